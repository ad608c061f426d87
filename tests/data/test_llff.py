"""The LLFF reader and writer (nerf_lab.data.llff): a simulated Blender scene written as LLFF and read back
gives the Blender reader's rays; LLFF's column order on a hand-made camera; every bad input named. Fast."""

from __future__ import annotations

import copy
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from conftest import reader_error
from PIL import Image

from nerf_lab.engine.cameras import look_at, rays_from_pose
from nerf_lab.data.blender import load_split
from nerf_lab.data.captures import apply_to_poses, holdout_split
from nerf_lab.data.llff import average_pose, classify_scene, read_llff, write_llff
from nerf_lab.data.simulator import simulate_scene

SCENE_DIR = Path(__file__).resolve().parents[2] / "conf" / "scene"
N_TRAIN, N_TEST, RES = 8, 2, 16


@pytest.fixture(scope="module")
def blender_scene(tmp_path_factory) -> Path:
    spec = copy.deepcopy(yaml.safe_load((SCENE_DIR / "default.yaml").read_text()))
    spec["cameras"].update(resolution=RES, views={"train": N_TRAIN, "val": 1, "test": N_TEST})
    return simulate_scene(spec, tmp_path_factory.mktemp("blender") / "scene")


@pytest.fixture(scope="module")
def llff_scene(blender_scene, tmp_path_factory) -> Path:
    return write_llff(blender_scene, tmp_path_factory.mktemp("llff") / "scene")


def blender_views(root: Path, resolution: int | None = None):
    """The Blender reader's train then test views: poses (n, 4, 4), focal, images (n, H, W, 3)."""
    train, test = load_split(root, "train", resolution), load_split(root, "test", resolution)
    assert train.focal == test.focal
    return torch.cat([train.poses, test.poses]), train.focal, torch.cat([train.images, test.images])


def opengl_from_file(path: Path) -> torch.Tensor:
    """poses_bounds.npy's poses in OpenGL columns, (n, 4, 4) float64: [right, up, back] = [c1, -c0, c2]."""
    rows = np.load(path)[:, :15].reshape(-1, 3, 5)
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    poses[:, :3, :4] = np.concatenate([rows[:, :, 1:2], -rows[:, :, 0:1], rows[:, :, 2:4]], axis=2)
    return torch.from_numpy(poses)


def nerf_normalisation(path: Path, bd_factor: float = 0.75) -> np.ndarray:
    """NeRF's load_llff_data (non-spherify) normalisation, transcribed in numpy: (n, 3, 4) poses."""
    def normalize(x):
        return x / np.linalg.norm(x)

    def viewmatrix(z, up, pos):
        vec2 = normalize(z)
        vec0 = normalize(np.cross(up, vec2))
        vec1 = normalize(np.cross(vec2, vec0))
        return np.stack([vec0, vec1, vec2, pos], 1)

    array = np.load(path)
    poses = array[:, :15].reshape(-1, 3, 5)
    poses = np.concatenate([poses[:, :, 1:2], -poses[:, :, 0:1], poses[:, :, 2:]], 2)
    bds = array[:, 15:]
    sc = 1.0 / (bds.min() * bd_factor)
    poses[:, :3, 3] *= sc
    c2w = viewmatrix(poses[:, :3, 2].sum(0), poses[:, :3, 1].sum(0), poses[:, :3, 3].mean(0))
    c2w = np.concatenate([c2w, [[0, 0, 0, 1.0]]], 0)
    full = np.concatenate([poses[:, :3, :4], np.tile([[[0, 0, 0, 1.0]]], (len(poses), 1, 1))], 1)
    return (np.linalg.inv(c2w) @ full)[:, :3, :4]


