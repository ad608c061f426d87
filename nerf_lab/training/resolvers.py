"""The project's OmegaConf resolvers, registered by train.py before Hydra composes a run."""

from __future__ import annotations

from pathlib import Path

from omegaconf import OmegaConf

from nerf_lab.errors import UserInputError


def train_wall_s(run_dir: str) -> float:
    """``${nerf_lab.train_wall_s:DIR}``: ``cost.train_wall_s`` of a finished run, for a run that trains
    for as long as another took."""
    from nerf_lab.training.record import read_record

    result = read_record(run_dir)
    if result is None:
        raise UserInputError(f"{run_dir}: no metrics.json (has that run finished?)")
    if result.get("status") != "ok":
        raise UserInputError(f"{Path(run_dir) / 'metrics.json'}: that run failed ({result.get('error')})")
    return float(result["cost"]["train_wall_s"])


def train_wall_time(run_dir: str) -> str:
    """``${nerf_lab.train_wall_time:DIR}``: that run's ``cost.train_wall_s`` as Lightning's ``max_time``
    string (DD:HH:MM:SS, rounded to the second)."""
    seconds = max(1, round(train_wall_s(run_dir)))
    return f"{seconds // 86400:02d}:{seconds // 3600 % 24:02d}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


def seed_list(count) -> str:
    """``${nerf_lab.seed_list:K}``: the sweep values ``0,1,...,K-1`` for ``seed`` (``seeds=K``)."""
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise UserInputError(f"seeds must be a whole number >= 1, got {count!r}")
    return ",".join(str(k) for k in range(count))


def seconds_label(max_time: str) -> str:
    """``${nerf_lab.seconds_label:DD:HH:MM:SS}``: a budget as a dir-name label, e.g. ``00:00:02:30`` -> ``150s``."""
    from nerf_lab.training.schedules import max_time_seconds

    return f"{round(max_time_seconds(str(max_time)))}s"


def sweep_or_run_dir(run_dir: str) -> str:
    """The dir a store shared by a sweep's runs lives in: the sweep's dir in a Hydra multirun, else ``run_dir``
    (a single run, or a config composed outside Hydra's app)."""
    from hydra.core.hydra_config import HydraConfig

    if HydraConfig.initialized():
        hc = HydraConfig.get()
        if str(hc.mode).endswith("MULTIRUN"):
            return str(hc.sweep.dir)
    return run_dir


def register_resolvers() -> None:
    OmegaConf.register_new_resolver("nerf_lab.train_wall_s", train_wall_s, replace=True)
    OmegaConf.register_new_resolver("nerf_lab.train_wall_time", train_wall_time, replace=True)
    OmegaConf.register_new_resolver("nerf_lab.seed_list", seed_list, replace=True)
    OmegaConf.register_new_resolver("nerf_lab.seconds_label", seconds_label, replace=True)
    OmegaConf.register_new_resolver("nerf_lab.sweep_or_run_dir", sweep_or_run_dir, replace=True)
