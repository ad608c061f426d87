"""Choices that depend on the device a run trains on: the mixed precision it supports, and how many rays a
render chunk holds. On a CPU they are the values measured here; on a GPU they follow what the card has."""

from __future__ import annotations

import functools

import torch

#: bytes of activations per sample in a no-grad render pass (an 8x256 field: a few 256-wide fp32 layers live
#: at once, plus the encodings), a deliberately high estimate
RENDER_BYTES_PER_SAMPLE = 8192
CPU_RENDER_CHUNK = 1024  # rays: renders as fast as 4096 on the CPU at under half the memory (docs/performance.md: Performance)
#: samples per CPU render chunk: 1024 rays of 64 samples (the CPU presets' and the hash grid's); a model with more
#: samples per ray renders fewer rays a chunk (the paper's 64 + 128: 320), which held its test pass on mic at 100x100
#: from 1,384 to 935 MB peak RSS (docs/performance.md: memory)
CPU_RENDER_SAMPLES = 65536
#: rays per CPU render chunk where an occupancy grid skips empty space: what a chunk holds for all its samples is
#: only their depths and which the grid keeps (the field runs on the kept ones, at most ``PACKED_RENDER_SAMPLES``
#: at a time: ``nerf_lab.engine.occupancy``); 8192 rays of 64 samples rendered the hash grid 1.7x faster than 1024
#: (docs/performance.md: the hash grid's step, third round)
CPU_SKIPPING_RENDER_RAYS = 8192


@functools.cache
def cpu_has_bf16() -> bool:
    """Whether this CPU runs bf16 matrix products in oneDNN (AVX-512 and later: Zen 4, Xeon with or without
    AMX). Without it (an AVX2-only CPU) oneDNN has no bf16 kernel at all and PyTorch's fallback bf16 GEMM
    is some 40x slower than float32 (docs/performance.md: Performance)."""
    probe = getattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", None)
    return bool(torch.backends.mkldnn.is_available() and probe is not None and probe())


def auto_precision(accelerator: str = "auto") -> str:
    """``trainer.precision=auto`` (filled in by ``nerf_lab.training.run.derive_settings``): ``bf16-mixed`` on a CPU
    with bf16 kernels and on GPUs with bf16 (Ampere and later), ``32-true`` on a CPU without them, ``16-mixed``
    (a loss scaler guards fp16's range) on older GPUs."""
    wants_gpu = str(accelerator) in ("gpu", "cuda") or (str(accelerator) == "auto" and torch.cuda.is_available())
    if not wants_gpu or not torch.cuda.is_available():
        return "bf16-mixed" if cpu_has_bf16() else "32-true"
    return "bf16-mixed" if torch.cuda.is_bf16_supported() else "16-mixed"


def render_chunk_for(device: torch.device, samples_per_ray: int, requested: int | str = "auto",
                     skipping: bool = False) -> int:
    """Rays per render chunk: ``requested`` when it is a number; for ``auto``, on the CPU 1024 or as many as hold
    ``CPU_RENDER_SAMPLES`` samples where that is fewer (a multiple of 64, at least 64) — with an occupancy grid
    (``skipping``) ``CPU_SKIPPING_RENDER_RAYS`` or as many as hold 8 × ``CPU_RENDER_SAMPLES`` samples — and on a
    GPU as many as a quarter of its free memory holds (a multiple of 1024, at most 65536)."""
    if requested != "auto":
        return int(requested)
    if device.type != "cuda":
        most, samples = (CPU_SKIPPING_RENDER_RAYS, 8 * CPU_RENDER_SAMPLES) if skipping else (CPU_RENDER_CHUNK, CPU_RENDER_SAMPLES)
        return min(most, max(64, samples // max(1, samples_per_ray) // 64 * 64))
    free, _ = torch.cuda.mem_get_info(device)
    rays = int(0.25 * free // (max(1, samples_per_ray) * RENDER_BYTES_PER_SAMPLE))
    return max(CPU_RENDER_CHUNK, min(65536, rays // 1024 * 1024))


def rank_and_world(trainer) -> tuple[int, int]:
    """(global rank, world size) of a Lightning trainer's process; (0, 1) without a trainer."""
    if trainer is None:
        return 0, 1
    return int(trainer.global_rank), int(trainer.world_size)
