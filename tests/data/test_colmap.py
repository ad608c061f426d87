"""Tests of nerf_lab.data.colmap: COLMAP's binary and text model files, the camera models' intrinsics, a
simulated Blender scene converted to COLMAP and read back (the same rays), and every bad input. Fast: one
tiny simulated scene (20x24 pixels, 7 views) for the whole file."""

from __future__ import annotations

import copy
import math
import struct
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from PIL import Image
from conftest import reader_error

from nerf_lab.engine.cameras import focal_from_fov, rays_from_pose
from nerf_lab.data import colmap
from nerf_lab.data.blender import read_image, read_transforms
from nerf_lab.data.captures import apply_to_poses, holdout_split, similarity_scale
from nerf_lab.data.colmap import (
    ColmapCamera,
    ColmapImage,
    ColmapPoints,
    camera_intrinsics,
    qvec_to_rotmat,
    read_cameras,
    read_colmap,
    read_images,
    read_points3d,
    rotmat_to_qvec,
    write_cameras,
    write_colmap,
    write_images,
    write_points3d,
)
from nerf_lab.data.distortion import distort, distort_images, undistort_images
from nerf_lab.data.simulator import simulate_scene

SCENE = Path(__file__).resolve().parents[2] / "conf" / "scene" / "default.yaml"
H, W = 20, 24  # not square: a swapped width and height shows
LENS = (-0.3, 0.05, 0.004, -0.003)  # OPENCV k1, k2, p1, p2: up to ~10 px in the wide 48x64 camera


# ------------------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def blender_scene(tmp_path_factory) -> Path:
    """A tiny simulated 360 scene: 5 train, 1 val, 2 test views, elevations 10-35 degrees."""
    spec = yaml.safe_load(SCENE.read_text())
    spec = copy.deepcopy(spec)
    spec["cameras"].update(resolution=[H, W], views={"train": 5, "val": 1, "test": 2}, elevation_deg=[10.0, 35.0])
    return simulate_scene(spec, tmp_path_factory.mktemp("blender"))


@pytest.fixture(scope="module")
def colmap_bin(blender_scene, tmp_path_factory) -> Path:
    return write_colmap(blender_scene, tmp_path_factory.mktemp("colmap_bin"))


def blender_views(root: Path) -> list[tuple[np.ndarray, float, Path]]:
    """(c2w float64, focal, image path) of the train then test views of a Blender scene."""
    views = []
    for split in ("train", "test"):
        meta = read_transforms(root / f"transforms_{split}.json")
        for frame in meta["frames"]:
            path = (root / frame["file_path"]).with_suffix(".png")
            views.append((np.array(frame["transform_matrix"]), focal_from_fov(meta["camera_angle_x"], W), path))
    return views


def on_white(path: Path) -> np.ndarray:
    rgba = read_image(path, "test")
    return rgba[..., :3] * rgba[..., 3:] + (1 - rgba[..., 3:])


