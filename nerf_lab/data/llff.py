"""LLFF's capture layout (``data=llff``): a reader returning a :class:`~nerf_lab.data.captures.Capture`, and a
writer that turns a Blender-format scene (the simulator's) into that layout.

An LLFF dir (Mildenhall et al., "Local Light Field Fusion", 2019; the layout NeRF's ``load_llff_data`` reads)
holds ``poses_bounds.npy``, an (n, 17) float array with one row per image in sorted order, and the images
in ``images/`` (the original resolution) and/or downscaled copies in ``images_<k>/`` (k× smaller). A row is
``row[:15].reshape(3, 5)`` = the 3×4 camera-to-world ``[R | t]`` followed by the column ``[h, w, focal]``
at the ORIGINAL resolution (``images/``'s, whichever dir is read), then ``row[15:17]`` = the view's near and
far depth bounds (of its COLMAP points). ``R``'s columns are the camera's axes in LLFF's order
``[down, right, backwards]``; OpenGL's ``[right, up, backwards]`` is ``[right, -down, backwards]``.

What :func:`read_llff` does.

Images: ``factor`` None reads ``images/`` when present, else the only ``images_<k>/`` there is (of
several, the smallest k); ``factor`` k reads ``images_<k>/`` (for k = 1: ``images_1/``, else ``images/``).
The images are the dir's .png/.jpg/.jpeg files (suffix in any case) sorted by name, row i of
poses_bounds.npy belonging to the i-th. One image is opened (its header only) for the files' size; the
intrinsics are ``focal · W / w`` (``w`` from the row), fx = fy, centred principal point (W/2, H/2).

Normalisation, NeRF's (``load_llff_data``): the poses' translations and the bounds are scaled by
``sc = 1 / (bounds.min() · bd_factor)``, so that the nearest bound is ``1 / bd_factor`` (NDC's near plane
at 1 lies in front of every surface); then, with ``recentre``, the poses are expressed in the frame of
their average pose (:func:`average_pose`; NeRF's ``recenter_poses``), which becomes the identity. Both
steps are the similarity ``Capture.world_from_file`` = ``inv(average) @ diag(sc, sc, sc, 1)``:
``apply_to_poses(world_from_file, file poses in OpenGL columns)`` is ``Capture.poses``.

``near``/``far``: ``0.9 · min`` and ``1.0 · max`` of the scaled bounds (NeRF's bounds without NDC);
``scene_type``: :func:`classify_scene`; splits: ``holdout_split(n, llffhold)`` (every llffhold-th view
is val and test, the others train).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from nerf_lab.engine.cameras import camera_directions, focal_from_fov
from nerf_lab.data.blender import (
    RIGID_TOLERANCE,
    DatasetFormatError,
    _read_depth,
    blend_and_resize,
    blender_frames,
    blender_views,
    read_npy,
    check_data_dir,
)
from nerf_lab.data.captures import Capture, check_finite, classify_scene, holdout_split, similarity, whole_number
from nerf_lab.errors import UserInputError

__all__ = ["IMAGE_SUFFIXES", "average_pose", "classify_scene", "read_llff", "write_llff"]

#: The image files an LLFF image dir is read for (the suffix compared case-insensitively), as LLFF's loader.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


#: Relative tolerance on the images' aspect ratio against ``h / w`` of poses_bounds.npy.
ASPECT_TOLERANCE = 0.01
#: :func:`write_llff`'s bounds for a view without an exact depth map (or without any surface in it): the
#: camera's distance to the origin ± this radius, the near bound at least :data:`MIN_NEAR`.
FALLBACK_RADIUS = 1.5
MIN_NEAR = 0.05

_POSES_BOUNDS = "poses_bounds.npy"
_FACTOR_DIR = re.compile(r"images_(\d+)")


# ================================================================================================ reading
def read_llff(root: str | Path, factor: int | None = None, llffhold: int = 8, bd_factor: float = 0.75,
              recentre: bool = True) -> Capture:
    """Read an LLFF capture's cameras (its images are read later, by
    :func:`~nerf_lab.data.captures.load_capture_split`).

    What it reads and how it normalises the poses: the module's docstring.

    Args:
        root: the capture dir, holding poses_bounds.npy and the image dir(s).

    Returns:
        A Capture: poses (n, 4, 4) float64 OpenGL camera-to-world, intrinsics (n, 4) float64 at the files'
        size, ``source`` = the poses_bounds.npy path.

    Raises:
        DatasetFormatError: a one-line message starting with the faulty file or dir and saying what was
            expected.
        UserInputError: ``factor`` not a whole number >= 1, ``bd_factor`` not a finite number > 0 or ``llffhold``
            not a whole number >= 0 (arguments, not files).
    """
    factor = whole_number("data.factor", factor, 1, allow_none=True)
    if isinstance(bd_factor, bool) or not isinstance(bd_factor, (int, float)) or not 0 < bd_factor < float("inf"):
        raise UserInputError(f"data.bd_factor must be a finite number > 0, got {bd_factor!r}")
    llffhold = whole_number("data.llffhold", llffhold, 0)
    root = Path(root)
    pb_path = root / _POSES_BOUNDS
    check_data_dir(root, f"an LLFF capture dir holding {_POSES_BOUNDS} and images/ or images_<k>/")
    array = _read_poses_bounds(pb_path)
    image_dir = _image_dir(root, factor)
    images = sorted((p for p in image_dir.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES),
                    key=lambda p: p.name)
    if not images:
        raise DatasetFormatError(f"{image_dir}: the image dir holds no images (expected .png, .jpg or .jpeg "
                                 f"files, one per row of {_POSES_BOUNDS})")
    n = array.shape[0]
    if n != len(images):
        raise DatasetFormatError(f"{pb_path}: {_POSES_BOUNDS} has {n} rows but {image_dir.name}/ holds "
                                 f"{len(images)} images (expected one row per image, in sorted order)")
    check_finite(array, str(pb_path), "the poses and bounds")
    rows = array[:, :15].reshape(n, 3, 5)
    hwf, bounds = rows[:, :, 4], array[:, 15:17]
    _check_bounds_and_hwf(bounds, hwf, pb_path)
    poses_file = _opengl_poses(rows[:, :, :4], pb_path)
    height, width = _image_size(images[0])
    aspect = (width / height) / (hwf[:, 1] / hwf[:, 0])
    if np.abs(aspect - 1.0).max() > ASPECT_TOLERANCE:
        k = int(np.abs(aspect - 1.0).argmax())
        raise DatasetFormatError(f"{pb_path}: row {k} gives an image of h x w = {hwf[k, 0]:g} x {hwf[k, 1]:g}, "
                                 f"but {images[0]} is {height} x {width}: expected the images' aspect ratio "
                                 f"within {ASPECT_TOLERANCE:.0%} of h/w (a downscaled copy of the images)")
    focal = hwf[:, 2] * width / hwf[:, 1]
    intrinsics = np.stack([focal, focal, np.full(n, 0.5 * width), np.full(n, 0.5 * height)], axis=-1)
    sc = 1.0 / (float(bounds.min()) * bd_factor)
    world_from_file, poses = _normalised(torch.from_numpy(poses_file), sc, recentre)
    return Capture(
        poses=poses,
        intrinsics=torch.from_numpy(intrinsics),
        height=height,
        width=width,
        image_paths=images,
        splits=holdout_split(n, llffhold),
        near=float(bounds.min() * sc * 0.9),
        far=float(bounds.max() * sc * 1.0),
        scene_type=classify_scene(poses),
        world_from_file=world_from_file,
        distortion=None,
        source=pb_path,
    )


def _check_bounds_and_hwf(bounds: np.ndarray, hwf: np.ndarray, pb_path: Path) -> None:
    """Positive depth bounds (n, 2) and a positive height, width and focal length (n, 3) in every row."""
    if (bounds <= 0).any():
        k, j = (int(i) for i in np.argwhere(bounds <= 0)[0])
        raise DatasetFormatError(f"{pb_path}: row {k}'s {('near', 'far')[j]} bound (column {15 + j}) is "
                                 f"{bounds[k, j]}, expected positive depth bounds")
    if (hwf <= 0).any():
        k, j = (int(i) for i in np.argwhere(hwf <= 0)[0])
        raise DatasetFormatError(f"{pb_path}: row {k}'s {('h', 'w', 'focal')[j]} (column {5 * j + 4}) is "
                                 f"{hwf[k, j]}, expected a positive image height, width and focal length")


def _normalised(poses_file: Tensor, sc: float, recentre: bool) -> tuple[Tensor, Tensor]:
    """NeRF's normalisation of OpenGL camera-to-world ``poses_file`` (n, 4, 4) float64: translations scaled by
    ``sc``, then (``recentre``) expressed in the frame of their average pose. Returns (world_from_file, poses)."""
    scaled = poses_file.clone()
    scaled[:, :3, 3] *= sc
    scaling = similarity(sc, torch.eye(3, dtype=torch.float64), torch.zeros(3, dtype=torch.float64))
    if not recentre:
        return scaling, scaled
    inverse = torch.linalg.inv(average_pose(scaled))
    return inverse @ scaling, inverse @ scaled


def _read_poses_bounds(path: Path) -> np.ndarray:
    """poses_bounds.npy as an (n, 17) float64 array, or a DatasetFormatError naming it."""
    expected = "an (n, 17) array written by numpy.save: per image a flattened 3x5 [R | t | hwf] and near, far"
    if path.is_dir():
        raise DatasetFormatError(f"{path}: is a directory, expected {expected}")
    if not path.is_file():
        raise DatasetFormatError(f"{path}: file not found (an LLFF capture dir holds {_POSES_BOUNDS}, {expected})")
    array = read_npy(path, expected, f"{path}:", f"{path}: cannot read the file")
    if array.ndim != 2 or array.shape[1] != 17 or array.shape[0] == 0:
        raise DatasetFormatError(f"{path}: holds an array of shape {array.shape}, expected {expected}")
    if array.dtype == np.bool_ or not (np.issubdtype(array.dtype, np.integer)
                                       or np.issubdtype(array.dtype, np.floating)):
        raise DatasetFormatError(f"{path}: holds {array.dtype} values, expected real numbers: {expected}")
    return array.astype(np.float64)


def _image_dir(root: Path, factor: int | None) -> Path:
    """The image dir that ``factor`` selects (see :func:`read_llff`)."""
    plain = root / "images"
    scaled = sorted((int(m.group(1)), p) for p in root.iterdir()
                    if p.is_dir() and (m := _FACTOR_DIR.fullmatch(p.name)))
    present = ([plain.name + "/"] if plain.is_dir() else []) + [p.name + "/" for _, p in scaled]
    if factor is None:
        if plain.is_dir():
            return plain
        if scaled:
            return scaled[0][1]
        raise DatasetFormatError(f"{root}: no image dir, expected images/ (the original resolution) or "
                                 f"images_<k>/ (downscaled k times) beside {_POSES_BOUNDS}")
    wanted = root / f"images_{int(factor)}"
    if wanted.is_dir():
        return wanted
    if factor == 1 and plain.is_dir():
        return plain
    raise DatasetFormatError(f"{wanted}: image dir not found (data.factor={factor} reads {wanted.name}/), "
                             f"the capture has {', '.join(present) if present else 'no image dir'}")


def _image_size(path: Path) -> tuple[int, int]:
    """(H, W) of an image file from its header, without decoding its pixels."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            width, height = im.size
    except Exception as err:  # noqa: BLE001 - any failure to open the file is a bad file
        text = str(err).strip().splitlines()
        raise DatasetFormatError(f"{path}: is not an image file Pillow can read "
                                 f"({text[0] if text else type(err).__name__}), expected a PNG or JPEG") from None
    return int(height), int(width)