# --------------------------------------------------------------------------------------- the round trip
@pytest.mark.parametrize("factor", [1, 2])
def test_round_trip_gives_the_blender_rays(blender_scene, tmp_path, factor):
    root = write_llff(blender_scene, tmp_path / "llff", factor=factor)
    names = sorted(p.name for p in (root / ("images" if factor == 1 else f"images_{factor}")).iterdir())
    assert names == [f"image{k:03d}.png" for k in range(N_TRAIN + N_TEST)]
    capture = read_llff(root)
    size = RES // factor
    assert (capture.height, capture.width) == (size, size)
    poses_b, focal_b, images_b = blender_views(blender_scene, size)
    m = capture.world_from_file
    rotation = m[:3, :3] / torch.linalg.det(m[:3, :3]).abs() ** (1 / 3)
    for k in range(N_TRAIN + N_TEST):  # view k is train k, then test k - N_TRAIN
        o_b, d_b = rays_from_pose(poses_b[k], size, size, focal_b)
        o, d = rays_from_pose(capture.poses[k], size, size, capture.intrinsics[k])
        o_mapped = (o_b.double() @ m[:3, :3].T + m[:3, 3]).float()
        d_mapped = d_b.double() @ rotation.T
        d_mapped = (d_mapped / d_mapped.norm(dim=-1, keepdim=True)).float()
        torch.testing.assert_close(o, o_mapped, atol=1e-5, rtol=0)
        torch.testing.assert_close(d, d_mapped, atol=1e-5, rtol=0)
    # the images are the Blender reader's (blended on white, same resize), to 8-bit rounding
    pixels = torch.stack([torch.from_numpy(np.asarray(Image.open(p), dtype=np.float32) / 255)
                          for p in capture.image_paths])
    assert pixels.shape == (N_TRAIN + N_TEST, size, size, 3)
    assert float((pixels - images_b).abs().max()) <= 0.5 / 255 + 1e-6
    # hwf at the full-size frames, as LLFF writes it; the reader scales the focal to the images read
    hwf = np.load(root / "poses_bounds.npy")[:, :15].reshape(-1, 3, 5)[:, :, 4]
    np.testing.assert_allclose(hwf[:, :2], [[RES, RES]] * len(hwf))
    torch.testing.assert_close(capture.intrinsics[:, 0], torch.full((len(hwf),), focal_b, dtype=torch.float64))
    torch.testing.assert_close(capture.intrinsics[:, 2:], torch.full((len(hwf), 2), size / 2, dtype=torch.float64))


def test_normalisation_is_nerfs_and_is_world_from_file(llff_scene):
    path = llff_scene / "poses_bounds.npy"
    capture = read_llff(llff_scene)
    file_poses = opengl_from_file(path)
    torch.testing.assert_close(apply_to_poses(capture.world_from_file, file_poses), capture.poses,
                               atol=1e-12, rtol=0)
    np.testing.assert_allclose(capture.poses[:, :3, :4].numpy(), nerf_normalisation(path), atol=1e-12)
    # recentred: the average pose is the identity
    torch.testing.assert_close(average_pose(capture.poses), torch.eye(4, dtype=torch.float64), atol=1e-12, rtol=0)
    # rigid: orthonormal rotations with det +1
    rotations = capture.poses[:, :3, :3]
    identity = torch.eye(3, dtype=torch.float64).expand(10, 3, 3)
    torch.testing.assert_close(rotations.transpose(1, 2) @ rotations, identity, atol=1e-12, rtol=0)
    torch.testing.assert_close(torch.linalg.det(rotations), torch.ones(10, dtype=torch.float64))
    # nearest bound scaled to 1 / bd_factor: near = 0.9 of it, far = the farthest bound alike
    bounds = np.load(path)[:, 15:]
    sc = 1 / (bounds.min() * 0.75)
    assert bounds.min() * sc == pytest.approx(1 / 0.75)
    assert capture.near == pytest.approx(0.9 / 0.75) and capture.far == pytest.approx(bounds.max() * sc)
    # without recentring the similarity is the scale alone
    plain = read_llff(llff_scene, recentre=False, bd_factor=0.5)
    expected = torch.diag(torch.tensor([1, 1, 1, 0.0], dtype=torch.float64)) / (bounds.min() * 0.5)
    expected[3, 3] = 1.0
    torch.testing.assert_close(plain.world_from_file, expected)
    torch.testing.assert_close(apply_to_poses(plain.world_from_file, file_poses), plain.poses)
    # LLFF's split: every 8th view held out
    assert capture.splits == holdout_split(10, 8)
    assert capture.splits["test"] == [0, 8] and capture.splits["train"] == [1, 2, 3, 4, 5, 6, 7, 9]
    assert read_llff(llff_scene, llffhold=3).splits["test"] == [0, 3, 6, 9]
    # an orbit around the scene is not forward-facing
    assert capture.scene_type == "360"
    assert capture.source == path and capture.distortion is None


