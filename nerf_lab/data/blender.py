"""Reader for the Blender synthetic NeRF format: ``transforms_{split}.json`` plus RGBA PNGs."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from nerf_lab.cameras import focal_from_fov


class DatasetFormatError(ValueError):
    """A scene directory that does not hold what the Blender format promises; the message names the file."""


@dataclass
class ViewSet:
    """The views of one split, at the working resolution.

    images: (n, H, W, 3) float32 in [0, 1], blended onto ``background``; alphas: (n, H, W) or None when
    the split has poses only; poses: (n, 4, 4) camera-to-world; depths: (n, H, W) exact depth when the
    scene ships it (simulated scenes), else None.
    """

    poses: Tensor
    height: int
    width: int
    focal: float
    images: Tensor | None = None
    alphas: Tensor | None = None
    depths: Tensor | None = None
    names: list[str] | None = None


def _field(obj: dict, key: str, where: Path):
    if key not in obj:
        raise DatasetFormatError(f"{where}: missing field '{key}'")
    return obj[key]


def read_transforms(path: str | Path) -> dict:
    """Parse one ``transforms_*.json``, checking the fields the format requires."""
    path = Path(path)
    if not path.is_file():
        raise DatasetFormatError(f"{path}: file not found")
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise DatasetFormatError(f"{path}: not valid JSON ({err})") from None
    _field(meta, "camera_angle_x", path)
    frames = _field(meta, "frames", path)
    if not isinstance(frames, list) or not frames:
        raise DatasetFormatError(f"{path}: field 'frames' must be a non-empty list")
    for k, frame in enumerate(frames):
        matrix = np.asarray(_field(frame, "transform_matrix", path.with_name(f"{path.name} frames[{k}]")), dtype=np.float64)
        if matrix.shape != (4, 4):
            raise DatasetFormatError(f"{path}: frames[{k}].transform_matrix must be 4x4, got shape {matrix.shape}")
    return meta


def _frame_image_path(root: Path, file_path: str) -> Path:
    path = (root / file_path).resolve()
    return path if path.suffix else path.with_suffix(".png")


def target_size(height: int, width: int, resolution: int | None) -> tuple[int, int]:
    """(H, W) scaled so that the width is ``resolution`` (aspect kept); unchanged when None."""
    if resolution is None:
        return height, width
    if resolution < 1:
        raise ValueError(f"resolution must be a positive width in pixels, got {resolution}")
    return max(1, round(height * resolution / width)), resolution


def resize_images(images: Tensor, height: int, width: int) -> Tensor:
    """Resample (n, h, w, C) images to (n, height, width, C): box-filter (area) when shrinking, antialiased
    bilinear otherwise."""
    if images.shape[1:3] == (height, width):
        return images
    x = images.permute(0, 3, 1, 2)
    shrinking = height <= images.shape[1] and width <= images.shape[2]
    if shrinking:
        x = F.interpolate(x, size=(height, width), mode="area")
    else:
        x = F.interpolate(x, size=(height, width), mode="bilinear", antialias=True, align_corners=False)
    return x.permute(0, 2, 3, 1).contiguous()


def load_split(
    root: str | Path,
    split: str,
    resolution: int | None = None,
    background: tuple[float, float, float] = (1.0, 1.0, 1.0),
    require_images: bool = True,
) -> ViewSet:
    """Load one split of a Blender-format scene.

    RGBA images are blended onto ``background`` (``rgb * a + bg * (1 - a)``) at full resolution and then
    resized, with the focal length scaled by the same factor. Poses-only splits (no ``file_path``) are
    allowed when ``require_images`` is False.
    """
    root = Path(root)
    meta_path = root / f"transforms_{split}.json"
    meta = read_transforms(meta_path)
    frames = meta["frames"]
    poses = torch.tensor(np.array([f["transform_matrix"] for f in frames], dtype=np.float32))
    has_files = all("file_path" in f for f in frames)
    if require_images and not has_files:
        missing = next(k for k, f in enumerate(frames) if "file_path" not in f)
        raise DatasetFormatError(f"{meta_path}: frames[{missing}] has no field 'file_path'")
    if not has_files:
        height, width = int(meta.get("h", 800)), int(meta.get("w", 800))
        out_h, out_w = target_size(height, width, resolution)
        focal = focal_from_fov(float(meta["camera_angle_x"]), width) * out_w / width
        return ViewSet(poses=poses, height=out_h, width=out_w, focal=focal)

    rgbs, alphas, depths, names = [], [], [], []
    for frame in frames:
        image_path = _frame_image_path(root, frame["file_path"])
        if not image_path.is_file():
            raise DatasetFormatError(f"{meta_path}: image '{frame['file_path']}' not found at {image_path}")
        pixels = np.asarray(iio.imread(image_path))
        if pixels.ndim == 2:
            pixels = np.repeat(pixels[..., None], 3, axis=-1)
        scale = 65535.0 if pixels.dtype == np.uint16 else 255.0
        pixels = pixels.astype(np.float32) / scale
        rgbs.append(pixels[..., :3])
        alphas.append(pixels[..., 3] if pixels.shape[-1] == 4 else np.ones(pixels.shape[:2], np.float32))
        depth_path = image_path.with_name(image_path.stem + "_depth.npy")
        depths.append(np.load(depth_path).astype(np.float32) if depth_path.is_file() else None)
        names.append(image_path.stem)
    shapes = {r.shape for r in rgbs}
    if len(shapes) != 1:
        raise DatasetFormatError(f"{meta_path}: images differ in size: {sorted(shapes)}")
    height, width = rgbs[0].shape[:2]
    out_h, out_w = target_size(height, width, resolution)
    bg = torch.tensor(background, dtype=torch.float32)
    rgb = torch.from_numpy(np.stack(rgbs))
    alpha = torch.from_numpy(np.stack(alphas))[..., None]
    blended = rgb * alpha + bg * (1.0 - alpha)
    images = resize_images(blended, out_h, out_w).clamp(0.0, 1.0)
    alpha_small = resize_images(alpha, out_h, out_w)[..., 0]
    depth = None
    if all(d is not None for d in depths):
        depth = torch.from_numpy(np.stack(depths))
        if depth.shape[1:] != (out_h, out_w):
            depth = None  # exact depth does not survive resampling; only kept at native resolution
    focal = focal_from_fov(float(meta["camera_angle_x"]), width) * out_w / width
    return ViewSet(poses=poses, height=out_h, width=out_w, focal=focal, images=images, alphas=alpha_small,
                   depths=depth, names=names)
