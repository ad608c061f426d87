"""nerfstudio's ``transforms.json``: :func:`read_nerfstudio` (cameras, split, normalisation, bad input) and
:func:`write_nerfstudio` (a simulated Blender scene converted and read back to the same rays). Fast: tiny
images, a few views."""

from __future__ import annotations

import copy
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from PIL import Image
from conftest import reader_error

from nerf_lab.engine.cameras import look_at, orbit_poses, rays_from_pose
from nerf_lab.data.blender import DatasetFormatError, load_split
from nerf_lab.data.captures import apply_to_poses, holdout_split
from nerf_lab.data.nerfstudio import read_applied_transform, read_nerfstudio, viewing_spread_deg, write_nerfstudio
from nerf_lab.data.simulator import simulate_scene

SCENE = Path(__file__).resolve().parents[2] / "conf" / "scene" / "default.yaml"
H, W = 16, 24  # non-square images throughout


# ---------------------------------------------------------------------------------------------- helpers
@pytest.fixture(scope="module")
def simulated(tmp_path_factory) -> tuple[Path, Path]:
    """A tiny simulated Blender scene (16x24, train 6, val 1, test 3) and its nerfstudio conversion."""
    spec = yaml.safe_load(SCENE.read_text())
    spec["cameras"]["resolution"] = [H, W]
    spec["cameras"]["views"] = {"train": 6, "val": 1, "test": 3}
    root = tmp_path_factory.mktemp("ns")
    blender = simulate_scene(spec, root / "blender")
    return blender, write_nerfstudio(blender, root / "nerfstudio")


def make_capture(root: Path, n: int = 4, poses: torch.Tensor | None = None, **top) -> tuple[Path, dict]:
    """A capture folder: ``n`` gray HxW PNGs in images/, a transforms.json with global intrinsics (updated
    by ``top``; a value None deletes the key). Returns (json path, meta) for tests to edit and rewrite."""
    (root / "images").mkdir(parents=True, exist_ok=True)
    poses = orbit_poses(n, 4.0, elevation_deg=20.0) if poses is None else poses
    frames = []
    for k, pose in enumerate(poses):
        name = f"images/frame_{k:05d}.png"
        Image.new("RGB", (W, H), (120, 120, 120)).save(root / name)
        frames.append({"file_path": name, "transform_matrix": pose.tolist()})
    meta = {"camera_model": "OPENCV", "fl_x": 20.0, "fl_y": 20.0, "cx": W / 2, "cy": H / 2, "w": W, "h": H,
            "k1": 0.0, "k2": 0.0, "p1": 0.0, "p2": 0.0, "frames": frames}
    for key, value in top.items():
        meta.pop(key) if value is None else meta.__setitem__(key, value)
    return write(root, meta), meta


def write(root: Path, meta) -> Path:
    """``meta`` as root/transforms.json: a dict as JSON, a str or bytes as they are."""
    path = root / "transforms.json"
    if isinstance(meta, bytes):
        path.write_bytes(meta)
    else:
        path.write_text(meta if isinstance(meta, str) else json.dumps(meta))
    return path


def pinhole_rays(pose: torch.Tensor, fx: float, fy: float, cx: float, cy: float) -> tuple[np.ndarray, np.ndarray]:
    """Rays through every pixel centre from the pinhole formula, in numpy float64, independent of nerf_lab:
    direction = R ((u - cx) / fx, -(v - cy) / fy, -1), u = i + 0.5, v = j + 0.5; unit length."""
    c2w = pose.numpy().astype(np.float64)
    v, u = np.meshgrid(np.arange(H) + 0.5, np.arange(W) + 0.5, indexing="ij")
    cam = np.stack([(u - cx) / fx, -(v - cy) / fy, -np.ones_like(u)], -1)
    dirs = cam @ c2w[:3, :3].T
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    return np.broadcast_to(c2w[:3, 3], dirs.shape), dirs


def map_rays(world_from_file: torch.Tensor, origins, dirs) -> tuple[np.ndarray, np.ndarray]:
    """Rays of the files' world in nerf_lab's: origins as points, directions rotated and renormalised."""
    m = world_from_file.numpy()
    o = np.asarray(origins, np.float64) @ m[:3, :3].T + m[:3, 3]
    d = np.asarray(dirs, np.float64) @ m[:3, :3].T
    return o, d / np.linalg.norm(d, axis=-1, keepdims=True)


