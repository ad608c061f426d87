"""The device-dependent choices: the mixed precision a run takes and the rays per render chunk."""

from __future__ import annotations

import torch

from nerf_lab.engine import device
from nerf_lab.engine.device import auto_precision, render_chunk_for


def fake_gpu(monkeypatch, bf16: bool, free_gib: float = 40.0) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *a, **k: bf16)
    monkeypatch.setattr(torch.cuda, "mem_get_info", lambda *a, **k: (int(free_gib * 2**30), int(80 * 2**30)))


def test_a_cpu_takes_bf16_mixed_where_it_has_bf16_kernels_else_float32(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.setattr(device, "cpu_has_bf16", lambda: True)
    assert auto_precision("auto") == auto_precision("cpu") == auto_precision("gpu") == "bf16-mixed"
    monkeypatch.setattr(device, "cpu_has_bf16", lambda: False)  # an AVX2-only CPU: bf16 GEMMs ~40x slower
    assert auto_precision("auto") == auto_precision("cpu") == "32-true"


def test_cpu_has_bf16_follows_onednn(monkeypatch):
    device.cpu_has_bf16.cache_clear()
    monkeypatch.setattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", lambda: False, raising=False)
    assert device.cpu_has_bf16() is False
    device.cpu_has_bf16.cache_clear()
    monkeypatch.setattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", lambda: True, raising=False)
    assert device.cpu_has_bf16() is torch.backends.mkldnn.is_available()
    device.cpu_has_bf16.cache_clear()


def test_a_gpu_takes_bf16_where_it_has_it_else_fp16_with_a_scaler(monkeypatch):
    monkeypatch.setattr(device, "cpu_has_bf16", lambda: True)
    fake_gpu(monkeypatch, bf16=True)
    assert auto_precision("gpu") == auto_precision("auto") == "bf16-mixed"
    fake_gpu(monkeypatch, bf16=False)
    assert auto_precision("gpu") == auto_precision("cuda") == "16-mixed"
    assert auto_precision("cpu") == "bf16-mixed"  # a CPU run on a GPU machine


def test_render_chunks_follow_the_device(monkeypatch):
    assert render_chunk_for(torch.device("cpu"), 64) == 1024
    assert render_chunk_for(torch.device("cpu"), 96) == 640  # 65,536 samples a chunk, in whole 64s of rays
    assert render_chunk_for(torch.device("cpu"), 192) == 320  # the paper's 64 + 128
    assert render_chunk_for(torch.device("cpu"), 10_000) == 64
    assert render_chunk_for(torch.device("cpu"), 64, 333) == 333  # a number is kept
    # with an occupancy grid a chunk's dense part is only depths and a mask: 8x the samples, at most 8192 rays
    assert render_chunk_for(torch.device("cpu"), 64, skipping=True) == 8192
    assert render_chunk_for(torch.device("cpu"), 192, skipping=True) == 2688
    assert render_chunk_for(torch.device("cpu"), 64, 333, skipping=True) == 333
    fake_gpu(monkeypatch, bf16=True, free_gib=40.0)
    big = render_chunk_for(torch.device("cuda", 0), 192)
    expected = int(0.25 * 40 * 2**30 // (192 * device.RENDER_BYTES_PER_SAMPLE)) // 1024 * 1024
    assert big == min(65536, expected) and big % 1024 == 0 and big > 1024
    fake_gpu(monkeypatch, bf16=True, free_gib=0.01)
    assert render_chunk_for(torch.device("cuda", 0), 192) == 1024  # never below the CPU chunk
    fake_gpu(monkeypatch, bf16=True, free_gib=1000.0)
    assert render_chunk_for(torch.device("cuda", 0), 2) == 65536  # capped
