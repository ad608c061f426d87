"""Shared command-line behaviour: a user's mistake is one line on stderr and exit status 2."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager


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


@contextmanager
def exit_on_user_error() -> Iterator[None]:
    """Turn a user-input error into ``error: <message>`` on stderr and exit status 2 (no traceback);
    anything else propagates."""
    try:
        yield
    except Exception as err:
        cause = user_error(err)
        if cause is None:
            raise
        print(f"error: {cause}", file=sys.stderr)
        raise SystemExit(2) from None
