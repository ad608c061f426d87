"""Shared command-line behaviour: a user's mistake is one line on stderr and exit status 2 (an unwritable run
dir too, checked by a Hydra callback before Hydra creates it, and an unknown group option, checked against
``conf/<group>/`` before Hydra starts); a run that stopped itself (non-finite steps) or a full disk one line and
status 1; SIGTERM status 143 after the interrupt checkpoint."""

from __future__ import annotations

import errno
import re
import signal
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from hydra.experimental.callback import Callback


def user_error(err: BaseException) -> BaseException | None:
    """The user-input error behind ``err`` (following its causes), or None for a genuine failure."""
    from nerf_lab.data.blender import DatasetFormatError
    from nerf_lab.data.simulator import SceneSpecError
    from nerf_lab.errors import UserInputError

    user_types = (DatasetFormatError, UserInputError, SceneSpecError, FileNotFoundError)
    seen: BaseException | None = err
    while seen is not None:
        if isinstance(seen, user_types):
            return seen
        seen = seen.__cause__ or seen.__context__
    return None


STORAGE_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EROFS)


def storage_error(err: BaseException) -> OSError | None:
    """The full-disk, over-quota or read-only-filesystem error behind ``err`` (following its causes), if any."""
    seen: BaseException | None = err
    while seen is not None:
        if isinstance(seen, OSError) and seen.errno in STORAGE_ERRNOS:
            return seen
        seen = seen.__cause__ or seen.__context__
    return None


#: Hydra's flags whose value is the next argument (``-cn train``), not an override.
_FLAGS_WITH_VALUE = {"-cn", "--config-name", "-c", "--cfg", "-p", "--package", "-sc", "--shell-completion",
                     "--experimental-rerun"}
#: Flags (and an override) that make Hydra look for configs elsewhere too: then the choices are not all in conf/.
_OTHER_CONFIG_DIRS = ("-cp", "--config-path", "-cd", "--config-dir", "hydra.searchpath")
_PLAIN_KEY = re.compile(r"[A-Za-z_]\w*")
_PLAIN_CHOICE = re.compile(r"[\w.\-]+(/[\w.\-]+)*")


def check_group_choices(argv: Sequence[str], conf_dir: str | Path) -> None:
    """Every ``group=option`` on a command line (``loss=l1``; a sweep's ``loss=mse,l1`` too) must name a file
    ``conf_dir/<group>/<option>.yaml``: a :class:`~nerf_lab.errors.UserInputError` naming the group, the bad
    choice and the available ones (Hydra's own message is several lines with its search path). Left to Hydra:
    ``+group=``, ``~group``, ``group/subgroup=``, ``key@package=``, dotted keys, sweep functions
    (``choice(...)``), ``null``, and everything once ``--config-dir``/``--config-path``/``hydra.searchpath``
    add other config dirs; ``hydra`` is Hydra's own group."""
    from nerf_lab.errors import UserInputError

    args = list(argv)
    if any(a.split("=", 1)[0].lstrip("+~") in _OTHER_CONFIG_DIRS for a in args):
        return
    conf_dir = Path(conf_dir)
    problems, after_flag = [], False
    for arg in args:
        if after_flag or arg.startswith("-"):
            after_flag = not after_flag and arg in _FLAGS_WITH_VALUE
            continue
        key, eq, value = arg.partition("=")
        group = conf_dir / key
        if not eq or key == "hydra" or not _PLAIN_KEY.fullmatch(key) or not group.is_dir():
            continue
        choices = value.split(",")
        if not all(_PLAIN_CHOICE.fullmatch(c) for c in choices):
            continue
        for choice in choices:
            if choice != "null" and not any((group / f"{choice}{ext}").is_file() for ext in (".yaml", ".yml")):
                options = sorted({p.stem for p in group.iterdir() if p.suffix in (".yaml", ".yml")})
                problems.append(f"{key}={choice}: expected one of {', '.join(options)} ({conf_dir.name}/{key}/)")
    if problems:
        raise UserInputError("; ".join(problems))


def check_sweep_values(argv: Sequence[str]) -> None:
    """Values that Hydra's sweeper or launcher reads before any job starts, where an error would be Hydra's
    traceback and exit status 1: ``seeds=K`` (the experiments' ``seed: ${nerf_lab.seed_list:${seeds}}``) and
    joblib's ``hydra.launcher.n_jobs``."""
    import yaml

    from nerf_lab.training.launchers import joblib_workers, usable_cores
    from nerf_lab.training.resolvers import seed_list

    checks = {"seeds": seed_list, "hydra.launcher.n_jobs": lambda n: joblib_workers(n, usable_cores())}
    for arg in argv:
        key, eq, value = arg.partition("=")
        check = checks.get(key.lstrip("+")) if eq and "," not in value else None  # a sweep over it: Hydra's
        if check is not None:
            try:
                check(yaml.safe_load(value))
            except yaml.YAMLError:
                check(value)


class RunDirCheck(Callback):
    """A Hydra callback: before Hydra creates the run (or sweep) dir, check that it can be created, so that an
    unwritable ``hydra.run.dir`` is one line and exit status 2 rather than Hydra's traceback."""

    def on_run_start(self, config, **kwargs) -> None:
        self._check("hydra.run.dir", config.hydra.run.dir)

    def on_multirun_start(self, config, **kwargs) -> None:
        self._check("hydra.sweep.dir", config.hydra.sweep.dir)

    @staticmethod
    def _check(key: str, directory: str) -> None:
        import os
        from pathlib import Path

        path = Path(directory).absolute()
        existing = next(p for p in (path, *path.parents) if p.exists())
        if existing.is_dir() and os.access(existing, os.W_OK | os.X_OK):
            return
        why = "is not a directory" if not existing.is_dir() else "is not writable"
        print(f"error: {key}={directory}: cannot create the run dir there ({existing} {why}); "
              f"give another with {key}=...", file=sys.stderr)
        raise SystemExit(2)


@contextmanager
def exit_on_user_error() -> Iterator[None]:
    """Turn a user-input error into ``error: <message>`` on stderr and exit status 2 (no traceback), a
    :class:`~nerf_lab.errors.RunStopped` into its message and status 1, and Lightning's SIGTERM exit (after
    the interrupt checkpoint is saved) into status 143; anything else propagates."""
    from nerf_lab.errors import RunStopped, note_reported

    try:
        yield
    except BaseException as err:
        # Lightning raises this (a SystemExit without a code) on SIGTERM; it can only come once it is loaded
        sigterm = getattr(sys.modules.get("lightning.pytorch.utilities.exceptions"), "SIGTERMException", ())
        if sigterm and isinstance(err, sigterm):
            raise SystemExit(128 + signal.SIGTERM) from None
        if isinstance(err, RunStopped):
            print(f"error: {err}", file=sys.stderr)
            raise SystemExit(1) from None
        full = storage_error(err)
        if full is not None:  # write_json keeps the previous file whole
            print(f"error: cannot write {full.filename or 'a result file'}: {full.strerror}; the previous file, "
                  "if any, is unchanged: free space (or fix the permissions) and run again", file=sys.stderr)
            raise SystemExit(1) from None
        cause = user_error(err) if isinstance(err, Exception) else None
        if cause is None:
            raise
        note_reported(err, f"error: {cause}")
        print(f"error: {cause}", file=sys.stderr)
        raise SystemExit(2) from None
