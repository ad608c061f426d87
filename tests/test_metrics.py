"""Image metrics: PSNR's cap and scale, and SSIM against an independent (kornia) computation with the NeRF
convention (11x11 Gaussian window, sigma 1.5, VALID borders)."""

from __future__ import annotations

import contextlib
import math

import kornia
import pytest
import torch

from nerf_lab.engine import metrics
from nerf_lab.engine.losses import ssim_map

MODES = ["float64", "float32", "bf16-autocast"]


def dtype_of(mode: str) -> torch.dtype:
    return torch.float64 if mode == "float64" else torch.float32


def region(mode: str):
    return torch.autocast("cpu", dtype=torch.bfloat16) if mode == "bf16-autocast" else contextlib.nullcontext()


# ------------------------------------------------------------------ PSNR

@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("value", [0.0, 0.5, 1.0])
def test_psnr_of_identical_images_is_the_cap(mode, value):
    img = torch.full((8, 8, 3), value, dtype=dtype_of(mode))
    with region(mode):
        p = metrics.psnr(img, img.clone())
    assert torch.isfinite(p)
    assert float(p) == pytest.approx(metrics.PSNR_CAP_DB) and metrics.PSNR_CAP_DB == 100.0


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize(("mse", "db"), [(0.01, 20.0), (1e-4, 40.0), (1.0, 0.0)])
def test_psnr_of_known_mse(mode, mse, db):
    target = torch.zeros(16, 16, 3, dtype=dtype_of(mode))
    pred = target + math.sqrt(mse)
    with region(mode):
        p = metrics.psnr(pred, target)
    assert p.dtype == torch.float32
    assert float(p) == pytest.approx(db, abs=1e-4)


def test_psnr_near_the_cap_is_monotone_and_capped():
    target = torch.zeros(4, 4, 3)
    assert float(metrics.psnr(target + 1e-6, target)) == pytest.approx(100.0, abs=1e-3)  # MSE 1e-12 < floor
    assert float(metrics.psnr(target + 1e-4, target)) == pytest.approx(80.0, abs=1e-3)


# ------------------------------------------------------------------ SSIM

def kornia_ssim(a: torch.Tensor, b: torch.Tensor) -> float:
    return float(kornia.metrics.ssim(a.double(), b.double(), 11, padding="valid").mean())


def images(kind: str) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed({"random": 0, "noisy": 1, "structured": 2, "shifted": 3}[kind])
    if kind == "random":
        return torch.rand(2, 3, 64, 64, generator=gen), torch.rand(2, 3, 64, 64, generator=gen)
    if kind == "noisy":
        a = torch.rand(1, 3, 64, 64, generator=gen)
        return a, (a + 0.1 * torch.randn(a.shape, generator=gen)).clamp(0, 1)
    yy, xx = torch.meshgrid(torch.linspace(0, 1, 64), torch.linspace(0, 1, 64), indexing="ij")
    checker = ((torch.floor(xx * 8) + torch.floor(yy * 8)) % 2)
    gradient = 0.5 * (xx + yy)
    ring = (torch.sin(20 * ((xx - 0.5) ** 2 + (yy - 0.5) ** 2).sqrt()) + 1) / 2
    a = torch.stack([checker, gradient, ring])[None]
    if kind == "structured":
        b = torch.stack([gradient, ring, checker])[None]
    else:  # the same structure shifted and dimmed
        b = 0.8 * torch.roll(a, shifts=(2, 3), dims=(-2, -1)) + 0.1
    return a, b


@pytest.mark.parametrize("kind", ["random", "noisy", "structured", "shifted"])
def test_ssim_matches_kornia_valid_and_the_loss_map(kind):
    a, b = images(kind)
    reference = kornia_ssim(a, b)
    ours = float(metrics.ssim(a, b))
    assert ours == pytest.approx(reference, abs=1e-5)
    assert float(ssim_map(a, b).mean()) == pytest.approx(reference, abs=1e-5)
    assert float(ssim_map(a.double(), b.double()).mean()) == pytest.approx(ours, abs=1e-5)
    # (H, W, 3) images give the same number
    assert float(metrics.ssim(a[0].permute(1, 2, 0), b[0].permute(1, 2, 0))) == pytest.approx(
        kornia_ssim(a[:1], b[:1]), abs=1e-5)


def test_ssim_of_an_image_with_itself_is_one_and_bf16_does_not_change_it():
    a, b = images("noisy")
    assert float(metrics.ssim(a, a)) == pytest.approx(1.0, abs=1e-6)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        in_bf16 = metrics.ssim(a, b)
    assert in_bf16.dtype == torch.float32
    assert float(in_bf16) == pytest.approx(float(metrics.ssim(a, b)), abs=1e-7)


@pytest.mark.parametrize(("c1", "c2"), [(0.5, 0.5), (0.0, 0.0), (1.0, 1.0), (0.2, 0.8), (0.0, 1.0)])
def test_ssim_of_constant_images_is_finite(c1, c2):
    a, b = torch.full((1, 3, 32, 32), c1), torch.full((1, 3, 32, 32), c2)
    value = metrics.ssim(a, b)
    assert torch.isfinite(value) and -1.0 <= float(value) <= 1.0 + 1e-6
    if c1 == c2:
        assert float(value) == pytest.approx(1.0, abs=1e-5)
    assert float(value) == pytest.approx(kornia_ssim(a, b), abs=1e-4)
    assert torch.isfinite(ssim_map(a, b)).all()


def test_ssim_too_small_is_a_clear_error():
    with pytest.raises(ValueError, match="11x11"):
        metrics.ssim(torch.rand(10, 10, 3), torch.rand(10, 10, 3))
    # exactly the window: one valid window
    a, b = torch.rand(11, 11, 3), torch.rand(11, 11, 3)
    assert float(metrics.ssim(a, b)) == pytest.approx(
        kornia_ssim(a.permute(2, 0, 1)[None], b.permute(2, 0, 1)[None]), abs=1e-5)


# ------------------------------------------------------------------ bf16 inputs, for real

@pytest.mark.parametrize("name", ["psnr", "ssim"])
def test_bf16_renders_are_measured_in_float32(name):
    """A bf16 render (cast explicitly: CPU autocast lowers only matmuls, so the "bf16-autocast" cases above
    run in float32) is measured in float32: the value is that of the same numbers in float32, bit for bit."""
    g = torch.Generator().manual_seed(0)
    target = torch.rand(24, 24, 3, generator=g)
    pred = (target + 0.05 * torch.randn(24, 24, 3, generator=g)).clamp(0, 1).to(torch.bfloat16)
    measure = getattr(metrics, name)
    value = measure(pred, target)
    assert value.dtype == torch.float32 and torch.isfinite(value)
    assert value.item() == measure(pred.float(), target).item()
