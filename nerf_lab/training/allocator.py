"""Keep freed activation memory in the process instead of handing it back to the OS on every free.

glibc's malloc serves each block above its mmap threshold (128 KiB, rising only as such blocks are freed)
with a fresh ``mmap`` and returns it with ``munmap`` on free. A training step allocates and frees the same
multi-MiB activation and gradient matrices hundreds of times, so every one of them is page-faulted and
zero-filled by the kernel again: in the profile of a bf16 step that shows up as the bias copy of each
``addmm`` and the ReLU backward running 5-50x slower than the same op on warm memory. Raising the mmap
threshold (and the trim threshold with it) makes those blocks come from the heap, where a freed block is
reused as it is. ``python -m nerf_lab.tools.bench`` measures the effect (docs/performance.md: Performance).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
#: glibc's ceiling for M_MMAP_THRESHOLD on 64-bit (HEAP_MAX / 2): larger values are refused.
GLIBC_MMAP_THRESHOLD_MAX_MB = 32


def keep_freed_memory(mmap_threshold_mb: int = GLIBC_MMAP_THRESHOLD_MAX_MB, trim_threshold_mb: int = 1024) -> bool:
    """Set glibc's ``M_MMAP_THRESHOLD`` and ``M_TRIM_THRESHOLD`` for this process.

    Blocks up to ``mmap_threshold_mb`` come from the heap; the heap is trimmed only once ``trim_threshold_mb``
    lies free at its top. Peak RSS is unchanged (the same blocks are live at the peak); memory freed after
    the peak stays with the process. Returns whether both settings were applied: False (and nothing
    changed) off Linux/glibc or for a refused value.
    """
    if not sys.platform.startswith("linux"):
        return False
    if not 0 < mmap_threshold_mb <= GLIBC_MMAP_THRESHOLD_MAX_MB or trim_threshold_mb <= 0:
        raise ValueError(f"mmap_threshold_mb must be in 1..{GLIBC_MMAP_THRESHOLD_MAX_MB} and trim_threshold_mb > 0, "
                         f"got {mmap_threshold_mb}, {trim_threshold_mb}")
    mallopt = _libc_function("mallopt")
    if mallopt is None:  # musl and other libcs without mallopt
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    trim = min(trim_threshold_mb * 2**20, 2**31 - 1)
    return bool(mallopt(M_MMAP_THRESHOLD, mmap_threshold_mb * 2**20)) and bool(mallopt(M_TRIM_THRESHOLD, trim))


def return_freed_memory() -> bool:
    """Hand the heap's free pages back to the OS now (glibc's ``malloc_trim(0)``): the pages
    :func:`keep_freed_memory` keeps between live blocks (``callbacks.freed_memory`` asks every 100 steps and
    before the test pass). Returns whether memory was released: False off glibc, or with none free."""
    trim = _libc_function("malloc_trim") if sys.platform.startswith("linux") else None
    if trim is None:
        return False
    trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int
    return bool(trim(0))


def _libc_function(name: str):
    """The C library's function ``name`` (a ctypes function), or None where the library or the name is missing."""
    try:
        return getattr(ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6"), name)
    except (OSError, AttributeError):
        return None


#: Where oneDNN and PyTorch's oneDNN layer (ideep) read their caches' capacities from, once, at first use: oneDNN's
#: primitive cache, and ideep's own per-thread cache of oneDNN computations. Both hold 1,024 by default.
ONEDNN_CACHE_VARIABLES = ("ONEDNN_PRIMITIVE_CACHE_CAPACITY", "LRU_CACHE_CAPACITY")


def cap_onednn_caches(capacity: int | None) -> list[str]:
    """Keep at most ``capacity`` entries in oneDNN's primitive cache and in ideep's computation cache (a kernel
    built for one matrix shape, with its scratch memory) instead of 1,024 each. The samples an occupancy grid
    keeps change in number as it learns, so the field's matrices go through a ladder of shapes
    (``nerf_lab.engine.occupancy.bucket_size``) and seldom come back to the early ones: with every kernel kept, a
    hash-grid run's RSS rose by ~320 MB in 90 s of training on mic at 100x100; capped at 128, by ~60 MB
    (docs/performance.md: memory). Set through the environment, so it applies where oneDNN has not run in this
    process yet, and never over a variable the user set. Returns the variables it set; None sets nothing."""
    if capacity is None:
        return []
    if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 0:
        raise ValueError(f"onednn_cache must be a whole number >= 0 or null, got {capacity!r}")
    unset = [name for name in ONEDNN_CACHE_VARIABLES if name not in os.environ]
    for name in unset:
        os.environ[name] = str(capacity)
    return unset


def apply_run_setting(cfg) -> None:
    """Apply a run config's ``allocator`` (a ``_target_`` node, normally :func:`keep_freed_memory`; null: malloc
    as it is) and its ``onednn_cache`` (:func:`cap_onednn_caches`): what training does before it builds anything,
    and the render command before it renders."""
    cap_onednn_caches(cfg.get("onednn_cache"))
    if cfg.get("allocator") is not None:
        from hydra.utils import call

        call(cfg.allocator)
