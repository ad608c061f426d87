"""COLMAP sparse models (``data=colmap``): a reader of COLMAP's documented file format
(https://colmap.github.io/format.html: ``cameras``, ``images``, ``points3D``, binary little-endian ``.bin``
or text ``.txt``) into a :class:`~nerf_lab.data.captures.Capture`, and a writer that turns a Blender-format
scene (nerf_lab's simulator) into a COLMAP capture, optionally through a distorted lens. pycolmap is not
needed.

Conventions:

* COLMAP stores world-to-camera poses: a Hamilton quaternion ``qvec = (w, x, y, z)`` and ``tvec``, with
  ``x_cam = R(qvec) @ x_world + tvec``; its camera axes are x right, y down, z forward (OpenCV). nerf_lab's
  poses are OpenGL camera-to-world (x right, y up, z back): ``c2w = inverse([R | t])`` with its y and z
  columns negated.
* Pixels: COLMAP puts the centre of the top-left pixel at (0.5, 0.5), as nerf_lab does, so a camera's
  principal point (cx, cy) is used as it is.
* Lens distortion: SIMPLE_RADIAL, RADIAL, OPENCV (and FULL_OPENCV whose rational coefficients k4..k6 are
  zero) are OpenCV's (k1, k2, p1, p2, k3) with the missing ones zero (:func:`camera_intrinsics`); the
  images are undistorted at load (:func:`nerf_lab.data.distortion.undistort_images`). Fisheye and other
  models are refused.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from nerf_lab.engine.cameras import camera_directions, focal_from_fov, scale_intrinsics
from nerf_lab.data.blender import DatasetFormatError, blender_frames, blender_views, read_image
from nerf_lab.data.captures import (
    Capture,
    classify_scene,
    apply_to_poses,
    check_finite,
    dir_name,
    holdout_split,
    normalise_orbit,
    similarity,
    similarity_scale,
    whole_number,
)
from nerf_lab.errors import UserInputError

__all__ = [
    "CAMERA_MODELS",
    "ColmapCamera",
    "ColmapImage",
    "ColmapPoints",
    "SUPPORTED_MODELS",
    "camera_intrinsics",
    "find_model",
    "qvec_to_rotmat",
    "read_cameras",
    "read_colmap",
    "read_images",
    "read_points3d",
    "rotmat_to_qvec",
    "scene_type_of",
    "write_cameras",
    "write_colmap",
    "write_images",
    "write_points3d",
]

#: COLMAP's camera models: id -> (name, number of parameters), as in COLMAP's ``src/colmap/sensor/models.h``.
CAMERA_MODELS: dict[int, tuple[str, int]] = {
    0: ("SIMPLE_PINHOLE", 3),
    1: ("PINHOLE", 4),
    2: ("SIMPLE_RADIAL", 4),
    3: ("RADIAL", 5),
    4: ("OPENCV", 8),
    5: ("OPENCV_FISHEYE", 8),
    6: ("FULL_OPENCV", 12),
    7: ("FOV", 5),
    8: ("SIMPLE_RADIAL_FISHEYE", 4),
    9: ("RADIAL_FISHEYE", 5),
    10: ("THIN_PRISM_FISHEYE", 12),
    11: ("RAD_TAN_THIN_PRISM_FISHEYE", 16),
}
_MODEL_IDS = {name: model_id for model_id, (name, _) in CAMERA_MODELS.items()}
_NUM_PARAMS = {name: n for name, n in CAMERA_MODELS.values()}

#: The models :func:`camera_intrinsics` maps to a pinhole plus OpenCV distortion (FULL_OPENCV only with its
#: rational coefficients k4, k5, k6 zero).
SUPPORTED_MODELS = ("SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV", "FULL_OPENCV")

_EXPECTED_MODEL = "expected cameras.bin/images.bin or .txt"


@dataclass
class ColmapCamera:
    """One entry of ``cameras.{bin,txt}``: ``params`` (k,) float64 in the order of COLMAP's ``model``."""

    id: int
    model: str
    width: int
    height: int
    params: np.ndarray


@dataclass
class ColmapImage:
    """One entry of ``images.{bin,txt}``: world-to-camera ``qvec`` (4,) (w, x, y, z) and ``tvec`` (3,);
    ``xys`` (k, 2) float64 keypoints in pixels and ``point3d_ids`` (k,) int64 (-1: no 3-D point)."""

    id: int
    qvec: np.ndarray
    tvec: np.ndarray
    camera_id: int
    name: str
    xys: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    point3d_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))


@dataclass
class ColmapPoints:
    """``points3D.{bin,txt}``: m points. ids (m,) int64, xyz (m, 3) float64, rgb (m, 3) uint8, error (m,)
    float64 reprojection error in pixels, tracks: m arrays (t, 2) int64 of (IMAGE_ID, POINT2D_IDX)."""

    ids: np.ndarray
    xyz: np.ndarray
    rgb: np.ndarray
    error: np.ndarray
    tracks: list[np.ndarray]

    def __len__(self) -> int:
        return len(self.ids)

    @staticmethod
    def empty() -> "ColmapPoints":
        return ColmapPoints(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3), np.uint8), np.zeros(0), [])


# ======================================================================================== rotations
def qvec_to_rotmat(qvec) -> np.ndarray:
    """The rotation (3, 3) float64 of a Hamilton quaternion (w, x, y, z) (normalised first)."""
    w, x, y, z = np.asarray(qvec, dtype=np.float64) / np.linalg.norm(qvec)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rotmat_to_qvec(rotation) -> np.ndarray:
    """The unit quaternion (w, x, y, z), w >= 0, of a rotation (3, 3) (Shepperd's method)."""
    m = np.asarray(rotation, dtype=np.float64)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


