"""Every bad data input is one :class:`DatasetFormatError` line naming the file (and frame / key) and what was
expected; every PNG flavour a scene may hold (gray, gray+alpha, palette, 16-bit, RGB) loads to the right pixels."""

from __future__ import annotations

import json
import math
import os
import re
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
import torch
from blender_layout import CAMERA_ANGLE_X, write_sphere_scene
from conftest import ROOT, reader_error
from PIL import Image

from nerf_lab.engine.cameras import orbit_poses
from nerf_lab.data.blender import DatasetFormatError, load_split, read_transforms

#: /proc/self/mem opens as a regular file, but reading it at offset 0 fails (EIO) even as root: a file that
#: exists and cannot be read, where chmod would not stop root.
UNREADABLE = Path("/proc/self/mem")
needs_unreadable = pytest.mark.skipif(not UNREADABLE.is_file(), reason="needs Linux's /proc/self/mem")


@pytest.fixture
def scene(tmp_path) -> Path:
    """A valid 8x8 scene: train 2 views, val 1, test 1."""
    return write_sphere_scene(tmp_path / "scene", size=8, views={"train": 2, "val": 1, "test": 1})


def _meta(root: Path, split: str = "train") -> dict:
    return json.loads((root / f"transforms_{split}.json").read_text())


def _write(root: Path, meta, split: str = "train") -> Path:
    path = root / f"transforms_{split}.json"
    if isinstance(meta, bytes):
        path.write_bytes(meta)
    else:
        path.write_text(meta if isinstance(meta, str) else json.dumps(meta))
    return path


def _fails(root: Path, pattern: str, capsys, *options: str) -> str:
    """``python -m nerf_lab.tools.check_data blender ROOT [options]`` (train, val then test split) exits with status 2
    and one line ``error: <message>``, the message matching ``pattern`` (a regex); returns the message."""
    message = reader_error("blender", root, *options, capsys=capsys)
    assert re.search(pattern, message), message
    return message


# -- 1. the data dir ------------------------------------------------------------------------------------------

def test_missing_data_dir_names_it_and_the_file_expected(tmp_path, capsys):
    _fails(tmp_path / "nowhere", re.escape(f"{tmp_path / 'nowhere'}: data dir not found (expected a "
                                           "Blender-format scene dir holding transforms_train.json)"), capsys)


def test_data_root_pointing_at_a_file(scene, capsys):
    _fails(scene / "transforms_train.json", r"transforms_train.json: is a file, not a data dir \(expected a "
                                            r"Blender-format scene dir holding transforms_train.json\)", capsys)


# -- 2. the transforms json -------------------------------------------------------------------------------------

def _set(key, value):
    def change(meta):
        meta[key] = value
        return meta
    return change


def _drop(key):
    def change(meta):
        del meta[key]
        return meta
    return change


