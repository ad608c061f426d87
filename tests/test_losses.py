"""Numerical behaviour of the photometric losses: log-cosh and Huber at their awkward points, SSIM on
degenerate patches, and every conf/loss/*.yaml building through Hydra."""

from __future__ import annotations

import contextlib
import math

import hydra
import pytest
import torch
from conftest import CONF_DIR
from omegaconf import OmegaConf

from nerf_lab.engine.losses import HuberLoss, LogCoshLoss, MSELoss, PhotometricLoss, SSIMLoss, log_cosh

MODES = ["float64", "float32", "bf16-autocast"]


def dtype_of(mode: str) -> torch.dtype:
    return torch.float64 if mode == "float64" else torch.float32


def region(mode: str):
    return torch.autocast("cpu", dtype=torch.bfloat16) if mode == "bf16-autocast" else contextlib.nullcontext()


def exact_log_cosh(x: float) -> float:
    """log(cosh(x)) to full float64 precision: 50 digits with mpmath (a torch dependency, through sympy)."""
    try:
        import mpmath
    except ImportError:  # float64 series/identity: log cosh x = log1p(2 sinh^2(x/2)), or |x| - log 2 + log1p(e^-2|x|)
        a = abs(x)
        return math.log1p(2 * math.sinh(a / 2) ** 2) if a < 20 else a - math.log(2) + math.log1p(math.exp(-2 * a))
    with mpmath.workdps(50):
        return float(mpmath.log(mpmath.cosh(mpmath.mpf(x))))


# ------------------------------------------------------------------ log-cosh

@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("x", [1e-8, -1e-8, 1e-3, 1.0, -1.0, 50.0, 1e4, -1e4])
def test_log_cosh_value_and_gradient(mode, x):
    xt = torch.tensor([x], dtype=dtype_of(mode), requires_grad=True)
    with region(mode):
        value = log_cosh(xt)
    (grad,) = torch.autograd.grad(value.sum(), xt)
    assert torch.isfinite(value).all() and torch.isfinite(grad).all()
    v, g = float(value.detach()), float(grad)
    # relative precision of the working dtype (float32 under autocast: the loss is not lowered to bf16)
    rtol = 1e-12 if mode == "float64" else 1e-6
    exact = exact_log_cosh(x)
    assert v == pytest.approx(exact, rel=rtol, abs=1e-300), (v, exact)
    naive = math.log(math.cosh(x)) if abs(x) < 700 else math.inf  # the float64 reference where finite
    if math.isfinite(naive):
        assert v == pytest.approx(naive, rel=rtol, abs=1e-15)
    else:
        assert v == pytest.approx(abs(x) - math.log(2.0), rel=rtol)
    assert v >= 0.0
    assert g == pytest.approx(math.tanh(x), rel=rtol, abs=1e-300)


@pytest.mark.parametrize("mode", MODES)
def test_log_cosh_large_residual_is_abs_minus_log2_and_never_overflows(mode):
    x = torch.tensor([100.0, 1e4, 1e30, -1e30], dtype=dtype_of(mode), requires_grad=True)
    with region(mode):
        value = log_cosh(x)
    (grad,) = torch.autograd.grad(value.sum(), x)
    assert torch.isfinite(value).all() and torch.isfinite(grad).all()
    torch.testing.assert_close(value, x.detach().abs() - math.log(2.0))
    torch.testing.assert_close(grad, torch.sign(x.detach()))


@pytest.mark.parametrize("mode", MODES)
def test_log_cosh_continuous_across_its_branch_switch(mode):
    # the implementation switches form at |x| = 10; value and gradient must not jump there
    x = torch.tensor([10.0 - 1e-5, 10.0, 10.0 + 1e-5], dtype=torch.float64).to(dtype_of(mode)).requires_grad_()
    with region(mode):
        value = log_cosh(x)
    (grad,) = torch.autograd.grad(value.sum(), x)
    ref = torch.tensor([exact_log_cosh(float(v)) for v in x.detach().double()], dtype=torch.float64)
    torch.testing.assert_close(value.double(), ref, rtol=1e-6, atol=0)
    torch.testing.assert_close(grad.double(), torch.tanh(x.detach().double()), rtol=1e-6, atol=0)


# ------------------------------------------------------------------ Huber

@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("delta", [0.5, 0.25, 0.1])
def test_huber_at_exactly_delta(mode, delta):
    loss = HuberLoss(delta=delta)
    target = torch.zeros(1, dtype=dtype_of(mode))
    # the residual that the loss (computing in float32) sees as exactly delta
    pred = torch.tensor([delta], dtype=torch.float32).to(dtype_of(mode)).requires_grad_()
    with region(mode):
        value = loss(pred, target)
    (grad,) = torch.autograd.grad(value, pred)
    tol = dict(rtol=1e-6, atol=1e-9)
    torch.testing.assert_close(float(value.detach()), delta**2 / 2, **tol)
    torch.testing.assert_close(float(grad), delta, **tol)
    # both sides continuous: just inside and just outside, value -> delta^2/2 and gradient -> delta
    for side in (1.0 - 1e-6, 1.0 + 1e-6):
        p = torch.tensor([delta * side], dtype=dtype_of(mode), requires_grad=True)
        with region(mode):
            v = loss(p, target)
        (g,) = torch.autograd.grad(v, p)
        torch.testing.assert_close(float(v.detach()), delta**2 / 2, rtol=1e-5, atol=0)
        torch.testing.assert_close(float(g), delta, rtol=1e-5, atol=0)


