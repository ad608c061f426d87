"""nerfstudio's ``transforms.json`` (the format ``ns-process-data`` writes): a reader that returns a
:class:`~nerf_lab.data.captures.Capture`, and a writer that converts a Blender-format scene (nerf_lab's
simulated scenes) into one, for tests and for comparing with nerfstudio.

The format (nerfstudio's ``nerfstudio_dataparser.py`` and its docs, "Data conventions"): one JSON object
with a list ``frames``, each with ``file_path`` (an image, relative to the json's folder) and
``transform_matrix`` (4x4 camera-to-world in the OpenGL/Blender convention: the camera looks down −z, +y
up: nerf_lab's own, so no axis flip); the intrinsics ``fl_x``, ``fl_y``, ``cx``, ``cy``, ``w``, ``h`` (pixels
of the image files) and the distortion ``k1``, ``k2``, ``k3``, ``k4``, ``p1``, ``p2`` at the top level, or in
each frame (a frame's value overrides the top-level one); ``camera_model`` (``OPENCV`` usually); optional
``train_filenames`` / ``val_filenames`` / ``test_filenames`` (an explicit split) and ``applied_transform``
(the 3x4 transform ``ns-process-data`` applied to COLMAP's poses before writing them).

What :func:`read_nerfstudio` does with each, in short (details in its docstring):

* frames are kept in the order of their ``file_path`` sorted (as nerfstudio sorts them), not the json's order;
* a missing ``fl_x`` / ``fl_y`` comes from ``camera_angle_x`` / ``camera_angle_y`` (the field of view in
  radians, instant-ngp's way), a missing one of the two from the other (square pixels); ``cx``, ``cy``
  default to the image centre ``w / 2``, ``h / 2``; a missing ``w`` / ``h`` is read from the image file;
* the distortion maps to OpenCV's 5 coefficients (k1, k2, p1, p2, k3); ``k4`` must be 0 and the camera
  model a perspective one (fisheye, equirectangular and the others are refused);
* ``applied_transform`` is validated (3x4 or 4x4, finite) and not undone: nerf_lab's "file world" is the
  world of the json's poses (:func:`read_applied_transform` returns it for a caller who wants COLMAP's);
* ``depth_file_path``, ``mask_path`` and nerfstudio's ``images_N`` downscaled folders are ignored.

The normalisation of :func:`read_nerfstudio` (``orient``):

* ``360``: :func:`~nerf_lab.data.captures.normalise_orbit`, nerfstudio's defaults
  (``orientation_method="up"``, centred on the poses, auto scale): +z is the cameras' mean up, the
  origin the point nearest every optical axis, the cameras at mean distance 1 from it. ``near`` =
  0.05, ``far`` = 4 × the largest camera distance to the centre (the background of a 360 capture is
  unbounded; this covers 3 orbit radii beyond the far side).
* ``forward``: LLFF's recentring, so that NDC applies: the mean camera (mean centre, mean viewing
  direction and up) becomes the identity (looking down −z, +y up); the scale puts the focus point
  (nearest every optical axis) at distance 1 in front of it, or, when the axes are (near) parallel or
  meet behind the cameras, the cameras' baseline at 1 / :data:`FORWARD_DEPTH_PER_BASELINE`. ``near`` =
  0.1, ``far`` = 2 × the largest camera distance to the focus point (NDC itself reaches infinity).
"""

from __future__ import annotations

import json
import math
from pathlib import Path, PurePosixPath

import numpy as np
import torch
from torch import Tensor

from nerf_lab.engine.cameras import focal_from_fov
from nerf_lab.data.blender import (
    DatasetFormatError,
    _as_number,
    _check_pose,
    _describe,
    blender_views,
    read_json_file,
)
from nerf_lab.data.captures import (
    Capture,
    classify_scene,
    apply_to_poses,
    holdout_split,
    normalise_orbit,
    similarity,
    similarity_scale,
    whole_number,
)
from nerf_lab.errors import UserInputError

#: The file a nerfstudio capture folder holds.
TRANSFORMS = "transforms.json"

#: nerfstudio's (COLMAP's) camera models that are a pinhole with at most OpenCV's 5-coefficient distortion.
PERSPECTIVE_MODELS = ("OPENCV", "PINHOLE", "SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL")

