"""Pinhole cameras in the Blender/OpenGL convention.

A camera-to-world matrix ``c2w`` maps camera coordinates to world coordinates; the camera looks down its
local −z axis with +y up and +x right. Pixel ``(row j, column i)`` has its centre at ``(i + 0.5, j + 0.5)``.

A camera's intrinsics are ``(fx, fy, cx, cy)`` in pixels, the principal point measured from the image's
top-left corner (COLMAP's and OpenCV's convention: a centred camera has ``cx = W / 2``, ``cy = H / 2``).
Every function that takes ``camera`` accepts a single focal length (a centred pinhole with square pixels,
the Blender format's ``camera_angle_x``) or an intrinsics tensor ``(..., 4)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor


def focal_from_fov(camera_angle_x: float, width: int) -> float:
    """Focal length in pixels of a pinhole with horizontal field of view ``camera_angle_x`` (radians)."""
    if not 0.0 < camera_angle_x < math.pi:
        raise ValueError(f"camera_angle_x must be in (0, pi) radians, got {camera_angle_x}")
    return 0.5 * width / math.tan(0.5 * camera_angle_x)


Camera = float | Tensor
"""A focal length in pixels (a centred pinhole with square pixels) or intrinsics ``(..., 4)``: fx, fy, cx, cy."""


def centred_intrinsics(focal: float, height: int, width: int) -> Tensor:
    """Intrinsics (4,) float64 of a centred pinhole with square pixels: ``(f, f, W / 2, H / 2)``."""
    return torch.tensor([focal, focal, 0.5 * width, 0.5 * height], dtype=torch.float64)


def as_intrinsics(camera: Camera, height: int, width: int) -> Tensor:
    """``camera`` as an intrinsics tensor (..., 4) float64 (fx, fy, cx, cy)."""
    if isinstance(camera, Tensor):
        assert camera.shape[-1] == 4, f"intrinsics must be (..., 4) (fx, fy, cx, cy), got {tuple(camera.shape)}"
        return camera.to(torch.float64)
    return centred_intrinsics(float(camera), height, width)


def scale_intrinsics(intrinsics: Tensor, scale_x: float, scale_y: float) -> Tensor:
    """Intrinsics (..., 4) of the same cameras after their images are resampled by ``scale_x`` in width and
    ``scale_y`` in height (pixel edges map to pixel edges: the principal point scales with the image)."""
    return intrinsics * intrinsics.new_tensor([scale_x, scale_y, scale_x, scale_y])


def camera_directions(height: int, width: int, camera: Camera, dtype: torch.dtype = torch.float32) -> Tensor:
    """Unnormalised ray directions in camera coordinates for every pixel centre.

    Returns:
        dirs: (height, width, 3), with z = -1.
    """
    rows, cols = torch.meshgrid(torch.arange(height, dtype=dtype), torch.arange(width, dtype=dtype), indexing="ij")
    return pixel_directions(rows, cols, height, width, camera)


def pixel_directions(row: Tensor, col: Tensor, height: int, width: int, camera: Camera) -> Tensor:
    """Unnormalised camera-space directions through the centres of pixels (``row``, ``col``), any shape
    (...) of the same floating dtype -> (..., 3), with z = -1: ``((i + 0.5 - cx) / fx, -(j + 0.5 - cy) / fy, -1)``.
    ``camera``: a focal length, or intrinsics (4,) or (..., 4) broadcasting against ``row``."""
    j, i = row + 0.5, col + 0.5
    if not isinstance(camera, Tensor):
        focal = float(camera)
        return torch.stack([(i - 0.5 * width) / focal, -(j - 0.5 * height) / focal, -torch.ones_like(i)], dim=-1)
    k = camera.to(i.dtype)
    fx, fy, cx, cy = k[..., 0], k[..., 1], k[..., 2], k[..., 3]
    return torch.stack([(i - cx) / fx, -(j - cy) / fy, -torch.ones_like(i)], dim=-1)


def rays_from_pose(c2w: Tensor, height: int, width: int, camera: Camera) -> tuple[Tensor, Tensor]:
    """World-space rays through every pixel centre of one camera.

    Args:
        c2w: (3, 4) or (4, 4) camera-to-world matrix.

    Returns:
        origins: (height, width, 3); directions: (height, width, 3), unit length.
    """
    assert c2w.shape[-2:] in ((3, 4), (4, 4)), f"c2w must be (3,4) or (4,4), got {tuple(c2w.shape)}"
    c2w = c2w.to(torch.float64)
    dirs_cam = camera_directions(height, width, camera, dtype=torch.float64)
    dirs = dirs_cam @ c2w[:3, :3].T
    dirs = dirs / dirs.norm(dim=-1, keepdim=True)
    origins = c2w[:3, 3].expand_as(dirs)
    return origins.float().contiguous(), dirs.float().contiguous()


def pixel_rays(c2w: Tensor, view: Tensor, row: Tensor, col: Tensor, height: int, width: int,
               camera: Camera) -> tuple[Tensor, Tensor]:
    """World-space rays through chosen pixel centres of several cameras: the rays :func:`rays_from_pose`
    gives at those pixels (the same float64 arithmetic, so equal to float32 round-off), without computing
    the others.

    Args:
        c2w: (n, 3, 4) or (n, 4, 4) camera-to-world matrices.
        view, row, col: (k,) integer indices: camera, pixel row (< height) and column (< width) of each ray.
        camera: a focal length shared by every camera, or intrinsics (n, 4), one row per camera.

    Returns:
        origins: (k, 3); directions: (k, 3), unit length; float32.
    """
    assert c2w.shape[-2:] in ((3, 4), (4, 4)), f"c2w must be (n,3,4) or (n,4,4), got {tuple(c2w.shape)}"
    c2w = c2w.to(torch.float64)[view]
    if isinstance(camera, Tensor) and camera.dim() == 2:
        camera = camera.to(torch.float64)[view]
    dirs_cam = pixel_directions(row.to(torch.float64), col.to(torch.float64), height, width, camera)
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


@dataclass(frozen=True)
class NDCCamera:
    """Normalised device coordinates of a forward-facing capture (NeRF's ``ndc_rays``, appendix C): the
    frustum of a camera at the world origin looking down −z, from the plane z = −``near_plane`` to infinity,
    mapped to the cube [−1, 1]³; a ray in it runs from t = 0 (the near plane) to t = 1 (infinity).

    ``fx``, ``fy``: the focal lengths in pixels of the image ``width`` × ``height`` (the principal point is
    taken as centred, as LLFF's cameras are). A world point (x, y, z) maps to
    ``(−fx/(W/2) · x/z, −fy/(H/2) · y/z, 1 + 2·near_plane/z)``.
    """

    fx: float
    fy: float
    width: int
    height: int
    near_plane: float = 1.0

    def point(self, points: Tensor) -> Tensor:
        """World points (..., 3) in front of the camera (z < 0) -> NDC points (..., 3): the closed form."""
        x, y, z = points.unbind(-1)
        return torch.stack([-self.fx / (0.5 * self.width) * x / z, -self.fy / (0.5 * self.height) * y / z,
                            1.0 + 2.0 * self.near_plane / z], dim=-1)

    def rays(self, origins: Tensor, directions: Tensor) -> tuple[Tensor, Tensor]:
        """World rays (n, 3) -> NDC rays (n, 3): origins on the near plane (t = 0), directions to the point at
        infinity (t = 1), not unit length. A ray's world points o + s·d with s > 0 beyond the near plane map
        onto o' + t·d' for t in [0, 1) (NeRF's formula, its eq. 25-26, with origins first moved to the near
        plane)."""
        oz = origins[..., 2]
        dz = directions[..., 2]
        shift = -(self.near_plane + oz) / dz
        o = origins + shift[..., None] * directions
        ox, oy, oz = o.unbind(-1)
        dx, dy, dz = directions.unbind(-1)
        ax, ay = -self.fx / (0.5 * self.width), -self.fy / (0.5 * self.height)
        o_ndc = torch.stack([ax * ox / oz, ay * oy / oz, 1.0 + 2.0 * self.near_plane / oz], dim=-1)
        d_ndc = torch.stack([ax * (dx / dz - ox / oz), ay * (dy / dz - oy / oz), -2.0 * self.near_plane / oz], dim=-1)
        return o_ndc, d_ndc


def average_pose(poses: Tensor) -> Tensor:
    """LLFF's average camera (NeRF's ``poses_avg``), (4, 4) float64: the mean centre, the normalised mean
    back (+z) axis, and +x, +y made orthonormal to it from the mean up (+y) axis. ``poses``: (n, 4, 4)."""
    poses = poses.to(torch.float64)
    back = poses[:, :3, 2].sum(0)
    back = back / back.norm()
    right = torch.linalg.cross(poses[:, :3, 1].sum(0), back)
    right = right / right.norm()
    c2w = torch.eye(4, dtype=torch.float64)
    c2w[:3, 0], c2w[:3, 1], c2w[:3, 2], c2w[:3, 3] = right, torch.linalg.cross(back, right), back, poses[:, :3, 3].mean(0)
    return c2w


def spiral_path(poses: Tensor, near: float, far: float, n_frames: int = 120, n_rotations: float = 2.0,
                z_rate: float = 0.5) -> Tensor:
    """LLFF's novel-view spiral for a forward-facing capture (NeRF's ``render_path_spiral``): the camera
    circles ``n_rotations`` times about the average pose in its image plane, with radii the 90th
    percentile of the cameras' offsets from it, moving in and out along its axis at ``z_rate`` of the
    turn, always looking at the point at NeRF's focus depth ``1 / (0.25 / near + 0.75 / (5 far))`` in
    front of the average camera.

    Args:
        poses: (n, 4, 4) camera-to-world (OpenGL) of the capture, in its normalised world.
        near, far: the capture's depth bounds (:class:`~nerf_lab.data.captures.Capture`).

    Returns:
        (n_frames, 4, 4) float64.
    """
    poses = poses.to(torch.float64)
    centre = average_pose(poses)
    up = poses[:, :3, 1].sum(0)
    up = up / up.norm()
    focus = 1.0 / (0.25 / near + 0.75 / (5.0 * far))
    offsets = (torch.linalg.inv(centre) @ poses)[:, :3, 3]  # the cameras' centres in the average camera's frame
    radii = torch.quantile(offsets.abs(), 0.9, dim=0)
    target = centre[:3, :3] @ torch.tensor([0.0, 0.0, -focus], dtype=torch.float64) + centre[:3, 3]
    frames = []
    for theta in torch.linspace(0.0, 2 * math.pi * n_rotations, n_frames + 1, dtype=torch.float64)[:-1]:
        local = torch.stack([torch.cos(theta), -torch.sin(theta), -torch.sin(theta * z_rate)]) * radii
        eye = centre[:3, :3] @ local + centre[:3, 3]
        back = (eye - target) / (eye - target).norm()
        right = torch.linalg.cross(up, back)
        right = right / right.norm()
        c2w = torch.eye(4, dtype=torch.float64)
        c2w[:3, 0], c2w[:3, 1], c2w[:3, 2], c2w[:3, 3] = right, torch.linalg.cross(back, right), back, eye
        frames.append(c2w)
    return torch.stack(frames)


def orbit_path(poses: Tensor, n_frames: int = 120, target: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Tensor:
    """A turntable for a 360° capture (or an object scene): ``n_frames`` cameras evenly spaced in azimuth
    about ``target`` (z up, as :func:`~nerf_lab.data.captures.normalise_orbit` orients a capture), at the
    cameras' mean distance and mean elevation, all looking at it, starting at the first camera's azimuth.
    (n, 4, 4) -> (n_frames, 4, 4) float64."""
    offsets = poses[:, :3, 3].to(torch.float64) - torch.tensor(target, dtype=torch.float64)
    distance = offsets.norm(dim=-1)
    elevation = float(torch.asin((offsets[:, 2] / distance).clamp(-1, 1)).mean())
    start = float(torch.atan2(offsets[0, 1], offsets[0, 0]))
    return torch.stack([spherical_pose(start + 2 * math.pi * k / n_frames, elevation, float(distance.mean()), target)
                        for k in range(n_frames)])