def test_bounds_from_exact_depth_and_without_it(blender_scene, llff_scene, tmp_path):
    bounds = np.load(llff_scene / "poses_bounds.npy")[:, 15:]
    poses, focal, _ = blender_views(blender_scene)
    depths = [np.load(blender_scene / split / f"r_{k}_depth.npy")
              for split, n in (("train", N_TRAIN), ("test", N_TEST)) for k in range(n)]
    for k, depth in enumerate(depths):  # z-depth of the surface points o + t d, along the camera's -z
        origins, dirs = rays_from_pose(poses[k], RES, RES, focal)
        points = origins.double() + torch.from_numpy(depth).double()[..., None] * dirs.double()
        camera = (points - poses[k, :3, 3].double()) @ poses[k, :3, :3].double()
        z = -camera[..., 2][torch.from_numpy(depth > 0)]
        np.testing.assert_allclose(bounds[k], [float(z.min()), float(z.max())], rtol=1e-5)
    # without the depth maps: the camera's distance (the orbit radius 4) ± 1.5
    bare = tmp_path / "bare"
    shutil.copytree(blender_scene, bare, ignore=shutil.ignore_patterns("*_depth.npy"))
    np.testing.assert_allclose(np.load(write_llff(bare, tmp_path / "llff") / "poses_bounds.npy")[:, 15:],
                               [[2.5, 5.5]] * (N_TRAIN + N_TEST), atol=1e-9)


def test_writer_refuses_an_existing_capture_and_a_factor_not_dividing(blender_scene, llff_scene, tmp_path):
    with pytest.raises(FileExistsError, match="already holds an LLFF capture"):
        write_llff(blender_scene, llff_scene)
    with pytest.raises(ValueError, match="factor 3 does not divide"):
        write_llff(blender_scene, tmp_path / "x", factor=3)


# ----------------------------------------------------------------------------------------- hand-made files
def write_capture(root: Path, rows: np.ndarray, n_images: int | None = None, dir_name: str = "images_8",
                  size: tuple[int, int] = (8, 6), suffix: str = ".png") -> Path:
    """An LLFF dir: ``rows`` saved as poses_bounds.npy and ``n_images`` (default: one per row) W x H images."""
    root.mkdir(parents=True, exist_ok=True)
    np.save(root / "poses_bounds.npy", rows)
    image_dir = root / dir_name
    image_dir.mkdir(exist_ok=True)
    for k in range(len(rows) if n_images is None else n_images):
        Image.new("RGB", size, (k, 0, 0)).save(image_dir / f"image{k:03d}{suffix}",
                                               format="PNG" if suffix.lower() == ".png" else "JPEG")
    return root


def llff_row(down, right, back, centre, h=60.0, w=80.0, focal=100.0, near=2.0, far=10.0) -> np.ndarray:
    c2w = np.stack([down, right, back, centre], axis=1).astype(np.float64)
    return np.concatenate([np.concatenate([c2w, [[h], [w], [focal]]], axis=1).reshape(15), [near, far]])


#: A camera at (0, -5, 0) looking along +y with +z up: LLFF's [down, right, back] = [-z, +x, -y].
DOWN, RIGHT, BACK = [0, 0, -1.0], [1.0, 0, 0], [0, -1.0, 0]


