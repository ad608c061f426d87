"""Pinhole cameras in the Blender/OpenGL convention.

A camera-to-world matrix ``c2w`` maps camera coordinates to world coordinates; the camera looks down its
local −z axis with +y up and +x right. Pixel ``(row j, column i)`` has its centre at ``(i + 0.5, j + 0.5)``.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor


def focal_from_fov(camera_angle_x: float, width: int) -> float:
    """Focal length in pixels of a pinhole with horizontal field of view ``camera_angle_x`` (radians)."""
    if not 0.0 < camera_angle_x < math.pi:
        raise ValueError(f"camera_angle_x must be in (0, pi) radians, got {camera_angle_x}")
    return 0.5 * width / math.tan(0.5 * camera_angle_x)


def camera_directions(height: int, width: int, focal: float, dtype: torch.dtype = torch.float32) -> Tensor:
    """Unnormalised ray directions in camera coordinates for every pixel centre.

    Returns:
        dirs: (height, width, 3), with z = -1.
    """
    rows, cols = torch.meshgrid(torch.arange(height, dtype=dtype), torch.arange(width, dtype=dtype), indexing="ij")
    return pixel_directions(rows, cols, height, width, focal)


def pixel_directions(row: Tensor, col: Tensor, height: int, width: int, focal: float) -> Tensor:
    """Unnormalised camera-space directions through the centres of pixels (``row``, ``col``), any shape
    (...) of the same floating dtype -> (..., 3), with z = -1."""
    j, i = row + 0.5, col + 0.5
    return torch.stack([(i - 0.5 * width) / focal, -(j - 0.5 * height) / focal, -torch.ones_like(i)], dim=-1)


def rays_from_pose(c2w: Tensor, height: int, width: int, focal: float) -> tuple[Tensor, Tensor]:
    """World-space rays through every pixel centre of one camera.

    Args:
        c2w: (3, 4) or (4, 4) camera-to-world matrix.

    Returns:
        origins: (height, width, 3); directions: (height, width, 3), unit length.
    """
    assert c2w.shape[-2:] in ((3, 4), (4, 4)), f"c2w must be (3,4) or (4,4), got {tuple(c2w.shape)}"
    c2w = c2w.to(torch.float64)
    dirs_cam = camera_directions(height, width, focal, dtype=torch.float64)
    dirs = dirs_cam @ c2w[:3, :3].T
    dirs = dirs / dirs.norm(dim=-1, keepdim=True)
    origins = c2w[:3, 3].expand_as(dirs)
    return origins.float().contiguous(), dirs.float().contiguous()


def pixel_rays(c2w: Tensor, view: Tensor, row: Tensor, col: Tensor, height: int, width: int,
               focal: float) -> tuple[Tensor, Tensor]:
    """World-space rays through chosen pixel centres of several cameras: the rays :func:`rays_from_pose`
    gives at those pixels (the same float64 arithmetic, so equal to float32 round-off), without computing
    the others.

    Args:
        c2w: (n, 3, 4) or (n, 4, 4) camera-to-world matrices.
        view, row, col: (k,) integer indices: camera, pixel row (< height) and column (< width) of each ray.

    Returns:
        origins: (k, 3); directions: (k, 3), unit length; float32.
    """
    assert c2w.shape[-2:] in ((3, 4), (4, 4)), f"c2w must be (n,3,4) or (n,4,4), got {tuple(c2w.shape)}"
    c2w = c2w.to(torch.float64)[view]
    dirs_cam = pixel_directions(row.to(torch.float64), col.to(torch.float64), height, width, focal)
    dirs = (c2w[:, :3, :3] @ dirs_cam[:, :, None])[:, :, 0]
    dirs = dirs / dirs.norm(dim=-1, keepdim=True)
    return c2w[:, :3, 3].float().contiguous(), dirs.float().contiguous()


def look_at(eye: Tensor, target: Tensor, up: Tensor | None = None) -> Tensor:
    """Camera-to-world (4, 4) matrix of a camera at ``eye`` looking at ``target`` (OpenGL convention)."""
    eye, target = torch.as_tensor(eye, dtype=torch.float64), torch.as_tensor(target, dtype=torch.float64)
    up = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64) if up is None else torch.as_tensor(up, dtype=torch.float64)
    back = eye - target
    back = back / back.norm()
    right = torch.linalg.cross(up, back)
    if right.norm() < 1e-9:  # looking straight along `up`: pick any perpendicular
        right = torch.linalg.cross(torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64), back)
    right = right / right.norm()
    cam_up = torch.linalg.cross(back, right)
    c2w = torch.eye(4, dtype=torch.float64)
    c2w[:3, 0], c2w[:3, 1], c2w[:3, 2], c2w[:3, 3] = right, cam_up, back, eye
    return c2w


def orbit_poses(
    n_views: int,
    radius: float,
    elevation_deg: float = 30.0,
    target: tuple[float, float, float] = (0.0, 0.0, 0.0),
    start_azimuth_deg: float = 0.0,
) -> Tensor:
    """``n_views`` cameras evenly spaced in azimuth on a circle around ``target`` (z up), all looking at it.

    Returns:
        c2w: (n_views, 4, 4), float64.
    """
    poses = []
    for k in range(n_views):
        azimuth = math.radians(start_azimuth_deg) + 2.0 * math.pi * k / n_views
        poses.append(spherical_pose(azimuth, math.radians(elevation_deg), radius, target))
    return torch.stack(poses)


def spherical_pose(
    azimuth: float, elevation: float, radius: float, target: tuple[float, float, float] = (0.0, 0.0, 0.0)
) -> Tensor:
    """Camera-to-world (4, 4) of a camera at (azimuth, elevation) radians and ``radius`` from ``target``."""
    t = torch.as_tensor(target, dtype=torch.float64)
    eye = t + radius * torch.tensor(
        [math.cos(elevation) * math.cos(azimuth), math.cos(elevation) * math.sin(azimuth), math.sin(elevation)],
        dtype=torch.float64,
    )
    return look_at(eye, t)