def _opengl_poses(c2w_llff: np.ndarray, where: Path) -> np.ndarray:
    """(n, 3, 4) LLFF ``[down, right, backwards | t]`` -> (n, 4, 4) OpenGL ``[right, up, backwards | t]``;
    each rotation checked orthonormal with det +1 (to :data:`~nerf_lab.data.blender.RIGID_TOLERANCE`)."""
    n = c2w_llff.shape[0]
    rotation = c2w_llff[:, :, :3]
    error = np.abs(np.swapaxes(rotation, 1, 2) @ rotation - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(rotation)
    bad = (error > RIGID_TOLERANCE) | (det < 0)
    if bad.any():
        k = int(np.argmax(bad))
        raise DatasetFormatError(f"{where}: row {k}'s camera-to-world rotation (columns 0-2 of "
                                 f"row[:15].reshape(3, 5)) is not a rotation (max |R^T R - I| = {error[k]:.3g}, "
                                 f"det {det[k]:.3g}), expected orthonormal columns with det +1")
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, 0] = c2w_llff[:, :, 1]  # right
    poses[:, :3, 1] = -c2w_llff[:, :, 0]  # up = -down
    poses[:, :3, 2] = c2w_llff[:, :, 2]  # backwards
    poses[:, :3, 3] = c2w_llff[:, :, 3]
    return poses