def forward_rows(n: int = 3) -> np.ndarray:
    return np.stack([llff_row(DOWN, RIGHT, BACK, [0.3 * k, -5.0, 0.0], near=2.0 + k, far=10.0) for k in range(n)])


def test_llff_columns_become_opengl(tmp_path):
    root = write_capture(tmp_path / "cap", forward_rows())
    capture = read_llff(root, recentre=False)
    sc = 1 / (2.0 * 0.75)
    expected = look_at(torch.tensor([0.0, -5.0, 0.0]), torch.tensor([0.0, 0.0, 0.0]))  # right x, up z, back -y
    torch.testing.assert_close(capture.poses[0, :3, :3], expected[:3, :3])
    torch.testing.assert_close(capture.poses[0, :3, 0], torch.tensor(RIGHT, dtype=torch.float64))
    torch.testing.assert_close(capture.poses[0, :3, 1], -torch.tensor(DOWN, dtype=torch.float64))
    torch.testing.assert_close(capture.poses[0, :3, 2], torch.tensor(BACK, dtype=torch.float64))
    torch.testing.assert_close(capture.poses[:, :3, 3], torch.tensor([[0.3 * k * sc, -5.0 * sc, 0.0] for k in range(3)],
                                                                    dtype=torch.float64))
    # hwf (60, 80, 100) at the original size; images 8x6: the focal scaled by 8/80, centred principal point
    assert (capture.height, capture.width) == (6, 8)
    torch.testing.assert_close(capture.intrinsics, torch.tensor([[10.0, 10.0, 4.0, 3.0]] * 3, dtype=torch.float64))
    assert capture.near == pytest.approx(0.9 / 0.75) and capture.far == pytest.approx(10.0 * sc)
    assert capture.scene_type == "forward"
    # recentred: every camera faces the average one's way, so every rotation is the identity
    recentred = read_llff(root)
    torch.testing.assert_close(recentred.poses[:, :3, :3], torch.eye(3, dtype=torch.float64).expand(3, 3, 3))
    torch.testing.assert_close(recentred.poses[:, :3, 3].mean(0), torch.zeros(3, dtype=torch.float64))


def test_scene_type_rule():
    ahead = look_at(torch.tensor([0.0, -5.0, 0.0]), torch.tensor([0.0, 0.0, 0.0]))
    behind = look_at(torch.tensor([0.0, 5.0, 0.0]), torch.tensor([0.0, 0.0, 0.0]))  # looks the other way
    assert classify_scene(torch.stack([ahead] * 9)) == "forward"
    assert classify_scene(torch.stack([ahead] * 9 + [behind])) == "360"  # one camera > 90° off the mean
    # an orbit at 31° elevation: every camera looks down, 59° off the mean, but from all around the scene
    orbit = [look_at(torch.tensor([math.cos(a), math.sin(a), 0.6]) * 3, torch.zeros(3)) for a in np.linspace(0, 6, 8)]
    assert classify_scene(torch.stack(orbit)) == "360"
    # seen from 63° above, the directions stay within ~27° of the mean: forward (NDC about the average camera)
    top = [look_at(torch.tensor([math.cos(a), math.sin(a), 2.0]) * 3, torch.zeros(3)) for a in np.linspace(0, 6, 8)]
    assert classify_scene(torch.stack(top)) == "forward"