#: Depth bounds of a ``360`` capture, in units of the orbit's mean radius (the cameras' mean distance to the
#: centre, 1 after normalisation): ``near`` = NEAR_360, ``far`` = FAR_360 × the largest camera distance.
NEAR_360, FAR_360 = 0.05, 4.0

#: Depth bounds of a ``forward`` capture, in units of the focus distance (1 after normalisation):
#: ``near`` = NEAR_FORWARD, ``far`` = FAR_FORWARD × the largest camera distance to the focus point.
NEAR_FORWARD, FAR_FORWARD = 0.1, 2.0

#: A forward rig whose optical axes are (near) parallel has no focus point: its focus distance is then taken
#: as this many times the cameras' baseline (their largest distance from their mean), LLFF-like captures.
FORWARD_DEPTH_PER_BASELINE = 10.0

_DISTORTION_KEYS = ("k1", "k2", "k3", "k4", "p1", "p2")
_SPLIT_KEYS = ("train_filenames", "val_filenames", "test_filenames")


# ============================================================================================= reader
def _frame_cameras(frames: list[dict], order: list[int], meta: dict, path: Path):
    """Each frame's image path, intrinsics (fx, fy, cx, cy) and OpenCV distortion, in ``order``, and the one
    image size (width, height) they share; a missing image or one of another size is a DatasetFormatError."""
    image_paths, intrinsics, distortion, size, first = [], [], [], None, None
    for k in order:
        frame, where = frames[k], f"{path}: frames[{k}]"
        image_path = (path.parent / frame["file_path"]).resolve()
        if not image_path.is_file():
            raise DatasetFormatError(f"{where}: image '{frame['file_path']}' not found at {image_path} "
                                     f"(file_path is relative to the json's folder)")
        width, height = _frame_size(frame, meta, path, k, image_path, check_file=first is None)
        if size is None:
            size, first = (width, height), k
        elif (width, height) != size:
            raise DatasetFormatError(
                f"{where} ({frame['file_path']}) is {width}x{height} pixels, but frames[{first}] "
                f"({frames[first]['file_path']}) is {size[0]}x{size[1]}: expected all images one size")
        _check_camera_model(frame, meta, path, k)
        intrinsics.append(_frame_intrinsics(frame, meta, path, k, width, height))
        distortion.append(_frame_distortion(frame, meta, path, k))
        image_paths.append(image_path)
    return image_paths, intrinsics, distortion, size