def load_rgb(path: Path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGB"), dtype=np.float32) / 255.0


def map_rays(world_from_file: torch.Tensor, origins: torch.Tensor, dirs: torch.Tensor):
    """Rays of the files' world in nerf_lab's: origins as points, directions rotated and renormalised."""
    m = world_from_file.to(torch.float64)
    o = origins.to(torch.float64) @ m[:3, :3].T + m[:3, 3]
    d = dirs.to(torch.float64) @ m[:3, :3].T
    return o, d / d.norm(dim=-1, keepdim=True)


# ------------------------------------------------------------------------------------------ round trips
def sample_model() -> tuple[list[ColmapCamera], list[ColmapImage], ColmapPoints]:
    rng = np.random.default_rng(0)
    cameras = [ColmapCamera(i + 1, name, 640 + i, 480 - i, rng.normal(size=n) * 100)
               for i, (name, n) in enumerate(colmap.CAMERA_MODELS.values())]
    images = []
    for i in range(4):
        q = rng.normal(size=4)
        m = 3 * i  # 0, 3, 6, 9 keypoints: an image with none too
        images.append(ColmapImage(10 + 7 * i, q / np.linalg.norm(q), rng.normal(size=3), cameras[i].id,
                                  f"dir/img {i}.jpg", rng.normal(size=(m, 2)) * 300,
                                  rng.integers(-1, 50, size=m).astype(np.int64)))
    tracks = [rng.integers(0, 40, size=(t, 2)).astype(np.int64) for t in (0, 1, 3, 2, 5)]
    points = ColmapPoints(np.array([5, 1, 99, 7, 2 ** 40], dtype=np.int64), rng.normal(size=(5, 3)),
                          rng.integers(0, 256, size=(5, 3)).astype(np.uint8), rng.random(5), tracks)
    return cameras, images, points


@pytest.mark.parametrize("suffix", [".bin", ".txt"])
def test_model_files_round_trip(tmp_path, suffix):
    """write then read gives back the same cameras, images (with keypoints) and points, exactly (the text
    format writes floats with repr, which round-trips)."""
    cameras, images, points = sample_model()
    got_cameras = read_cameras(write_cameras(tmp_path / f"cameras{suffix}", cameras))
    got_images = read_images(write_images(tmp_path / f"images{suffix}", images))
    got_points = read_points3d(write_points3d(tmp_path / f"points3D{suffix}", points))
    assert list(got_cameras) == [c.id for c in cameras]
    for cam in cameras:
        got = got_cameras[cam.id]
        assert (got.model, got.width, got.height) == (cam.model, cam.width, cam.height)
        assert np.array_equal(got.params, cam.params)
    assert list(got_images) == [im.id for im in images]
    for im in images:
        got = got_images[im.id]
        assert (got.name, got.camera_id) == (im.name, im.camera_id)
        assert np.array_equal(got.qvec, im.qvec) and np.array_equal(got.tvec, im.tvec)
        assert got.xys.shape == (len(im.point3d_ids), 2) and np.array_equal(got.xys, im.xys)
        assert np.array_equal(got.point3d_ids, im.point3d_ids)
    assert np.array_equal(got_points.ids, points.ids) and np.array_equal(got_points.xyz, points.xyz)
    assert np.array_equal(got_points.rgb, points.rgb) and np.array_equal(got_points.error, points.error)
    assert all(np.array_equal(a.reshape(-1, 2), b) for a, b in zip(got_points.tracks, points.tracks))


def test_rewriting_in_the_other_format_leaves_no_stale_model(blender_scene, tmp_path):
    write_colmap(blender_scene, tmp_path / "c", n_points=10)
    out = write_colmap(blender_scene, tmp_path / "c", binary=False, n_points=10)
    assert sorted(p.suffix for p in (out / "sparse" / "0").iterdir()) == [".txt"] * 3


def test_empty_points_round_trip(tmp_path):
    for suffix in (".bin", ".txt"):
        assert len(read_points3d(write_points3d(tmp_path / f"points3D{suffix}", ColmapPoints.empty()))) == 0


def test_quaternions_round_trip():
    rng = np.random.default_rng(1)
    qs = [rng.normal(size=4) for _ in range(50)]
    qs += [np.array(q, dtype=float) for q in ([1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1],
                                              [1e-9, 1, 1, 0], [0.01, 0, 0.7, 0.7])]  # every branch
    for q in qs:
        q = q / np.linalg.norm(q)
        q = -q if q[0] < 0 else q
        rotation = qvec_to_rotmat(q)
        assert np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-12) and np.linalg.det(rotation) > 0
        back = rotmat_to_qvec(rotation)
        assert np.allclose(qvec_to_rotmat(back), rotation, atol=1e-12)
        assert np.allclose(back, q, atol=1e-9) or abs(q[0]) < 1e-8  # w = 0: q and -q are both w >= 0


@pytest.mark.parametrize("model, params, intrinsics, distortion", [
    ("SIMPLE_PINHOLE", [500, 320, 240], [500, 500, 320, 240], None),
    ("PINHOLE", [500, 510, 320, 240], [500, 510, 320, 240], None),
    ("SIMPLE_RADIAL", [500, 320, 240, -0.1], [500, 500, 320, 240], [-0.1, 0, 0, 0, 0]),
    ("SIMPLE_RADIAL", [500, 320, 240, 0.0], [500, 500, 320, 240], None),
    ("RADIAL", [500, 320, 240, -0.1, 0.02], [500, 500, 320, 240], [-0.1, 0.02, 0, 0, 0]),
    ("OPENCV", [500, 510, 320, 240, -0.1, 0.02, 0.001, -0.002], [500, 510, 320, 240], [-0.1, 0.02, 0.001, -0.002, 0]),
    ("FULL_OPENCV", [500, 510, 320, 240, -0.1, 0.02, 0.001, -0.002, 0.003, 0, 0, 0], [500, 510, 320, 240],
     [-0.1, 0.02, 0.001, -0.002, 0.003]),
])
def test_camera_intrinsics_per_model(model, params, intrinsics, distortion):
    k, d = camera_intrinsics(ColmapCamera(3, model, 640, 480, np.array(params, dtype=float)))
    assert k.dtype == np.float64 and np.array_equal(k, intrinsics)
    assert (d is None) if distortion is None else (d.shape == (5,) and np.array_equal(d, distortion))


# ------------------------------------------------------------------------- a simulated scene, read back
@pytest.mark.parametrize("binary", [True, False])
def test_simulated_scene_gives_the_blender_rays(blender_scene, tmp_path, binary):
    out = write_colmap(blender_scene, tmp_path / "colmap", binary=binary)
    suffix = ".bin" if binary else ".txt"
    assert sorted(p.name for p in (out / "sparse" / "0").iterdir()) == sorted(
        f"{n}{suffix}" for n in ("cameras", "images", "points3D"))
    capture = read_colmap(out)
    views = blender_views(blender_scene)
    n = len(views)
    assert capture.poses.shape == (n, 4, 4) and capture.intrinsics.shape == (n, 4)
    assert (capture.height, capture.width) == (H, W) and capture.distortion is None
    assert capture.scene_type == "360"
    assert capture.splits == holdout_split(n, 8)
    # images in written order (train then test), blended on white, as 8-bit PNGs
    assert [p.name for p in capture.image_paths] == sorted(p.name for p in (out / "images").iterdir())
    assert [p.name.split("_", 2)[1] for p in capture.image_paths] == ["train"] * 5 + ["test"] * 2
    file_poses = torch.from_numpy(np.stack([c2w for c2w, _, _ in views]))
    assert torch.allclose(apply_to_poses(capture.world_from_file, file_poses), capture.poses, atol=1e-9, rtol=0)
    for k, (c2w, focal, image) in enumerate(views):
        assert np.abs(load_rgb(capture.image_paths[k]) - on_white(image)).max() <= 0.5 / 255 + 1e-6
        origins, dirs = map_rays(capture.world_from_file, *rays_from_pose(torch.from_numpy(c2w), H, W, focal))
        got_o, got_d = rays_from_pose(capture.poses[k], H, W, capture.intrinsics[k])
        assert (got_o.double() - origins).abs().max() < 1e-5
        assert (got_d.double() - dirs).abs().max() < 1e-5