# ======================================================================================== binary I/O
class _Bytes:
    """A cursor over a binary file's bytes whose reads past the end are a DatasetFormatError naming it."""

    def __init__(self, path: Path):
        self.path = path
        self.data = _read_bytes(path)
        self.offset = 0

    def take(self, fmt: str, what: str) -> tuple:
        size = struct.calcsize("<" + fmt)
        if self.offset + size > len(self.data):
            self._truncated(size, what)
        values = struct.unpack_from("<" + fmt, self.data, self.offset)
        self.offset += size
        return values

    def array(self, dtype: np.dtype, count: int, what: str) -> np.ndarray:
        dtype = np.dtype(dtype)
        size = dtype.itemsize * count
        if self.offset + size > len(self.data):
            self._truncated(size, what)
        values = np.frombuffer(self.data, dtype=dtype, count=count, offset=self.offset)
        self.offset += size
        return values

    def cstring(self, what: str) -> str:
        end = self.data.find(b"\x00", self.offset)
        if end < 0:
            raise DatasetFormatError(f"{self.path}: truncated binary file: {what} at byte {self.offset} has no "
                                     f"terminating NUL byte before the end of the file ({len(self.data)} bytes)")
        raw, start = self.data[self.offset:end], self.offset
        self.offset = end + 1
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            raise DatasetFormatError(f"{self.path}: {what} at byte {start} is not UTF-8 text: {raw[:40]!r}") from None

    def finish(self) -> None:
        if self.offset != len(self.data):
            raise DatasetFormatError(f"{self.path}: {len(self.data) - self.offset} bytes after the last record "
                                     f"(byte {self.offset}), expected the file to end there: not a COLMAP "
                                     f"{self.path.stem} file, or a corrupt one")

    def _truncated(self, size: int, what: str) -> None:
        have = len(self.data) - self.offset
        raise DatasetFormatError(f"{self.path}: truncated binary file: expected {size} bytes for {what} at "
                                 f"byte {self.offset}, found {have}")


def _read_bytes(path: Path) -> bytes:
    if not path.is_file():
        raise DatasetFormatError(f"{path}: file not found")
    try:
        return path.read_bytes()
    except OSError as err:
        raise DatasetFormatError(f"{path}: cannot read the file ({err.strerror or err})") from None


def _read_lines(path: Path) -> list[tuple[int, str]]:
    """(line number, text) of every line of a text model file, comments and blank lines kept."""
    raw = _read_bytes(path)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise DatasetFormatError(f"{path}: not a text file (not UTF-8), expected COLMAP's text format") from None
    return list(enumerate(text.splitlines(), start=1))


def _is_data(line: str) -> bool:
    stripped = line.strip()
    return bool(stripped) and not stripped.startswith("#")


def _numbers(tokens: list[str], kind, path: Path, lineno: int, what: str) -> list:
    try:
        return [kind(t) for t in tokens]
    except ValueError:
        raise DatasetFormatError(f"{path}: line {lineno}: expected {what}, got {' '.join(tokens)[:80]!r}") from None


def _suffix(path: Path) -> str:
    if path.suffix not in (".bin", ".txt"):
        raise DatasetFormatError(f"{path}: unknown COLMAP model file suffix '{path.suffix}', expected .bin or .txt")
    return path.suffix


# =========================================================================================== cameras
def _model_error(path: Path, camera_id: int, model, detail: str = "unknown camera model") -> DatasetFormatError:
    known = ", ".join(f"{i} {n}" for i, (n, _) in CAMERA_MODELS.items())
    return DatasetFormatError(f"{path}: camera {camera_id} has {detail} {model!r}; the models COLMAP writes are "
                              f"{known}; nerf_lab supports {', '.join(SUPPORTED_MODELS)}")


def read_cameras(path: str | Path) -> dict[int, ColmapCamera]:
    """``cameras.bin`` or ``cameras.txt`` (by suffix) -> {camera id: :class:`ColmapCamera`}.

    Binary layout: uint64 count; per camera int32 id, int32 model id, uint64 width, uint64 height, then the
    model's number of float64 parameters. Text: ``CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]`` per line. An
    unknown model, a wrong number of parameters, a duplicate id or a truncated file is a
    :class:`DatasetFormatError` naming the file."""
    path = Path(path)
    cameras: dict[int, ColmapCamera] = {}

    def add(camera: ColmapCamera, where: str) -> None:
        if camera.id in cameras:
            raise DatasetFormatError(f"{path}: {where}camera id {camera.id} appears twice, expected unique ids")
        if camera.width < 1 or camera.height < 1:
            raise DatasetFormatError(f"{path}: {where}camera {camera.id} is {camera.width}x{camera.height} "
                                     f"pixels, expected a positive width and height")
        cameras[camera.id] = camera

    if _suffix(path) == ".bin":
        f = _Bytes(path)
        (count,) = f.take("Q", "the number of cameras")
        for k in range(count):
            camera_id, model_id, width, height = f.take("iiQQ", f"camera {k} of {count}")
            if model_id not in CAMERA_MODELS:
                raise _model_error(path, camera_id, model_id, "unknown camera model id")
            name, n = CAMERA_MODELS[model_id]
            params = f.array(np.float64, n, f"the {n} parameters of camera {camera_id} ({name})").copy()
            add(ColmapCamera(camera_id, name, int(width), int(height), params), "")
        f.finish()
        return cameras
    for lineno, line in _read_lines(path):
        if not _is_data(line):
            continue
        tokens = line.split()
        expected = "'CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]'"
        if len(tokens) < 4:
            raise DatasetFormatError(f"{path}: line {lineno}: expected {expected}, got {line.strip()[:80]!r}")
        camera_id, width, height = _numbers([tokens[0], tokens[2], tokens[3]], int, path, lineno,
                                            f"{expected} with integer id, width and height")
        model = tokens[1]
        if model not in _NUM_PARAMS:
            raise _model_error(path, camera_id, model)
        params = np.array(_numbers(tokens[4:], float, path, lineno, f"{_NUM_PARAMS[model]} parameters"))
        if len(params) != _NUM_PARAMS[model]:
            raise DatasetFormatError(f"{path}: line {lineno}: camera {camera_id} ({model}) has {len(params)} "
                                     f"parameters, expected {_NUM_PARAMS[model]}")
        add(ColmapCamera(camera_id, model, width, height, params), f"line {lineno}: ")
    return cameras