def read_nerfstudio(root: str | Path, llffhold: int = 8, scene_type: str = "auto", orient: bool = True) -> Capture:
    """Read a nerfstudio capture's ``transforms.json`` (its cameras; the images are read by
    :func:`~nerf_lab.data.captures.load_capture_split`).

    Args:
        root: the capture folder holding ``transforms.json``, or the json file itself (any name); image
            paths are relative to the json's folder.
        llffhold: the split when the json has no ``train_filenames``: every ``llffhold``-th view (in the
            sorted order) held out for val/test (:func:`~nerf_lab.data.captures.holdout_split`).
        scene_type: ``auto``, ``forward`` or ``360``. ``auto``: the rule every reader shares
            (:func:`~nerf_lab.data.captures.classify_scene`).
        orient: normalise the poses into nerf_lab's world (``world_from_file``); False keeps the json's
            world (``world_from_file`` = identity; near/far still estimated, in the json's units).

    The normalisation (``orient``) for each scene type: the module's docstring.

    Returns:
        a :class:`Capture`: views in the order of their ``file_path`` sorted (as nerfstudio sorts them:
        by path components); rotation blocks snapped to the nearest rotation (the file's may be off by up
        to :data:`~nerf_lab.data.blender.RIGID_TOLERANCE`); intrinsics (fx, fy, cx, cy) at the image files'
        resolution; ``distortion`` (n, 5) OpenCV (k1, k2, p1, p2, k3) or None when every coefficient is 0;
        ``splits`` from ``train_filenames`` / ``val_filenames`` / ``test_filenames`` when the json has them
        (a view in none of them is in no split; a missing ``val_filenames`` is ``test_filenames`` and the
        other way round), else ``holdout_split(n, llffhold)``.

    Raises:
        DatasetFormatError: one line, starting with the json's path, saying what was expected: the json
            missing or invalid; no or empty ``frames``; a frame without ``file_path`` or with a bad
            ``transform_matrix`` (non-finite, non-rigid, a reflection); an image missing; no focal length;
            no ``w``/``h`` and an unreadable image; images of different sizes; a ``w``/``h`` that is not the
            image file's size; a non-perspective ``camera_model`` or ``k4`` ≠ 0; a bad split list or
            ``applied_transform``.
        UserInputError: ``scene_type`` or ``llffhold`` out of range (a config error, not a data one).
    """
    scene_type = str(scene_type)  # data.scene_type=360 arrives as an integer
    if scene_type not in ("auto", "forward", "360"):
        raise UserInputError(f"data.scene_type must be auto, forward or 360 for a nerfstudio capture, got {scene_type!r}")
    llffhold = whole_number("data.llffhold", llffhold, 0)
    path, meta = _load_json(root)
    folder = path.parent
    frames = _frames(meta, path)
    order = sorted(range(len(frames)), key=lambda k: PurePosixPath(frames[k]["file_path"]).parts)
    _applied_transform(meta, path)  # validated only: the file world is the json's

    image_paths, intrinsics, distortion, (width, height) = _frame_cameras(frames, order, meta, path)

    file_poses = torch.tensor(np.array([frames[k]["transform_matrix"] for k in order], dtype=np.float64))
    file_poses = _snap_rigid(file_poses, path, order)
    kind = scene_type if scene_type != "auto" else classify_scene(file_poses)
    normaliser, near, far = (_orbit_normaliser if kind == "360" else _forward_normaliser)(file_poses)
    if orient:
        world_from_file = normaliser
    else:
        world_from_file = torch.eye(4, dtype=torch.float64)
        scale = similarity_scale(normaliser)
        near, far = near / scale, far / scale
    poses = apply_to_poses(world_from_file, file_poses)

    splits = _splits(meta, path, folder, image_paths, llffhold)
    coefficients = torch.tensor(distortion, dtype=torch.float64)
    return Capture(
        poses=poses,
        intrinsics=torch.tensor(intrinsics, dtype=torch.float64),
        height=height,
        width=width,
        image_paths=image_paths,
        splits=splits,
        near=float(near),
        far=float(far),
        scene_type=kind,
        world_from_file=world_from_file,
        distortion=coefficients if bool((coefficients != 0).any()) else None,
        source=path,
    )


def read_applied_transform(root: str | Path) -> Tensor | None:
    """The json's ``applied_transform`` as a (4, 4) float64 matrix (the transform ``ns-process-data``
    applied to the original, COLMAP, poses: ``json_pose = applied @ colmap_pose``), or None when it has none.
    :func:`read_nerfstudio` does not undo it: a point of COLMAP's world is
    ``capture.world_from_file @ applied @ x_colmap``."""
    path, meta = _load_json(root)
    return _applied_transform(meta, path)


def viewing_spread_deg(poses: Tensor) -> float:
    """The largest angle in degrees between two cameras' viewing directions (their −z axes); 0 for one."""
    dirs = -poses[:, :3, 2].to(torch.float64)
    dirs = dirs / dirs.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    lowest = 1.0
    for start in range(0, dirs.shape[0], 2048):  # (2048, n) dot products at a time
        lowest = min(lowest, float((dirs[start:start + 2048] @ dirs.T).min()))
    return math.degrees(math.acos(max(-1.0, min(1.0, lowest))))


# --------------------------------------------------------------------------------------- the json
def _load_json(root: str | Path) -> tuple[Path, dict]:
    root = Path(root)
    path = root if root.suffix.lower() == ".json" and not root.is_dir() else root / TRANSFORMS
    if not path.exists():
        if not root.exists():
            raise DatasetFormatError(f"{root}: not found, expected a nerfstudio capture folder holding "
                                     f"{TRANSFORMS} (or the json file itself)")
        raise DatasetFormatError(f"{path}: file not found, expected nerfstudio's {TRANSFORMS} (the cameras "
                                 f"of the capture, as ns-process-data writes it)")
    if path.is_dir():
        raise DatasetFormatError(f"{path}: is a directory, expected nerfstudio's {TRANSFORMS} file")
    meta = read_json_file(path, f"nerfstudio's {TRANSFORMS}")
    if not isinstance(meta, dict):
        raise DatasetFormatError(f"{path}: expected a JSON object with 'frames' and the intrinsics at the top "
                                 f"level, got {_describe(meta)}")
    return path, meta


