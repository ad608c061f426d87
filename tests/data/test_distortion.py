"""Tests of nerf_lab.data.distortion: OpenCV's / COLMAP's lens distortion, its inverse, and the resampling of
images between a distorted camera and its pinhole. Fast (well under a second)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from nerf_lab.data.colmap import ColmapCamera, camera_intrinsics
from nerf_lab.data.distortion import distort, distort_images, undistort_images, undistort_points

torch.manual_seed(0)


# ---------------------------------------------------------------- COLMAP's formulas, written out independently
# (COLMAP's src/colmap/sensor/models.h: Distortion(extra_params, u, v, &du, &dv); the distorted point is
# (u + du, v + dv).)
def colmap_simple_radial(u, v, k):
    r2 = u * u + v * v
    radial = k * r2
    return u + u * radial, v + v * radial


def colmap_radial(u, v, k1, k2):
    r2 = u * u + v * v
    radial = k1 * r2 + k2 * r2 * r2
    return u + u * radial, v + v * radial


def colmap_opencv(u, v, k1, k2, p1, p2):
    u2, uv, v2 = u * u, u * v, v * v
    r2 = u2 + v2
    radial = k1 * r2 + k2 * r2 * r2
    du = u * radial + 2 * p1 * uv + p2 * (r2 + 2 * u2)
    dv = v * radial + 2 * p2 * uv + p1 * (r2 + 2 * v2)
    return u + du, v + dv


def opencv_with_k3(u, v, k1, k2, p1, p2, k3):
    r2 = u * u + v * v
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    return (u * radial + 2 * p1 * u * v + p2 * (r2 + 2 * u * u),
            v * radial + p1 * (r2 + 2 * v * v) + 2 * p2 * u * v)


def grid_points(extent: float = 0.6, n: int = 41) -> torch.Tensor:
    s = torch.linspace(-extent, extent, n, dtype=torch.float64)
    return torch.stack(torch.meshgrid(s, s, indexing="ij"), dim=-1).reshape(-1, 2)


@pytest.mark.parametrize("model, params, reference", [
    ("SIMPLE_RADIAL", [500.0, 320.0, 240.0, -0.21], lambda u, v, p: colmap_simple_radial(u, v, p[3])),
    ("RADIAL", [500.0, 320.0, 240.0, -0.21, 0.05], lambda u, v, p: colmap_radial(u, v, p[3], p[4])),
    ("OPENCV", [500.0, 510.0, 320.0, 240.0, -0.21, 0.05, 0.0013, -0.0021],
     lambda u, v, p: colmap_opencv(u, v, *p[4:8])),
])
def test_distort_matches_colmap_formula(model, params, reference):
    """distort with the coefficients camera_intrinsics maps each model to = COLMAP's own formula."""
    _, coeffs = camera_intrinsics(ColmapCamera(1, model, 640, 480, np.array(params)))
    xy = grid_points()
    got = distort(xy, torch.from_numpy(coeffs))
    ref_u, ref_v = reference(xy[:, 0], xy[:, 1], params)
    assert torch.allclose(got, torch.stack([ref_u, ref_v], -1), rtol=0, atol=1e-15)


def test_distort_k3_matches_opencv_formula():
    coeffs = torch.tensor([-0.2, 0.05, 0.001, -0.002, 0.01], dtype=torch.float64)
    xy = grid_points()
    ref_u, ref_v = opencv_with_k3(xy[:, 0], xy[:, 1], *coeffs.tolist())
    assert torch.allclose(distort(xy, coeffs), torch.stack([ref_u, ref_v], -1), rtol=0, atol=1e-15)


@pytest.mark.parametrize("coeffs", [
    [-0.25, 0.07, 0.001, -0.0005, 0.0],   # barrel
    [0.12, 0.03, -0.002, 0.001, 0.0],     # pincushion
    [-0.3, 0.1, 0.0, 0.0, -0.02],         # with k3
    [0.0, 0.0, 0.003, 0.004, 0.0],        # tangential only
])
def test_undistort_points_inverts_distort(coeffs):
    coeffs = torch.tensor(coeffs, dtype=torch.float64)
    xy = grid_points(0.6)
    assert (undistort_points(distort(xy, coeffs), coeffs) - xy).abs().max() < 1e-9
    xd = grid_points(0.5)
    assert (distort(undistort_points(xd, coeffs), coeffs) - xd).abs().max() < 1e-9


def test_undistort_points_broadcasts_per_view_coefficients():
    coeffs = torch.tensor([[-0.2, 0.0, 0.0, 0.0, 0.0], [0.1, 0.02, 0.001, 0.0, 0.0]], dtype=torch.float64)
    xy = grid_points(0.5, 11).expand(2, -1, -1)
    xd = distort(xy, coeffs[:, None, :])
    assert (xd[0] - distort(xy[0], coeffs[0])).abs().max() == 0
    assert (undistort_points(xd, coeffs[:, None, :]) - xy).abs().max() < 1e-9