def write_cameras(path: str | Path, cameras: dict[int, ColmapCamera] | list[ColmapCamera]) -> Path:
    """Write ``cameras.bin`` or ``cameras.txt`` (by suffix), the layout :func:`read_cameras` reads."""
    path = Path(path)
    items = list(cameras.values()) if isinstance(cameras, dict) else list(cameras)
    for cam in items:
        if cam.model not in _MODEL_IDS or len(cam.params) != _NUM_PARAMS[cam.model]:
            raise ValueError(f"camera {cam.id}: model {cam.model!r} with {len(cam.params)} parameters is not a "
                             f"COLMAP camera model")
    if _suffix(path) == ".bin":
        chunks = [struct.pack("<Q", len(items))]
        for cam in items:
            chunks.append(struct.pack("<iiQQ", cam.id, _MODEL_IDS[cam.model], cam.width, cam.height))
            chunks.append(np.asarray(cam.params, dtype="<f8").tobytes())
        path.write_bytes(b"".join(chunks))
        return path
    lines = ["# Camera list with one line of data per camera:", "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]",
             f"# Number of cameras: {len(items)}"]
    for cam in items:
        lines.append(" ".join([str(cam.id), cam.model, str(cam.width), str(cam.height),
                               *(repr(float(p)) for p in cam.params)]))
    path.write_text("\n".join(lines) + "\n")
    return path


