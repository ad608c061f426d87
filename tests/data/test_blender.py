"""The Blender-format reader on a real-sized layout (800x800 RGBA, camera_angle_x) made in the test."""

from __future__ import annotations

import json
import re

import pytest
import torch
from blender_layout import CAMERA_ANGLE_X, write_sphere_scene
from conftest import reader_error

from nerf_lab.engine.cameras import focal_from_fov
from nerf_lab.data.blender import load_split, read_image, resize_images, target_size


@pytest.fixture(scope="module")
def lego_like(tmp_path_factory):
    return write_sphere_scene(tmp_path_factory.mktemp("blender"), size=800, views={"train": 2, "val": 1, "test": 1})


def test_reads_resizes_and_scales_focal(lego_like):
    views = load_split(lego_like, "train", resolution=100, background=(1.0, 1.0, 1.0))
    assert views.images.shape == (2, 100, 100, 3) and views.poses.shape == (2, 4, 4)
    assert views.focal == pytest.approx(focal_from_fov(CAMERA_ANGLE_X, 800) / 8)
    # corners are empty (alpha 0) and come out as the white background; the centre is the sphere
    torch.testing.assert_close(views.images[0, 0, 0], torch.ones(3))
    assert float(views.alphas[0, 50, 50]) == pytest.approx(1.0)
    assert float(views.images[0, 50, 50, 2]) < 0.5
    black = load_split(lego_like, "train", resolution=100, background=(0.0, 0.0, 0.0))
    torch.testing.assert_close(black.images[0, 0, 0], torch.zeros(3))


def test_missing_file_and_field_name_them(lego_like, tmp_path, capsys):
    """``python -m nerf_lab.tools.check_data blender`` reads train, val, then test: a scene whose train (and val) split
    is fine (a small copy of the layout, 8x8) and lego_like's val (then test) file broken."""
    assert re.search("transforms_train.json: file not found", reader_error("blender", tmp_path, capsys=capsys))
    scene = write_sphere_scene(tmp_path / "scene", size=8, views={"train": 2, "val": 1, "test": 1})
    good_val = (scene / "transforms_val.json").read_text()
    meta = json.loads((lego_like / "transforms_val.json").read_text())
    del meta["camera_angle_x"]
    (scene / "transforms_val.json").write_text(json.dumps(meta))
    message = reader_error("blender", scene, "resolution=8", capsys=capsys)
    assert re.search("transforms_val.json: missing field 'camera_angle_x'", message), message
    (scene / "transforms_val.json").write_text(good_val)
    meta = json.loads((lego_like / "transforms_test.json").read_text())
    meta["frames"][0]["file_path"] = "./test/missing"
    (scene / "transforms_test.json").write_text(json.dumps(meta))
    message = reader_error("blender", scene, "resolution=8", capsys=capsys)
    assert re.search("image './test/missing' not found", message), message


@pytest.mark.parametrize("resolution", [100, None, 1000])  # shrink, native size, enlarge
def test_one_image_at_a_time_is_the_stack_resized_at_once(lego_like, resolution):
    """Blending and resizing each image alone gives, bit for bit, what blending and resizing the split's
    stack of full-size images at once gives."""
    background = (0.2, 0.4, 1.0)
    views = load_split(lego_like, "train", resolution=resolution, background=background)
    frames = json.loads((lego_like / "transforms_train.json").read_text())["frames"]
    rgba = torch.stack([torch.from_numpy(read_image(lego_like / f"{f['file_path']}.png", "test")) for f in frames])
    rgb, alpha = rgba[..., :3].contiguous(), rgba[..., 3:].contiguous()
    height, width = target_size(800, 800, resolution)
    blended = rgb * alpha + torch.tensor(background) * (1.0 - alpha)
    assert torch.equal(views.images, resize_images(blended, height, width).clamp(0.0, 1.0))
    assert torch.equal(views.alphas, resize_images(alpha, height, width)[..., 0])
    assert views.images.shape == (2, height, width, 3) and views.alphas.shape == (2, height, width)
