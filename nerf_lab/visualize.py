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


def save_figure(fig, path: str | Path) -> None:
    """Save a matplotlib figure (format from the suffix), atomically."""
    path = Path(path)
    write_atomically(path, lambda p: fig.savefig(p, format=path.suffix.lstrip(".") or "png"))
