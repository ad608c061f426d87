"""Contrast preprocessing: the transform, where it applies, where runs are evaluated, bad values."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from conftest import TINY, compose_train
from nerf_lab.data.contrast import ContrastTransform
from nerf_lab.errors import UserInputError
from nerf_lab.training.run import train

QUICK = [*TINY, "data.resolution=32", "system.model.lpips_nets=[]", "system.turntable_frames=0", "trainer.precision=32-true"]


def run(overrides: list[str], out: Path, scene_cache: Path):
    return train(compose_train([*QUICK, *overrides, f"paths.cache_dir={scene_cache}"], out))


def test_gain_1_bias_0_is_the_identity_bit_for_bit():
    x = torch.rand(4, 9, 7, 3, generator=torch.Generator().manual_seed(0))
    identity = ContrastTransform(gain=1.0, bias=0.0)
    assert torch.equal(identity.forward(x), x) and torch.equal(identity.inverse(x), x)
    assert not identity.clipped(x).any()


def test_a_run_with_the_identity_transform_has_the_metrics_of_a_run_without(tmp_path, scene_cache):
    plain, _ = run([], tmp_path / "plain", scene_cache)
    identity, objects = run(["preprocess=contrast"], tmp_path / "identity", scene_cache)
    assert identity["preprocess"]["gain"] == 1.0 and identity["preprocess"]["offset"] == 0.0
    for key, value in plain["quality"]["test"].items():
        assert identity["quality"]["test"][key] == value, key  # exactly
        assert identity["quality"]["test"][f"{key}_original"] == value
    assert identity["quality"]["train_mse"] == plain["quality"]["train_mse"]


def test_inverse_undoes_forward_where_nothing_clips():
    x = torch.rand(1000, 3, generator=torch.Generator().manual_seed(1)) * 0.5
    transform = ContrastTransform(gain=1.7, bias=0.05)
    assert not transform.clipped(x).any()
    torch.testing.assert_close(transform.inverse(transform.forward(x)), x, atol=1e-6, rtol=0)
    eight_bit = ContrastTransform(gain=2.0, bias=1.5, bias_scale=255)
    assert eight_bit.offset == pytest.approx(1.5 / 255)
    y = torch.rand(1000, 3, generator=torch.Generator().manual_seed(2)) * 0.45
    torch.testing.assert_close(eight_bit.inverse(eight_bit.forward(y)), y, atol=1e-6, rtol=0)


def test_the_clipped_fraction_is_exact_on_a_made_image(tmp_path, scene_cache):
    image = torch.full((10, 10, 3), 0.25)
    image.view(-1)[:37] = 0.9      # 37 of 300 values: 0.9 * 2 > 1
    image.view(-1)[37:40] = 0.5    # 0.5 * 2 = 1.0 exactly: not clipped
    transform = ContrastTransform(gain=2.0)
    assert int(transform.clipped(image).sum()) == 37
    assert int(transform.clipped(image).sum()) / image.numel() == 37 / 300
    assert float(transform.forward(image).max()) == 1.0
    # in a run: the fractions in metrics.json are those of the split's images
    metrics, objects = run(["preprocess=contrast", "preprocess.gain=1.6"], tmp_path / "r", scene_cache)
    from nerf_lab.data.blender import load_split

    data = objects["datamodule"]
    original = load_split(data.scene_dir, "test", 32, data.background).images[: data.test_views]
    expected = int(((original * 1.6) > 1.0).sum()) / original.numel()
    assert metrics["preprocess"]["clipped_fraction"]["test"] == expected
    assert expected > 0.05  # the white background clips
    pixels = ((original * 1.6) > 1.0).any(-1)
    assert metrics["preprocess"]["test_pixels_inexact_inverse"] == int(pixels.sum()) / pixels.numel()


@pytest.mark.parametrize("space", ["original", "enhanced"])
def test_renders_are_compared_with_the_images_of_the_evaluation_space(space, tmp_path, scene_cache, monkeypatch):
    import nerf_lab.engine.metrics as metrics_module

    seen = []
    real_psnr = metrics_module.psnr
    monkeypatch.setattr(metrics_module, "psnr", lambda pred, target: seen.append((pred, target)) or real_psnr(pred, target))
    metrics, objects = run(["preprocess=contrast", "preprocess.gain=0.6", "preprocess.bias=0.1",
                            f"preprocess.evaluate_in={space}"], tmp_path / space, scene_cache)
    from nerf_lab.data.blender import load_split

    data = objects["datamodule"]
    untouched = load_split(data.scene_dir, "test", 32, data.background).images[: data.test_views]
    transform = ContrastTransform(gain=0.6, bias=0.1)
    test_targets = seen[-2 * len(untouched):]  # the test pass: two spaces per view, this run's space first
    firsts, seconds = test_targets[0::2], test_targets[1::2]
    expect_first = untouched if space == "original" else transform.forward(untouched)
    expect_second = transform.forward(untouched) if space == "original" else untouched
    for k in range(len(untouched)):
        assert torch.equal(firsts[k][1], expect_first[k]) and torch.equal(seconds[k][1], expect_second[k])
    assert metrics["quality"]["test"]["psnr"] == metrics["quality"]["test"][f"psnr_{space}"]
    assert metrics["preprocess"]["evaluate_in"] == space
    # the original-space render is the inverse of the enhanced one, clipped to [0, 1]
    render = firsts[0][0] if space == "enhanced" else seconds[0][0]
    back = firsts[0][0] if space == "original" else seconds[0][0]
    torch.testing.assert_close(back, transform.inverse(render).clamp(0, 1))


def test_the_background_goes_through_the_transform(tmp_path, scene_cache):
    metrics, objects = run(["preprocess=contrast", "preprocess.gain=0.3", "preprocess.bias=1.5",
                            "preprocess.bias_scale=255"], tmp_path / "r", scene_cache)
    grey = 0.3 + 1.5 / 255  # the default scene's white background, enhanced
    torch.testing.assert_close(objects["system"].model.background, torch.full((3,), grey))
    assert metrics["preprocess"]["background"] == pytest.approx([grey] * 3)
    assert metrics["config"]["system"]["model"]["background"] == pytest.approx([grey] * 3)
    train_images = objects["datamodule"].train_views.images
    assert float(train_images.max()) <= grey + 1e-6  # what the model composites against is what it is shown


@pytest.mark.parametrize("values, key", [({"gain": 0.0}, "preprocess.gain"), ({"gain": -1.0}, "preprocess.gain"),
                                         ({"gain": float("nan")}, "preprocess.gain"),
                                         ({"bias": float("inf")}, "preprocess.bias"),
                                         ({"evaluate_in": "both"}, "preprocess.evaluate_in")])
def test_bad_values_are_one_line_naming_the_key(values, key):
    with pytest.raises(UserInputError) as err:
        ContrastTransform(**values)
    assert key in str(err.value) and "\n" not in str(err.value)


def test_a_setting_that_clips_every_training_pixel_is_refused_before_training(tmp_path, scene_cache):
    with pytest.raises(UserInputError, match="clips every pixel") as err:
        run(["preprocess=contrast", "preprocess.bias=-2.0"], tmp_path / "r", scene_cache)
    assert "preprocess.bias" in str(err.value)
    assert not (tmp_path / "r" / "checkpoints").exists()