# ------------------------------------------------------------------------------------ the round trip
def test_simulated_scene_round_trip_gives_the_blender_readers_rays(simulated):
    blender, transforms = simulated
    capture = read_nerfstudio(transforms.parent)
    train, test = load_split(blender, "train"), load_split(blender, "test")
    assert (capture.height, capture.width) == (H, W) == (train.height, train.width)
    assert capture.scene_type == "360"
    assert capture.splits == {"train": [0, 1, 2, 3, 4, 5], "val": [6, 7, 8], "test": [6, 7, 8]}
    assert capture.distortion is None and capture.source == transforms
    assert [p.name for p in capture.image_paths] == [f"frame_{k:05d}.png" for k in range(9)]
    file_poses = torch.cat([train.poses, test.poses]).to(torch.float64)
    assert torch.allclose(apply_to_poses(capture.world_from_file, file_poses), capture.poses, atol=1e-6)
    assert torch.allclose(capture.poses[:, :3, 3].norm(dim=-1).mean(), torch.tensor(1.0, dtype=torch.float64))
    for k, (view, j) in enumerate([(train, j) for j in range(6)] + [(test, j) for j in range(3)]):
        expected = map_rays(capture.world_from_file, *rays_from_pose(view.poses[j], H, W, view.focal))
        got = rays_from_pose(capture.poses[k], H, W, capture.intrinsics[k])
        for a, b in zip(got, expected):
            np.testing.assert_allclose(a.numpy(), b, atol=1e-5)
    # the images are Blender's blended on white, to 8 bits
    for k, (view, j) in enumerate([(train, j) for j in range(6)] + [(test, j) for j in range(3)]):
        png = np.asarray(Image.open(capture.image_paths[k]), np.float32) / 255.0
        assert png.shape == (H, W, 3)
        assert np.abs(png - view.images[j].numpy()).max() <= 0.5 / 255 + 1e-6


def test_per_frame_intrinsics_read_like_global_ones(simulated, tmp_path):
    blender, transforms = simulated
    per_frame = write_nerfstudio(blender, tmp_path / "per_frame", per_frame_intrinsics=True)
    meta = json.loads(per_frame.read_text())
    assert "fl_x" not in meta and all("fl_x" in f and "w" in f for f in meta["frames"])
    a, b = read_nerfstudio(transforms.parent), read_nerfstudio(per_frame)  # the json file itself as root
    assert torch.equal(a.intrinsics, b.intrinsics) and torch.allclose(a.poses, b.poses, atol=1e-12)
    assert a.splits == b.splits


def test_a_frames_intrinsics_override_the_global_ones(tmp_path):
    path, meta = make_capture(tmp_path)
    meta["frames"][1].update(fl_x=30.0, cy=5.0, k1=0.25)
    write(tmp_path, meta)
    capture = read_nerfstudio(tmp_path)
    assert capture.intrinsics[0].tolist() == [20.0, 20.0, W / 2, H / 2]
    assert capture.intrinsics[1].tolist() == [30.0, 20.0, W / 2, 5.0]
    assert capture.distortion[:, 0].tolist() == [0.0, 0.25, 0.0, 0.0]


def test_camera_angle_fallback_and_default_principal_point(tmp_path):
    angle_x, angle_y = 1.1, 0.9
    make_capture(tmp_path, fl_x=None, fl_y=None, cx=None, cy=None, camera_angle_x=angle_x)
    capture = read_nerfstudio(tmp_path)
    fx = 0.5 * W / math.tan(0.5 * angle_x)
    assert torch.allclose(capture.intrinsics, torch.tensor([fx, fx, W / 2, H / 2], dtype=torch.float64))
    make_capture(tmp_path, fl_x=None, fl_y=None, camera_angle_x=angle_x, camera_angle_y=angle_y)
    fy = 0.5 * H / math.tan(0.5 * angle_y)
    assert torch.allclose(read_nerfstudio(tmp_path).intrinsics[:, :2], torch.tensor([fx, fy], dtype=torch.float64))
    make_capture(tmp_path, fl_y=None)  # one focal given: square pixels
    assert read_nerfstudio(tmp_path).intrinsics[0, :2].tolist() == [20.0, 20.0]


def test_missing_size_is_read_from_the_images(tmp_path):
    make_capture(tmp_path, w=None, h=None)
    capture = read_nerfstudio(tmp_path)
    assert (capture.height, capture.width) == (H, W)


