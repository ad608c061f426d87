"""Photometric losses by name. Each is a small module ``loss(pred, target, patch_size=None) -> scalar``
built from config (``conf/loss/<name>.yaml`` with a ``_target_`` here); adding a loss means one class and
one yaml. ``pred`` and ``target`` are (n_rays, 3); for patch batches the rays are ``n_patches`` row-major
P×P patches and ``patch_size`` is P.

For small residuals x: MSE ≈ x², Huber ≈ x²/2 and log-cosh ≈ x²/2 (each the standard definition), so
Huber and log-cosh agree with each other and with MSE/2; for large ones Huber and log-cosh grow like
δ|x| and |x|, which is what makes them robust to outliers.
"""

from __future__ import annotations

import math

import kornia
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from nerf_lab.errors import UserInputError


class PhotometricLoss(nn.Module):
    """Base: the residual losses work on ray and patch batches alike."""

    #: True when the loss needs image structure, i.e. ``data.batch_mode=patches`` (what ``auto`` picks for it).
    needs_patches = False
    #: ``data.patch_size`` and ``data.n_patches`` where they are ``auto``: the patches of a patch batch.
    patch_size, n_patches = 32, 1


class MSELoss(PhotometricLoss):
    """Mean squared error, the NeRF paper's loss."""

    def forward(self, pred: Tensor, target: Tensor, patch_size: int | None = None) -> Tensor:
        return torch.mean((pred.float() - target.float()) ** 2)


class HuberLoss(PhotometricLoss):
    """Huber: x²/2 for |x| ≤ delta, delta·(|x| − delta/2) beyond (continuous, with a continuous gradient,
    at |x| = delta)."""

    def __init__(self, delta: float = 0.1) -> None:
        super().__init__()
        if delta <= 0:
            raise UserInputError(f"loss.delta must be > 0, got {delta}")
        self.delta = float(delta)

    def forward(self, pred: Tensor, target: Tensor, patch_size: int | None = None) -> Tensor:
        return F.huber_loss(pred.float(), target.float(), delta=self.delta)


def log_cosh(x: Tensor) -> Tensor:
    """log(cosh(x)), overflow- and cancellation-free; its gradient is tanh(x).

    ``log1p(2 sinh²(|x|/2))`` (= log cosh x) for |x| < 10, accurate to relative precision for tiny residuals
    (≈ x²/2), and ``|x| + softplus(−2|x|) − log 2`` beyond, which never overflows. The small branch's input
    is clamped so that neither branch's gradient is inf/NaN where it is not selected.
    """
    a = x.abs()
    small = a.clamp(max=10.0)
    return torch.where(a < 10.0, torch.log1p(2.0 * torch.sinh(0.5 * small) ** 2),
                       a + F.softplus(-2.0 * a) - math.log(2.0))


class LogCoshLoss(PhotometricLoss):
    """Mean log-cosh of the residual: quadratic near 0, linear for large residuals, smooth everywhere."""

    def forward(self, pred: Tensor, target: Tensor, patch_size: int | None = None) -> Tensor:
        return torch.mean(log_cosh(pred.float() - target.float()))


def ssim_map(x: Tensor, y: Tensor, window: int = 11, sigma: float = 1.5, k1: float = 0.01, k2: float = 0.03,
             data_range: float = 1.0) -> Tensor:
    """The SSIM map (Wang et al. 2004) over VALID windows (those fully inside the image).

    Args:
        x, y: (N, C, H, W) with H, W >= ``window``.

    Returns:
        (N, C, H − window + 1, W − window + 1).
    """
    if x.shape[-1] < window or x.shape[-2] < window:
        raise ValueError(f"SSIM with an {window}x{window} window needs patches of at least that size, got "
                         f"{tuple(x.shape[-2:])}: raise data.patch_size or lower loss.window")
    kernel = kornia.filters.get_gaussian_kernel2d((window, window), (sigma, sigma)).to(x)
    blur = lambda z: kornia.filters.filter2d(z, kernel, padding="valid")  # noqa: E731
    c1, c2 = (k1 * data_range) ** 2, (k2 * data_range) ** 2
    mu_x, mu_y = blur(x), blur(y)
    var_x = blur(x * x) - mu_x**2
    var_y = blur(y * y) - mu_y**2
    cov = blur(x * y) - mu_x * mu_y
    return ((2 * mu_x * mu_y + c1) * (2 * cov + c2)) / ((mu_x**2 + mu_y**2 + c1) * (var_x + var_y + c2))


class SSIMLoss(PhotometricLoss):
    """``1 − SSIM`` over P×P patches (never over a shuffled ray vector), optionally mixed with MSE:
    ``(1 − w)(1 − SSIM) + w·MSE`` with ``w = mse_weight``."""

    needs_patches = True
    # Sixteen 8x8 patches (a 7x7 window) rather than four 16x16 (an 11x11 window), the same 1024 rays: with four
    # patches many batches of a mostly empty scene hold only background, whose SSIM a white render maximises, and
    # the field empties after the start-up (docs/startup.md: SSIM's collapse; tests/test_collapse.py).
    patch_size, n_patches = 8, 16

    def __init__(self, window: int = 11, sigma: float = 1.5, mse_weight: float = 0.0) -> None:
        super().__init__()
        if window < 1 or window % 2 == 0:
            raise UserInputError(f"loss.window must be an odd positive size, got {window}")
        if not sigma > 0:
            raise UserInputError(f"loss.sigma must be > 0, got {sigma}")
        if not 0.0 <= mse_weight <= 1.0:
            raise UserInputError(f"loss.mse_weight must be in [0, 1], got {mse_weight}")
        self.window, self.sigma, self.mse_weight = int(window), float(sigma), float(mse_weight)

    def forward(self, pred: Tensor, target: Tensor, patch_size: int | None = None) -> Tensor:
        if patch_size is None:
            raise ValueError("the SSIM loss needs patch batches (data.batch_mode=patches), got a ray batch")
        n = pred.shape[0] // (patch_size * patch_size)
        assert n * patch_size**2 == pred.shape[0], f"{pred.shape[0]} rays are not whole {patch_size}x{patch_size} patches"
        as_images = lambda z: z.float().reshape(n, patch_size, patch_size, 3).permute(0, 3, 1, 2)  # noqa: E731
        with torch.autocast(device_type=pred.device.type, enabled=False):
            loss = 1.0 - ssim_map(as_images(pred), as_images(target), self.window, self.sigma).mean()
            if self.mse_weight:
                loss = (1.0 - self.mse_weight) * loss + self.mse_weight * torch.mean((pred.float() - target.float()) ** 2)
        return loss
