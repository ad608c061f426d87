"""Lens distortion of real cameras: OpenCV's / COLMAP's Brown-Conrady model (radial k1, k2, k3, tangential p1,
p2) on normalised camera coordinates, its inverse, and the resampling of whole images between a distorted
camera and the pinhole camera with the same intrinsics.

Conventions:

* Normalised camera coordinates ``(x, y) = (X / Z, Y / Z)`` of a point in COLMAP's / OpenCV's camera frame
  (x right, y down, z forward). A pixel of intrinsics (fx, fy, cx, cy) lies at ``(u, v) = (fx x + cx,
  fy y + cy)``, measured from the top-left corner of the image, so that the centre of pixel (row j, column i)
  is ``(i + 0.5, j + 0.5)``: COLMAP's convention and nerf_lab's (:mod:`nerf_lab.engine.cameras`).
* ``coeffs`` are OpenCV's first five ``(k1, k2, p1, p2, k3)``: COLMAP's SIMPLE_RADIAL (k), RADIAL (k1, k2)
  and OPENCV (k1, k2, p1, p2) cameras are this model with the missing coefficients zero
  (:func:`nerf_lab.data.colmap.camera_intrinsics` maps them).
* Everything here is float64 arithmetic on torch tensors; array-likes are converted.

The image resampling is done here with :func:`torch.nn.functional.grid_sample` rather than with
``kornia.geometry.calibration.undistort_image``: kornia puts pixel centres at integer coordinates and samples
with ``align_corners=True`` (so its principal point would have to be shifted by half a pixel), pads with zeros,
returns no validity mask, builds its sampling map in the image's dtype, and does not return the input exactly
for zero coefficients. The few lines below do what nerf_lab needs: the map in float64, border padding, a mask
of the pixels whose source lies outside the image (or beyond the lens model's valid radius), and the input
itself for a pinhole.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = ["distort", "distort_images", "distortion_jacobian", "is_pinhole", "undistort_images",
           "undistort_points"]


def _coefficients(coeffs) -> tuple[Tensor, ...]:
    """``coeffs`` (..., 5) (or (..., 4): k3 = 0) as five float64 tensors (..., 1) k1, k2, p1, p2, k3."""
    c = torch.as_tensor(coeffs, dtype=torch.float64)
    if c.shape[-1] == 4:
        c = F.pad(c, (0, 1))
    if c.shape[-1] != 5:
        raise ValueError(f"distortion coefficients must be (..., 5) (k1, k2, p1, p2, k3) or (..., 4), "
                         f"got shape {tuple(c.shape)}")
    return tuple(c[..., i: i + 1] for i in range(5))


def distort(xy, coeffs) -> Tensor:
    """Distorted normalised coordinates of ideal (pinhole) ones: OpenCV's / COLMAP's formula

    ``r2 = x² + y²``, ``radial = 1 + k1 r2 + k2 r2² + k3 r2³``,
    ``x' = x·radial + 2 p1 x y + p2 (r2 + 2 x²)``, ``y' = y·radial + p1 (r2 + 2 y²) + 2 p2 x y``.

    Args:
        xy: (..., 2) normalised camera coordinates (x, y).
        coeffs: (5,) or (..., 5) (k1, k2, p1, p2, k3), broadcasting against ``xy``'s leading dims; (..., 4)
            means k3 = 0.

    Returns:
        (..., 2) float64 distorted coordinates (x', y').
    """
    xy = torch.as_tensor(xy, dtype=torch.float64)
    k1, k2, p1, p2, k3 = _coefficients(coeffs)
    x, y = xy[..., 0:1], xy[..., 1:2]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return torch.cat([xd, yd], dim=-1)


def distortion_jacobian(xy, coeffs) -> Tensor:
    """The Jacobian (..., 2, 2) ``d(x', y') / d(x, y)`` of :func:`distort` at ``xy`` (..., 2)."""
    xy = torch.as_tensor(xy, dtype=torch.float64)
    k1, k2, p1, p2, k3 = _coefficients(coeffs)
    x, y = xy[..., 0:1], xy[..., 1:2]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    d_radial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r2
    dxdx = radial + 2.0 * x * x * d_radial + 2.0 * p1 * y + 6.0 * p2 * x
    dxdy = 2.0 * x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y
    dydy = radial + 2.0 * y * y * d_radial + 6.0 * p1 * y + 2.0 * p2 * x
    row0 = torch.cat([dxdx, dxdy], dim=-1)
    row1 = torch.cat([dxdy, dydy], dim=-1)  # dy'/dx = dx'/dy
    return torch.stack([row0, row1], dim=-2)


def undistort_points(xy, coeffs, iterations: int = 20, tolerance: float = 1e-14) -> Tensor:
    """The ideal (pinhole) normalised coordinates whose :func:`distort` is ``xy``: Newton's method from
    ``xy`` itself, the 2x2 Jacobian in closed form, stopped after ``iterations`` steps or once every residual
    ``|distort(x) - xy|`` is below ``tolerance``. It converges quadratically wherever the lens model is
    invertible (inside the radius where ``distort`` is monotonic: any normal lens over its image), to ~1e-15
    in a handful of steps; where a Newton step cannot be taken (singular Jacobian), that step is the
    fixed-point one OpenCV iterates. Beyond the model's valid radius the result is meaningless: check
    ``distort(result)`` against ``xy`` where that matters.

    Args:
        xy: (..., 2) distorted normalised coordinates.
        coeffs: (5,) or (..., 5) (k1, k2, p1, p2, k3), broadcasting against ``xy``'s leading dims.

    Returns:
        (..., 2) float64 undistorted coordinates.
    """
    target = torch.as_tensor(xy, dtype=torch.float64)
    coeffs = torch.as_tensor(coeffs, dtype=torch.float64)
    x = target.clone()
    for _ in range(iterations):
        residual = distort(x, coeffs) - target
        if not bool((residual.abs() > tolerance).any()):
            break
        jac = distortion_jacobian(x, coeffs)
        a, b, c, d = jac[..., 0, 0], jac[..., 0, 1], jac[..., 1, 0], jac[..., 1, 1]
        det = a * d - b * c
        ok = det.abs() > 1e-12
        safe = torch.where(ok, det, torch.ones_like(det))
        rx, ry = residual[..., 0], residual[..., 1]
        newton = torch.stack([(d * rx - b * ry) / safe, (a * ry - c * rx) / safe], dim=-1)
        step = torch.where(ok[..., None], newton, residual)  # fixed point: x <- x - (distort(x) - target)
        x = x - step
    return x


def is_pinhole(coeffs) -> bool:
    """Whether every coefficient of ``coeffs`` (any shape) is zero (or ``coeffs`` is None)."""
    return coeffs is None or not bool(torch.as_tensor(coeffs).ne(0).any())


def _pixel_centres(height: int, width: int) -> tuple[Tensor, Tensor]:
    """(H, W) float64 u (x, column) and v (y, row) coordinates of the pixel centres (top-left corner = 0)."""
    v, u = torch.meshgrid(torch.arange(height, dtype=torch.float64) + 0.5,
                          torch.arange(width, dtype=torch.float64) + 0.5, indexing="ij")
    return u, v


def _sample(image: Tensor, u: Tensor, v: Tensor) -> Tensor:
    """Bilinear samples (H', W', C) of ``image`` (H, W, C) at pixel coordinates u, v (H', W') (top-left
    corner = 0, pixel centres at +0.5), border padding."""
    height, width = image.shape[:2]
    grid = torch.stack([2.0 * u / width - 1.0, 2.0 * v / height - 1.0], dim=-1)[None].to(image.dtype)
    out = F.grid_sample(image.permute(2, 0, 1)[None], grid, mode="bilinear", padding_mode="border",
                        align_corners=False)
    return out[0].permute(1, 2, 0)


def _inside(u: Tensor, v: Tensor, height: int, width: int) -> Tensor:
    return (u >= 0) & (u <= width) & (v >= 0) & (v <= height)


def _check(images: Tensor, intrinsics, distortion) -> tuple[Tensor, Tensor | None]:
    if images.dim() != 4:
        raise ValueError(f"images must be (n, H, W, C), got shape {tuple(images.shape)}")
    n = images.shape[0]
    intrinsics = torch.as_tensor(intrinsics, dtype=torch.float64).reshape(-1, 4).expand(n, 4)
    if distortion is not None:
        distortion = torch.as_tensor(distortion, dtype=torch.float64)
        if distortion.shape[-1] == 4:
            distortion = F.pad(distortion, (0, 1))
        distortion = distortion.reshape(-1, 5).expand(n, 5)
    return intrinsics, distortion


def undistort_images(images: Tensor, intrinsics, distortion) -> tuple[Tensor, Tensor]:
    """The pinhole images, with the same intrinsics, of images taken through distorted lenses.

    Each output pixel centre ``(u, v)`` -> normalised ``((u - cx) / fx, (v - cy) / fy)`` -> :func:`distort` ->
    its pixel in the distorted image -> bilinear sample there (``grid_sample``, ``align_corners=False``: pixel
    centres at +0.5, border padding). The output has the input's size; pixels whose source is outside the
    distorted image keep the border's colour and are marked invalid, as are those beyond the radius where the
    lens model folds back (its Jacobian determinant <= 0). Views whose coefficients are all zero are returned
    exactly as they are (all valid), one view at a time so that only one view's sampling map is in memory.

    Args:
        images: (n, H, W, C) float (float32) images of the distorted cameras.
        intrinsics: (n, 4) or (4,) (fx, fy, cx, cy) in pixels of these images.
        distortion: (n, 5) or (5,) (k1, k2, p1, p2, k3), or None (every view a pinhole).

    Returns:
        undistorted: (n, H, W, C), the input's dtype; valid: (n, H, W) bool.
    """
    def source(xy: Tensor, coeffs: Tensor) -> tuple[Tensor, Tensor]:  # where the lens took each pinhole pixel
        return distort(xy, coeffs), torch.linalg.det(distortion_jacobian(xy, coeffs)) > 0

    return _resample(images, intrinsics, distortion, source)

def distort_images(images: Tensor, intrinsics, distortion) -> tuple[Tensor, Tensor]:
    """The inverse of :func:`undistort_images`: the images a distorted lens of these intrinsics takes of the
    scene that pinhole ``images`` show. Each output pixel centre -> normalised -> :func:`undistort_points` ->
    its pixel in the pinhole image -> bilinear sample (border padding). Invalid: a source outside the pinhole
    image, or a point where the undistortion did not converge (residual > 1e-9).

    Args:
        images: (n, H, W, C) float pinhole images; intrinsics: (n, 4) or (4,); distortion: (n, 5) or (5,) or None.

    Returns:
        distorted: (n, H, W, C), the input's dtype; valid: (n, H, W) bool.
    """
    def source(xy_d: Tensor, coeffs: Tensor) -> tuple[Tensor, Tensor]:  # the pinhole pixel a lens pixel shows
        xy = undistort_points(xy_d, coeffs)
        return xy, (distort(xy, coeffs) - xy_d).abs().amax(-1) < 1e-9

    return _resample(images, intrinsics, distortion, source)


def _resample(images: Tensor, intrinsics, distortion, source) -> tuple[Tensor, Tensor]:
    """Each view resampled at ``source``: for every output pixel centre's normalised coordinates (H, W, 2),
    ``source(xy, coeffs)`` gives the normalised coordinates to sample the input at and a (H, W) validity;
    pinhole views are copied as they are. Returns the images (n, H, W, C) and valid (n, H, W)."""
    intrinsics, distortion = _check(images, intrinsics, distortion)
    n, height, width = images.shape[:3]
    out = images.clone()
    valid = torch.ones(n, height, width, dtype=torch.bool)
    if distortion is None:
        return out, valid
    u, v = _pixel_centres(height, width)
    for k in range(n):
        if is_pinhole(distortion[k]):
            continue
        fx, fy, cx, cy = intrinsics[k].tolist()
        xy, ok = source(torch.stack([(u - cx) / fx, (v - cy) / fy], dim=-1), distortion[k])
        su, sv = fx * xy[..., 0] + cx, fy * xy[..., 1] + cy
        out[k] = _sample(images[k], su, sv)
        valid[k] = _inside(su, sv, height, width) & ok
    return out, valid
