"""Writing renders as pictures: PNGs, colour-mapped depth, GIFs and MP4 videos (H.264). Writes go through a
temporary file and a rename, so an interrupted run never leaves a half-written image."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import torch
from torch import Tensor

from nerf_lab.errors import UserInputError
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


def beside_depth(out: dict[str, Tensor], depth_range: tuple[float, float]) -> Tensor:
    """A render ({"rgb" (H, W, 3), "depth", "opacity" (H, W)}) as one video frame (H, 2W, 3): the colour beside its
    colour-mapped depth (:func:`depth_to_rgb`), float32 on the CPU."""
    rgb, depth, opacity = (out[k].float().cpu() for k in ("rgb", "depth", "opacity"))
    return torch.cat([rgb, depth_to_rgb(depth, opacity, depth_range)], dim=1)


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


def check_video(fps, quality, fps_name: str = "fps", quality_name: str = "quality") -> tuple[float, float]:
    """``(fps, quality)`` as floats for :func:`save_mp4`, or a :class:`~nerf_lab.errors.UserInputError` naming
    ``fps_name`` or ``quality_name`` (the key or flag the user set): fps a finite number > 0, quality a number
    from 0 to 10."""
    def number(value) -> bool:
        return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)

    if not number(fps) or fps <= 0:
        raise UserInputError(f"{fps_name} must be a number > 0 (frames per second), got {fps!r}")
    if not number(quality) or not 0 <= quality <= 10:
        raise UserInputError(f"{quality_name} must be a number from 0 to 10 (video quality, 10 best), got {quality!r}")
    return float(fps), float(quality)


def mp4_crf(quality: float) -> int:
    """libx264's constant rate factor (0 lossless ... 51 worst) for imageio's 0-10 quality: imageio-ffmpeg's
    ``int((1 - quality / 10) * 51)`` (8 -> 10, 5 -> 25, 0 -> 51), at least 1: x264's lossless crf 0 would switch
    to the High 4:4:4 Predictive profile, which browsers and many players do not open."""
    return max(1, int((1 - quality / 10.0) * 51))


def save_mp4(path: str | Path, frames: Sequence[Tensor], fps: float = 24.0, quality: float = 8) -> None:
    """Save (H, W, 3) frames in [0, 1] as an H.264 MP4 (libx264, pixel format yuv420p, which every player
    opens), through imageio's ffmpeg plugin (imageio-ffmpeg's ffmpeg binary). ``fps`` > 0; ``quality`` on
    imageio's scale 0-10 (10 best; libx264's crf :func:`mp4_crf`). yuv420p keeps colour at half resolution
    and needs an even height and width: an odd H or W is padded by one row at the bottom or one column at the
    right, a copy of the edge (the video is (H + H % 2, W + W % 2), never rescaled). Written atomically; the
    moov atom is at the front (``+faststart``), so that a browser plays it while it loads."""
    fps, quality = check_video(fps, quality)
    if len(frames) == 0:
        raise ValueError("save_mp4: no frames")
    stack = np.stack([to_uint8(torch.as_tensor(f)) for f in frames])  # (N, H, W, 3)
    height, width = stack.shape[1:3]
    stack = np.pad(stack, ((0, 0), (0, height % 2), (0, width % 2), (0, 0)), mode="edge")

    def write(tmp: Path) -> None:
        # the temporary name ends in .tmp<pid>, from which ffmpeg cannot tell the container: "-f mp4" says it.
        # macro_block_size=1: imageio would rescale to a multiple of 16; the frames are padded to even sizes
        iio.imwrite(tmp, stack, plugin="FFMPEG", extension=".mp4", fps=fps, codec="libx264", pixelformat="yuv420p",
                    quality=None, macro_block_size=1, ffmpeg_log_level="error",
                    output_params=["-crf", str(mp4_crf(quality)), "-movflags", "+faststart", "-f", "mp4"])
        if not tmp.is_file() or tmp.stat().st_size == 0:  # ffmpeg reports a failed open on stderr and exits
            raise OSError(f"ffmpeg wrote no video to {tmp}")

    write_atomically(Path(path), write)


def save_turntable(path: str | Path, render_pose, poses: Sequence[Tensor], depth_range: tuple[float, float],
                   video: tuple[float, float] | None = None) -> None:
    """A GIF at ``path`` of ``render_pose(pose)`` (a dict with ``rgb`` (H, W, 3), ``depth`` and ``opacity``
    (H, W)) at each of ``poses`` ((4, 4) camera-to-world each), each frame (H, 2W, 3) the colour beside its
    colour-mapped depth; with ``video=(fps, quality)`` also an MP4 of the same frames beside it
    (``path`` with suffix ``.mp4``, :func:`save_mp4`)."""
    from tqdm import tqdm

    if video is not None:
        video = check_video(*video)  # before rendering: a bad setting costs no frames
    frames = [beside_depth(render_pose(pose), depth_range)
              for pose in tqdm(poses, desc="turntable", unit="frame", leave=False)]
    path = Path(path)
    save_gif(path, frames)
    if video is not None:
        save_mp4(path.with_suffix(".mp4"), frames, *video)


def save_figure(fig, path: str | Path) -> None:
    """Save a matplotlib figure (format from the suffix), atomically."""
    path = Path(path)
    write_atomically(path, lambda p: fig.savefig(p, format=path.suffix.lstrip(".") or "png"))
