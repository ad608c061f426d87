"""A tiny Blender-format scene made in the tests: one shaded sphere, RGBA PNGs, ``camera_angle_x``."""

from __future__ import annotations

import json
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import torch

from nerf_lab.engine.cameras import focal_from_fov, orbit_poses, rays_from_pose

CAMERA_ANGLE_X = 0.6911112070083618  # the Blender scenes' value


def write_sphere_scene(root: Path, size: int = 800, views: dict[str, int] | None = None, radius: float = 1.0,
                       distance: float = 4.0) -> Path:
    """Write transforms_{train,val,test}.json and RGBA PNGs of a red/green shaded unit sphere."""
    views = views or {"train": 3, "val": 1, "test": 2}
    focal = focal_from_fov(CAMERA_ANGLE_X, size)
    for s, (split, n) in enumerate(views.items()):
        (root / split).mkdir(parents=True, exist_ok=True)
        poses = orbit_poses(n, distance, elevation_deg=20.0 + 10 * s, start_azimuth_deg=17.0 * s)
        frames = []
        for k, pose in enumerate(poses):
            origins, dirs = rays_from_pose(pose, size, size, focal)
            b = (origins * dirs).sum(-1)
            disc = b**2 - ((origins**2).sum(-1) - radius**2)
            hit = disc > 0
            t = -b - disc.clamp_min(0).sqrt()
            normal = origins + t[..., None] * dirs
            shade = (normal @ torch.tensor([0.3, -0.5, 0.8]) / 0.99).clamp(0.1, 1)
            rgb = torch.stack([shade, 0.5 * (normal[..., 2] + 1) * shade, 0.2 * torch.ones_like(shade)], -1)
            rgba = torch.cat([rgb * hit[..., None], hit[..., None].float()], -1)
            iio.imwrite(root / split / f"r_{k}.png", (rgba.numpy() * 255 + 0.5).astype(np.uint8))
            frames.append({"file_path": f"./{split}/r_{k}", "rotation": 0.0, "transform_matrix": pose.tolist()})
        (root / f"transforms_{split}.json").write_text(json.dumps({"camera_angle_x": CAMERA_ANGLE_X, "frames": frames}))
    return root
