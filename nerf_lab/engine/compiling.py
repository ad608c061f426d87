"""``torch.compile`` where it can build kernels, the eager function where it cannot.

The engine compiles a few small, hot functions (the hash encoding, the occupancy grid's test of every sample):
each is one loop in C++ instead of a dozen passes over its tensors. Compiling needs a C++ compiler at run time;
:func:`compiler_available` says whether there is one, and :func:`compiled_or_eager` falls back to the exact eager
function, with one warning, where the first compiled call fails.
"""

from __future__ import annotations

import logging
import os
import shutil
from collections.abc import Callable

log = logging.getLogger(__name__)

#: ``NERF_LAB_COMPILE=0`` (or ``false``, ``off``, ``no``) makes every ``auto`` compile run eagerly: what the test
#: suite sets, whose processes would each compile afresh on a new machine (minutes in all); ``compile=true`` still
#: compiles.
COMPILE_VARIABLE = "NERF_LAB_COMPILE"


def compiler_available() -> bool:
    """Whether ``torch.compile`` can build CPU kernels here: a C++ compiler on the PATH (``$CXX``, ``c++``, ``g++``
    or ``clang++``), unless ``NERF_LAB_COMPILE`` says no. What ``compile="auto"`` decides by; a compile that still
    fails falls back to eager."""
    if os.environ.get(COMPILE_VARIABLE, "").strip().lower() in ("0", "false", "off", "no"):
        return False
    return any(shutil.which(name) for name in (os.environ.get("CXX", ""), "c++", "g++", "clang++") if name)


def warn_eager(what: str, err: Exception) -> None:
    """The one warning that compiling ``what`` failed and it runs eagerly."""
    first = str(err).splitlines()[0] if str(err) else type(err).__name__
    log.warning("%s: torch.compile failed (%s); running eagerly", what, first)


def compiled_or_eager(function: Callable, what: str, eager: Callable | None = None, **compile_kwargs) -> Callable:
    """``function`` through ``torch.compile(function, **compile_kwargs)``; where its first call raises, a warning
    naming ``what`` and ``eager`` (``function`` itself when None) from then on: the same values, the compiled
    function being a faster form of it."""
    import torch

    compiled = torch.compile(function, **compile_kwargs)
    fallback = function if eager is None else eager
    state: dict[str, Callable] = {}

    def call(*args, **kwargs):
        run = state.get("run")
        if run is not None:
            return run(*args, **kwargs)
        try:
            out = compiled(*args, **kwargs)
            state["run"] = compiled
        except Exception as err:  # noqa: BLE001 - whatever the compiler raises, the eager function is exact
            warn_eager(what, err)
            state["run"] = fallback
            out = fallback(*args, **kwargs)
        return out

    return call