def test_image_dir_choice(tmp_path):
    rows = forward_rows(2)
    both = write_capture(tmp_path / "a", rows, dir_name="images_4")
    write_capture(both, rows, dir_name="images_2", size=(16, 12))
    assert read_llff(both).image_paths[0].parent.name == "images_2"  # the smallest factor
    assert read_llff(both, factor=4).width == 8
    write_capture(both, rows, dir_name="images", size=(80, 60))
    assert read_llff(both).width == 80 and read_llff(both, factor=1).width == 80  # images/ first
    # names sorted, .png/.jpg/.jpeg in any case; other files ignored
    mixed = write_capture(tmp_path / "b", forward_rows(3), n_images=0, dir_name="images")
    for name, fmt in (("b.JPG", "JPEG"), ("a.png", "PNG"), ("c.jpeg", "JPEG")):
        Image.new("RGB", (8, 6)).save(mixed / "images" / name, format=fmt)
    (mixed / "images" / "notes.txt").write_text("x")
    assert [p.name for p in read_llff(mixed).image_paths] == ["a.png", "b.JPG", "c.jpeg"]


# ------------------------------------------------------------------------------------------------ bad input
#: /proc/self/mem opens as a regular file, but reading it at offset 0 fails (EIO) even as root.
UNREADABLE = Path("/proc/self/mem")
PB_EXPECTED = "an (n, 17) array written by numpy.save: per image a flattened 3x5 [R | t | hwf] and near, far"


def bad(tmp_path: Path, rows=None, **kwargs) -> Path:
    return write_capture(tmp_path / "cap", forward_rows() if rows is None else rows, **kwargs)


def fails(root: Path, pattern: str, capsys, *options: str) -> str:
    """``python -m nerf_lab.tools.check_data llff ROOT [options]`` exits with status 2 and one line ``error: <message>``,
    the message matching ``pattern`` (a regex); returns the message."""
    message = reader_error("llff", root, *options, capsys=capsys)
    assert re.search(pattern, message), message
    return message


@pytest.mark.parametrize("option, expected", [
    ("factor=0", "data.factor must be a whole number >= 1 or null, got 0"),
    ("factor=2.5", "data.factor must be a whole number >= 1 or null, got 2.5"),
    ("factor=true", "data.factor must be a whole number >= 1 or null, got True"),
    ("factor='4'", "data.factor must be a whole number >= 1 or null, got '4'"),
    ("bd_factor=0", "data.bd_factor must be a finite number > 0, got 0"),
    ("bd_factor=-0.75", "data.bd_factor must be a finite number > 0, got -0.75"),
    ("bd_factor=.nan", "data.bd_factor must be a finite number > 0, got nan"),
    ("bd_factor=abc", "data.bd_factor must be a finite number > 0, got 'abc'"),
    ("factor=abc", "data.factor must be a whole number >= 1 or null, got 'abc'"),
])
def test_bad_reader_option_is_a_config_error(tmp_path, capsys, option, expected):
    assert reader_error("llff", bad(tmp_path), option, capsys=capsys) == expected


def test_root_missing_or_a_file(tmp_path, capsys):
    fails(tmp_path / "nowhere", r"nowhere: data dir not found \(expected an LLFF capture dir", capsys)
    (tmp_path / "file").write_text("x")
    fails(tmp_path / "file", "file: is a file, not a data dir", capsys)