def _normalise(v: Tensor) -> Tensor:
    return v / v.norm().clamp_min(1e-12)


def average_pose(poses: Tensor) -> Tensor:
    """NeRF's ``poses_avg``: the (4, 4) float64 camera-to-world at the mean of the cameras' centres, its z
    axis the normalised sum of their z (backwards) axes, its x axis ``normalise(up × z)`` with ``up`` the sum
    of their y axes, its y axis ``z × x`` (``viewmatrix``).

    Args:
        poses: (n, 4, 4) or (n, 3, 4) camera-to-world, OpenGL columns.
    """
    poses = poses.to(torch.float64)
    z = _normalise(poses[:, :3, 2].sum(0))
    x = _normalise(torch.linalg.cross(poses[:, :3, 1].sum(0), z))
    y = _normalise(torch.linalg.cross(z, x))
    m = torch.eye(4, dtype=torch.float64)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, y, z, poses[:, :3, 3].mean(0)
    return m


# ================================================================================================ writing
def write_llff(blender_dir: str | Path, out_dir: str | Path, factor: int = 1) -> Path:
    """Convert a Blender-format scene dir (``transforms_{train,val,test}.json`` + RGBA PNGs, as the simulator
    writes) into an LLFF dir; returns ``out_dir``.

    Views, in this order: every train frame, then every test frame (val is skipped), named
    ``image000.png``, ``image001.png``, … (more digits when there are 1000 views or more) in ``images/``
    (``factor`` 1) or ``images_<factor>/``: image ``k`` is ``train`` frame ``k`` for ``k < n_train`` and
    ``test`` frame ``k - n_train`` after. LLFF's split of the result (:func:`read_llff`'s every
    ``llffhold``-th view) is NOT the Blender test split: it holds out views 0, 8, 16, … of that order.

    Images: RGB PNGs, each frame blended onto the scene's background (``scene.json``'s ``background`` when it
    is a colour, else white: ``rgb · a + bg · (1 − a)``, the Blender reader's
    :func:`~nerf_lab.data.blender.blend_and_resize`), area-downscaled ``factor`` times (the frames' height
    and width must be multiples of ``factor``), 8 bits.

    ``poses_bounds.npy`` (n, 17) float64: the poses in LLFF's columns ``[down, right, backwards | t]`` and,
    as LLFF writes it, ``[h, w, focal]`` of the FULL-resolution frames (the ones ``images_<factor>/`` is
    downscaled from: NeRF's loader and :func:`read_llff` both scale the focal down to the images read);
    then the view's near and far bounds: min and max over the pixels with a surface (depth > 0) of the
    z-depth (along the camera's −z) of the frame's exact ``<stem>_depth.npy`` (the simulator's distance
    along the unit pixel-centre ray, times that ray's −z component); without a depth map, or with no
    surface in the view, the camera's distance to the origin ± :data:`FALLBACK_RADIUS`.

    Raises:
        DatasetFormatError: a faulty Blender dir (named as its reader names it).
        ValueError: ``factor`` < 1 or not dividing the frames' size.
        FileExistsError: ``out_dir`` already holds poses_bounds.npy or a non-empty target image dir.
    """
    from PIL import Image

    if isinstance(factor, bool) or int(factor) != factor or factor < 1:
        raise ValueError(f"factor must be a whole number >= 1, got {factor!r}")
    factor = int(factor)
    blender_dir, out = Path(blender_dir), Path(out_dir)
    image_dir = out / ("images" if factor == 1 else f"images_{factor}")
    if (out / _POSES_BOUNDS).exists() or (image_dir.is_dir() and any(image_dir.iterdir())):
        raise FileExistsError(f"{out}: already holds an LLFF capture ({_POSES_BOUNDS} or {image_dir.name}/): "
                              f"write into a new dir")
    background = _scene_background(blender_dir)
    frames = blender_frames(blender_dir)
    digits = max(3, len(str(len(frames) - 1)))
    rows = []
    for index, view in enumerate(blender_views(blender_dir, frames)):
        where, path, angle, rgba = view.where, view.image_path, view.camera_angle_x, view.rgba
        c2w = np.array(view.frame["transform_matrix"], dtype=np.float64)
        height, width = rgba.shape[:2]
        if index == 0:
            if height % factor or width % factor:
                raise ValueError(f"factor {factor} does not divide the frames' size {width}x{height} "
                                 f"({path}): images_{factor}/ would not be an exact downscale")
            image_dir.mkdir(parents=True, exist_ok=True)
        rgb = torch.empty(height // factor, width // factor, 3)
        blend_and_resize(rgba, background, rgb, torch.empty(height // factor, width // factor))
        pixels = np.rint(rgb.numpy() * 255.0).clip(0, 255).astype(np.uint8)
        Image.fromarray(pixels, mode="RGB").save(image_dir / f"image{index:0{digits}d}.png", format="PNG",
                                                 compress_level=6, optimize=False)
        focal = focal_from_fov(angle, width)
        near, far = _view_bounds(path, c2w, height, width, focal, where)
        llff = np.concatenate([-c2w[:3, 1:2], c2w[:3, 0:1], c2w[:3, 2:4],
                               np.array([[height], [width], [focal]], dtype=np.float64)], axis=1)
        rows.append(np.concatenate([llff.reshape(15), [near, far]]))
    np.save(out / _POSES_BOUNDS, np.stack(rows).astype(np.float64))
    return out


def _scene_background(blender_dir: Path) -> np.ndarray:
    """(3,) float32: ``scene.json``'s background when it is a colour, else white."""
    try:
        bg = json.loads((blender_dir / "scene.json").read_text()).get("background")
    except (OSError, ValueError, AttributeError):
        bg = None
    if isinstance(bg, list) and len(bg) == 3 and all(isinstance(c, (int, float)) for c in bg):
        return np.asarray(bg, dtype=np.float32)
    return np.ones(3, dtype=np.float32)


def _view_bounds(image_path: Path, c2w: np.ndarray, height: int, width: int, focal: float,
                 where: str) -> tuple[float, float]:
    """(near, far) z-depth bounds of one view (see :func:`write_llff`)."""
    depth_path = image_path.with_name(image_path.stem + "_depth.npy")
    if depth_path.is_file():
        t = _read_depth(depth_path, (height, width), where).astype(np.float64)
        hit = np.isfinite(t) & (t > 0)
        if hit.any():
            dirs = camera_directions(height, width, focal, dtype=torch.float64).numpy()  # z = -1
            z = t / np.linalg.norm(dirs, axis=-1)  # unit ray's -z component is 1 / |dirs|
            return float(z[hit].min()), float(z[hit].max())
    distance = float(np.linalg.norm(c2w[:3, 3]))
    return max(distance - FALLBACK_RADIUS, MIN_NEAR), distance + FALLBACK_RADIUS