def _frames(meta: dict, path: Path) -> list[dict]:
    """``frames``: a non-empty list of objects with a non-empty ``file_path`` (unique) and a rigid pose."""
    if "frames" not in meta:
        raise DatasetFormatError(f"{path}: missing field 'frames' (the list of views, each with a 'file_path' "
                                 f"and a 'transform_matrix')")
    frames = meta["frames"]
    if not isinstance(frames, list):
        raise DatasetFormatError(f"{path}: field 'frames' must be a list of frame objects, got {_describe(frames)}")
    if not frames:
        raise DatasetFormatError(f"{path}: field 'frames' is empty: expected at least one frame with a "
                                 f"'file_path' and a 'transform_matrix'")
    seen: dict[tuple, int] = {}
    for k, frame in enumerate(frames):
        where = f"{path}: frames[{k}]"
        if not isinstance(frame, dict):
            raise DatasetFormatError(f"{where} must be an object with a 'file_path' and a 'transform_matrix', "
                                     f"got {_describe(frame)}")
        if "file_path" not in frame:
            raise DatasetFormatError(f"{where} has no field 'file_path' (its image, relative to the json)")
        file_path = frame["file_path"]
        if not isinstance(file_path, str) or not file_path.strip() or "\x00" in file_path:
            raise DatasetFormatError(f"{where}.file_path must be a non-empty string (an image path relative to "
                                     f"the json), got {_describe(file_path)}")
        if "transform_matrix" not in frame:
            raise DatasetFormatError(f"{where} has no field 'transform_matrix' (its 4x4 camera-to-world pose)")
        _check_pose(frame["transform_matrix"], f"{where}.transform_matrix")
        key = PurePosixPath(file_path).parts
        if key in seen:
            raise DatasetFormatError(f"{where}.file_path '{file_path}' is also frames[{seen[key]}]'s: expected "
                                     f"one frame per image")
        seen[key] = k
    return frames


def _lookup(frame: dict, meta: dict, path: Path, k: int, key: str):
    """``key``'s value (the frame's, else the top level's) and where it came from, or (None, None)."""
    if key in frame:
        return frame[key], f"{path}: frames[{k}].{key}"
    if key in meta:
        return meta[key], f"{path}: field '{key}'"
    return None, None


def _number(value, where: str, what: str, positive: bool = False, whole: bool = False) -> float:
    number = _as_number(value)
    if number is None:
        raise DatasetFormatError(f"{where} must be a number ({what}), got {_describe(value)}")
    if not math.isfinite(number):
        raise DatasetFormatError(f"{where} is {value}, expected a finite number ({what})")
    if whole and not number.is_integer():
        raise DatasetFormatError(f"{where} is {value}, expected a whole number ({what})")
    if positive and number <= 0:
        raise DatasetFormatError(f"{where} is {value}, expected a positive number ({what})")
    return number


def _frame_size(frame: dict, meta: dict, path: Path, k: int, image_path: Path, check_file: bool) -> tuple[int, int]:
    """(w, h) of frame ``k``: the json's, or the image file's where the json has none. With ``check_file``
    (the first view), the json's size must be the file's: the intrinsics are at the files' resolution."""
    declared = {}
    for key, what in (("w", "the image width in pixels"), ("h", "the image height in pixels")):
        value, where = _lookup(frame, meta, path, k, key)
        if where is not None:
            declared[key] = int(_number(value, where, what, positive=True, whole=True))
    if len(declared) == 2 and not check_file:
        return declared["w"], declared["h"]
    actual = _image_size(image_path, f"{path}: frames[{k}]")
    if declared and (declared.get("w", actual[0]), declared.get("h", actual[1])) != actual:
        said = ", ".join(f"{key}={v}" for key, v in declared.items())
        raise DatasetFormatError(f"{path}: frames[{k}]: image {image_path} is {actual[0]}x{actual[1]} pixels, but "
                                 f"the json says {said}: expected 'w', 'h' and the intrinsics at the image "
                                 f"files' resolution")
    return actual


def _image_size(image_path: Path, where: str) -> tuple[int, int]:
    from PIL import Image

    try:
        with Image.open(image_path) as im:
            return im.size
    except Exception as err:  # noqa: BLE001 - any failure to read the header is a bad file
        raise DatasetFormatError(f"{where}: cannot read the size of image {image_path} ({err}): expected an "
                                 f"image file, or 'w' and 'h' in the json") from None


