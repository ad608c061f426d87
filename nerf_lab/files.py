"""Writing files so that a reader never sees half of one: through a temporary file beside it and a rename."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path


def write_atomically(path: str | Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp)`` on a temporary path beside ``path``, then rename it to ``path``. A failed write (a
    full disk, an error in ``write``) leaves the previous file as it was, and no temporary file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text_atomically(path: str | Path, text: str) -> None:
    """A text file (a report's markdown or CSV, a json), written atomically."""
    write_atomically(path, lambda tmp: tmp.write_text(text))


def write_json(path: str | Path, payload: dict) -> None:
    """``payload`` as indented JSON (no NaN: strict JSON), written atomically."""
    write_text_atomically(path, json.dumps(payload, indent=2, default=str, allow_nan=False))
