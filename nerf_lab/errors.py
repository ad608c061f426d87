"""Errors reported in one line, no traceback: the user's input is wrong (a config value, a file), or a run
stopped itself and says why."""

from __future__ import annotations

import os
import sys
from pathlib import Path

#: Set (by the test suite) to a file: each user error the command line reports appends its site there, so that
#: a test can check that every user error of the package is reached through the command line by some test.
REPORTED_ERRORS_ENV = "NERF_LAB_REPORTED_ERRORS"
_PACKAGE_PARENT = Path(__file__).resolve().parent.parent


class UserInputError(ValueError):
    """A bad config value or input file; the message says which and why. ``site``: ``"path.py:line"`` of the
    expression that built it (the path relative to the package's parent dir), for the walk over every user
    error in the tests."""

    def __init__(self, *args: object) -> None:
        super().__init__(*args)
        self.site = _construct_site()


class RunStopped(RuntimeError):
    """A run that stopped itself before its end (e.g. non-finite steps in a row); metrics.json says why."""


def _construct_site() -> str | None:
    """``"path.py:line"`` of the call that built the error being initialised (past the ``__init__`` of its
    subclasses)."""
    frame = sys._getframe(2)
    while frame is not None and frame.f_code.co_name == "__init__" and isinstance(frame.f_locals.get("self"),
                                                                                     UserInputError):
        frame = frame.f_back
    if frame is None:
        return None
    path = Path(frame.f_code.co_filename).resolve()
    try:
        return f"{path.relative_to(_PACKAGE_PARENT).as_posix()}:{frame.f_lineno}"
    except ValueError:
        return f"{path.as_posix()}:{frame.f_lineno}"


def note_reported(err: BaseException, printed: str) -> None:
    """Append the site of every user error in ``err``'s chain, with the command and the line ``printed``, to
    the file ``$NERF_LAB_REPORTED_ERRORS`` names, if it is set (nothing otherwise)."""
    log = os.environ.get(REPORTED_ERRORS_ENV)
    if not log:
        return
    sites, seen = [], err
    while seen is not None:
        if isinstance(seen, UserInputError) and seen.site:
            sites.append(seen.site)
        seen = seen.__cause__ or seen.__context__
    if sites:
        import json

        command = " ".join(_command_words(sys.argv))
        with open(log, "a", encoding="utf-8") as file:
            file.write("".join(json.dumps({"site": site, "command": command, "message": printed}) + "\n"
                               for site in sites))


def _command_words(argv: list[str]) -> list[str]:
    """``python train.py ...`` / ``python -m nerf_lab.tools.render ...`` for ``sys.argv``, each word shell-quoted."""
    import shlex

    script = Path(argv[0]) if argv else Path("?")
    parts = script.with_suffix("").parts
    if "nerf_lab" in parts:  # python -m nerf_lab.x
        module = ".".join(parts[parts.index("nerf_lab"):]).removesuffix(".__main__").removesuffix(".__init__")
        head = ["python", "-m", module]
    else:
        head = ["python", script.name]
    return head + [shlex.quote(a) for a in argv[1:]]