def test_distortion_maps_to_opencv_order(tmp_path):
    make_capture(tmp_path, k1=0.1, k2=0.2, k3=0.3, p1=0.4, p2=0.5, k4=0.0)
    capture = read_nerfstudio(tmp_path)
    assert capture.distortion.shape == (4, 5)
    assert torch.allclose(capture.distortion, torch.tensor([0.1, 0.2, 0.4, 0.5, 0.3], dtype=torch.float64))
    make_capture(tmp_path, k1=None, k2=None, p1=None, p2=None, camera_model="PINHOLE")
    assert read_nerfstudio(tmp_path).distortion is None  # missing coefficients are 0: a pinhole


@pytest.mark.parametrize("orient", [False, True])
def test_off_centre_non_square_pixels_give_the_pinhole_formulas_rays(tmp_path, orient):
    fx, fy, cx, cy = 21.5, 27.25, 9.3, 10.1
    path, meta = make_capture(tmp_path, fl_x=fx, fl_y=fy, cx=cx, cy=cy)
    capture = read_nerfstudio(tmp_path, orient=orient)
    assert capture.intrinsics[2].tolist() == [fx, fy, cx, cy]
    file_poses = torch.tensor([f["transform_matrix"] for f in meta["frames"]], dtype=torch.float64)
    if not orient:
        assert torch.equal(capture.world_from_file, torch.eye(4, dtype=torch.float64))
        assert torch.allclose(capture.poses, file_poses, atol=1e-12)
    for k in range(len(file_poses)):
        expected = map_rays(capture.world_from_file, *pinhole_rays(file_poses[k], fx, fy, cx, cy))
        got = rays_from_pose(capture.poses[k], H, W, capture.intrinsics[k])
        for a, b in zip(got, expected):
            np.testing.assert_allclose(a.numpy(), b, atol=1e-5)


# ------------------------------------------------------------------------------ order, split, worlds
def test_frames_are_sorted_by_file_name(tmp_path):
    path, meta = make_capture(tmp_path, n=5)
    shuffled = [meta["frames"][k] for k in (3, 0, 4, 2, 1)]
    write(tmp_path, dict(meta, frames=shuffled))
    capture = read_nerfstudio(tmp_path, orient=False)
    assert [p.name for p in capture.image_paths] == [f"frame_{k:05d}.png" for k in range(5)]
    expected = torch.tensor([f["transform_matrix"] for f in meta["frames"]], dtype=torch.float64)
    assert torch.allclose(capture.poses, expected, atol=1e-12)


def test_explicit_split_lists_take_precedence_over_llffhold(tmp_path):
    path, meta = make_capture(tmp_path, n=9)
    assert read_nerfstudio(tmp_path).splits == holdout_split(9, 8)
    assert read_nerfstudio(tmp_path, llffhold=3).splits == holdout_split(9, 3)
    names = [f["file_path"] for f in meta["frames"]]
    write(tmp_path, dict(meta, train_filenames=names[2:], test_filenames=["./" + names[1], names[0]]))
    splits = read_nerfstudio(tmp_path, llffhold=3).splits
    assert splits == {"train": list(range(2, 9)), "val": [0, 1], "test": [0, 1]}


def test_orient_false_keeps_the_files_world_and_scales_the_bounds(tmp_path):
    make_capture(tmp_path, n=6)
    oriented, kept = read_nerfstudio(tmp_path), read_nerfstudio(tmp_path, orient=False)
    assert oriented.scene_type == kept.scene_type == "360"
    assert (oriented.near, oriented.far) == pytest.approx((0.05, 4.0))
    assert (kept.near, kept.far) == pytest.approx((0.05 * 4.0, 4.0 * 4.0))  # the orbit's radius is 4


def test_applied_transform_is_reported_not_undone(tmp_path):
    path, meta = make_capture(tmp_path)
    plain = read_nerfstudio(tmp_path)
    assert read_applied_transform(tmp_path) is None
    applied = [[0.0, 1.0, 0.0, 0.5], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 2.0]]
    write(tmp_path, dict(meta, applied_transform=applied))
    assert read_applied_transform(tmp_path).tolist() == [*applied, [0.0, 0.0, 0.0, 1.0]]
    assert torch.allclose(read_nerfstudio(tmp_path).poses, plain.poses, atol=1e-12)