def _check_camera_model(frame: dict, meta: dict, path: Path, k: int) -> None:
    model, where = _lookup(frame, meta, path, k, "camera_model")
    if where is None:
        return  # nerfstudio's default: a perspective camera
    expected = f"one of {', '.join(PERSPECTIVE_MODELS)} (a pinhole with OpenCV's k1, k2, p1, p2, k3 at most)"
    if not isinstance(model, str):
        raise DatasetFormatError(f"{where} must be a string, {expected}, got {_describe(model)}")
    if model.upper() in PERSPECTIVE_MODELS:
        return
    if "FISHEYE" in model.upper():
        raise DatasetFormatError(f"{where} is '{model}': fisheye cameras are not supported, expected {expected}; "
                                 f"undistort the images first (e.g. COLMAP's image_undistorter) and write "
                                 f"PINHOLE cameras")
    raise DatasetFormatError(f"{where} is '{model}', an unknown or unsupported camera model: expected {expected}")


def _frame_intrinsics(frame: dict, meta: dict, path: Path, k: int, width: int, height: int) -> list[float]:
    """(fx, fy, cx, cy) of frame ``k`` at the files' resolution."""
    focal = {}
    for key, angle_key, size in (("fl_x", "camera_angle_x", width), ("fl_y", "camera_angle_y", height)):
        value, where = _lookup(frame, meta, path, k, key)
        if where is not None:
            focal[key] = _number(value, where, "the focal length in pixels", positive=True)
            continue
        angle, where = _lookup(frame, meta, path, k, angle_key)
        if where is not None:
            number = _number(angle, where, "the field of view in radians")
            if not 0.0 < number < math.pi:
                raise DatasetFormatError(f"{where} is {angle}, expected a field of view in (0, pi) radians")
            focal[key] = focal_from_fov(number, size)
    if not focal:
        raise DatasetFormatError(f"{path}: frames[{k}] has no fl_x/fl_y or camera_angle_x: expected the focal "
                                 f"length in pixels ('fl_x', 'fl_y'), at the top level or in every frame")
    fx = focal.get("fl_x", focal.get("fl_y"))
    fy = focal.get("fl_y", fx)  # one of the two given: square pixels
    principal = []
    for key, centre in (("cx", 0.5 * width), ("cy", 0.5 * height)):
        value, where = _lookup(frame, meta, path, k, key)
        principal.append(centre if where is None else
                         _number(value, where, "the principal point in pixels from the top-left corner"))
    return [fx, fy, *principal]


def _frame_distortion(frame: dict, meta: dict, path: Path, k: int) -> list[float]:
    """Frame ``k``'s OpenCV coefficients (k1, k2, p1, p2, k3); a missing one is 0; ``k4`` must be 0."""
    values = {}
    for key in _DISTORTION_KEYS:
        value, where = _lookup(frame, meta, path, k, key)
        values[key] = 0.0 if where is None else _number(value, where, "a distortion coefficient")
        if key == "k4" and values[key] != 0.0:
            raise DatasetFormatError(f"{where} is {value}: expected k4 = 0 (nerf_lab undistorts with OpenCV's "
                                     f"5 coefficients k1, k2, p1, p2, k3; a k4 is a fisheye or full-OpenCV "
                                     f"camera)")
    return [values["k1"], values["k2"], values["p1"], values["p2"], values["k3"]]


def _applied_transform(meta: dict, path: Path) -> Tensor | None:
    if "applied_transform" not in meta:
        return None
    value, where = meta["applied_transform"], f"{path}: field 'applied_transform'"
    expected = "a 3x4 (or 4x4) matrix of finite numbers, the transform ns-process-data applied to the poses"
    if not isinstance(value, list) or len(value) not in (3, 4) or not all(
            isinstance(row, list) and len(row) == 4 for row in value):
        raise DatasetFormatError(f"{where} must be {expected}, got {_describe(value)}")
    for i, row in enumerate(value):
        for j, v in enumerate(row):
            number = _as_number(v)
            if number is None or not math.isfinite(number):
                raise DatasetFormatError(f"{where}[{i}][{j}] is {_describe(v)}, expected {expected}")
    matrix = torch.eye(4, dtype=torch.float64)
    matrix[:len(value)] = torch.tensor(value, dtype=torch.float64)
    if len(value) == 4 and not torch.allclose(matrix[3], torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64)):
        raise DatasetFormatError(f"{where} has last row {matrix[3].tolist()}, expected [0, 0, 0, 1] ({expected})")
    return matrix


