"""Reader for the Blender synthetic NeRF format: ``transforms_{split}.json`` plus RGBA PNGs."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from nerf_lab.engine.cameras import Camera, focal_from_fov
from nerf_lab.errors import UserInputError


class DatasetFormatError(UserInputError):
    """A scene directory that does not hold what the Blender format promises; the message names the file."""


@dataclass
class ViewSet:
    """The views of one split, at the working resolution.

    images: (n, H, W, 3) float32 in [0, 1], blended onto ``background``; alphas: (n, H, W) or None when
    the split has poses only; poses: (n, 4, 4) camera-to-world; depths: (n, H, W) exact depth when the
    scene ships it (simulated scenes), else None. ``focal``: the focal length in pixels of a centred pinhole
    with square pixels (the Blender format's cameras); ``intrinsics``: (n, 4) float64 (fx, fy, cx, cy) per
    view, at the working resolution, for cameras that are not (real captures); None: every view is the
    centred pinhole of ``focal``. Rays come from :meth:`camera`/:attr:`cameras`.
    """

    poses: Tensor
    height: int
    width: int
    focal: float
    images: Tensor | None = None
    alphas: Tensor | None = None
    depths: Tensor | None = None
    names: list[str] | None = None
    intrinsics: Tensor | None = None

    @property
    def cameras(self) -> "Camera":
        """What the ray functions of :mod:`nerf_lab.engine.cameras` take for all views: intrinsics (n, 4) or the focal."""
        return self.intrinsics if self.intrinsics is not None else self.focal

    def camera(self, k: int) -> "Camera":
        """View ``k``'s camera: its intrinsics (4,) or the shared focal length."""
        return self.intrinsics[k] if self.intrinsics is not None else self.focal


#: Tolerance on a camera-to-world matrix: max |R^T R - I| of its rotation block, and max |last row - [0, 0, 0, 1]|.
#: Blender's files are accurate to ~1e-6; a matrix off by more is not a rigid transform.
RIGID_TOLERANCE = 1e-2

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _describe(value) -> str:
    """A JSON value's type, with a short repr for scalars: for messages."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, dict):
        return "an object"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    text = repr(value)
    text = text if len(text) <= 40 else text[:37] + "..."
    return f"the {'string' if isinstance(value, str) else 'number'} {text}"


def _as_number(value) -> float | None:
    """``value`` as a float when it is a JSON number (not a boolean), else None; may be nan/inf."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        return float(value)
    except OverflowError:  # an integer too large for a float
        return math.inf


def _field(obj: dict, key: str, where: Path | str, what: str = ""):
    if key not in obj:
        raise DatasetFormatError(f"{where}: missing field '{key}'" + (f" ({what})" if what else ""))
    return obj[key]


def _check_pose(matrix, where: str) -> None:
    """A 4x4 list of finite numbers whose rotation block is orthonormal and last row is [0, 0, 0, 1]."""
    expected = "a 4x4 camera-to-world matrix (4 rows of 4 numbers)"
    if not isinstance(matrix, list):
        raise DatasetFormatError(f"{where} must be {expected}, got {_describe(matrix)}")
    if len(matrix) != 4:
        raise DatasetFormatError(f"{where} must be {expected}, got {len(matrix)} rows")
    for i, row in enumerate(matrix):
        if not isinstance(row, list) or len(row) != 4:
            got = f"{len(row)} entries" if isinstance(row, list) else _describe(row)
            raise DatasetFormatError(f"{where} must be {expected}, got row {i} with {got}")
        for j, value in enumerate(row):
            number = _as_number(value)
            if number is None:
                raise DatasetFormatError(f"{where}[{i}][{j}] must be a number, got {_describe(value)}")
            if not math.isfinite(number):
                raise DatasetFormatError(f"{where}[{i}][{j}] is {value}, expected a finite number")
    m = np.array(matrix, dtype=np.float64)
    last_row_error = float(np.abs(m[3] - (0.0, 0.0, 0.0, 1.0)).max())
    if last_row_error > RIGID_TOLERANCE:
        raise DatasetFormatError(f"{where} is not a rigid transform: its last row must be [0, 0, 0, 1], "
                                 f"got {[float(v) for v in m[3]]}")
    rotation = m[:3, :3]
    error = float(np.abs(rotation.T @ rotation - np.eye(3)).max())
    if error > RIGID_TOLERANCE:
        raise DatasetFormatError(f"{where} is not a rigid transform: its 3x3 rotation block is not orthonormal "
                                 f"(max |R^T R - I| = {error:.3g}, tolerance {RIGID_TOLERANCE:g})")


def read_transforms(path: str | Path) -> dict:
    """Parse one ``transforms_*.json``, checking the fields the format requires: ``camera_angle_x`` in
    (0, pi), a non-empty list ``frames`` of objects with a rigid 4x4 ``transform_matrix``, and optional
    ``w``/``h`` as positive whole numbers. Any fault is a :class:`DatasetFormatError` naming the file."""
    path = Path(path)
    if path.is_dir():
        raise DatasetFormatError(f"{path}: is a directory, expected a transforms JSON file")
    if not path.is_file():
        raise DatasetFormatError(f"{path}: file not found")
    meta = read_json_file(path)
    if not isinstance(meta, dict):
        raise DatasetFormatError(f"{path}: expected a JSON object with 'camera_angle_x' and 'frames' at the top "
                                 f"level, got {_describe(meta)}")
    angle = _field(meta, "camera_angle_x", path, "the horizontal field of view in radians")
    number = _as_number(angle)
    if number is None:
        raise DatasetFormatError(f"{path}: field 'camera_angle_x' must be a number (the horizontal field of view "
                                 f"in radians), got {_describe(angle)}")
    if not (math.isfinite(number) and 0.0 < number < math.pi):
        raise DatasetFormatError(f"{path}: field 'camera_angle_x' must be an angle in (0, pi) radians, got {angle}")
    for key in ("w", "h"):
        if key in meta:
            size = _as_number(meta[key])
            if size is None or not size.is_integer() or size < 1:
                raise DatasetFormatError(f"{path}: field '{key}' must be a positive whole number of pixels, "
                                         f"got {_describe(meta[key])}")
    frames = _field(meta, "frames", path, "the list of views, each with a 'transform_matrix'")
    if not isinstance(frames, list):
        raise DatasetFormatError(f"{path}: field 'frames' must be a list of frame objects, got {_describe(frames)}")
    if not frames:
        raise DatasetFormatError(f"{path}: field 'frames' is empty: expected at least one frame with a "
                                 f"'transform_matrix' (camera pose)")
    for k, frame in enumerate(frames):
        if not isinstance(frame, dict):
            raise DatasetFormatError(f"{path}: frames[{k}] must be an object with a 'transform_matrix', "
                                     f"got {_describe(frame)}")
        if "transform_matrix" not in frame:
            raise DatasetFormatError(f"{path}: frames[{k}] has no field 'transform_matrix' "
                                     f"(its 4x4 camera-to-world pose)")
        _check_pose(frame["transform_matrix"], f"{path}: frames[{k}].transform_matrix")
    return meta


def _frame_image_path(root: Path, file_path: str) -> Path:
    path = (root / file_path).resolve()
    return path if path.suffix else path.with_suffix(".png")


def read_frame_image(root: Path, frame: dict, where: str) -> tuple[Path, np.ndarray]:
    """A frame's image file (its ``file_path`` relative to ``root``, ``.png`` where it has no suffix) and its
    pixels, (H, W, 4) float32 RGBA in [0, 1]; a missing file is a DatasetFormatError naming ``where``."""
    path = _frame_image_path(root, frame["file_path"])
    if not path.is_file():
        raise DatasetFormatError(f"{where}: image '{frame['file_path']}' not found at {path}")
    return path, read_image(path, where)


def _first_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return text[0] if text else type(err).__name__


def read_image(path: Path, where: str) -> np.ndarray:
    """Decode an image file to (H, W, 4) float32 RGBA in [0, 1].

    8-bit gray (L), gray+alpha (LA), palette (P, with or without transparency), RGB (alpha 1) and RGBA are
    converted with Pillow; 16-bit gray keeps its 16 bits; 16-bit RGB(A) and gray+alpha are read by Pillow
    at 8 bits (their high byte). A file that does not decode, or whose content is another format than its
    name says (JPEG bytes in a ``.png``), is a :class:`DatasetFormatError` starting with ``where`` and
    naming ``path``.
    """
    from PIL import Image, UnidentifiedImageError

    expected = Image.registered_extensions().get(path.suffix.lower())
    try:
        with open(path, "rb") as f:
            head = f.read(16)
    except OSError as err:
        raise DatasetFormatError(f"{where}: cannot read image {path} ({err.strerror or err})") from None
    if not head:
        raise DatasetFormatError(f"{where}: image {path} is an empty file, expected {expected or 'an image'} data")
    try:
        with Image.open(path) as im:
            if expected is not None and im.format != expected:
                raise DatasetFormatError(f"{where}: image {path} holds {im.format} data, not {expected} as its "
                                         f"name says: re-save it as {expected}")
            im.load()
            return _rgba_pixels(im, path, where)
    except DatasetFormatError:
        raise
    except UnidentifiedImageError:
        if head.startswith(_PNG_SIGNATURE):
            raise DatasetFormatError(f"{where}: image {path} is a truncated or corrupt PNG "
                                     f"(Pillow cannot read its header)") from None
        raise DatasetFormatError(f"{where}: image {path} is not an image file Pillow can read, expected "
                                 f"{expected or 'an image'} data (the file starts with {head[:8]!r})") from None
    except Exception as err:  # noqa: BLE001 - any decoder failure is a bad file: zlib, struct, EOF, PIL's own
        raise DatasetFormatError(f"{where}: image {path} is truncated or corrupt ({_first_line(err)})") from None


def _rgba_pixels(im, path: Path, where: str) -> np.ndarray:
    if im.mode.startswith("I;16") or (im.mode == "I" and im.format == "PNG"):  # 16-bit grayscale
        gray = np.asarray(im).astype(np.float32) / 65535.0
        rgba = np.empty((*gray.shape, 4), np.float32)
        rgba[..., :3], rgba[..., 3] = gray[..., None], 1.0
        return rgba
    if im.mode in ("I", "F", "I;32", "F;32"):  # 32-bit integer / float images: no known range
        raise DatasetFormatError(f"{where}: image {path} has pixel mode '{im.mode}' (32-bit), expected 8- or "
                                 f"16-bit gray, gray+alpha, palette, RGB or RGBA")
    if im.mode != "RGBA":
        try:
            im = im.convert("RGBA")
        except ValueError as err:
            raise DatasetFormatError(f"{where}: image {path} has pixel mode '{im.mode}', which does not convert "
                                     f"to RGBA ({_first_line(err)})") from None
    rgba = np.asarray(im).astype(np.float32)
    rgba /= 255.0  # in place: one float copy of the image at a time
    return rgba


def target_size(height: int, width: int, resolution: int | None) -> tuple[int, int]:
    """(H, W) scaled so that the width is ``resolution`` (aspect kept); unchanged when None."""
    if resolution is None:
        return height, width
    if isinstance(resolution, bool) or not isinstance(resolution, int) or resolution < 1:
        raise UserInputError(f"data.resolution must be a width in pixels, a whole number >= 1 or null, got {resolution!r}")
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


def blender_frames(blender_dir: Path) -> list[tuple[str, int, dict, float, Path]]:
    """(split, index, frame, camera_angle_x, its json) of the train then test frames of a Blender-format scene,
    for the writers that turn one into a capture's layout; every frame's ``file_path`` a non-empty string (a
    test split that is missing or has no frames, as the simulator writes for ``views.test = 0``, is skipped)."""
    frames = []
    for split in ("train", "test"):
        meta_path = blender_dir / f"transforms_{split}.json"
        if split == "test" and (not meta_path.is_file() or _has_no_frames(meta_path)):
            continue
        if not meta_path.is_file():
            raise DatasetFormatError(f"{meta_path}: file not found (a Blender-format scene dir holds "
                                     f"transforms_train.json and transforms_test.json)")
        meta = read_transforms(meta_path)
        _check_file_paths(meta, meta_path, required=True)
        frames.extend((split, k, frame, float(meta["camera_angle_x"]), meta_path) for k, frame in enumerate(meta["frames"]))
    return frames


def _check_file_paths(meta: dict, meta_path: Path, required: bool) -> None:
    """Every frame's ``file_path`` a non-empty string (one that has none passes unless ``required``)."""
    for k, frame in enumerate(meta["frames"]):
        file_path = frame.get("file_path")
        if (required or "file_path" in frame) and (not isinstance(file_path, str) or not file_path.strip()):
            raise DatasetFormatError(f"{meta_path}: frames[{k}].file_path must be a non-empty string (an image "
                                     f"path relative to the json), got {_describe(file_path)}")


class BlenderView(NamedTuple):
    """One frame of a Blender-format scene, its image decoded (:func:`blender_views`)."""
    split: str
    index: int             # within its split's json
    frame: dict
    camera_angle_x: float
    where: str             # "<json>: frames[<index>]", for messages
    image_path: Path
    rgba: np.ndarray       # (H, W, 4) float32 in [0, 1]


def blender_views(blender_dir: Path, frames: list | None = None) -> Iterator[BlenderView]:
    """The train then test frames of :func:`blender_frames` (``frames``, where the caller has read them), each
    with its image decoded, for the writers that turn a scene into a capture's layout: an image that is
    missing, or not the first one's size, is a DatasetFormatError naming the frame."""
    size = None
    for split, k, frame, angle, meta_path in blender_frames(blender_dir) if frames is None else frames:
        where = f"{meta_path}: frames[{k}]"
        path, rgba = read_frame_image(blender_dir, frame, where)
        if size is None:
            size = rgba.shape[:2]
        elif rgba.shape[:2] != size:
            raise DatasetFormatError(f"{where}: image {path} is {rgba.shape[1]}x{rgba.shape[0]} pixels, expected "
                                     f"{size[1]}x{size[0]} like the first image: a capture's images are one size")
        yield BlenderView(split, k, frame, angle, where, path, rgba)


def _has_no_frames(path: Path) -> bool:
    try:
        meta = json.loads(path.read_text())
    except (OSError, ValueError):
        return False  # read_transforms says what is wrong
    return isinstance(meta, dict) and meta.get("frames") == []


def read_json_file(path: Path, expected: str = "") -> object:
    """The parsed JSON of the file ``path``; one that cannot be read or is not JSON (or not UTF-8) is a
    DatasetFormatError naming it, with ``, expected <expected>`` after the reason where ``expected`` is given."""
    suffix = f", expected {expected}" if expected else ""
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise DatasetFormatError(f"{path}: cannot read the file ({err.strerror or err})") from None
    try:
        return json.loads(raw)
    except json.JSONDecodeError as err:
        raise DatasetFormatError(f"{path}: not valid JSON ({err}){suffix}") from None
    except UnicodeDecodeError:
        raise DatasetFormatError(f"{path}: not valid JSON (the file is not UTF-8 text){suffix}") from None


def check_data_dir(root: Path, expected: str) -> None:
    """A reader's data dir is there and is a dir; else one DatasetFormatError naming it and ``expected``
    (what such a dir holds)."""
    if not root.exists():
        raise DatasetFormatError(f"{root}: data dir not found (expected {expected})")
    if not root.is_dir():
        raise DatasetFormatError(f"{root}: is a file, not a data dir (expected {expected})")


def _split_transforms(root: Path, meta_path: Path) -> dict:
    """A split's transforms json, read, after checking that the scene dir and the file are there; every frame's
    ``file_path`` (where given) a non-empty string."""
    check_data_dir(root, f"a Blender-format scene dir holding {meta_path.name}")
    if not meta_path.exists():
        raise DatasetFormatError(f"{meta_path}: file not found (a Blender-format scene dir holds "
                                 f"transforms_train.json, transforms_val.json and transforms_test.json)")
    meta = read_transforms(meta_path)
    _check_file_paths(meta, meta_path, required=False)
    return meta


def load_split(
    root: str | Path,
    split: str,
    resolution: int | None = None,
    background: tuple[float, float, float] = (1.0, 1.0, 1.0),
    require_images: bool = True,
) -> ViewSet:
    """Load one split of a Blender-format scene.

    RGBA images are blended onto ``background`` (``rgb * a + bg * (1 - a)``) at full resolution and then
    resized, with the focal length scaled by the same factor: one image at a time, each written into the
    split's (n, H, W, 3) stack at the working size, so that the full-size pixels of only one view are in
    memory at once. Poses-only splits (no ``file_path``) are allowed when ``require_images`` is False.
    """
    root = Path(root)
    meta_path = root / f"transforms_{split}.json"
    meta = _split_transforms(root, meta_path)
    frames = meta["frames"]
    poses = torch.tensor(np.array([f["transform_matrix"] for f in frames], dtype=np.float32))
    has_files = all("file_path" in f for f in frames)
    if require_images and not has_files:
        missing = next(k for k, f in enumerate(frames) if "file_path" not in f)
        raise DatasetFormatError(f"{meta_path}: frames[{missing}] has no field 'file_path' (its image, "
                                 f"relative to the json)")
    if not has_files:
        height, width = int(meta.get("h", 800)), int(meta.get("w", 800))
        out_h, out_w = target_size(height, width, resolution)
        focal = focal_from_fov(float(meta["camera_angle_x"]), width) * out_w / width
        return ViewSet(poses=poses, height=out_h, width=out_w, focal=focal)

    n = len(frames)
    bg = np.asarray(background, dtype=np.float32)
    images = alphas = depth = None  # (n, out_h, out_w, 3), (n, out_h, out_w), (n, H, W): allocated at frames[0]
    first, names = None, []
    for k, frame in enumerate(frames):  # one full-size image in memory at a time
        where = f"{meta_path}: frames[{k}]"
        image_path, pixels = read_frame_image(root, frame, where)
        if first is None:
            first = (image_path, pixels.shape[:2])
            height, width = pixels.shape[:2]
            out_h, out_w = target_size(height, width, resolution)
            images = torch.empty(n, out_h, out_w, 3)
            alphas = torch.empty(n, out_h, out_w)
            native = (out_h, out_w) == (height, width)  # exact depth does not survive resampling
            depth = torch.empty(n, height, width) if native else None
        elif pixels.shape[:2] != first[1]:
            (h0, w0), (h, w) = first[1], pixels.shape[:2]
            raise DatasetFormatError(f"{where}: image {image_path} is {w}x{h} pixels, but frames[0] "
                                     f"({first[0].name}) is {w0}x{h0}: all images of a split must be one size")
        blend_and_resize(pixels, bg, images[k], alphas[k])
        del pixels
        depth_path = image_path.with_name(image_path.stem + "_depth.npy")
        if depth_path.is_file():
            view_depth = _read_depth(depth_path, first[1], where)  # read (and checked) even when not kept
            if depth is not None:
                depth[k] = torch.from_numpy(view_depth)
        else:
            depth = None  # kept only when every view has one
        names.append(image_path.stem)
    focal = focal_from_fov(float(meta["camera_angle_x"]), width) * out_w / width
    return ViewSet(poses=poses, height=out_h, width=out_w, focal=focal, images=images, alphas=alphas,
                   depths=depth, names=names)


def blend_and_resize(rgba: np.ndarray, background: np.ndarray, rgb_out: Tensor, alpha_out: Tensor) -> None:
    """Blend one RGBA image onto ``background`` (``rgb * a + bg * (1 - a)``) at its own size, resize it
    (:func:`resize_images`) to the size of ``rgb_out`` and write it there, clamped to [0, 1], and its
    resized alpha into ``alpha_out``.

    The blend runs in numpy, on one thread: the same float32 products and sum as in torch, without waking
    torch's intra-op threads for each small op (on a busy CPU each wake-up can cost a scheduler slice).

    Args:
        rgba: (H, W, 4) float32 in [0, 1]; background: (3,) float32.
        rgb_out: (height, width, 3) float32, written; alpha_out: (height, width) float32, written.
    """
    height, width = rgb_out.shape[:2]
    alpha = np.ascontiguousarray(rgba[..., 3:])
    blended = rgba[..., :3] * alpha
    blended += background * (1.0 - alpha)
    torch.clamp(resize_images(torch.from_numpy(blended)[None], height, width)[0], 0.0, 1.0, out=rgb_out)
    alpha_out.copy_(resize_images(torch.from_numpy(alpha)[None], height, width)[0, ..., 0])


def read_npy(path: Path, expected: str, named: str, unreadable: str) -> np.ndarray:
    """The array of a ``.npy`` file (never a pickle), or one DatasetFormatError: ``unreadable (the OS's
    reason)`` for a file that cannot be read, ``named is not a .npy file`` / ``is not a readable .npy array``,
    each saying what was ``expected``."""
    try:
        with open(path, "rb") as f:
            magic = f.read(6)
    except OSError as err:
        raise DatasetFormatError(f"{unreadable} ({err.strerror or err})") from None
    if magic != b"\x93NUMPY":
        raise DatasetFormatError(f"{named} is not a .npy file, expected {expected}")
    try:
        return np.load(path, allow_pickle=False)
    except Exception as err:  # noqa: BLE001 - any failure to parse the file is a bad file
        raise DatasetFormatError(f"{named} is not a readable .npy array ({_first_line(err)}), "
                                 f"expected {expected}") from None


def _read_depth(path: Path, shape: tuple[int, int], where: str) -> np.ndarray:
    """A view's exact depth map (``<image stem>_depth.npy``): an (H, W) array like its image."""
    expected = f"an array written by numpy.save with its image's shape {tuple(shape)}"
    depth = read_npy(path, expected, f"{where}: depth map {path}", f"{where}: cannot read depth map {path}")
    if depth.shape != tuple(shape) or not np.issubdtype(depth.dtype, np.number):
        raise DatasetFormatError(f"{where}: depth map {path} has shape {depth.shape} ({depth.dtype}), expected "
                                 f"numbers in its image's shape {tuple(shape)}")
    return depth.astype(np.float32)