def forward_rig(converge: bool) -> torch.Tensor:
    """A 3x3 grid of cameras 0.4 apart at z = 0, looking at (0, 0, -5) or all straight down -z."""
    poses = []
    for x in (-0.4, 0.0, 0.4):
        for y in (-0.4, 0.0, 0.4):
            eye = torch.tensor([x, y, 0.0], dtype=torch.float64)
            if converge:
                poses.append(look_at(eye, torch.tensor([0.0, 0.0, -5.0]), up=torch.tensor([0.0, 1.0, 0.0])))
            else:
                pose = torch.eye(4, dtype=torch.float64)
                pose[:3, 3] = eye
                poses.append(pose)
    return torch.stack(poses)


@pytest.mark.parametrize("converge", [True, False])
def test_forward_rig_is_forward_and_recentred_for_ndc(tmp_path, converge):
    rig = forward_rig(converge)
    # the rig seen from an arbitrary world: rotated and shifted
    turn = look_at(torch.tensor([1.0, 2.0, 3.0]), torch.tensor([0.0, 0.5, 0.0]))
    make_capture(tmp_path, n=len(rig), poses=turn @ rig)
    assert viewing_spread_deg(turn @ rig) < 20
    capture = read_nerfstudio(tmp_path)
    assert capture.scene_type == "forward"
    assert torch.allclose(capture.poses[:, :3, :3].mean(0), capture.poses[4, :3, :3], atol=1e-2)
    assert torch.allclose(capture.poses[4], torch.eye(4, dtype=torch.float64), atol=1e-9)  # the middle camera
    spread = capture.poses[:, :3, 3].norm(dim=-1).max()
    assert float(spread) == pytest.approx(0.4 * math.sqrt(2) / 5 if converge else 0.1, rel=1e-6)
    assert capture.near == 0.1 and capture.far > 1.0
    assert read_nerfstudio(tmp_path, scene_type="360").scene_type == "360"


@pytest.mark.parametrize("option, expected", [
    ("scene_type=object", "data.scene_type must be auto, forward or 360 for a nerfstudio capture, got 'object'"),
    ("llffhold=-1", "data.llffhold must be a whole number >= 0, got -1"),
])
def test_bad_reader_option_is_a_config_error(tmp_path, capsys, option, expected):
    make_capture(tmp_path)
    assert reader_error("nerfstudio", tmp_path, option, capsys=capsys) == expected


# -------------------------------------------------------------------------------------------- bad input
def _frame(meta: dict, k: int = 0) -> dict:
    return meta["frames"][k]


def _unreadable_image_and_no_size(root: Path, meta: dict) -> None:
    del meta["w"], meta["h"]
    (root / _frame(meta)["file_path"]).write_bytes(b"not a png at all")


def _second_size(root: Path, meta: dict) -> None:
    Image.new("RGB", (W, H + 2)).save(root / _frame(meta, 1)["file_path"])
    _frame(meta, 1)["h"] = H + 2


def _names(meta: dict, *ks: int) -> list[str]:
    return [_frame(meta, k)["file_path"] for k in ks]