def _snap_rigid(poses: Tensor, path: Path, order: list[int]) -> Tensor:
    """The poses with their rotation blocks replaced by the nearest rotation (SVD) and the last row exact;
    a reflection (determinant < 0) is refused."""
    rotation = poses[:, :3, :3]
    det = torch.linalg.det(rotation)
    if bool((det < 0).any()):
        k = order[int(torch.nonzero(det < 0)[0, 0])]
        raise DatasetFormatError(f"{path}: frames[{k}].transform_matrix is not a rigid transform: its 3x3 block "
                                 f"is a reflection (determinant {float(det[det < 0][0]):.3g}), expected a rotation")
    u, _, vh = torch.linalg.svd(rotation)
    out = poses.clone()
    out[:, :3, :3] = u @ vh
    out[:, 3] = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64)
    return out


def _splits(meta: dict, path: Path, folder: Path, image_paths: list[Path], llffhold: int) -> dict[str, list[int]]:
    """nerfstudio's explicit split (``*_filenames``) when the json has one, else LLFF's holdout."""
    present = [key for key in _SPLIT_KEYS if key in meta]
    if not present:
        return holdout_split(len(image_paths), llffhold)
    if "train_filenames" not in present:
        raise DatasetFormatError(f"{path}: has '{present[0]}' but no 'train_filenames': expected nerfstudio's "
                                 f"explicit split to list the training images too")
    if len(present) == 1:
        raise DatasetFormatError(f"{path}: has 'train_filenames' but neither 'val_filenames' nor "
                                 f"'test_filenames': expected the held-out images listed too")
    index = {p: i for i, p in enumerate(image_paths)}
    chosen = {}
    for key in present:
        names = meta[key]
        where = f"{path}: field '{key}'"
        if not isinstance(names, list):
            raise DatasetFormatError(f"{where} must be a list of image paths (as in frames[].file_path), "
                                     f"got {_describe(names)}")
        picked = set()
        for i, name in enumerate(names):
            if not isinstance(name, str) or not name.strip() or "\x00" in name:
                raise DatasetFormatError(f"{path}: {key}[{i}] must be an image path (as in frames[].file_path), "
                                         f"got {_describe(name)}")
            resolved = (folder / name).resolve()
            if resolved not in index:
                raise DatasetFormatError(f"{path}: {key}[{i}] '{name}' is not the file_path of any frame: expected "
                                         f"the image paths of frames, relative to the json")
            picked.add(index[resolved])
        chosen[key.split("_")[0]] = sorted(picked)
    if not chosen["train"]:
        raise DatasetFormatError(f"{path}: field 'train_filenames' is empty: expected at least one training image")
    chosen.setdefault("val", chosen.get("test"))
    chosen.setdefault("test", chosen.get("val"))
    return {"train": chosen["train"], "val": list(chosen["val"]), "test": list(chosen["test"])}


# ------------------------------------------------------------------------------------ normalisation
def _orbit_normaliser(file_poses: Tensor) -> tuple[Tensor, float, float]:
    """(world_from_file, near, far) of a 360 capture: :func:`normalise_orbit`; bounds in its units."""
    world_from_file = normalise_orbit(file_poses)
    distance = apply_to_poses(world_from_file, file_poses)[:, :3, 3].norm(dim=-1)
    return world_from_file, NEAR_360, FAR_360 * float(distance.max())