# ----------------------------------------------------------------------------------------- images
H, W = 48, 64
K = torch.tensor([50.0, 52.0, 31.7, 24.2], dtype=torch.float64)  # off-centre principal point, fx != fy
COEFFS = torch.tensor([-0.15, 0.02, 0.002, -0.001, 0.0], dtype=torch.float64)


def pattern(xy: torch.Tensor) -> torch.Tensor:
    """A smooth function of the ray direction (normalised coordinates (..., 2)) -> (..., 2) two channels."""
    x, y = xy[..., 0], xy[..., 1]
    return torch.stack([0.5 + 0.25 * torch.sin(2.5 * x + 0.3) * torch.cos(3.0 * y) + 0.1 * x,
                        0.4 + 0.3 * torch.cos(2.0 * x - 1.5 * y)], dim=-1)


def pixel_grid(height: int = H, width: int = W) -> tuple[torch.Tensor, torch.Tensor]:
    v, u = torch.meshgrid(torch.arange(height, dtype=torch.float64) + 0.5,
                          torch.arange(width, dtype=torch.float64) + 0.5, indexing="ij")
    return u, v


def to_normalised(u, v, k=K):
    return torch.stack([(u - k[2]) / k[0], (v - k[3]) / k[1]], dim=-1)


def distorted_pattern_image(coeffs=COEFFS) -> torch.Tensor:
    """(1, H, W, 2) float32: what a camera with lens ``coeffs`` sees of :func:`pattern`: at each pixel centre,
    the pattern at the ray through it (the undistorted coordinates of the pixel's distorted ones)."""
    u, v = pixel_grid()
    rays = undistort_points(to_normalised(u, v), coeffs)
    return pattern(rays)[None].float()