def test_near_far_hold_the_scene(blender_scene, colmap_bin):
    """near / far from the points: the exact z-depths of (almost) every pixel that sees a surface, in the
    normalised world, lie between them."""
    capture = read_colmap(colmap_bin)
    scale = similarity_scale(capture.world_from_file)
    z = []
    for c2w, focal, image in blender_views(blender_scene):
        depth = torch.from_numpy(np.load(image.with_name(image.stem + "_depth.npy"))).double()
        _, dirs = rays_from_pose(torch.from_numpy(c2w), H, W, focal)
        cos = -(dirs.double() @ torch.from_numpy(c2w[:3, :3]))[..., 2]  # unit ray vs the optical axis
        z.append((depth * cos * scale)[depth > 0])
    z = torch.cat(z)
    assert 0 < capture.near < capture.far
    inside = ((z >= capture.near) & (z <= capture.far)).double().mean()
    assert inside > 0.95
    assert capture.near > 0.5 * float(z.min()) and capture.far < 2 * float(z.max())


def test_points_are_on_the_surfaces(blender_scene, colmap_bin):
    """The written 3-D points lie on the depth maps: each one, seen from the view its track names, is at that
    pixel and at that pixel's depth."""
    points = read_points3d(colmap_bin / "sparse" / "0" / "points3D.bin")
    images = read_images(colmap_bin / "sparse" / "0" / "images.bin")
    assert 200 <= len(points) <= 300
    views = blender_views(blender_scene)
    for k in range(0, len(points), 17):
        (image_id, idx), = points.tracks[k]
        image = images[image_id]
        assert image.point3d_ids[idx] == points.ids[k]
        c2w, _, path = views[image_id - 1]
        u, v = image.xys[idx]
        depth = np.load(path.with_name(path.stem + "_depth.npy"))[int(v), int(u)]
        assert abs(np.linalg.norm(points.xyz[k] - c2w[:3, 3]) - depth) < 1e-5


@pytest.fixture(scope="module")
def wide_scene(tmp_path_factory) -> Path:
    """A 48x64 scene through a wide camera close to the objects, so that they fill the frame where a lens
    moves pixels most; 3 train views and no test views (an empty test split)."""
    spec = yaml.safe_load(SCENE.read_text())
    spec["cameras"].update(resolution=[48, 64], views={"train": 3, "val": 0, "test": 0}, elevation_deg=[10.0, 35.0],
                           camera_angle_x=1.2, radius=2.0)
    return simulate_scene(spec, tmp_path_factory.mktemp("wide"))


def test_distorted_capture_undistorts_to_the_pinhole_images(wide_scene, tmp_path):
    height, width = 48, 64
    out = write_colmap(wide_scene, tmp_path / "lens", distortion=LENS)
    cameras = read_cameras(out / "sparse" / "0" / "cameras.bin")
    assert [c.model for c in cameras.values()] == ["OPENCV"]  # PINHOLE promoted to carry the lens
    capture = read_colmap(out)
    pinhole = read_colmap(write_colmap(wide_scene, tmp_path / "pinhole"))
    n = len(capture.image_paths)
    assert n == 3 and capture.distortion.shape == (n, 5)
    assert torch.equal(capture.distortion, torch.tensor([[*LENS, 0.0]] * n, dtype=torch.float64))
    assert torch.allclose(capture.poses, pinhole.poses, atol=1e-12)
    assert torch.equal(capture.intrinsics, pinhole.intrinsics)
    # the keypoints are COLMAP's full projection of the 3-D points: world -> camera -> distort -> K
    images = read_images(out / "sparse" / "0" / "images.bin")
    points = read_points3d(out / "sparse" / "0" / "points3D.bin")
    fx, fy, cx, cy = capture.intrinsics[0].tolist()
    assert len(points) > 200
    for k in range(len(points)):
        (image_id, idx), = points.tracks[k]
        im = images[image_id]
        cam = qvec_to_rotmat(im.qvec) @ points.xyz[k] + im.tvec
        xy = distort(torch.tensor(cam[:2] / cam[2]), torch.tensor([*LENS, 0.0])).numpy()
        assert np.allclose(xy * [fx, fy] + [cx, cy], im.xys[idx], atol=1e-9)
    # the written images are the distorted pinhole renders (to 8-bit rounding) ...
    distorted = torch.from_numpy(np.stack([load_rgb(p) for p in capture.image_paths]))
    reference = torch.from_numpy(np.stack([load_rgb(p) for p in pinhole.image_paths]))
    expected, _ = distort_images(reference, capture.intrinsics, capture.distortion)
    assert (distorted - expected).abs().max() < 1.5 / 255
    # ... and undistorting them gives back the pinhole images, to the blur of two bilinear resamplings
    undistorted, valid = undistort_images(distorted, capture.intrinsics, capture.distortion)
    assert valid.shape == (n, height, width) and bool(valid.all())  # a barrel lens: every source is inside
    before = (distorted - reference).abs().mean()
    after = (undistorted - reference).abs().mean()
    assert after < 0.03 and after < 0.5 * before, (float(before), float(after))