TRANSFORMS_CASES = {
    "not_json": (lambda m: '{"camera_angle_x": 0.69, "frames": [', r"transforms_train.json: not valid JSON \(Expecting"),
    "not_utf8": (lambda m: b"\xff\xfe\x00\xd8garbage\x89", r"transforms_train.json: not valid JSON"),
    "latin1_text": (lambda m: b'{"camera_angle_x": 0.69, "frames": "caf\xe9"}',
                    r"transforms_train.json: not valid JSON \(the file is not UTF-8 text\)$"),
    "top_level_list": (lambda m: [m], r"transforms_train.json: expected a JSON object with 'camera_angle_x' and "
                                      r"'frames' at the top level, got a list of 1"),
    "top_level_number": (lambda m: "3", r"expected a JSON object .* got the number 3"),
    "no_camera_angle_x": (_drop("camera_angle_x"), r"transforms_train.json: missing field 'camera_angle_x' "
                                                   r"\(the horizontal field of view in radians\)"),
    "angle_string": (_set("camera_angle_x", "0.69"), r"field 'camera_angle_x' must be a number \(the horizontal "
                                                     r"field of view in radians\), got the string '0.69'"),
    "angle_null": (_set("camera_angle_x", None), r"field 'camera_angle_x' must be a number .* got null"),
    "angle_bool": (_set("camera_angle_x", True), r"field 'camera_angle_x' must be a number .* got the boolean true"),
    "angle_nan": (lambda m: json.dumps(m).replace(str(CAMERA_ANGLE_X), "NaN"),
                  r"field 'camera_angle_x' must be an angle in \(0, pi\) radians, got nan"),
    "angle_inf": (lambda m: json.dumps(m).replace(str(CAMERA_ANGLE_X), "Infinity"),
                  r"field 'camera_angle_x' must be an angle in \(0, pi\) radians, got inf"),
    "angle_zero": (_set("camera_angle_x", 0), r"must be an angle in \(0, pi\) radians, got 0$"),
    "angle_pi": (_set("camera_angle_x", math.pi), r"must be an angle in \(0, pi\) radians, got 3.14159"),
    "angle_degrees": (_set("camera_angle_x", 39.6), r"must be an angle in \(0, pi\) radians, got 39.6"),
    "no_frames": (_drop("frames"), r"transforms_train.json: missing field 'frames' \(the list of views"),
    "frames_object": (_set("frames", {"0": {}}), r"field 'frames' must be a list of frame objects, got an object"),
    "frames_string": (_set("frames", "r_0"), r"field 'frames' must be a list of frame objects, got the string 'r_0'"),
    "frames_empty": (_set("frames", []), r"transforms_train.json: field 'frames' is empty: expected at least one "
                                         r"frame with a 'transform_matrix'"),
    "frame_not_object": (lambda m: {**m, "frames": [m["frames"][0], "./train/r_1"]},
                         r"transforms_train.json: frames\[1\] must be an object with a 'transform_matrix', "
                         r"got the string './train/r_1'"),
    "bad_width": (_set("w", "800"), r"transforms_train.json: field 'w' must be a positive whole number of pixels, "
                                    r"got the string '800'"),
    "bad_height": (_set("h", 0.5), r"field 'h' must be a positive whole number of pixels, got the number 0.5"),
}


@pytest.mark.parametrize("case", list(TRANSFORMS_CASES))
def test_bad_transforms_json(scene, capsys, case):
    change, pattern = TRANSFORMS_CASES[case]
    _write(scene, change(_meta(scene)))
    message = _fails(scene, pattern, capsys)  # one line, no traceback: the decoder's errors are not chained in
    assert message.startswith(f"{scene / 'transforms_train.json'}: "), message


def test_missing_transforms_json_says_what_a_scene_holds(scene, capsys):
    (scene / "transforms_val.json").unlink()  # the train split before it reads
    _fails(scene, r"transforms_val.json: file not found \(a Blender-format scene dir holds transforms_train.json, "
                  r"transforms_val.json and transforms_test.json\)", capsys)


def test_transforms_json_that_is_a_directory(scene, capsys):
    (scene / "transforms_val.json").unlink()
    (scene / "transforms_val.json").mkdir()
    _fails(scene, r"transforms_val.json: is a directory, expected a transforms JSON file", capsys)


def test_transforms_json_that_is_not_a_regular_file(scene, capsys):
    """A fifo (or device) of that name exists but is neither a dir nor a file."""
    (scene / "transforms_test.json").unlink()
    os.mkfifo(scene / "transforms_test.json")
    assert reader_error("blender", scene, capsys=capsys) == f"{scene / 'transforms_test.json'}: file not found"


@needs_unreadable
def test_transforms_json_that_cannot_be_read(scene, capsys):
    (scene / "transforms_val.json").unlink()
    (scene / "transforms_val.json").symlink_to(UNREADABLE)
    assert reader_error("blender", scene, capsys=capsys) == (
        f"{scene / 'transforms_val.json'}: cannot read the file (Input/output error)")


# -- 3. frames: images and poses --------------------------------------------------------------------------------

def _set_matrix(value):
    def change(meta):
        meta["frames"][1]["transform_matrix"] = value
        return meta
    return change


def _edit_matrix(edit):
    def change(meta):
        m = np.array(meta["frames"][1]["transform_matrix"])
        meta["frames"][1]["transform_matrix"] = edit(m).tolist()
        return meta
    return change


def _edit_frame(edit):
    """Edit frames[1] in place."""
    def change(meta):
        edit(meta["frames"][1])
        return meta
    return change


def _edit_rows(edit):
    """Edit frames[1].transform_matrix as nested lists, in place."""
    return _edit_frame(lambda frame: edit(frame["transform_matrix"]))


def _rotate(m, degrees=7.0):
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    out = m.copy()
    out[:3, :3] = m[:3, :3] @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    return out