def camera_intrinsics(camera: ColmapCamera, where: str | Path | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """A COLMAP camera as nerf_lab's pinhole intrinsics and OpenCV distortion.

    SIMPLE_PINHOLE (f, cx, cy), PINHOLE (fx, fy, cx, cy), SIMPLE_RADIAL (f, cx, cy, k), RADIAL (f, cx, cy,
    k1, k2), OPENCV (fx, fy, cx, cy, k1, k2, p1, p2), FULL_OPENCV (fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5,
    k6) with k4 = k5 = k6 = 0. cx, cy are COLMAP's, which measures pixels from the top-left corner with the
    first pixel's centre at (0.5, 0.5) like nerf_lab.

    Returns:
        intrinsics: (4,) float64 (fx, fy, cx, cy); distortion: (5,) float64 (k1, k2, p1, p2, k3), or None
        when every coefficient is zero.
    Raises:
        DatasetFormatError naming ``where`` (the cameras file) for a model not in :data:`SUPPORTED_MODELS`.
    """
    p = np.asarray(camera.params, dtype=np.float64)
    where = Path(where) if where is not None else Path("<cameras>")
    model = camera.model
    if model in _NUM_PARAMS and len(p) != _NUM_PARAMS[model]:
        raise DatasetFormatError(f"{where}: camera {camera.id} ({model}) has {len(p)} parameters, expected "
                                 f"{_NUM_PARAMS[model]}")
    k = np.zeros(5)
    if model == "SIMPLE_PINHOLE":
        intrinsics = [p[0], p[0], p[1], p[2]]
    elif model == "PINHOLE":
        intrinsics = list(p[:4])
    elif model == "SIMPLE_RADIAL":
        intrinsics, k[0] = [p[0], p[0], p[1], p[2]], p[3]
    elif model == "RADIAL":
        intrinsics, k[:2] = [p[0], p[0], p[1], p[2]], p[3:5]
    elif model == "OPENCV":
        intrinsics, k[:4] = list(p[:4]), p[4:8]
    elif model == "FULL_OPENCV":
        if np.any(p[9:12] != 0):
            raise DatasetFormatError(f"{where}: camera {camera.id} is FULL_OPENCV with rational distortion "
                                     f"(k4, k5, k6 = {list(map(float, p[9:12]))}), expected k4 = k5 = k6 = 0: "
                                     f"nerf_lab supports {', '.join(SUPPORTED_MODELS)} (undistort the images "
                                     f"with colmap image_undistorter first)")
        intrinsics, k[:4], k[4] = list(p[:4]), p[4:8], p[8]
    elif model in _NUM_PARAMS:
        raise DatasetFormatError(f"{where}: camera {camera.id} has camera model {model!r}, which nerf_lab does not "
                                 f"support: expected one of {', '.join(SUPPORTED_MODELS)} (undistort the images "
                                 f"with colmap image_undistorter first)")
    else:
        raise _model_error(where, camera.id, model)
    intrinsics = np.array(intrinsics, dtype=np.float64)
    check_finite(np.concatenate([intrinsics, k]), f"{where}: camera {camera.id}", "its parameters")
    if intrinsics[0] <= 0 or intrinsics[1] <= 0:
        raise DatasetFormatError(f"{where}: camera {camera.id} has focal lengths {intrinsics[:2].tolist()}, "
                                 f"expected positive numbers of pixels")
    return intrinsics, (None if not np.any(k) else k)


# ============================================================================================ images
def read_images(path: str | Path) -> dict[int, ColmapImage]:
    """``images.bin`` or ``images.txt`` (by suffix) -> {image id: :class:`ColmapImage`}.

    Binary layout: uint64 count; per image int32 id, 4 float64 qvec (w, x, y, z), 3 float64 tvec, int32
    camera id, the NUL-terminated name, uint64 number of keypoints, then per keypoint float64 x, y and
    int64 3-D point id. Text: two lines per image, ``IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME`` and
    ``POINTS2D[]`` as (X, Y, POINT3D_ID) triples (possibly empty)."""
    path = Path(path)
    images: dict[int, ColmapImage] = {}

    def add(image: ColmapImage, where: str) -> None:
        if image.id in images:
            raise DatasetFormatError(f"{path}: {where}image id {image.id} appears twice, expected unique ids")
        images[image.id] = image

    if _suffix(path) == ".bin":
        f = _Bytes(path)
        (count,) = f.take("Q", "the number of images")
        for k in range(count):
            values = f.take("idddddddi", f"image {k} of {count}")
            image_id, camera_id = values[0], values[8]
            name = f.cstring(f"the name of image {image_id}")
            (n_points,) = f.take("Q", f"the number of keypoints of image {image_id} ('{name}')")
            raw = f.array(np.dtype([("x", "<f8"), ("y", "<f8"), ("id", "<i8")]), n_points,
                          f"the {n_points} keypoints of image {image_id} ('{name}')")
            xys = np.stack([raw["x"], raw["y"]], axis=-1).astype(np.float64)
            add(ColmapImage(image_id, np.array(values[1:5]), np.array(values[5:8]), camera_id, name, xys,
                            raw["id"].astype(np.int64)), "")
        f.finish()
        return images
    lines = _read_lines(path)
    k = 0
    while k < len(lines):
        lineno, line = lines[k]
        k += 1
        if not _is_data(line):
            continue
        tokens = line.split()
        expected = "'IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME'"
        if len(tokens) < 10:
            raise DatasetFormatError(f"{path}: line {lineno}: expected {expected}, got {line.strip()[:80]!r}")
        (image_id,) = _numbers(tokens[:1], int, path, lineno, f"{expected} with an integer IMAGE_ID")
        pose = np.array(_numbers(tokens[1:8], float, path, lineno, f"{expected} with 7 numbers QW..TZ"))
        (camera_id,) = _numbers(tokens[8:9], int, path, lineno, f"{expected} with an integer CAMERA_ID")
        name = " ".join(tokens[9:])
        # the second line of an image: its keypoints, possibly empty (a blank line), never a comment
        points = lines[k][1].split() if k < len(lines) else []
        points_lineno = lines[k][0] if k < len(lines) else lineno + 1
        k += 1
        if len(points) % 3:
            raise DatasetFormatError(f"{path}: line {points_lineno}: expected the keypoints of image {image_id} "
                                     f"as (X Y POINT3D_ID) triples, got {len(points)} numbers")
        xy = _numbers(points[0::3] + points[1::3], float, path, points_lineno, "keypoint coordinates X Y")
        ids = _numbers(points[2::3], int, path, points_lineno, "integer POINT3D_IDs")
        m = len(ids)
        xys = np.array(xy, dtype=np.float64).reshape(2, m).T.copy()
        add(ColmapImage(image_id, pose[:4], pose[4:], camera_id, name, xys, np.array(ids, dtype=np.int64)),
            f"line {lineno}: ")
    return images


def write_images(path: str | Path, images: dict[int, ColmapImage] | list[ColmapImage]) -> Path:
    """Write ``images.bin`` or ``images.txt`` (by suffix), the layout :func:`read_images` reads."""
    path = Path(path)
    items = list(images.values()) if isinstance(images, dict) else list(images)
    if _suffix(path) == ".bin":
        chunks = [struct.pack("<Q", len(items))]
        for im in items:
            chunks.append(struct.pack("<idddddddi", im.id, *map(float, im.qvec), *map(float, im.tvec), im.camera_id))
            chunks.append(im.name.encode("utf-8") + b"\x00")
            chunks.append(struct.pack("<Q", len(im.point3d_ids)))
            raw = np.zeros(len(im.point3d_ids), dtype=[("x", "<f8"), ("y", "<f8"), ("id", "<i8")])
            if len(raw):
                raw["x"], raw["y"], raw["id"] = im.xys[:, 0], im.xys[:, 1], im.point3d_ids
            chunks.append(raw.tobytes())
        path.write_bytes(b"".join(chunks))
        return path
    mean = sum(len(im.point3d_ids) for im in items) / max(len(items), 1)
    lines = ["# Image list with two lines of data per image:",
             "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME",
             "#   POINTS2D[] as (X, Y, POINT3D_ID)",
             f"# Number of images: {len(items)}, mean observations per image: {mean}"]
    for im in items:
        lines.append(" ".join([str(im.id), *(repr(float(v)) for v in im.qvec), *(repr(float(v)) for v in im.tvec),
                               str(im.camera_id), im.name]))
        lines.append(" ".join(f"{float(x)!r} {float(y)!r} {int(i)}" for (x, y), i in zip(im.xys, im.point3d_ids)))
    path.write_text("\n".join(lines) + "\n")
    return path


# ============================================================================================ points
def read_points3d(path: str | Path) -> ColmapPoints:
    """``points3D.bin`` or ``points3D.txt`` (by suffix) -> :class:`ColmapPoints`.

    Binary layout: uint64 count; per point uint64 id, 3 float64 xyz, 3 uint8 rgb, float64 error, uint64
    track length, then per track element int32 image id and int32 keypoint index. Text:
    ``POINT3D_ID X Y Z R G B ERROR TRACK[]`` (TRACK as IMAGE_ID POINT2D_IDX pairs) per line."""
    path = Path(path)
    ids, xyz, rgb, error, tracks = [], [], [], [], []
    if _suffix(path) == ".bin":
        f = _Bytes(path)
        (count,) = f.take("Q", "the number of 3-D points")
        for k in range(count):
            values = f.take("QdddBBBd", f"3-D point {k} of {count}")
            (length,) = f.take("Q", f"the track length of 3-D point {values[0]}")
            track = f.array("<i4", 2 * length, f"the {length}-element track of 3-D point {values[0]}")
            ids.append(values[0])
            xyz.append(values[1:4])
            rgb.append(values[4:7])
            error.append(values[7])
            tracks.append(track.reshape(length, 2).astype(np.int64))
        f.finish()
    else:
        for lineno, line in _read_lines(path):
            if not _is_data(line):
                continue
            tokens = line.split()
            expected = "'POINT3D_ID X Y Z R G B ERROR TRACK[]'"
            if len(tokens) < 8 or (len(tokens) - 8) % 2:
                raise DatasetFormatError(f"{path}: line {lineno}: expected {expected} with TRACK as (IMAGE_ID "
                                         f"POINT2D_IDX) pairs, got {len(tokens)} values")
            (point_id,) = _numbers(tokens[:1], int, path, lineno, f"{expected} with an integer POINT3D_ID")
            values = _numbers(tokens[1:4] + tokens[7:8], float, path, lineno, f"{expected} with numbers X Y Z ERROR")
            colour = _numbers(tokens[4:7], int, path, lineno, f"{expected} with integer R G B")
            track = _numbers(tokens[8:], int, path, lineno, "integer TRACK pairs")
            ids.append(point_id)
            xyz.append(values[:3])
            rgb.append(colour)
            error.append(values[3])
            tracks.append(np.array(track, dtype=np.int64).reshape(-1, 2))
    if not ids:
        return ColmapPoints.empty()
    return ColmapPoints(np.array(ids, dtype=np.int64), np.array(xyz, dtype=np.float64),
                        np.clip(np.array(rgb), 0, 255).astype(np.uint8), np.array(error, dtype=np.float64), tracks)


def write_points3d(path: str | Path, points: ColmapPoints) -> Path:
    """Write ``points3D.bin`` or ``points3D.txt`` (by suffix), the layout :func:`read_points3d` reads."""
    path = Path(path)
    n = len(points)
    if _suffix(path) == ".bin":
        chunks = [struct.pack("<Q", n)]
        for k in range(n):
            track = np.asarray(points.tracks[k], dtype="<i4").reshape(-1, 2)
            chunks.append(struct.pack("<QdddBBBd", int(points.ids[k]), *map(float, points.xyz[k]),
                                      *map(int, points.rgb[k]), float(points.error[k])))
            chunks.append(struct.pack("<Q", len(track)))
            chunks.append(track.tobytes())
        path.write_bytes(b"".join(chunks))
        return path
    mean = sum(len(t) for t in points.tracks) / max(n, 1)
    lines = ["# 3D point list with one line of data per point:",
             "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)",
             f"# Number of points: {n}, mean track length: {mean}"]
    for k in range(n):
        track = " ".join(f"{int(i)} {int(j)}" for i, j in np.asarray(points.tracks[k]).reshape(-1, 2))
        lines.append(" ".join([str(int(points.ids[k])), *(repr(float(v)) for v in points.xyz[k]),
                               *(str(int(c)) for c in points.rgb[k]), repr(float(points.error[k])), track]).rstrip())
    path.write_text("\n".join(lines) + "\n")
    return path


# ============================================================================================ reader
def find_model(root: str | Path, sparse_dir: str | None = None) -> tuple[Path, Path, Path | None]:
    """The (cameras, images, points3D or None) files of the COLMAP model of a capture: in ``root/sparse_dir``
    when given, else the first of ``root/sparse/0`` and ``root/sparse`` that holds one; ``.bin`` preferred
    over ``.txt`` (as COLMAP does); points3D of the same format preferred, else the other, else None."""
    root = Path(root)
    candidates = [root / sparse_dir] if sparse_dir is not None else [root / "sparse" / "0", root / "sparse"]
    for folder in candidates:
        for suffix in (".bin", ".txt"):
            cameras, images = folder / f"cameras{suffix}", folder / f"images{suffix}"
            if cameras.is_file() and images.is_file():
                other = ".txt" if suffix == ".bin" else ".bin"
                points = next((p for p in (folder / f"points3D{suffix}", folder / f"points3D{other}") if p.is_file()),
                              None)
                return cameras, images, points
    where = candidates[0]
    also = f" (nor in {candidates[1]})" if len(candidates) > 1 else ""
    raise DatasetFormatError(f"{where}: no COLMAP model: {_EXPECTED_MODEL} in {where}{also}")


def scene_type_of(poses: Tensor) -> str:
    """``360`` when the cameras surround the scene, else ``forward``: the rule every reader shares
    (:func:`nerf_lab.data.captures.classify_scene`). (n, 4, 4) camera-to-world, OpenGL convention."""
    return classify_scene(poses)


def _average_pose(poses: Tensor) -> Tensor:
    """LLFF's average camera-to-world (4, 4): mean centre, mean back (+z) axis, mean up (+y) axis."""
    centre = poses[:, :3, 3].mean(0)
    back = poses[:, :3, 2].sum(0)
    back = back / back.norm()
    up = poses[:, :3, 1].sum(0)
    right = torch.linalg.cross(up, back)
    right = right / right.norm()
    up = torch.linalg.cross(back, right)
    m = torch.eye(4, dtype=torch.float64)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, up, back, centre
    return m


def _point_depths(points: np.ndarray, w2c: np.ndarray, intrinsics: np.ndarray, sizes: list[tuple[int, int]],
                  max_points: int = 20000) -> np.ndarray:
    """z-depths (along each camera's optical axis, in the files' units) of the 3-D points that are in front
    of a camera and whose pinhole projection falls inside its image, over all cameras (at most
    ``max_points`` points, an even subsample)."""
    if len(points) > max_points:
        points = points[np.linspace(0, len(points) - 1, max_points).astype(np.int64)]
    depths = []
    for k in range(len(w2c)):
        cam = points @ w2c[k, :3, :3].T + w2c[k, :3, 3]
        z = cam[:, 2]
        front = z > 1e-9
        fx, fy, cx, cy = intrinsics[k]
        height, width = sizes[k]
        u = fx * cam[front, 0] / z[front] + cx
        v = fy * cam[front, 1] / z[front] + cy
        inside = (u >= 0) & (u <= width) & (v >= 0) & (v <= height)
        depths.append(z[front][inside])
    return np.concatenate(depths) if depths else np.zeros(0)


#: near = NEAR_MARGIN × the 1st percentile of the points' depths, far = FAR_MARGIN × the 99th.
NEAR_MARGIN, FAR_MARGIN = 0.9, 1.1


def read_colmap(root: str | Path, llffhold: int = 8, images_dir: str = "images", sparse_dir: str | None = None,
                scene_type: str | None = "auto") -> Capture:
    """Read a COLMAP capture: ``root/images_dir/<name>`` images and a sparse model in ``root/sparse/0/`` or
    ``root/sparse/`` (or ``root/sparse_dir``), ``.bin`` preferred over ``.txt``.

    * Views: the model's images sorted by name; poses converted to OpenGL camera-to-world (module doc).
      Cameras may differ (several camera ids) as long as every image has one size. When the image files are a
      uniformly downscaled copy (``images_dir="images_4"``), the intrinsics are scaled to the files' size (the
      image headers are read for their size).
    * ``scene_type`` (``auto`` or None: decided by :func:`scene_type_of`, the rule every reader shares; or
      ``forward`` / ``360`` to force it):
      ``360`` is normalised by :func:`~nerf_lab.data.captures.normalise_orbit` (+z up, the centre the point
      nearest every optical axis, the cameras at mean distance 1 from it); ``forward`` like LLFF: recentred
      on the average pose (it becomes the identity: looking down −z, +y up) and scaled so that the 5th
      percentile of the points' depths is 1.
    * near / far: the z-depths of the 3-D points in every camera that sees them (in front, projecting inside
      the image), scaled into nerf_lab's world: near = 0.9 × their 1st percentile, far = 1.1 × their 99th.
      Without points3D (or none seen by any camera), a range from the camera distances: for ``360``, with the
      cameras at distances d from the orbit centre, near = 0.05 × min d, far = 2 × max d; for ``forward``,
      scaled so that the camera centres' RMS distance from their mean is 0.1 (the scene assumed at least ten
      such spreads away), near = 1, far = 100.
    * split: :func:`~nerf_lab.data.captures.holdout_split` (every ``llffhold``-th view held out).

    Raises:
        DatasetFormatError: one line naming the file and what was expected: no root or no model, an unknown or
        unsupported camera model, an image missing from ``images_dir``, an image whose camera id is not in
        cameras, a non-finite or zero qvec / non-finite tvec, no images, images of different sizes, a
        truncated or malformed file.
    """
    root = Path(root)
    images_dir, sparse_dir = dir_name("data.reader.images_dir", images_dir), dir_name("data.reader.sparse_dir", sparse_dir)
    llffhold = whole_number("data.llffhold", llffhold, 0)
    scene_type = None if scene_type is None else str(scene_type)  # data.scene_type=360 arrives as an integer
    if not root.is_dir():
        what = "is a file, not" if root.exists() else "not found, expected"
        raise DatasetFormatError(f"{root}: {what} a COLMAP capture dir (holding {images_dir}/ and sparse/0/ with "
                                 f"cameras.bin/images.bin or .txt)")
    if scene_type not in (None, "auto", "360", "forward"):
        raise UserInputError(f"data.scene_type must be auto, forward or 360 for a COLMAP capture, got {scene_type!r}")
    scene_type = None if scene_type == "auto" else scene_type
    cameras_path, images_path, points_path = find_model(root, sparse_dir)
    cameras = read_cameras(cameras_path)
    images = read_images(images_path)
    if not images:
        raise DatasetFormatError(f"{images_path}: lists no images, expected at least one registered image")
    points = read_points3d(points_path) if points_path is not None else ColmapPoints.empty()
    if len(points):
        check_finite(points.xyz, f"{points_path}", "the 3-D points' xyz")
    views = _registered_views(root / images_dir, sorted(images.values(), key=lambda im: im.name), cameras,
                              cameras_path, images_path)
    c2w_cv = np.linalg.inv(views.w2c)
    c2w_cv[:, 3] = (0.0, 0.0, 0.0, 1.0)
    file_poses = torch.from_numpy(c2w_cv @ np.diag([1.0, -1.0, -1.0, 1.0]))  # OpenCV -> OpenGL axes
    kind = scene_type or scene_type_of(file_poses)
    depths = _point_depths(points.xyz, views.w2c, views.intrinsics, views.sizes) if len(points) else np.zeros(0)
    world_from_file, near, far = _normalisation(kind, file_poses, depths)
    return Capture(
        poses=apply_to_poses(world_from_file, file_poses),
        intrinsics=torch.from_numpy(views.intrinsics),
        height=views.sizes[0][0],
        width=views.sizes[0][1],
        image_paths=views.paths,
        splits=holdout_split(len(views.paths), llffhold),
        near=float(near),
        far=float(far),
        scene_type=kind,
        world_from_file=world_from_file,
        distortion=torch.from_numpy(views.distortion) if np.any(views.distortion) else None,
        source=images_path,
    )


@dataclass
class _Views:
    """The registered images in name order: world-to-camera (n, 4, 4) OpenCV, intrinsics (n, 4) at the files'
    size, distortion (n, 5) OpenCV (k1, k2, p1, p2, k3), the image files, their (height, width)."""
    w2c: np.ndarray
    intrinsics: np.ndarray
    distortion: np.ndarray
    paths: list[Path]
    sizes: list[tuple[int, int]]


def _registered_views(image_dir: Path, ordered: list, cameras: dict, cameras_path: Path, images_path: Path) -> _Views:
    """Each image's pose and camera, checked: its camera id known, a finite non-zero qvec and finite tvec, its
    file present, of its camera's size or a uniformly scaled copy (the intrinsics then scaled), every image of
    one size."""
    camera_cache: dict[int, tuple[np.ndarray, np.ndarray | None]] = {}
    n = len(ordered)
    views = _Views(np.zeros((n, 4, 4)), np.zeros((n, 4)), np.zeros((n, 5)), [], [])
    for k, im in enumerate(ordered):
        where = f"{images_path}: image {im.id} ('{im.name}')"
        if im.camera_id not in cameras:
            known = sorted(cameras)
            more = " ..." if len(known) > 10 else ""
            raise DatasetFormatError(f"{where} refers to camera {im.camera_id}, which is not in {cameras_path} "
                                     f"(expected one of its camera ids {known[:10]}{more})")
        check_finite(im.qvec, where, "qvec")
        check_finite(im.tvec, where, "tvec")
        if np.linalg.norm(im.qvec) < 1e-12:
            raise DatasetFormatError(f"{where}: qvec is {im.qvec.tolist()}, expected a non-zero quaternion "
                                     f"(QW QX QY QZ)")
        camera = cameras[im.camera_id]
        if im.camera_id not in camera_cache:
            camera_cache[im.camera_id] = camera_intrinsics(camera, cameras_path)
        cam_k, cam_d = camera_cache[im.camera_id]
        image_path = image_dir / im.name
        if not image_path.is_file():
            raise DatasetFormatError(f"{where} is missing from {image_dir}: no file {image_path} (expected "
                                     f"every image {images_path.name} lists there)")
        width, height = _image_size(image_path, where)
        if (width, height) != (camera.width, camera.height):
            sx, sy = width / camera.width, height / camera.height
            if abs(round(camera.width * sy) - width) > 1 or abs(round(camera.height * sx) - height) > 1:
                raise DatasetFormatError(f"{where}: image file {image_path} is {width}x{height} pixels, but its "
                                         f"camera {camera.id} in {cameras_path} is {camera.width}x{camera.height}: "
                                         f"expected that size or a uniformly scaled copy")
            cam_k = scale_intrinsics(torch.from_numpy(cam_k), sx, sy).numpy()
        if views.sizes and (height, width) != views.sizes[0]:
            (h0, w0) = views.sizes[0]
            raise DatasetFormatError(f"{images_path}: image '{im.name}' is {width}x{height} pixels but "
                                     f"'{ordered[0].name}' is {w0}x{h0}: expected all images of one size")
        views.w2c[k] = np.eye(4)
        views.w2c[k, :3, :3], views.w2c[k, :3, 3] = qvec_to_rotmat(im.qvec), im.tvec
        views.intrinsics[k] = cam_k
        if cam_d is not None:
            views.distortion[k] = cam_d
        views.paths.append(image_path)
        views.sizes.append((height, width))
    return views


def _normalisation(kind: str, file_poses: Tensor, depths: np.ndarray) -> tuple[Tensor, float, float]:
    """(world_from_file, near, far) for a capture of ``kind`` with OpenGL camera-to-world ``file_poses`` and
    its points' z-depths ``depths`` (file units; none: ranges from the cameras), as :func:`read_colmap` says."""
    if kind == "360":
        world_from_file = normalise_orbit(file_poses)
        scale = similarity_scale(world_from_file)
        if len(depths):
            return world_from_file, NEAR_MARGIN * np.percentile(depths, 1) * scale, \
                FAR_MARGIN * np.percentile(depths, 99) * scale
        distances = apply_to_poses(world_from_file, file_poses)[:, :3, 3].norm(dim=-1)
        return world_from_file, 0.05 * float(distances.min()), 2.0 * float(distances.max())
    average = _average_pose(file_poses)
    if len(depths):
        scale = 1.0 / max(float(np.percentile(depths, 5)), 1e-12)
    else:
        centres = file_poses[:, :3, 3]
        spread = float((centres - centres.mean(0)).norm(dim=-1).pow(2).mean().sqrt())
        scale = 0.1 / spread if spread > 1e-12 else 1.0
    rotation = average[:3, :3].T
    world_from_file = similarity(scale, rotation, -scale * (rotation @ average[:3, 3]))
    if len(depths):
        return world_from_file, NEAR_MARGIN * np.percentile(depths, 1) * scale, \
            FAR_MARGIN * np.percentile(depths, 99) * scale
    return world_from_file, 1.0, 100.0

def _image_size(path: Path, where: str) -> tuple[int, int]:
    """(width, height) of an image file, from its header."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            return im.size
    except (UnidentifiedImageError, OSError) as err:
        raise DatasetFormatError(f"{where}: image {path} is not an image file Pillow can read "
                                 f"({str(err).splitlines()[0] if str(err) else type(err).__name__})") from None


# ============================================================================================ writer
_PINHOLES = ("SIMPLE_PINHOLE", "PINHOLE")
_WRITABLE = ("SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV")


def _camera_params(model: str, fx: float, fy: float, cx: float, cy: float, k: np.ndarray) -> list[float]:
    """The COLMAP parameters of a camera of ``model`` with these intrinsics and OpenCV coefficients ``k``
    (5,), or a ValueError when the model cannot hold them."""
    k1, k2, p1, p2, k3 = k.tolist()
    if k3 != 0:
        raise ValueError(f"distortion k3 = {k3}: the COLMAP models written here ({', '.join(_WRITABLE)}) have no k3")
    if model in ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL") and fx != fy:
        raise ValueError(f"model {model} has one focal length, got fx = {fx}, fy = {fy}")
    needs = {"SIMPLE_PINHOLE": [k1, k2, p1, p2], "PINHOLE": [k1, k2, p1, p2], "SIMPLE_RADIAL": [k2, p1, p2],
             "RADIAL": [p1, p2], "OPENCV": []}[model]
    if any(needs):
        raise ValueError(f"model {model} cannot hold distortion (k1, k2, p1, p2) = {[k1, k2, p1, p2]}: use OPENCV")
    return {
        "SIMPLE_PINHOLE": [fx, cx, cy],
        "PINHOLE": [fx, fy, cx, cy],
        "SIMPLE_RADIAL": [fx, cx, cy, k1],
        "RADIAL": [fx, cx, cy, k1, k2],
        "OPENCV": [fx, fy, cx, cy, k1, k2, p1, p2],
    }[model]


def write_colmap(blender_dir: str | Path, out_dir: str | Path, binary: bool = True, model: str = "PINHOLE",
                 distortion=None, *, n_points: int = 300, seed: int = 0) -> Path:
    """Convert a Blender-format scene (``transforms_{train,test}.json`` + RGBA PNGs, as nerf_lab's simulator
    writes) into a COLMAP capture ``out_dir/images/*.png`` + ``out_dir/sparse/0/{cameras,images,points3D}``
    (``.bin`` when ``binary``, else ``.txt``); returns ``out_dir``.

    * Views: train then test (val skipped), named ``{k:04d}_{split}_{stem}.png`` so that sorted order is the
      written order; RGB blended on white. One camera (id 1) for all views: the Blender camera's focal length
      from ``camera_angle_x``, principal point at the image centre (W/2, H/2), with ``model`` (SIMPLE_PINHOLE,
      PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV).
    * ``distortion``: OpenCV (k1, k2, p1, p2) (or 5 values with k3 = 0). The images written are then the
      distorted versions of the pinhole renders (:func:`~nerf_lab.data.distortion.distort_images`: each
      distorted pixel samples the pinhole image at its undistorted location), so that undistorting them gives
      back the pinhole images (to the two bilinear resamplings, and up to pixels whose source is outside the
      pinhole image). A pinhole ``model`` is promoted to OPENCV; a model that cannot hold the coefficients
      (SIMPLE_RADIAL with k2 or p, RADIAL with p) is a ValueError.
    * points3D: ``n_points`` points (seeded by ``seed``) back-projected from the views' exact depth maps
      (``<stem>_depth.npy`` next to the PNG: the simulator's distance along the unit pixel-centre ray, 0 where
      nothing is hit), spread evenly over the views, coloured by their pixel, each with a one-element track
      (the view it was taken from, a keypoint at its pixel in the written image); none when no depth map
      exists.
    * World: the Blender scene's own, so ``read_colmap``'s ``world_from_file`` maps Blender's world to the
      normalised one.
    """
    from PIL import Image

    from nerf_lab.data.distortion import distort_images

    blender_dir, out = Path(blender_dir), Path(out_dir)
    model, k = _writable_model(model, distortion)
    frames = blender_frames(blender_dir)
    n_views = len(frames)
    (out / "images").mkdir(parents=True, exist_ok=True)
    sparse = out / "sparse" / "0"
    sparse.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    digits = max(4, len(str(n_views)))
    images, observations = [], []  # observations: (image id, keypoint uv, xyz, rgb)
    size = focal = None
    per_view = -(-n_points // n_views) if n_points > 0 else 0
    for index, view in enumerate(blender_views(blender_dir, frames)):
        split, frame, source, rgba = view.split, view.frame, view.image_path, view.rgba
        if size is None:
            size = rgba.shape[:2]
            focal = focal_from_fov(view.camera_angle_x, size[1])
        intr = np.array([focal, focal, 0.5 * size[1], 0.5 * size[0]])
        pinhole_rgb = rgb = _on_white(rgba)
        if np.any(k):
            rgb = distort_images(torch.from_numpy(rgb)[None], torch.from_numpy(intr), torch.from_numpy(k))[0][0].numpy()
        name = f"{index:0{digits}d}_{split}_{source.stem}.png"
        pixels = np.clip(np.rint(rgb * 255.0), 0, 255).astype(np.uint8)
        Image.fromarray(pixels, mode="RGB").save(out / "images" / name, format="PNG")
        c2w_gl = np.array(frame["transform_matrix"], dtype=np.float64)
        c2w_cv = c2w_gl @ np.diag([1.0, -1.0, -1.0, 1.0])
        rotation = c2w_cv[:3, :3].T
        images.append(ColmapImage(index + 1, rotmat_to_qvec(rotation), -rotation @ c2w_cv[:3, 3], 1, name))
        depth_path = source.with_name(source.stem + "_depth.npy")
        if per_view and depth_path.is_file():
            observations.extend(_depth_observations(np.load(depth_path).astype(np.float64), pinhole_rgb, c2w_gl,
                                                    intr, k, index + 1, per_view, rng))
    if len(observations) > n_points:
        keep = np.sort(rng.choice(len(observations), size=n_points, replace=False))
        observations = [observations[i] for i in keep]
    points = _attach_points(images, observations)
    height, img_w = size
    params = _camera_params(model, focal, focal, 0.5 * img_w, 0.5 * height, k)
    suffix, other = (".bin", ".txt") if binary else (".txt", ".bin")
    for stale in ("cameras", "images", "points3D"):  # a model of the other format would be read instead
        (sparse / f"{stale}{other}").unlink(missing_ok=True)
    write_cameras(sparse / f"cameras{suffix}", [ColmapCamera(1, model, img_w, height, np.array(params))])
    write_images(sparse / f"images{suffix}", images)
    write_points3d(sparse / f"points3D{suffix}", points)
    return out


def _writable_model(model: str, distortion) -> tuple[str, np.ndarray]:
    """:func:`write_colmap`'s camera model and its OpenCV coefficients (k1, k2, p1, p2, k3): a pinhole model
    with distortion promoted to OPENCV; a model that cannot hold them is a ValueError, raised before anything
    is written."""
    if model not in _WRITABLE:
        raise ValueError(f"model must be one of {', '.join(_WRITABLE)}, got {model!r}")
    k = np.zeros(5)
    if distortion is not None:
        values = np.asarray(distortion, dtype=np.float64).reshape(-1)
        if values.shape[0] not in (4, 5):
            raise ValueError(f"distortion must be (k1, k2, p1, p2) or (k1, k2, p1, p2, k3), got {values.tolist()}")
        k[: len(values)] = values
        if model in _PINHOLES and np.any(k):
            model = "OPENCV"
    _camera_params(model, 1.0, 1.0, 0.0, 0.0, k)  # the model can hold the coefficients
    return model, k


def _depth_observations(depth: np.ndarray, pinhole_rgb: np.ndarray, c2w_gl: np.ndarray, intr: np.ndarray,
                        k: np.ndarray, image_id: int, count: int, rng) -> list[tuple]:
    """Up to ``count`` of a view's surface points, drawn by ``rng`` from its exact depth map (H, W) (distance
    along the unit pixel-centre ray, 0: no hit): (image id, keypoint uv in the written, distorted image,
    world xyz, uint8 colour of the pinhole render)."""
    from nerf_lab.data.distortion import distort

    rows, cols = np.nonzero(depth > 0)
    if not len(rows):
        return []
    pick = rng.choice(len(rows), size=min(count, len(rows)), replace=False)
    rows, cols = rows[pick], cols[pick]
    height, width = depth.shape
    dirs = camera_directions(height, width, torch.from_numpy(intr), dtype=torch.float64)[rows, cols]
    dirs = dirs / dirs.norm(dim=-1, keepdim=True)
    world = (dirs.numpy() @ c2w_gl[:3, :3].T) * depth[rows, cols, None] + c2w_gl[:3, 3]
    xy = np.stack([(cols + 0.5 - intr[2]) / intr[0], (rows + 0.5 - intr[3]) / intr[1]], axis=-1)
    xy_d = distort(xy, k).numpy() if np.any(k) else xy
    uv = xy_d * intr[:2] + intr[2:]
    colours = np.clip(np.rint(pinhole_rgb[rows, cols] * 255.0), 0, 255).astype(np.uint8)
    return [(image_id, uv[i], world[i], colours[i]) for i in range(len(rows))]


def _attach_points(images: list, observations: list[tuple]) -> ColmapPoints:
    """The points3D of ``observations`` (ids from 1, each with a one-element track), and each image's
    keypoints (``xys``, ``point3d_ids``) set to the points it observed."""
    by_id = {im.id: im for im in images}
    keypoints: dict[int, list] = {im.id: [] for im in images}
    tracks = []
    for point_index, (image_id, uv, _, _) in enumerate(observations):
        tracks.append(np.array([[image_id, len(keypoints[image_id])]], dtype=np.int64))
        keypoints[image_id].append((uv, point_index + 1))
    for image_id, entries in keypoints.items():
        if entries:
            by_id[image_id].xys = np.array([uv for uv, _ in entries], dtype=np.float64)
            by_id[image_id].point3d_ids = np.array([pid for _, pid in entries], dtype=np.int64)
    if not observations:
        return ColmapPoints.empty()
    return ColmapPoints(np.arange(1, len(observations) + 1, dtype=np.int64), np.array([o[2] for o in observations]),
                        np.array([o[3] for o in observations]), np.zeros(len(observations)), tracks)

def _on_white(rgba: np.ndarray) -> np.ndarray:
    """(H, W, 3) RGB of an RGBA image (H, W, 4) blended on white."""
    return rgba[..., :3] * rgba[..., 3:] + (1.0 - rgba[..., 3:])