@pytest.mark.parametrize("mode", MODES)
def test_huber_and_log_cosh_are_half_mse_for_small_residuals(mode):
    gen = torch.Generator().manual_seed(0)
    target = torch.rand(256, 3, generator=gen, dtype=torch.float64).to(dtype_of(mode))
    signs = torch.randint(0, 2, (256, 3), generator=gen).to(target) * 2 - 1
    pred = target + 1e-3 * signs
    with region(mode):
        mse = MSELoss()(pred, target)
        huber = HuberLoss(delta=0.1)(pred, target)
        lc = LogCoshLoss()(pred, target)
    for value in (mse, huber, lc):
        assert value.dtype == torch.float32 and torch.isfinite(value)
    # residuals are 1e-3 up to float32 rounding of pred and target (relative ~1e-4 of the residual)
    torch.testing.assert_close(float(huber), float(mse) / 2, rtol=1e-5, atol=0)
    torch.testing.assert_close(float(lc), float(mse) / 2, rtol=1e-5, atol=0)  # x^4/12 term is 1e-7 relative


# ------------------------------------------------------------------ SSIM loss

def patches(value, n=2, size=16, dtype=torch.float32):
    if callable(value):
        return value(n * size * size).to(dtype)
    return torch.full((n * size * size, 3), float(value), dtype=dtype)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("mse_weight", [0.0, 0.5])
@pytest.mark.parametrize("values", [(0.5, 0.5), (0.0, 0.0), (1.0, 1.0), (0.2, 0.8), (0.0, 1.0)])
def test_ssim_loss_on_constant_patches_is_finite_with_finite_gradients(mode, mse_weight, values):
    pred = patches(values[0], dtype=dtype_of(mode)).requires_grad_()
    target = patches(values[1], dtype=dtype_of(mode))
    with region(mode):
        loss = SSIMLoss(mse_weight=mse_weight)(pred, target, patch_size=16)
    (grad,) = torch.autograd.grad(loss, pred)
    assert loss.dtype == torch.float32
    assert torch.isfinite(loss) and torch.isfinite(grad).all()
    loss = loss.detach()
    assert -1e-6 <= float(loss) <= 2.0 + 1e-6
    if values[0] == values[1]:
        assert float(loss) == pytest.approx(0.0, abs=1e-5)


def test_ssim_loss_rejects_one_pixel_patches_and_ray_batches():
    loss = SSIMLoss()
    rays = torch.rand(16, 3)
    with pytest.raises(ValueError, match="patch"):
        loss(rays, rays, patch_size=1)
    with pytest.raises(ValueError, match="patch batches"):
        loss(rays, rays, patch_size=None)
    with pytest.raises(ValueError, match="patch"):  # smaller than the window
        loss(torch.rand(4 * 64, 3), torch.rand(4 * 64, 3), patch_size=8)


# ------------------------------------------------------------------ config

LOSS_YAMLS = sorted((CONF_DIR / "loss").glob("*.yaml"))


@pytest.mark.parametrize("path", LOSS_YAMLS, ids=[p.stem for p in LOSS_YAMLS])
def test_every_loss_config_instantiates(path):
    cfg = OmegaConf.load(path)
    node = cfg.loss if "_target_" not in cfg else cfg  # ssim.yaml is `# @package _global_`
    loss = hydra.utils.instantiate(node)
    assert isinstance(loss, PhotometricLoss)
    pred, target = torch.rand(2 * 16 * 16, 3), torch.rand(2 * 16 * 16, 3)
    value = loss(pred, target, patch_size=16 if loss.needs_patches else None)
    assert value.ndim == 0 and torch.isfinite(value)


def test_loss_configs_were_found():
    assert {p.stem for p in LOSS_YAMLS} >= {"mse", "huber", "log_cosh", "ssim"}


# ------------------------------------------------------------------ bf16 inputs, for real

LOSSES_FOR_BF16 = [MSELoss(), HuberLoss(delta=0.1), LogCoshLoss(), SSIMLoss(window=11), SSIMLoss(mse_weight=0.5)]


@pytest.mark.parametrize("loss", LOSSES_FOR_BF16, ids=["mse", "huber", "log_cosh", "ssim", "ssim+mse"])
def test_bf16_predictions_are_scored_in_float32(loss):
    """bf16 colours (what a field may hand back under bf16-mixed; cast explicitly here, since CPU autocast
    lowers only matmuls and the "bf16-autocast" cases above run in float32) are scored in float32: the loss is
    the float32 loss of the same numbers, bit for bit, and its gradient reaches the bf16 input finite."""
    g = torch.Generator().manual_seed(0)
    n, patch = 4, 16
    pred = torch.rand(n * patch * patch, 3, generator=g).to(torch.bfloat16).requires_grad_()
    target = torch.rand(n * patch * patch, 3, generator=g)
    value = loss(pred, target, patch_size=patch)
    assert value.dtype == torch.float32
    reference = loss(pred.detach().float(), target, patch_size=patch)
    assert value.item() == reference.item() and math.isfinite(value.item())
    (grad,) = torch.autograd.grad(value, pred)
    assert grad.dtype == torch.bfloat16 and torch.isfinite(grad).all() and grad.abs().sum() > 0
