"""Sweeps handed to Hydra's launcher and sweeper plugins (docs/scale-out.md: Scale-out).

The plugins run the jobs; this module fits each job to its share of the machine and keeps an Optuna
study's storage where the sweeper can open it:

- :func:`share_threads`, called by ``train.py`` at the start of every job: under ``hydra/launcher=joblib``
  the jobs of a sweep run side by side on one machine, so each takes ``usable cores // n_jobs`` torch
  threads (at least 1) instead of all of them (joblib itself passes an exported ``OMP_NUM_THREADS`` on to
  every worker unchanged); under the submitit launchers (``slurm``, ``slurm_local``) each job takes its
  ``cpus_per_task``. The top-level ``threads`` key (conf/train.yaml) is ``auto`` (that rule; a single run
  or the sequential basic launcher keeps torch's default), a whole number (every run, single or swept,
  takes that many) or null (torch is left alone).
- :class:`OptunaStorageDir`, a Hydra callback of ``hparams_search=optuna``: SQLite cannot create the dir of
  its database file, so before the sweeper opens ``sqlite:///<dir>/optuna.db`` the dir is made.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback

from nerf_lab.errors import UserInputError

log = logging.getLogger(__name__)

#: What child processes (data loader workers, subprocesses) read for their own thread pools.
THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS")


def usable_cores() -> int:
    """The CPUs this process may run on (its affinity: a SLURM allocation, ``taskset``), else all."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def joblib_workers(n_jobs: Any, cores: int) -> int:
    """How many jobs joblib runs at once for ``n_jobs``: as joblib reads it, -1 is all cores, -2 all but
    one, ...; None is 1."""
    if n_jobs is None:
        return 1
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, int) or n_jobs == 0:
        raise UserInputError(f"hydra.launcher.n_jobs={n_jobs}: expected a number of parallel jobs >= 1, or -1 "
                             "(all cores), -2 (all but one), ...")
    return max(1, cores + 1 + n_jobs) if n_jobs < 0 else n_jobs


def job_threads(threads: Any, launcher: Mapping | None, in_multirun: bool, cores: int) -> int | None:
    """The torch threads one job should take, or None to leave torch's default (all cores).

    ``threads``: the config's ``threads`` (``auto`` or a whole number >= 1); ``launcher``: the job's
    ``hydra.launcher`` config; ``cores``: :func:`usable_cores`."""
    if threads is None:
        return None
    if isinstance(threads, int) and not isinstance(threads, bool):
        if threads < 1:
            raise UserInputError(f"threads={threads}: expected auto or a whole number >= 1")
        return threads
    if threads != "auto":
        raise UserInputError(f"threads={threads}: expected auto or a whole number >= 1")
    if not in_multirun or launcher is None:
        return None
    target = str(launcher.get("_target_", ""))
    if target.endswith("JoblibLauncher"):  # n_jobs jobs side by side on this machine
        return max(1, cores // joblib_workers(launcher.get("n_jobs", -1), cores))
    if "hydra_submitit_launcher" in target:  # a job (each task of it) owns cpus_per_task cores
        cpus = launcher.get("cpus_per_task")
        return max(1, min(int(cpus), cores)) if cpus else None
    return None  # the basic launcher runs one job at a time: all cores


def share_threads(cfg: Mapping) -> int | None:
    """Set this job's torch threads (and ``OMP_NUM_THREADS`` / ``MKL_NUM_THREADS`` for its children) by
    :func:`job_threads` from ``cfg.threads`` and the running Hydra launcher. Returns the threads set, or
    None where torch keeps its default."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    launcher, in_multirun = None, False
    if HydraConfig.initialized():
        hydra_cfg = HydraConfig.get()
        launcher, in_multirun = hydra_cfg.get("launcher"), hydra_cfg.mode == RunMode.MULTIRUN
    n = job_threads(cfg.get("threads", "auto"), launcher, in_multirun, usable_cores())
    if n is None:
        return None
    import torch

    torch.set_num_threads(n)
    for var in THREAD_ENV:
        os.environ[var] = str(n)
    log.info("torch threads: %d (of %d usable cores)", n, usable_cores())
    return n


def sqlite_path(storage: Any) -> Path | None:
    """The database file of a ``sqlite:///path`` storage URL, else None."""
    prefix = "sqlite:///"
    if not isinstance(storage, str) or not storage.startswith(prefix):
        return None
    path = storage[len(prefix):]
    return Path(path) if path and path != ":memory:" else None


class OptunaStorageDir(Callback):
    """Before the Optuna sweeper opens ``hydra.sweeper.storage``, create the dir of its SQLite file (SQLite
    creates the file but not its dir), so that the first sweep of a study starts in a fresh sweep dir."""

    def on_multirun_start(self, config, **kwargs) -> None:
        sweeper = config.hydra.get("sweeper") or {}
        path = sqlite_path(sweeper.get("storage"))
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