def bilinear(image: torch.Tensor, u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Bilinear sample of (H, W, C) at pixel coordinates (k,) (centres at +0.5), written out by hand."""
    x, y = u - 0.5, v - 0.5
    x0, y0 = x.floor().long(), y.floor().long()
    fx, fy = (x - x0).unsqueeze(-1), (y - y0).unsqueeze(-1)
    img = image.to(torch.float64)
    return ((1 - fx) * (1 - fy) * img[y0, x0] + fx * (1 - fy) * img[y0, x0 + 1]
            + (1 - fx) * fy * img[y0 + 1, x0] + fx * fy * img[y0 + 1, x0 + 1])


def colmap_project(points: torch.Tensor, rotation: torch.Tensor, translation: torch.Tensor, coeffs,
                   k=K) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """COLMAP's projection: world -> camera -> normalise -> distort -> K. Returns the normalised ray
    coordinates, the distorted pixel and the pinhole pixel (k, 2) each."""
    cam = points @ rotation.T + translation
    xy = cam[:, :2] / cam[:, 2:]
    xd = distort(xy, coeffs)
    return xy, xd * k[:2] + k[2:], xy * k[:2] + k[2:]


def rotation_about(axis, angle) -> torch.Tensor:
    a = torch.tensor(axis, dtype=torch.float64)
    a = a / a.norm()
    kx = torch.tensor([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]], dtype=torch.float64)
    return torch.eye(3, dtype=torch.float64) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


def test_undistorted_image_matches_pattern_at_projected_points():
    """3-D points projected with COLMAP's full model into a distorted image of an analytic pattern: after
    undistort_images, the image at each point's pinhole projection holds the pattern of its ray."""
    distorted = distorted_pattern_image()
    undistorted, valid = undistort_images(distorted, K[None], COEFFS[None])
    assert undistorted.shape == distorted.shape and undistorted.dtype == torch.float32
    assert valid.shape == (1, H, W) and bool(valid.all())  # barrel lens: every pinhole pixel has a source

    rotation, translation = rotation_about([0.3, -1.0, 0.2], 0.4), torch.tensor([0.2, -0.1, 3.0], dtype=torch.float64)
    g = torch.Generator().manual_seed(1)
    rand = lambda *shape: torch.rand(*shape, generator=g, dtype=torch.float64)  # noqa: E731
    cam = torch.stack([(rand(400) - 0.5) * 1.1, (rand(400) - 0.5) * 0.8, torch.ones(400, dtype=torch.float64)], -1)
    cam = cam * (2 + 3 * rand(400, 1))  # camera-frame points 2-5 units deep
    world = (cam - translation) @ rotation  # camera -> world: R^T (x - t)
    rays, distorted_px, pinhole_px = colmap_project(world, rotation, translation, COEFFS)
    interior = ((pinhole_px > 1.0) & (pinhole_px < torch.tensor([W - 1.0, H - 1.0], dtype=torch.float64))).all(-1)
    interior &= ((distorted_px > 1.0) & (distorted_px < torch.tensor([W - 1.0, H - 1.0], dtype=torch.float64))).all(-1)
    assert interior.sum() > 200
    expected = pattern(rays[interior])
    # the synthetic image is right: the distorted image at the distorted projection shows the ray's pattern
    seen = bilinear(distorted[0], distorted_px[interior, 0], distorted_px[interior, 1])
    assert (seen - expected).abs().max() < 2e-3
    # the undistorted image at the pinhole projection shows it too
    got = bilinear(undistorted[0], pinhole_px[interior, 0], pinhole_px[interior, 1])
    assert (got - expected).abs().max() < 2e-3
    # and the distortion is large enough for this to mean something: the raw image there is off
    raw = bilinear(distorted[0], pinhole_px[interior, 0], pinhole_px[interior, 1])
    assert (raw - expected).abs().max() > 10 * (got - expected).abs().max()


def test_undistorted_image_every_pixel_matches_pattern():
    undistorted, valid = undistort_images(distorted_pattern_image(), K, COEFFS)
    u, v = pixel_grid()
    expected = pattern(to_normalised(u, v))
    inner = (slice(1, -1), slice(1, -1))  # the outermost ring samples the border (clamped) of the source
    assert (undistorted[0][inner].double() - expected[inner]).abs().max() < 2e-3


def test_validity_mask_marks_sources_outside_the_image():
    """A pincushion lens pushes the pinhole image's corners outside the distorted image: invalid there."""
    coeffs = torch.tensor([0.4, 0.1, 0.0, 0.0, 0.0], dtype=torch.float64)
    _, valid = undistort_images(distorted_pattern_image(coeffs), K, coeffs)
    u, v = pixel_grid()
    xd = distort(to_normalised(u, v), coeffs)
    su, sv = xd[..., 0] * K[0] + K[2], xd[..., 1] * K[1] + K[3]
    inside = (su >= 0) & (su <= W) & (sv >= 0) & (sv <= H)
    assert torch.equal(valid[0], inside)
    assert not bool(valid[0, 0, 0]) and bool(valid[0, H // 2, W // 2])


def test_zero_distortion_returns_the_input_exactly():
    images = torch.rand(3, H, W, 3)
    for zero in (None, torch.zeros(3, 5, dtype=torch.float64), torch.zeros(5)):
        out, valid = undistort_images(images, K.expand(3, 4), zero)
        assert torch.equal(out, images) and bool(valid.all())
        out, valid = distort_images(images, K.expand(3, 4), zero)
        assert torch.equal(out, images) and bool(valid.all())
    # a batch where only one view has a lens: the pinhole views are untouched
    coeffs = torch.zeros(3, 5, dtype=torch.float64)
    coeffs[1] = COEFFS
    out, _ = undistort_images(images, K.expand(3, 4), coeffs)
    assert torch.equal(out[0], images[0]) and torch.equal(out[2], images[2]) and not torch.equal(out[1], images[1])


def test_distort_images_is_the_inverse_of_undistort_images():
    """A pinhole image of the pattern, distorted by distort_images, is the synthetic distorted image; and
    undistorting it gives the pinhole image back (interior, to bilinear accuracy)."""
    u, v = pixel_grid()
    pinhole = pattern(to_normalised(u, v))[None].float()
    distorted, valid = distort_images(pinhole, K, COEFFS)
    # a barrel lens sees more than the pinhole: its corners look outside the pinhole image (invalid there)
    assert not bool(valid[0, 0, 0]) and bool(valid[0, H // 2, W // 2])
    u, v = pixel_grid()
    source = undistort_points(to_normalised(u, v), COEFFS) * K[:2] + K[2:]
    within = lambda lo, hi: ((source >= lo) & (source <= torch.tensor([W, H], dtype=torch.float64) - hi)).all(-1)
    assert torch.equal(valid[0], within(0.0, 0.0))  # valid: the source lies in the pinhole image
    strict = within(0.5, 0.5)  # away from the half-pixel band where bilinear sampling clamps to the border
    assert (distorted[0][strict] - distorted_pattern_image()[0][strict]).abs().max() < 2e-3
    inner = (slice(2, -2), slice(2, -2))
    back, valid_back = undistort_images(distorted, K, COEFFS)
    assert (back[0][inner] - pinhole[0][inner]).abs().max() < 3e-3
    assert bool(valid_back[0][inner].all())