BAD = {
    "invalid json": ("{frames: [", r"not valid JSON .*expected nerfstudio's transforms.json"),
    "not utf-8": (b'{"frames": "\xff\xfe"}',
                  r"not valid JSON \(the file is not UTF-8 text\), expected nerfstudio's transforms.json$"),
    "not an object": ("[1, 2]", r"expected a JSON object with 'frames'.*got a list of 2"),
    "no frames": (lambda r, m: m.pop("frames"), r"missing field 'frames'"),
    "frames not a list": (lambda r, m: m.update(frames={"0": _frame(m)}),
                          r"field 'frames' must be a list of frame objects, got an object$"),
    "empty frames": (lambda r, m: m.update(frames=[]), r"'frames' is empty: expected at least one frame"),
    "frame not an object": (lambda r, m: m["frames"].__setitem__(0, 3), r"frames\[0\] must be an object"),
    "no file_path": (lambda r, m: _frame(m).pop("file_path"), r"frames\[0\] has no field 'file_path'"),
    "file_path not a string": (lambda r, m: _frame(m, 2).update(file_path=7),
                               r"frames\[2\]\.file_path must be a non-empty string \(an image path relative to the "
                               r"json\), got the number 7$"),
    "blank file_path": (lambda r, m: _frame(m).update(file_path="  "),
                        r"frames\[0\]\.file_path must be a non-empty string .*got the string '  '$"),
    "a NUL in file_path": (lambda r, m: _frame(m).update(file_path="images/a\x00.png"),
                           r"frames\[0\]\.file_path must be a non-empty string .*got the string 'images/a\\x00.png'$"),
    "no transform_matrix": (lambda r, m: _frame(m, 1).pop("transform_matrix"),
                            r"frames\[1\] has no field 'transform_matrix' \(its 4x4 camera-to-world pose\)$"),
    "duplicate image": (lambda r, m: _frame(m, 1).update(file_path="./" + _frame(m)["file_path"]),
                        r"frames\[1\]\.file_path .* is also frames\[0\]'s: expected one frame per image"),
    "no intrinsics": (lambda r, m: [m.pop("fl_x"), m.pop("fl_y")],
                      r"frames\[0\] has no fl_x/fl_y or camera_angle_x: expected the focal length in pixels"),
    "focal not a number": (lambda r, m: m.update(fl_x="20"), r"field 'fl_x' must be a number \(the focal length"),
    "negative focal": (lambda r, m: _frame(m, 2).update(fl_y=-3), r"frames\[2\]\.fl_y is -3, expected a positive"),
    "non-finite focal": (lambda r, m: m.update(fl_x=float("nan")),
                         r"field 'fl_x' is nan, expected a finite number \(the focal length in pixels\)$"),
    "fractional width": (lambda r, m: m.update(w=W + 0.5),
                         rf"field 'w' is {W + 0.5}, expected a whole number \(the image width in pixels\)$"),
    "bad camera_angle_x": (lambda r, m: [m.pop("fl_x"), m.pop("fl_y"), m.update(camera_angle_x=4.0)],
                           r"'camera_angle_x' is 4.0, expected a field of view in \(0, pi\) radians"),
    "non-finite pose": (lambda r, m: _frame(m, 1)["transform_matrix"][0].__setitem__(3, float("nan")),
                        r"frames\[1\]\.transform_matrix\[0\]\[3\] is nan, expected a finite number"),
    "non-rigid pose": (lambda r, m: _frame(m)["transform_matrix"][0].__setitem__(0, 3.0),
                       r"frames\[0\]\.transform_matrix is not a rigid transform"),
    "reflected pose": (lambda r, m: [row.__setitem__(0, -row[0]) for row in _frame(m, 3)["transform_matrix"][:3]],
                       r"frames\[3\]\.transform_matrix is not a rigid transform: .*reflection.*expected a rotation"),
    "image missing": (lambda r, m: (r / _frame(m, 2)["file_path"]).unlink(),
                      r"frames\[2\]: image 'images/frame_00002.png' not found at .*relative to the json's folder"),
    "no size, bad image": (_unreadable_image_and_no_size,
                           r"frames\[0\]: cannot read the size of image .*expected an image file, or 'w' and 'h'"),
    "size not the file's": (lambda r, m: m.update(w=2 * W),
                            rf"is {W}x{H} pixels, but the json says w={2 * W}, h={H}: expected 'w', 'h' and the "
                            r"intrinsics at the image files' resolution"),
    "two sizes": (_second_size, rf"frames\[1\] \(images/frame_00001.png\) is {W}x{H + 2} pixels, but frames\[0\] "
                                rf"\(images/frame_00000.png\) is {W}x{H}: expected all images one size"),
    "camera_model not a string": (lambda r, m: _frame(m, 1).update(camera_model=["OPENCV"]),
                                  r"frames\[1\]\.camera_model must be a string, one of OPENCV, PINHOLE, "
                                  r"SIMPLE_PINHOLE, SIMPLE_RADIAL, RADIAL \(.*\), got a list of 1$"),
    "fisheye": (lambda r, m: m.update(camera_model="OPENCV_FISHEYE"),
                r"'camera_model' is 'OPENCV_FISHEYE': fisheye cameras are not supported, expected one of OPENCV"),
    "unknown model": (lambda r, m: m.update(camera_model="EQUIRECTANGULAR"),
                      r"'EQUIRECTANGULAR', an unknown or unsupported camera model: expected one of OPENCV"),
    "k4": (lambda r, m: m.update(k4=0.01), r"field 'k4' is 0.01: expected k4 = 0"),
    "bad coefficient": (lambda r, m: _frame(m).update(p1=None),
                        r"frames\[0\]\.p1 must be a number \(a distortion coefficient\), got null"),
    "bad applied_transform": (lambda r, m: m.update(applied_transform=[[1, 0, 0, 0]]),
                              r"'applied_transform' must be a 3x4 \(or 4x4\) matrix of finite numbers"),
    "applied_transform entry": (lambda r, m: m.update(applied_transform=[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, "2"]]),
                                r"field 'applied_transform'\[2\]\[3\] is the string '2', expected a 3x4 \(or 4x4\) "
                                r"matrix of finite numbers"),
    "applied_transform last row": (lambda r, m: m.update(applied_transform=[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0],
                                                                            [0, 0, 1, 1]]),
                                   r"field 'applied_transform' has last row \[0\.0, 0\.0, 1\.0, 1\.0\], expected "
                                   r"\[0, 0, 0, 1\]"),
    "unknown split name": (lambda r, m: m.update(train_filenames=["images/frame_00000.png"],
                                                 test_filenames=["images/nope.png"]),
                           r"test_filenames\[0\] 'images/nope.png' is not the file_path of any frame"),
    "split without train": (lambda r, m: m.update(test_filenames=["images/frame_00000.png"]),
                            r"has 'test_filenames' but no 'train_filenames': expected"),
    "split without held-out": (lambda r, m: m.update(train_filenames=_names(m, 0, 1)),
                               r"has 'train_filenames' but neither 'val_filenames' nor 'test_filenames': expected the "
                               r"held-out images listed too$"),
    "split not a list": (lambda r, m: m.update(train_filenames=_names(m, 0, 1), val_filenames=_names(m, 2)[0]),
                         r"field 'val_filenames' must be a list of image paths \(as in frames\[\]\.file_path\), got "
                         r"the string 'images/frame_00002.png'$"),
    "split entry not a path": (lambda r, m: m.update(train_filenames=[*_names(m, 0, 1), None],
                                                     test_filenames=_names(m, 2)),
                               r"train_filenames\[2\] must be an image path \(as in frames\[\]\.file_path\), got null$"),
    "empty train split": (lambda r, m: m.update(train_filenames=[], test_filenames=_names(m, 2, 3)),
                          r"field 'train_filenames' is empty: expected at least one training image$"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_is_one_line_naming_the_file_and_the_expected_thing(tmp_path, capsys, case):
    change, pattern = BAD[case]
    path, meta = make_capture(tmp_path)
    if isinstance(change, (str, bytes)):
        write(tmp_path, change)
    else:
        change(tmp_path, meta)
        write(tmp_path, meta)
    message = reader_error("nerfstudio", tmp_path, capsys=capsys)  # one line, exit status 2
    assert message.startswith(f"{path}: "), message
    assert re.search(pattern, message), message


def test_missing_json_and_folder_are_named(tmp_path, capsys):
    assert reader_error("nerfstudio", tmp_path, capsys=capsys) == (
        f"{tmp_path / 'transforms.json'}: file not found, expected nerfstudio's transforms.json (the cameras of the "
        f"capture, as ns-process-data writes it)")
    assert reader_error("nerfstudio", tmp_path / "nowhere", capsys=capsys) == (
        f"{tmp_path / 'nowhere'}: not found, expected a nerfstudio capture folder holding transforms.json (or the "
        f"json file itself)")
    (tmp_path / "transforms.json").mkdir()
    assert reader_error("nerfstudio", tmp_path, capsys=capsys) == (
        f"{tmp_path / 'transforms.json'}: is a directory, expected nerfstudio's transforms.json file")


@pytest.mark.skipif(not Path("/proc/self/mem").is_file(), reason="needs Linux's /proc/self/mem")
def test_unreadable_json_is_named(tmp_path, capsys):
    path = tmp_path / "cameras.json"  # the json itself as the root, any name
    path.symlink_to("/proc/self/mem")  # a file whose read fails (EIO), even for root
    message = reader_error("nerfstudio", path, capsys=capsys)
    assert message.startswith(f"{path}: cannot read the file (") and message.endswith(")"), message
    assert len(message) > len(f"{path}: cannot read the file ()"), message  # the OS's reason is given


def test_writer_refuses_a_blender_scene_with_a_missing_image(simulated, tmp_path):
    blender, _ = simulated
    broken = tmp_path / "broken"
    broken.mkdir()
    for split in ("train", "test"):
        meta = json.loads((blender / f"transforms_{split}.json").read_text())
        meta = copy.deepcopy(meta)
        meta["frames"][0]["file_path"] = "./missing/r_0"
        (broken / f"transforms_{split}.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetFormatError, match=re.escape(f"{broken / 'transforms_train.json'}: frames[0]: image")):
        write_nerfstudio(broken, tmp_path / "out")