def test_poses_bounds_missing_not_npy_or_wrong_shape(tmp_path, capsys):
    root = bad(tmp_path)
    (root / "poses_bounds.npy").unlink()
    fails(root, r"poses_bounds.npy: file not found", capsys)
    (root / "poses_bounds.npy").write_text("1 2 3")
    fails(root, r"poses_bounds.npy: is not a .npy file, expected an \(n, 17\) array", capsys)
    np.save(root / "poses_bounds.npy", forward_rows()[:, :15])
    fails(root, r"poses_bounds.npy: holds an array of shape \(3, 15\), expected an \(n, 17\)", capsys)
    np.save(root / "poses_bounds.npy", forward_rows()[0])
    fails(root, r"poses_bounds.npy: holds an array of shape \(17,\)", capsys)
    np.save(root / "poses_bounds.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    fails(root, r"poses_bounds.npy: is not a readable .npy array", capsys)


def test_poses_bounds_a_directory_or_unreadable(tmp_path, capsys):
    root = bad(tmp_path)
    path = root / "poses_bounds.npy"
    path.unlink()
    path.mkdir()
    assert reader_error("llff", root, capsys=capsys) == f"{path}: is a directory, expected {PB_EXPECTED}"
    if not UNREADABLE.is_file():
        pytest.skip("needs Linux's /proc/self/mem for a file that cannot be read")
    path.rmdir()
    path.symlink_to(UNREADABLE)
    assert reader_error("llff", root, capsys=capsys) == f"{path}: cannot read the file (Input/output error)"


@pytest.mark.parametrize("values", [forward_rows() > 0, forward_rows() + 0j, forward_rows().astype(str)],
                         ids=["bool", "complex", "str"])
def test_poses_bounds_of_non_real_values(tmp_path, capsys, values):
    root = bad(tmp_path)
    np.save(root / "poses_bounds.npy", values)
    assert reader_error("llff", root, capsys=capsys) == (
        f"{root / 'poses_bounds.npy'}: holds {values.dtype} values, expected real numbers: {PB_EXPECTED}")


def test_row_count_differs_from_images(tmp_path, capsys):
    root = bad(tmp_path, rows=forward_rows(20), n_images=19)
    fails(root, r"poses_bounds.npy: poses_bounds.npy has 20 rows but images_8/ holds 19 images", capsys)


@pytest.mark.parametrize("column, value, message", [
    (3, np.nan, r"poses_bounds.npy: the poses and bounds holds a non-finite value \(nan at index \(1, 3\)\)"),
    (16, np.inf, r"poses_bounds.npy: the poses and bounds holds a non-finite value \(inf at index \(1, 16\)\)"),
    (15, 0.0, r"poses_bounds.npy: row 1's near bound \(column 15\) is 0.0, expected positive depth bounds"),
    (16, -1.0, r"poses_bounds.npy: row 1's far bound \(column 16\) is -1.0, expected positive"),
    (14, 0.0, r"poses_bounds.npy: row 1's focal \(column 14\) is 0.0, expected a positive image height, width "
              r"and focal"),
    (9, -80.0, r"poses_bounds.npy: row 1's w \(column 9\) is -80.0"),
    (0, 0.5, r"poses_bounds.npy: row 1's camera-to-world rotation .* is not a rotation"),
])
def test_bad_values(tmp_path, capsys, column, value, message):
    rows = forward_rows()
    rows[1, column] = value
    fails(bad(tmp_path, rows=rows), message, capsys)


def test_mirrored_rotation(tmp_path, capsys):
    rows = np.stack([llff_row(DOWN, [-1.0, 0, 0], BACK, [0, -5.0, 0])] * 2)  # det -1
    fails(bad(tmp_path, rows=rows), r"poses_bounds.npy: row 0's .* det -1\), expected orthonormal columns with det \+1",
          capsys)


def test_aspect_ratio_mismatch(tmp_path, capsys):
    fails(bad(tmp_path, size=(8, 8)), r"poses_bounds.npy: row 0 gives an image of h x w = 60 x 80, but "
                                      r".*image000.png is 8 x 8: expected the images' aspect ratio", capsys)


def test_image_dirs_missing_or_empty(tmp_path, capsys):
    root = bad(tmp_path)
    shutil.rmtree(root / "images_8")
    fails(root, r"cap: no image dir, expected images/ .* or images_<k>/", capsys)
    (root / "images_8").mkdir()
    (root / "images_8" / "readme.txt").write_text("x")
    fails(root, r"images_8: the image dir holds no images \(expected .png, .jpg", capsys)
    fails(root, r"images_4: image dir not found \(data.factor=4 reads images_4/\), the capture has images_8/", capsys,
          "factor=4")
    (root / "images_8" / "image000.png").write_text("not a png")
    (root / "images_8" / "image001.png").write_text("not a png")
    (root / "images_8" / "image002.png").write_text("not a png")
    fails(root, r"image000.png: is not an image file Pillow can read", capsys)
