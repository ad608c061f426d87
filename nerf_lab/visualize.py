"""Writing renders as pictures: PNGs, colour-mapped depth, GIFs. Writes go through a temporary file
and a rename, so an interrupted run never leaves a half-written image."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import torch
from torch import Tensor

from nerf_lab.files import write_atomically


def to_uint8(image: Tensor) -> np.ndarray:
    """(H, W, C) or (H, W) floats in [0, 1] -> uint8 array."""
    return (image.detach().float().clamp(0, 1).cpu().numpy() * 255.0 + 0.5).astype(np.uint8)


def save_png(path: str | Path, image: Tensor) -> None:
    """Save an (H, W, 3) or (H, W) image in [0, 1] as an 8-bit PNG."""
    write_atomically(Path(path), lambda p: iio.imwrite(p, to_uint8(image), extension=".png"))


def depth_to_rgb(depth: Tensor, opacity: Tensor, depth_range: tuple[float, float]) -> Tensor:
    """Colour-map depth (H, W) over ``depth_range`` with matplotlib's turbo map (near = dark blue... far = red);
    pixels with opacity < 0.5 are white. Returns (H, W, 3) in [0, 1]."""
    from matplotlib import colormaps

    lo, hi = depth_range
    scaled = ((depth.float() - lo) / max(hi - lo, 1e-12)).clamp(0, 1).cpu().numpy()
    rgb = torch.from_numpy(colormaps["turbo"](scaled)[..., :3].astype(np.float32))
    return torch.where((opacity.cpu() >= 0.5)[..., None], rgb, torch.ones_like(rgb))


def save_depth_png(path: str | Path, depth: Tensor, opacity: Tensor, depth_range: tuple[float, float]) -> None:
    save_png(path, depth_to_rgb(depth, opacity, depth_range))


def save_gif(path: str | Path, frames: Sequence[Tensor], fps: float = 15.0) -> None:
    """Save (H, W, 3) frames in [0, 1] as a looping GIF."""
    stack = np.stack([to_uint8(f) for f in frames])
    write_atomically(Path(path), lambda p: iio.imwrite(p, stack, extension=".gif", duration=1000.0 / fps, loop=0))


def save_test_renders(directory: str | Path, renders: Sequence[tuple[int, dict[str, Tensor]]],
                      depth_range: tuple[float, float]) -> None:
    """Each tested view's pictures in ``directory``: ``r_<view>_rgb.png``, ``_depth.png`` (colour-mapped over
    ``depth_range``), ``_opacity.png`` and ``_gt.png`` (the image it was scored against, for reports).
    ``renders``: (view index, {"rgb" (H, W, 3), "depth" (H, W), "opacity" (H, W), "gt" (H, W, 3)})."""
    directory = Path(directory)
    for view, out in renders:
        stem = f"r_{view}"
        save_png(directory / f"{stem}_rgb.png", out["rgb"])
        save_depth_png(directory / f"{stem}_depth.png", out["depth"], out["opacity"], depth_range)
        save_png(directory / f"{stem}_opacity.png", out["opacity"])
        save_png(directory / f"{stem}_gt.png", out["gt"])


def save_turntable(path: str | Path, render_pose, poses: Sequence[Tensor], depth_range: tuple[float, float]) -> None:
    """A GIF of ``render_pose(pose)`` (a dict with ``rgb`` (H, W, 3), ``depth`` and ``opacity`` (H, W)) at each of
    ``poses``, each frame the colour beside its colour-mapped depth."""
    from tqdm import tqdm

    frames = []
    for pose in tqdm(poses, desc="turntable", unit="frame", leave=False):
        out = render_pose(pose)
        frames.append(torch.cat([out["rgb"].cpu(), depth_to_rgb(out["depth"].cpu(), out["opacity"].cpu(), depth_range)], dim=1))
    save_gif(path, frames)


def save_figure(fig, path: str | Path) -> None:
    """Save a matplotlib figure (format from the suffix), atomically."""
    path = Path(path)
    write_atomically(path, lambda p: fig.savefig(p, format=path.suffix.lstrip(".") or "png"))
