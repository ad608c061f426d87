"""Shared command-line behaviour: a user's mistake is one line on stderr and exit status 2."""

from __future__ import annotations

import sys
from collections.abc import Callable

from hydra.errors import InstantiationException


def _user_error(err: BaseException) -> BaseException | None:
    from nerf_lab.data.blender import DatasetFormatError
    from nerf_lab.errors import UserInputError

    user_types: tuple[type[BaseException], ...] = (DatasetFormatError, UserInputError, FileNotFoundError)
    try:
        from nerf_lab.data.simulator import SceneSpecError

        user_types += (SceneSpecError,)
    except ImportError:
        pass
    seen = err
    while seen is not None:
        if isinstance(seen, user_types):
            return seen
        seen = seen.__cause__ or seen.__context__
    return None


def report_user_errors(entry: Callable[[], object]) -> int:
    """Run ``entry``; a user input error becomes ``error: <message>`` and exit code 2."""
    try:
        entry()
    except (Exception, SystemExit) as err:  # noqa: BLE001
        if isinstance(err, SystemExit):
            raise
        cause = _user_error(err)
        if cause is None:
            raise
        print(f"error: {cause}", file=sys.stderr)
        return 2
    return 0