def test_forward_capture_is_normalised_like_llff(tmp_path):
    """Cameras on a small grid looking one way (COLMAP's +z) at points 4-8 units away: ``forward``; the
    average pose becomes the identity and the 5th percentile of the points' depths 1."""
    root = tmp_path / "forward"
    (root / "images").mkdir(parents=True)
    sparse = root / "sparse" / "0"
    sparse.mkdir(parents=True)
    rng = np.random.default_rng(3)
    tilt = qvec_to_rotmat([0.95, 0.1, -0.2, 0.05])  # the whole capture turned and moved in the files' world
    offset = np.array([2.0, -1.0, 5.0])
    images = []
    for i in range(9):
        centre = np.array([(i % 3 - 1) * 0.3, (i // 3 - 1) * 0.2, 0.0])
        look = qvec_to_rotmat(rotmat_to_qvec(_small_rotation(rng)))  # a few degrees off the common axis
        w2c_r = look @ tilt.T
        images.append(ColmapImage(i + 1, rotmat_to_qvec(w2c_r), -w2c_r @ (tilt @ centre + offset), 1, f"{i:02d}.png"))
        Image.new("RGB", (16, 12)).save(root / "images" / f"{i:02d}.png")
    local = np.stack([rng.uniform(-2, 2, 500), rng.uniform(-1.5, 1.5, 500), rng.uniform(4, 8, 500)], -1)
    world = local @ tilt.T + offset
    write_cameras(sparse / "cameras.txt", [ColmapCamera(1, "PINHOLE", 16, 12, np.array([14.0, 14.0, 8.0, 6.0]))])
    write_images(sparse / "images.txt", images)
    write_points3d(sparse / "points3D.txt", ColmapPoints(np.arange(500), world, np.zeros((500, 3), np.uint8),
                                                         np.zeros(500), [np.zeros((0, 2), np.int64)] * 500))
    capture = read_colmap(root)
    assert capture.scene_type == "forward"
    poses = capture.poses
    assert poses[:, :3, 3].mean(0).abs().max() < 1e-9  # recentred
    back = poses[:, :3, 2].sum(0)
    assert (back / back.norm() - torch.tensor([0, 0, 1.0], dtype=torch.float64)).abs().max() < 1e-9  # looks down -z
    # depths along -z of the points in the normalised world, seen by the cameras
    points = torch.from_numpy(world) @ capture.world_from_file[:3, :3].T + capture.world_from_file[:3, 3]
    depths = []
    for c2w in poses:
        cam = (points - c2w[:3, 3]) @ c2w[:3, :3]
        z = -cam[:, 2]
        u = 14.0 * cam[:, 0] / z + 8.0
        v = -14.0 * cam[:, 1] / z + 6.0
        depths.append(z[(z > 0) & (u >= 0) & (u <= 16) & (v >= 0) & (v <= 12)])
    depths = torch.cat(depths)
    assert abs(float(torch.quantile(depths, 0.05)) - 1.0) < 1e-6
    assert capture.near < 1.0 < capture.far
    assert (depths >= capture.near).double().mean() > 0.99 and (depths <= capture.far).double().mean() > 0.99
    assert read_colmap(root, scene_type="360").scene_type == "360"  # the rule can be overridden
    # without points3D: scaled so that the cameras' RMS distance from their mean is 0.1; near 1, far 100
    (sparse / "points3D.txt").unlink()
    capture = read_colmap(root)
    centres = capture.poses[:, :3, 3]
    assert capture.scene_type == "forward" and (capture.near, capture.far) == (1.0, 100.0)
    assert abs(float((centres - centres.mean(0)).norm(dim=-1).pow(2).mean().sqrt()) - 0.1) < 1e-9


def _small_rotation(rng) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = math.radians(rng.uniform(0, 5))
    kx = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


def test_no_points_falls_back_to_camera_distances(colmap_bin, tmp_path):
    root = _copy_capture(colmap_bin, tmp_path / "nopoints")
    (root / "sparse" / "0" / "points3D.bin").unlink()
    capture = read_colmap(root)
    distances = capture.poses[:, :3, 3].norm(dim=-1)
    assert capture.scene_type == "360"
    assert math.isclose(capture.near, 0.05 * float(distances.min()))
    assert math.isclose(capture.far, 2.0 * float(distances.max()))


def test_model_in_sparse_and_sparse_dir_and_text_fallback(colmap_bin, tmp_path):
    root = _copy_capture(colmap_bin, tmp_path / "flat")
    reference = read_colmap(colmap_bin)
    for f in (root / "sparse" / "0").iterdir():  # the model directly in sparse/
        f.rename(root / "sparse" / f.name)
    (root / "sparse" / "0").rmdir()
    assert torch.equal(read_colmap(root).poses, reference.poses)
    (root / "custom").mkdir()
    for f in (root / "sparse").iterdir():
        f.rename(root / "custom" / f.name)
    assert torch.equal(read_colmap(root, sparse_dir="custom").poses, reference.poses)
    # .txt next to .bin: the .bin is read (a broken .txt is never opened)
    (root / "custom" / "cameras.txt").write_text("garbage\n")
    (root / "custom" / "images.txt").write_text("garbage\n")
    assert torch.equal(read_colmap(root, sparse_dir="custom").poses, reference.poses)


def test_downscaled_images_scale_the_intrinsics(colmap_bin, tmp_path):
    root = _copy_capture(colmap_bin, tmp_path / "half")
    (root / "images_2").mkdir()
    for p in (root / "images").iterdir():
        Image.open(p).resize((W // 2, H // 2)).save(root / "images_2" / p.name)
    full, half = read_colmap(root), read_colmap(root, images_dir="images_2")
    assert (half.height, half.width) == (H // 2, W // 2)
    assert torch.allclose(half.intrinsics, full.intrinsics * 0.5)


def test_several_cameras_of_one_size_are_allowed(colmap_bin, tmp_path, capsys):
    root = _copy_capture(colmap_bin, tmp_path / "two")
    sparse = root / "sparse" / "0"
    cam = read_cameras(sparse / "cameras.bin")[1]
    other = ColmapCamera(2, "SIMPLE_RADIAL", cam.width, cam.height, np.array([cam.params[0] * 1.1, 12.0, 10.0, -0.05]))
    write_cameras(sparse / "cameras.bin", [cam, other])
    images = read_images(sparse / "images.bin")
    images[3].camera_id = 2
    write_images(sparse / "images.bin", images)
    capture = read_colmap(root)
    k = [p.name for p in capture.image_paths].index(images[3].name)
    assert math.isclose(float(capture.intrinsics[k, 0]), cam.params[0] * 1.1)
    assert float(capture.distortion[k, 0]) == -0.05 and not capture.distortion[k - 1].any()


# ------------------------------------------------------------------------------------------ bad inputs
def _copy_capture(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def _raises(root: Path, *fragments: str, capsys, **kwargs) -> str:
    """``python -m nerf_lab.tools.check_data colmap ROOT [option=value]`` refuses ``root`` in one line holding
    every fragment."""
    message = reader_error("colmap", root, *(f"{k}={v}" for k, v in kwargs.items()), capsys=capsys)
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    return message


def _text_capture(colmap_bin: Path, dst: Path) -> Path:
    """A copy of the capture with its model converted to text (easy to break by hand)."""
    root = _copy_capture(colmap_bin, dst)
    sparse = root / "sparse" / "0"
    write_cameras(sparse / "cameras.txt", read_cameras(sparse / "cameras.bin"))
    write_images(sparse / "images.txt", read_images(sparse / "images.bin"))
    write_points3d(sparse / "points3D.txt", read_points3d(sparse / "points3D.bin"))
    for name in ("cameras", "images", "points3D"):
        (sparse / f"{name}.bin").unlink()
    return root


def test_missing_root_and_missing_model(tmp_path, capsys):
    message = _raises(tmp_path / "nowhere", "COLMAP capture dir", capsys=capsys)
    assert message.startswith(str(tmp_path / "nowhere"))
    (tmp_path / "a_file").write_text("not a dir")
    assert _raises(tmp_path / "a_file", capsys=capsys) == (
        f"{tmp_path / 'a_file'}: is a file, not a COLMAP capture dir (holding images/ and sparse/0/ with "
        f"cameras.bin/images.bin or .txt)")
    (tmp_path / "empty" / "images").mkdir(parents=True)
    message = _raises(tmp_path / "empty", "no COLMAP model", "cameras.bin/images.bin or .txt",
                      str(tmp_path / "empty" / "sparse" / "0"), capsys=capsys)
    assert message.startswith(str(tmp_path / "empty" / "sparse" / "0"))
    (tmp_path / "empty" / "sparse" / "0").mkdir(parents=True)
    (tmp_path / "empty" / "sparse" / "0" / "cameras.bin").write_bytes(struct.pack("<Q", 0))  # images.bin missing
    _raises(tmp_path / "empty", "no COLMAP model", capsys=capsys)


def test_unknown_camera_model_name(colmap_bin, tmp_path, capsys):
    root = _text_capture(colmap_bin, tmp_path / "t")
    path = root / "sparse" / "0" / "cameras.txt"
    path.write_text(path.read_text().replace(" PINHOLE ", " PINHOLE_X "))
    message = _raises(root, "camera 1", "'PINHOLE_X'", "SIMPLE_PINHOLE", "OPENCV", capsys=capsys)
    assert message.startswith(str(path))


def test_unknown_camera_model_id(colmap_bin, tmp_path, capsys):
    root = _copy_capture(colmap_bin, tmp_path / "b")
    path = root / "sparse" / "0" / "cameras.bin"
    data = bytearray(path.read_bytes())
    data[12:16] = struct.pack("<i", 42)  # camera 0's model id: after the count (8) and its id (4)
    path.write_bytes(bytes(data))
    message = _raises(root, "camera 1", "42", "SIMPLE_PINHOLE", "OPENCV", capsys=capsys)
    assert message.startswith(str(path))


@pytest.mark.parametrize("model, n, detail", [
    ("OPENCV_FISHEYE", 8, "has camera model 'OPENCV_FISHEYE', which nerf_lab does not support: expected one of "),
    ("FULL_OPENCV", 12, "is FULL_OPENCV with rational distortion (k4, k5, k6 = [1.0, 1.0, 1.0]), expected k4 = k5 = "
                        "k6 = 0: nerf_lab supports "),
    ("FOV", 5, "has camera model 'FOV', which nerf_lab does not support: expected one of "),
])
def test_unsupported_camera_models_are_refused(colmap_bin, tmp_path, capsys, model, n, detail):
    root = _copy_capture(colmap_bin, tmp_path / "c")
    sparse = root / "sparse" / "0"
    write_cameras(sparse / "cameras.bin", [ColmapCamera(7, model, W, H, np.ones(n))])
    images = read_images(sparse / "images.bin")
    for im in images.values():
        im.camera_id = 7
    write_images(sparse / "images.bin", images)
    message = _raises(root, detail, "SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV, FULL_OPENCV",
                      capsys=capsys)
    assert message.startswith(f"{sparse / 'cameras.bin'}: camera 7 "), message


def test_unsupported_camera_model_in_a_capture(colmap_bin, tmp_path, capsys):
    root = _copy_capture(colmap_bin, tmp_path / "fisheye")
    path = root / "sparse" / "0" / "cameras.bin"
    cam = read_cameras(path)[1]
    write_cameras(path, [ColmapCamera(1, "OPENCV_FISHEYE", cam.width, cam.height, np.r_[cam.params, 0.1, 0, 0, 0])])
    message = _raises(root, "camera 1", "OPENCV_FISHEYE", "SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV", capsys=capsys)
    assert message.startswith(str(path))


def test_image_missing_from_images_dir(colmap_bin, tmp_path, capsys):
    root = _copy_capture(colmap_bin, tmp_path / "missing")
    victim = sorted((root / "images").iterdir())[3]
    victim.unlink()
    message = _raises(root, victim.name, "missing", str(victim), capsys=capsys)
    assert message.startswith(str(root / "sparse" / "0" / "images.bin"))


def test_image_with_unknown_camera_id(colmap_bin, tmp_path, capsys):
    root = _copy_capture(colmap_bin, tmp_path / "camid")
    path = root / "sparse" / "0" / "images.bin"
    images = read_images(path)
    images[2].camera_id = 9
    write_images(path, images)
    message = _raises(root, "camera 9", "cameras.bin", "[1]", images[2].name, capsys=capsys)
    assert message.startswith(str(path))


@pytest.mark.parametrize("field, index", [("qvec", 1), ("tvec", 6)])
def test_non_finite_pose(colmap_bin, tmp_path, field, index, capsys):
    root = _text_capture(colmap_bin, tmp_path / field)
    path = root / "sparse" / "0" / "images.txt"
    lines = path.read_text().splitlines()
    first = next(i for i, line in enumerate(lines) if line and not line.startswith("#"))
    tokens = lines[first].split()
    tokens[index] = "nan"
    lines[first] = " ".join(tokens)
    path.write_text("\n".join(lines) + "\n")
    message = _raises(root, field, "non-finite", "image 1", capsys=capsys)
    assert message.startswith(str(path))


def test_zero_quaternion(colmap_bin, tmp_path, capsys):
    root = _copy_capture(colmap_bin, tmp_path / "q0")
    path = root / "sparse" / "0" / "images.bin"
    images = read_images(path)
    images[1].qvec = np.zeros(4)
    write_images(path, images)
    assert _raises(root, "qvec", "non-zero quaternion", capsys=capsys).startswith(str(path))


def test_zero_images(colmap_bin, tmp_path, capsys):
    root = _copy_capture(colmap_bin, tmp_path / "none")
    path = root / "sparse" / "0" / "images.bin"
    write_images(path, [])
    assert _raises(root, "no images", "at least one", capsys=capsys).startswith(str(path))


@pytest.mark.parametrize("name", ["cameras.bin", "images.bin", "points3D.bin"])
def test_truncated_binary_files(colmap_bin, tmp_path, name, capsys):
    """Cut anywhere (in a count, inside a record, inside a name or a track), a binary file is a clear
    DatasetFormatError naming it, never a struct.error."""
    root = _copy_capture(colmap_bin, tmp_path / "cut")
    path = root / "sparse" / "0" / name
    data = path.read_bytes()
    for cut in sorted({0, 3, 8, 9, 20, 31, 40, 70, 75, len(data) // 2, len(data) - 1}):
        if cut >= len(data):
            continue
        path.write_bytes(data[:cut])
        message = _raises(root, "truncated", capsys=capsys)
        assert message.startswith(str(path)), message
    path.write_bytes(data + b"\x00\x01")  # and bytes after the last record
    assert _raises(root, "after the last record", capsys=capsys).startswith(str(path))


def test_malformed_text_lines(colmap_bin, tmp_path, capsys):
    root = _text_capture(colmap_bin, tmp_path / "txt")
    cams = root / "sparse" / "0" / "cameras.txt"
    good = cams.read_text()
    cams.write_text(good.replace(" PINHOLE 24 20 ", " PINHOLE 24 twenty "))
    assert _raises(root, "line 4", "CAMERA_ID MODEL WIDTH HEIGHT", capsys=capsys).startswith(str(cams))
    cams.write_text(good.rstrip("\n").rsplit(" ", 1)[0] + "\n")  # a parameter short
    assert _raises(root, "3 parameters, expected 4", capsys=capsys).startswith(str(cams))
    cams.write_text(good)
    images = root / "sparse" / "0" / "images.txt"
    lines = images.read_text().splitlines()
    lines[5] = lines[5] + " 1.0"  # keypoints not in triples
    images.write_text("\n".join(lines) + "\n")
    assert _raises(root, "line 6", "triples", capsys=capsys).startswith(str(images))


def test_images_of_different_sizes(colmap_bin, tmp_path, capsys):
    root = _copy_capture(colmap_bin, tmp_path / "sizes")
    sparse = root / "sparse" / "0"
    cam = read_cameras(sparse / "cameras.bin")[1]
    write_cameras(sparse / "cameras.bin", [cam, ColmapCamera(2, "PINHOLE", 30, 20, np.array([30.0, 30.0, 15.0, 10.0]))])
    images = read_images(sparse / "images.bin")
    images[4].camera_id = 2
    write_images(sparse / "images.bin", images)
    Image.new("RGB", (30, 20)).save(root / "images" / images[4].name)
    first = sorted(im.name for im in images.values())[0]
    message = _raises(root, images[4].name, first, "30x20", "24x20", "one size", capsys=capsys)
    assert message.startswith(str(sparse / "images.bin"))


def test_bad_scene_type_is_a_config_error(colmap_bin, capsys):
    assert _raises(colmap_bin, capsys=capsys, scene_type="object") == (
        "data.scene_type must be auto, forward or 360 for a COLMAP capture, got 'object'")


@pytest.mark.parametrize("suffix", [".bin", ".txt"])
def test_duplicate_ids(colmap_bin, tmp_path, capsys, suffix):
    root = _text_capture(colmap_bin, tmp_path / "t") if suffix == ".txt" else _copy_capture(colmap_bin, tmp_path / "b")
    sparse = root / "sparse" / "0"
    where = "line 5: " if suffix == ".txt" else ""  # the second camera / image (after the header comments)
    cameras = sparse / f"cameras{suffix}"
    good_cameras = cameras.read_bytes()
    (cam,) = read_cameras(cameras).values()
    write_cameras(cameras, [cam, ColmapCamera(cam.id, "PINHOLE", W, H, np.array([30.0, 30.0, 12.0, 10.0]))])
    assert _raises(root, capsys=capsys) == f"{cameras}: {where}camera id {cam.id} appears twice, expected unique ids"
    cameras.write_bytes(good_cameras)
    images_path = sparse / f"images{suffix}"
    images = list(read_images(images_path).values())
    images[3].id = images[0].id
    write_images(images_path, images)
    where = "line 11: " if suffix == ".txt" else ""  # the fourth image's first line (two lines per image)
    assert _raises(root, capsys=capsys) == (
        f"{images_path}: {where}image id {images[0].id} appears twice, expected unique ids")


@pytest.mark.parametrize("width, height", [(0, H), (W, 0)])
def test_camera_of_no_pixels(colmap_bin, tmp_path, capsys, width, height):
    root = _copy_capture(colmap_bin, tmp_path / "zero")
    path = root / "sparse" / "0" / "cameras.bin"
    (cam,) = read_cameras(path).values()
    write_cameras(path, [ColmapCamera(cam.id, cam.model, width, height, cam.params)])
    assert _raises(root, capsys=capsys) == (
        f"{path}: camera {cam.id} is {width}x{height} pixels, expected a positive width and height")


@pytest.mark.parametrize("params", [[-30.0, 30.0, 12.0, 10.0], [30.0, 0.0, 12.0, 10.0]])
def test_camera_with_a_non_positive_focal_length(colmap_bin, tmp_path, capsys, params):
    root = _copy_capture(colmap_bin, tmp_path / "focal")
    path = root / "sparse" / "0" / "cameras.bin"
    write_cameras(path, [ColmapCamera(1, "PINHOLE", W, H, np.array(params))])
    assert _raises(root, capsys=capsys) == (
        f"{path}: camera 1 has focal lengths {params[:2]}, expected positive numbers of pixels")


def test_short_text_lines(colmap_bin, tmp_path, capsys):
    """A camera, image or 3-D point line with too few values names its file, line and the expected layout."""
    root = _text_capture(colmap_bin, tmp_path / "txt")
    sparse = root / "sparse" / "0"
    cameras = sparse / "cameras.txt"
    good = cameras.read_text()
    lines = good.splitlines()
    lines[3] = " ".join(lines[3].split()[:3])  # CAMERA_ID MODEL WIDTH: no HEIGHT
    cameras.write_text("\n".join(lines) + "\n")
    assert _raises(root, capsys=capsys) == (
        f"{cameras}: line 4: expected 'CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]', got '1 PINHOLE {W}'")
    cameras.write_text(good)
    images = sparse / "images.txt"
    good = images.read_text()
    lines = good.splitlines()
    short = " ".join(lines[4].split()[:9])  # no NAME
    lines[4] = short
    images.write_text("\n".join(lines) + "\n")
    assert _raises(root, capsys=capsys) == (
        f"{images}: line 5: expected 'IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME', got {short[:80]!r}")
    images.write_text(good)
    points = sparse / "points3D.txt"
    lines = points.read_text().splitlines()
    lines[3] += " 5"  # a track pair cut in half
    points.write_text("\n".join(lines) + "\n")
    n = len(lines[3].split())
    assert n % 2 == 1
    assert _raises(root, capsys=capsys) == (
        f"{points}: line 4: expected 'POINT3D_ID X Y Z R G B ERROR TRACK[]' with TRACK as (IMAGE_ID POINT2D_IDX) "
        f"pairs, got {n} values")


def test_model_files_that_are_not_text(colmap_bin, tmp_path, capsys):
    root = _copy_capture(colmap_bin, tmp_path / "bytes")
    path = root / "sparse" / "0" / "images.bin"
    images = read_images(path)
    first = images[min(images)]
    data = path.read_bytes()
    name = first.name.encode() + b"\x00"
    assert data.count(name) == 1
    start = data.index(name)
    bad = b"\xff" + name[1:-1]  # the first byte of a name is no UTF-8 text
    path.write_bytes(data.replace(name, bad + b"\x00"))
    assert _raises(root, capsys=capsys) == (
        f"{path}: the name of image {first.id} at byte {start} is not UTF-8 text: {bad[:40]!r}")
    text = _text_capture(colmap_bin, tmp_path / "text")
    cameras = text / "sparse" / "0" / "cameras.txt"
    cameras.write_bytes(b"1 PINHOLE 24 20 \xff\xfe\n")
    assert _raises(text, capsys=capsys) == (
        f"{cameras}: not a text file (not UTF-8), expected COLMAP's text format")


@pytest.mark.skipif(not Path("/proc/self/mem").is_file(), reason="needs Linux's /proc/self/mem")
def test_unreadable_model_file(colmap_bin, tmp_path, capsys):
    root = _copy_capture(colmap_bin, tmp_path / "unreadable")
    path = root / "sparse" / "0" / "cameras.bin"
    path.unlink()
    path.symlink_to("/proc/self/mem")  # a file whose read fails (EIO), even for root
    message = _raises(root, capsys=capsys)
    assert message.startswith(f"{path}: cannot read the file (") and message.endswith(")"), message
    assert len(message) > len(f"{path}: cannot read the file ()"), message  # the OS's reason is given


def test_image_file_not_a_scaled_copy_of_its_camera(colmap_bin, tmp_path, capsys):
    root = _copy_capture(colmap_bin, tmp_path / "stretched")
    sparse = root / "sparse" / "0"
    images = read_images(sparse / "images.bin")
    victim = images[3]
    Image.new("RGB", (W + 6, H)).save(root / "images" / victim.name)  # wider, not taller: not uniform
    assert _raises(root, capsys=capsys) == (
        f"{sparse / 'images.bin'}: image {victim.id} ('{victim.name}'): image file {root / 'images' / victim.name} "
        f"is {W + 6}x{H} pixels, but its camera 1 in {sparse / 'cameras.bin'} is {W}x{H}: expected that size or a "
        f"uniformly scaled copy")


def test_image_file_that_is_no_image(colmap_bin, tmp_path, capsys):
    root = _copy_capture(colmap_bin, tmp_path / "garbage")
    images = read_images(root / "sparse" / "0" / "images.bin")
    victim = images[2]
    (root / "images" / victim.name).write_bytes(b"not a png at all")
    message = _raises(root, capsys=capsys)
    prefix = (f"{root / 'sparse' / '0' / 'images.bin'}: image {victim.id} ('{victim.name}'): image "
              f"{root / 'images' / victim.name} is not an image file Pillow can read (")
    assert message.startswith(prefix) and message.endswith(")") and len(message) > len(prefix) + 1, message


def test_write_colmap_refuses_a_model_that_cannot_hold_the_lens(blender_scene, tmp_path):
    with pytest.raises(ValueError, match="cannot hold distortion"):
        write_colmap(blender_scene, tmp_path / "x", model="SIMPLE_RADIAL", distortion=LENS)
    out = write_colmap(blender_scene, tmp_path / "radial", model="RADIAL", distortion=(-0.2, 0.05, 0, 0), n_points=0)
    (cam,) = read_cameras(out / "sparse" / "0" / "cameras.bin").values()
    assert cam.model == "RADIAL" and np.array_equal(cam.params[3:], [-0.2, 0.05])
    assert len(read_points3d(out / "sparse" / "0" / "points3D.bin")) == 0