POSE = r"transforms_train.json: frames\[1\]\.transform_matrix"
POSE_CASES = {
    "no_matrix": (lambda m: {**m, "frames": [m["frames"][0], {"file_path": "./train/r_1"}]},
                  r"transforms_train.json: frames\[1\] has no field 'transform_matrix' \(its 4x4 camera-to-world pose\)"),
    "3x4": (_edit_matrix(lambda m: m[:3]), POSE + r" must be a 4x4 camera-to-world matrix \(4 rows of 4 numbers\), "
                                                  r"got 3 rows"),
    "ragged": (_edit_rows(lambda rows: rows.__setitem__(2, rows[2][:3])), POSE + r" must be a 4x4 .* got row 2 with 3 entries"),
    "flat": (_edit_matrix(lambda m: m.reshape(-1)), POSE + r" must be a 4x4 .* got 16 rows"),
    "string": (_set_matrix("identity"), POSE + r" must be a 4x4 .* got the string 'identity'"),
    "string_entry": (_edit_rows(lambda rows: rows[1].__setitem__(2, "0.5")),
                     POSE + r"\[1\]\[2\] must be a number, got the string '0.5'"),
    "bool_entry": (_edit_rows(lambda rows: rows[0].__setitem__(0, False)),
                   POSE + r"\[0\]\[0\] must be a number, got the boolean false"),
    "null_entry": (_edit_rows(lambda rows: rows[0].__setitem__(3, None)),
                   POSE + r"\[0\]\[3\] must be a number, got null"),
    "nan_entry": (_edit_rows(lambda rows: rows[2].__setitem__(1, math.nan)),  # json.dumps writes NaN
                  POSE + r"\[2\]\[1\] is nan, expected a finite number"),
    "inf_entry": (_edit_rows(lambda rows: rows[3].__setitem__(3, -math.inf)),  # -Infinity
                  POSE + r"\[3\]\[3\] is -inf, expected a finite number"),
    "scaled": (_edit_matrix(lambda m: np.diag([2.0, 2.0, 2.0, 1.0]) @ m),
               POSE + r" is not a rigid transform: its 3x3 rotation block is not orthonormal "
                      r"\(max \|R\^T R - I\| = 3, tolerance 0.01\)"),
    "sheared": (_edit_matrix(lambda m: np.array([[1, 0.1, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]) @ m),
                POSE + r" is not a rigid transform: its 3x3 rotation block is not orthonormal"),
    "last_row": (_edit_matrix(lambda m: np.vstack([m[:3], [0.0, 0.0, 1.0, 1.0]])),
                 POSE + r" is not a rigid transform: its last row must be \[0, 0, 0, 1\], got \[0.0, 0.0, 1.0, 1.0\]"),
    "file_path_number": (_edit_frame(lambda frame: frame.__setitem__("file_path", 7)),
                         r"transforms_train.json: frames\[1\]\.file_path must be a non-empty string \(an image path "
                         r"relative to the json\), got the number 7"),
    "no_file_path": (_edit_frame(lambda frame: frame.pop("file_path")),
                     r"transforms_train.json: frames\[1\] has no field 'file_path'"),
}


@pytest.mark.parametrize("case", list(POSE_CASES))
def test_bad_frame(scene, capsys, case):
    change, pattern = POSE_CASES[case]
    _write(scene, change(_meta(scene)))
    _fails(scene, pattern, capsys)


def test_poses_within_tolerance_still_load(scene):
    """Blender's own matrices are accurate to ~1e-6: noise of 1e-4 is within tolerance, and so is any rotation."""
    meta = _meta(scene)
    rng = np.random.default_rng(0)
    noisy = np.array(meta["frames"][0]["transform_matrix"]) + rng.normal(0, 1e-4, (4, 4))  # last row too
    meta["frames"][0]["transform_matrix"] = noisy.tolist()
    meta["frames"][1]["transform_matrix"] = _rotate(np.array(meta["frames"][1]["transform_matrix"])).tolist()
    _write(scene, meta)
    views = load_split(scene, "train")
    torch.testing.assert_close(views.poses[1], torch.tensor(meta["frames"][1]["transform_matrix"], dtype=torch.float32))


def test_missing_image_names_frame_and_path(scene, capsys):
    (scene / "train" / "r_1.png").unlink()
    _fails(scene, r"transforms_train.json: frames\[1\]: image './train/r_1' not found at " + re.escape(
        str((scene / "train" / "r_1.png").resolve())), capsys)


@pytest.mark.skipif(not Path("/work/shared/data/mic/transforms_val.json").is_file(), reason="real scene not here")
def test_real_blender_scene_still_loads():
    views = load_split("/work/shared/data/mic", "val", resolution=20)
    assert views.images.shape == (5, 20, 20, 3) and bool(torch.isfinite(views.images).all())
    assert float(views.alphas.max()) == 1.0 and float(views.alphas.min()) == 0.0


# -- 4. images of mixed sizes ------------------------------------------------------------------------------------

def test_images_of_mixed_sizes(scene, capsys):
    Image.new("RGBA", (6, 5), (10, 20, 30, 255)).save(scene / "train" / "r_1.png")
    _fails(scene, r"transforms_train.json: frames\[1\]: image " + re.escape(str((scene / "train" / "r_1.png").resolve()))
           + r" is 6x5 pixels, but frames\[0\] \(r_0.png\) is 8x8: all images of a split must be one size", capsys)


# -- 5. images that do not decode ------------------------------------------------------------------------------

def _noise_png(path: Path) -> bytes:
    pixels = np.random.default_rng(1).integers(0, 256, (8, 8, 4), dtype=np.uint8)
    Image.fromarray(pixels, "RGBA").save(path)
    return path.read_bytes()


def _truncate_data(data: bytes) -> bytes:
    return data[: data.index(b"IDAT") + 60]


def _corrupt_data(data: bytes) -> bytes:
    start = data.index(b"IDAT") + 10
    return data[:start] + bytes(b ^ 0x5A for b in data[start:start + 40]) + data[start + 40:]


def _jpeg(path: Path) -> bytes:
    Image.new("RGB", (8, 8), (200, 10, 10)).save(path, format="JPEG")
    return path.read_bytes()


IMAGE_CASES = {
    "truncated_in_data": (lambda p: _truncate_data(_noise_png(p)), r"is truncated or corrupt \(image file is truncated"),
    "truncated_in_header": (lambda p: _noise_png(p)[:30], r"is a truncated or corrupt PNG \(Pillow cannot read its header\)"),
    "corrupt_data": (lambda p: _corrupt_data(_noise_png(p)), r"is truncated or corrupt \("),
    "jpeg_bytes": (_jpeg, r"holds JPEG data, not PNG as its name says: re-save it as PNG"),
    "text": (lambda p: b"version https://git-lfs.github.com/spec/v1\n",
             r"is not an image file Pillow can read, expected PNG data \(the file starts with b'version '\)"),
    "empty": (lambda p: b"", r"is an empty file, expected PNG data"),
}


@pytest.mark.parametrize("case", list(IMAGE_CASES))
def test_undecodable_image_names_its_path(scene, capsys, case):
    """One line (no PIL traceback) naming the frame and the image."""
    make, pattern = IMAGE_CASES[case]
    path = (scene / "train" / "r_1.png").resolve()
    path.write_bytes(make(path))
    _fails(scene, r"transforms_train.json: frames\[1\]: image " + re.escape(str(path)) + " " + pattern, capsys)


@needs_unreadable
def test_image_that_cannot_be_read(scene, capsys):
    path = scene.resolve() / "test" / "r_0.png"
    path.unlink()
    path.symlink_to(UNREADABLE)
    assert reader_error("blender", scene, capsys=capsys) == (
        f"{scene / 'transforms_test.json'}: frames[0]: cannot read image {path} (Input/output error)")


def _tiff_la(path: Path) -> None:
    """An 8x8 gray+alpha TIFF with premultiplied ("associated") alpha, which Pillow opens in mode 'La' (Pillow
    writes only unassociated alpha): header, one IFD, one uncompressed strip."""
    data = bytes((7 * i) % 256 for i in range(8 * 8 * 2))
    tags = [(256, 3, 1, 8), (257, 3, 1, 8), (258, 3, 2, 8 | 8 << 16), (259, 3, 1, 1), (262, 3, 1, 1),
            (273, 4, 1, None), (277, 3, 1, 2), (278, 3, 1, 8), (279, 4, 1, len(data)), (284, 3, 1, 1),
            (338, 3, 1, 1)]  # width, height, bits (8, 8), no compression, black is zero, strip at ..., 2 samples,
    data_at = 8 + 2 + 12 * len(tags) + 4  # ... rows per strip, strip bytes, chunky, extra sample: associated alpha
    ifd = struct.pack("<H", len(tags)) + b"".join(struct.pack("<HHII", tag, kind, count, data_at if value is None
                                                              else value) for tag, kind, count, value in tags)
    path.write_bytes(b"II*\x00" + struct.pack("<I", 8) + ifd + struct.pack("<I", 0) + data)


@pytest.mark.parametrize("mode, write, expected", [
    ("F", lambda p: Image.fromarray(np.full((8, 8), 0.5, np.float32)).save(p),
     "has pixel mode 'F' (32-bit), expected 8- or 16-bit gray, gray+alpha, palette, RGB or RGBA"),
    ("I", lambda p: Image.fromarray(np.full((8, 8), 70000, np.int32)).save(p),
     "has pixel mode 'I' (32-bit), expected 8- or 16-bit gray, gray+alpha, palette, RGB or RGBA"),
    ("La", _tiff_la, "has pixel mode 'La', which does not convert to RGBA (conversion from La to L not supported)"),
])
def test_image_in_a_pixel_mode_without_rgba(scene, capsys, mode, write, expected):
    """A TIFF (a PNG in mode I is 16-bit gray) in a mode that has no RGBA meaning: one line naming the mode."""
    path = scene.resolve() / "train" / "r_1.tif"
    write(path)
    assert Image.open(path).mode == mode
    meta = _meta(scene)
    meta["frames"][1]["file_path"] = "./train/r_1.tif"
    _write(scene, meta)
    message = reader_error("blender", scene, capsys=capsys)
    assert message == f"{scene / 'transforms_train.json'}: frames[1]: image {path} {expected}"


def test_bad_depth_map_names_it(scene, capsys):
    np.save(scene / "train" / "r_0_depth.npy", np.ones((8, 8), np.float32))
    (scene / "train" / "r_1_depth.npy").write_bytes(b"depth")
    _fails(scene, r"frames\[1\]: depth map .*r_1_depth.npy is not a .npy file, expected an array written by "
                  r"numpy.save with its image's shape \(8, 8\)", capsys)
    (scene / "train" / "r_1_depth.npy").write_bytes(b"\x93NUMPY garbage")
    _fails(scene, r"frames\[1\]: depth map .*r_1_depth.npy is not a readable .npy array \(", capsys)
    np.save(scene / "train" / "r_1_depth.npy", np.ones((4, 8), np.float32))
    _fails(scene, r"frames\[1\]: depth map .*r_1_depth.npy has shape \(4, 8\) \(float32\), expected numbers in "
                  r"its image's shape \(8, 8\)", capsys)
    np.save(scene / "train" / "r_1_depth.npy", np.full((8, 8), 3.0, np.float32))
    torch.testing.assert_close(load_split(scene, "train").depths, torch.tensor([1.0, 3.0])[:, None, None].expand(2, 8, 8))


@needs_unreadable
def test_depth_map_that_cannot_be_read(scene, capsys):
    depth = scene.resolve() / "val" / "r_0_depth.npy"
    depth.symlink_to(UNREADABLE)
    assert reader_error("blender", scene, capsys=capsys) == (
        f"{scene / 'transforms_val.json'}: frames[0]: cannot read depth map {depth} (Input/output error)")


# -- 6. image flavours that must load correctly ---------------------------------------------------------------------

H, W = 3, 4  # not square, so a transposed read shows
RGBA8 = np.array([[[255, 0, 0, 255], [0, 255, 0, 128], [0, 0, 255, 0], [10, 20, 30, 255]],
                  [[40, 50, 60, 200], [255, 255, 255, 255], [0, 0, 0, 255], [90, 80, 70, 60]],
                  [[1, 2, 3, 4], [128, 128, 128, 255], [77, 88, 99, 255], [250, 5, 125, 30]]], np.uint8)
RGBA16 = (RGBA8.astype(np.uint32) * 257 + np.array([0, 100, 200, 50])).clip(0, 65535).astype(np.uint16)


def _png16(path: Path, pixels: np.ndarray, color_type: int) -> None:
    """A 16-bit PNG (Pillow cannot write 16-bit RGB(A) or gray+alpha): IHDR, one IDAT of unfiltered rows, IEND."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    rows = pixels.astype(">u2").reshape(pixels.shape[0], -1)
    raw = b"".join(b"\x00" + row.tobytes() for row in rows)
    ihdr = struct.pack(">IIBBBBB", pixels.shape[1], pixels.shape[0], 16, color_type, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def _gray(rgba8):
    return rgba8[..., 0]


def _palette(path: Path, transparency: bool) -> np.ndarray:
    """A P-mode PNG whose indices are not its colours; returns the RGBA it shows."""
    indices = (np.arange(H * W).reshape(H, W) % 3).astype(np.uint8)
    colors = np.array([[200, 30, 40], [5, 250, 60], [70, 80, 90]], np.uint8)
    alphas = np.array([255, 128, 0] if transparency else [255, 255, 255], np.uint8)
    im = Image.fromarray(indices, "P")
    im.putpalette(colors.reshape(-1).tolist())
    im.save(path, **({"transparency": bytes(alphas)} if transparency else {}))
    assert Image.open(path).mode == "P"
    return np.concatenate([colors[indices], alphas[indices][..., None]], -1).astype(np.float64) / 255


def _write_flavour(path: Path, flavour: str) -> tuple[np.ndarray, float]:
    """Write one image flavour; returns the RGBA in [0, 1] it should load as and the tolerance."""
    exact = 1e-6
    if flavour == "rgba8":
        Image.fromarray(RGBA8, "RGBA").save(path)
        return RGBA8 / 255, exact
    if flavour == "rgb8":
        Image.fromarray(RGBA8[..., :3].copy(), "RGB").save(path)
        return np.concatenate([RGBA8[..., :3] / 255, np.ones((H, W, 1))], -1), exact
    if flavour == "gray8":
        Image.fromarray(_gray(RGBA8), "L").save(path)
        g = _gray(RGBA8)[..., None] / 255
        return np.concatenate([g, g, g, np.ones((H, W, 1))], -1), exact
    if flavour == "gray_alpha8":
        Image.fromarray(np.stack([_gray(RGBA8), RGBA8[..., 3]], -1), "LA").save(path)
        g = _gray(RGBA8)[..., None] / 255
        return np.concatenate([g, g, g, RGBA8[..., 3:] / 255], -1), exact
    if flavour == "gray16":
        Image.fromarray(RGBA16[..., 0]).save(path)  # uint16 -> mode I;16
        g = RGBA16[..., :1] / 65535
        return np.concatenate([g, g, g, np.ones((H, W, 1))], -1), exact
    if flavour == "rgba16":
        _png16(path, RGBA16, color_type=6)
        return RGBA16 / 65535, 1 / 255 + 1e-6  # Pillow reads 16-bit RGBA at 8 bits (the high byte)
    if flavour == "gray_alpha16":
        _png16(path, RGBA16[..., [0, 3]], color_type=4)
        g = RGBA16[..., :1] / 65535
        return np.concatenate([g, g, g, RGBA16[..., 3:] / 65535], -1), 1 / 255 + 1e-6
    if flavour == "palette":
        return _palette(path, transparency=False), exact
    if flavour == "palette_transparent":
        return _palette(path, transparency=True), exact
    raise AssertionError(flavour)


@pytest.mark.parametrize("flavour", ["rgba8", "rgb8", "gray8", "gray_alpha8", "gray16", "rgba16", "gray_alpha16",
                                     "palette", "palette_transparent"])
def test_image_flavours_load_to_their_pixels(tmp_path, flavour):
    (tmp_path / "train").mkdir()
    expected, tol = _write_flavour(tmp_path / "train" / "a.png", flavour)
    pose = orbit_poses(1, 4.0)[0].tolist()
    _write(tmp_path, {"camera_angle_x": CAMERA_ANGLE_X, "frames": [{"file_path": "./train/a", "transform_matrix": pose}]})
    bg = np.array([0.25, 0.5, 0.75])
    views = load_split(tmp_path, "train", background=tuple(bg))
    assert views.images.shape == (1, H, W, 3) and (views.height, views.width) == (H, W)
    rgb, alpha = expected[..., :3], expected[..., 3:]
    np.testing.assert_allclose(views.alphas[0].numpy(), alpha[..., 0], atol=tol, rtol=0)
    np.testing.assert_allclose(views.images[0].numpy(), rgb * alpha + bg * (1 - alpha), atol=tol, rtol=0)


def test_jpeg_named_jpg_loads(tmp_path):
    (tmp_path / "train").mkdir()
    Image.new("RGB", (W, H), (200, 100, 50)).save(tmp_path / "train" / "a.jpg", quality=95)
    pose = orbit_poses(1, 4.0)[0].tolist()
    _write(tmp_path, {"camera_angle_x": CAMERA_ANGLE_X, "frames": [{"file_path": "./train/a.jpg", "transform_matrix": pose}]})
    views = load_split(tmp_path, "train", background=(0.0, 0.0, 0.0))
    torch.testing.assert_close(views.images[0], torch.tensor([200, 100, 50]).div(255).expand(H, W, 3).float(), atol=3 / 255, rtol=0)
    assert bool((views.alphas == 1).all())


# -- 7. an empty split ------------------------------------------------------------------------------------------

def test_empty_split_names_the_split_file(scene, capsys):
    meta = _meta(scene, "val")
    meta["frames"] = []
    _write(scene, meta, "val")
    assert load_split(scene, "train").images.shape[0] == 2  # the other splits are fine
    _fails(scene, re.escape(f"{scene / 'transforms_val.json'}: field 'frames' is empty: expected at least one frame "
                            "with a 'transform_matrix' (camera pose)") + "$", capsys)


# -- 8. render's poses file ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("poses, pattern", [
    ({"camera_angle_x": CAMERA_ANGLE_X, "frames": []}, r"poses.json: field 'frames' is empty: expected at least one frame"),
    ({"camera_angle_x": CAMERA_ANGLE_X}, r"poses.json: missing field 'frames' \(the list of views"),
    ({"camera_angle_x": CAMERA_ANGLE_X, "w": "wide", "frames": [{"transform_matrix": np.eye(4).tolist()}]},
     r"poses.json: field 'w' must be a positive whole number of pixels, got the string 'wide'"),
])
def test_render_cli_rejects_a_bad_poses_file(tmp_path, capsys, poses, pattern):
    from nerf_lab.tools.render import main, render_poses

    path = tmp_path / "poses.json"
    path.write_text(json.dumps(poses))
    with pytest.raises(SystemExit) as info:
        main([str(tmp_path / "no_run"), str(path)])  # the poses file is checked before the run is loaded
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith(f"error: {path}"), err
    assert re.search(pattern, err), err
    with pytest.raises(DatasetFormatError, match=pattern):
        render_poses(None, path, tmp_path / "out", 4, 4)
    assert not (tmp_path / "out").exists()


def test_render_cli_with_good_poses_still_checks_the_run(tmp_path, capsys):
    from nerf_lab.tools.render import main

    path = tmp_path / "poses.json"
    path.write_text(json.dumps({"camera_angle_x": CAMERA_ANGLE_X, "frames": [{"transform_matrix": np.eye(4).tolist()}]}))
    assert read_transforms(path)["frames"][0]["transform_matrix"][3] == [0.0, 0.0, 0.0, 1.0]
    with pytest.raises(SystemExit) as info:
        main([str(tmp_path / "no_run"), str(path)])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {tmp_path / 'no_run'}") and "poses.json" not in err, err


# -- train.py end to end ---------------------------------------------------------------------------------------------

def test_train_with_a_missing_data_dir_is_one_error_line(tmp_path):
    missing, run_dir = tmp_path / "no_such_scene", tmp_path / "run"
    env = {**os.environ, "NERF_LAB_CACHE": str(tmp_path / "cache")}
    done = subprocess.run([sys.executable, "train.py", "data=blender", f"data.root={missing}", "trainer.max_steps=1",
                           f"hydra.run.dir={run_dir}"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 2, done.stderr[-3000:]
    assert "Traceback" not in done.stderr and "Traceback" not in done.stdout
    errors = [line for line in done.stderr.splitlines() if line.startswith("error:")]
    assert errors == [f"error: {missing}: data dir not found (expected a Blender-format scene dir holding "
                      "transforms_train.json)"], done.stderr[-3000:]
    metrics = run_dir / "metrics.json"
    assert not metrics.exists() or json.loads(metrics.read_text()).get("status") != "ok"