def _forward_normaliser(file_poses: Tensor) -> tuple[Tensor, float, float]:
    """(world_from_file, near, far) of a forward capture: the mean camera to the identity, the focus point
    at distance 1 in front of it (LLFF's recentring, scaled by the focus; see :func:`read_nerfstudio`)."""
    centres, axes = file_poses[:, :3, 3], file_poses[:, :3, :3]
    mean_centre = centres.mean(0)
    back = axes[:, :, 2].sum(0)
    back = back / back.norm().clamp_min(1e-12)
    right = torch.linalg.cross(axes[:, :, 1].sum(0), back)
    right = right / right.norm().clamp_min(1e-12)
    up = torch.linalg.cross(back, right)
    mean_rotation = torch.stack([right, up, back], dim=1)  # columns: the mean camera's axes
    forward = -axes[:, :, 2]
    projectors = torch.eye(3, dtype=torch.float64) - forward[:, :, None] * forward[:, None, :]
    lhs, rhs = projectors.sum(0), (projectors @ centres[:, :, None]).sum(0)[:, 0]
    depth = 0.0
    if float(torch.linalg.eigvalsh(lhs)[0]) / len(file_poses) > 1e-3:  # the axes converge (> ~2° apart)
        focus = torch.linalg.solve(lhs, rhs)
        depth = float((focus - mean_centre) @ -back)
    if not depth > 0:  # parallel axes, or meeting behind the cameras: a depth from the baseline
        baseline = float((centres - mean_centre).norm(dim=-1).max())
        depth = FORWARD_DEPTH_PER_BASELINE * baseline if baseline > 0 else 1.0
        focus = mean_centre - depth * back
    scale = 1.0 / depth
    world_from_file = similarity(scale, mean_rotation.T, -scale * (mean_rotation.T @ mean_centre))
    far = FAR_FORWARD * scale * float((centres - focus).norm(dim=-1).max())
    return world_from_file, NEAR_FORWARD, far


# ============================================================================================= writer
def write_nerfstudio(blender_dir: str | Path, out_dir: str | Path, per_frame_intrinsics: bool = False) -> Path:
    """Convert a Blender-format scene (``transforms_{train,val,test}.json`` + RGBA PNGs, as nerf_lab's
    simulator writes) into a nerfstudio capture: ``out_dir/transforms.json`` and ``out_dir/images/``.

    The train views then the test views (val is skipped) become ``images/frame_00000.png``, … (RGB, blended
    onto white, 8 bits), so that the reader's sorted order is the train views then the test views; the json
    lists them in ``train_filenames`` and ``test_filenames`` (and ``val_filenames`` = the test views): the
    split is Blender's. The poses are copied as they are (both formats are OpenGL camera-to-world); the
    intrinsics are the centred pinhole of each split's ``camera_angle_x`` at the images' size: ``fl_x`` =
    ``fl_y``, ``cx`` = ``w / 2``, ``cy`` = ``h / 2``, ``camera_model`` OPENCV with zero distortion; at the
    top level, or in every frame with ``per_frame_intrinsics`` (or when the splits' focal lengths differ).
    Images of another principal point or pixel shape cannot be made from the PNGs (they would need
    re-rendering), so the writer offers none.

    Returns:
        the path of the ``transforms.json`` written.
    """
    from PIL import Image

    blender_dir, out = Path(blender_dir), Path(out_dir)
    (out / "images").mkdir(parents=True, exist_ok=True)
    frames, names, cameras = [], {"train": [], "test": []}, []
    for view in blender_views(blender_dir):
        split, frame, angle, rgba = view.split, view.frame, view.camera_angle_x, view.rgba
        height, width = rgba.shape[:2]
        rgb = rgba[..., :3] * rgba[..., 3:] + (1.0 - rgba[..., 3:])
        name = f"images/frame_{len(frames):05d}.png"
        Image.fromarray(np.clip(np.rint(rgb * 255.0), 0, 255).astype(np.uint8), mode="RGB").save(out / name)
        focal = focal_from_fov(angle, width)
        cameras.append({"fl_x": focal, "fl_y": focal, "cx": 0.5 * width, "cy": 0.5 * height,
                        "w": width, "h": height, "k1": 0.0, "k2": 0.0, "p1": 0.0, "p2": 0.0})
        frames.append({"file_path": name, "transform_matrix": frame["transform_matrix"]})
        names[split].append(name)
    per_frame = per_frame_intrinsics or any(c != cameras[0] for c in cameras)
    transforms: dict = {"camera_model": "OPENCV"}
    if per_frame:
        frames = [{**frame, **camera} for frame, camera in zip(frames, cameras)]
    else:
        transforms.update(cameras[0])
    transforms.update(frames=frames, train_filenames=names["train"], val_filenames=list(names["test"]),
                      test_filenames=names["test"])
    path = out / TRANSFORMS
    path.write_text(json.dumps(transforms, indent=2) + "\n")
    return path
