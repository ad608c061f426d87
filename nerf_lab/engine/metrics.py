"""Image-quality metrics on whole images, with their conventions in one place.

* PSNR: ``-10 log10(MSE)`` over all pixels and channels, data range 1; identical images give the cap
  :data:`PSNR_CAP_DB` (100 dB, i.e. MSE floored at 1e-10) rather than inf, so it stays valid JSON.
* SSIM: as the NeRF paper computed it — 11×11 Gaussian window, σ = 1.5, K1 = 0.01, K2 = 0.03, data range
  1, VALID borders (only windows fully inside the image), mean over the map and the channels.
* LPIPS: v0.1 heads on AlexNet or VGG features (:mod:`nerf_lab.engine.lpips`), images scaled to [−1, 1].

All metrics run in float32 whatever the training precision.
"""

from __future__ import annotations

import torch
from torch import Tensor
from torchmetrics.functional.image import structural_similarity_index_measure

PSNR_CAP_DB = 100.0


def psnr_from_mse(mse: Tensor) -> Tensor:
    """PSNR in dB (data range 1) of a mean squared error, capped at ``PSNR_CAP_DB``. mse: any shape."""
    return -10.0 * torch.log10(mse.float().clamp_min(10.0 ** (-PSNR_CAP_DB / 10.0)))


def psnr(pred: Tensor, target: Tensor) -> Tensor:
    """PSNR in dB (data range 1), capped at ``PSNR_CAP_DB``. pred, target: (..., 3) or any equal shape."""
    with torch.autocast(device_type=pred.device.type, enabled=False):
        return psnr_from_mse(torch.mean((pred.float() - target.float()) ** 2))


def ssim(pred: Tensor, target: Tensor) -> Tensor:
    """SSIM with the NeRF paper's convention. pred, target: (H, W, 3) or (N, 3, H, W) in [0, 1]."""
    if pred.ndim == 3:
        pred, target = pred.permute(2, 0, 1)[None], target.permute(2, 0, 1)[None]
    if min(pred.shape[-2:]) < 11:
        raise ValueError(f"SSIM needs images of at least 11x11 pixels, got {tuple(pred.shape[-2:])}")
    with torch.autocast(device_type=pred.device.type, enabled=False):
        # torchmetrics reflect-pads the image and (in recent versions) averages the whole padded-SAME map;
        # the NeRF convention is VALID windows only, so crop the map's 5-pixel border before the mean.
        _, full = structural_similarity_index_measure(
            pred.float(), target.float(), gaussian_kernel=True, sigma=1.5, kernel_size=11,
            data_range=1.0, k1=0.01, k2=0.03, return_full_image=True,
        )
        assert full.shape[-2:] == pred.shape[-2:], f"unexpected SSIM map shape {tuple(full.shape)}"
        return full[..., 5:-5, 5:-5].mean()


def depth_errors(pred_depth: Tensor, true_depth: Tensor, pred_opacity: Tensor, true_alpha: Tensor) -> dict:
    """Depth error against exact depth (simulated scenes), over pixels whose true alpha and predicted
    opacity both exceed 0.5 (and whose true depth is known, > 0).

    Args:
        pred_depth, true_depth, pred_opacity, true_alpha: (H, W).

    Returns:
        ``depth_abs_rel`` (mean |d − d*| / d*), ``depth_rmse`` (same units as the scene), ``depth_pixels``;
        the errors are None when no pixel qualifies.
    """
    mask = (pred_opacity > 0.5) & (true_alpha > 0.5) & (true_depth > 0)
    n = int(mask.sum())
    if n == 0:
        return {"depth_abs_rel": None, "depth_rmse": None, "depth_pixels": 0}
    pred, true = pred_depth[mask].double(), true_depth[mask].double()
    return {"depth_abs_rel": float(((pred - true).abs() / true).mean()),
            "depth_rmse": float(((pred - true) ** 2).mean().sqrt()), "depth_pixels": n}
