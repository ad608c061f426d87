"""The object's PSNR in a simulated capture (nerf_lab.tools.bench_unbounded): the object mask from the simulator's
depth is the simulator's own alpha, and the whole-image PSNR of the written renders is the test pass's."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import TINY, compose_train, run_command_line
from omegaconf import OmegaConf

from nerf_lab.tools.bench_unbounded import main, masked_psnr, object_mask, object_radius, score_run


def test_masked_psnr_is_over_the_mask_only():
    render, truth = np.zeros((2, 2, 3)), np.zeros((2, 2, 3))
    render[0, 0] = 0.1  # an error of 0.1 in one pixel
    mask = np.array([[True, False], [False, False]])
    assert masked_psnr(render, truth, mask) == pytest.approx(20.0)
    assert masked_psnr(render, truth, ~mask) == pytest.approx(100.0)  # no error: MSE floored at 1e-10
    assert masked_psnr(render, truth, np.zeros((2, 2), dtype=bool)) is None


def test_the_object_mask_is_the_simulators_alpha_and_the_whole_psnr_the_test_passs(simulated_captures, tmp_path,
                                                                                  scene_cache, capsys):
    from nerf_lab.data.blender import read_image
    from nerf_lab.training.run import train

    blender = simulated_captures["blender"]
    spec = json.loads((blender / "scene.json").read_text())["spec"]
    radius = object_radius(spec)
    # every view of the default scene (all its objects inside the orbit): the depth-and-radius mask is alpha > 0.5
    for split in ("train", "test"):
        meta = json.loads((blender / f"transforms_{split}.json").read_text())
        for frame in meta["frames"]:
            stem = frame["file_path"].split("/")[-1]
            depth = np.load(blender / split / f"{stem}_depth.npy").astype(np.float64)
            alpha = read_image(blender / split / f"{stem}.png", stem)[..., 3]
            mask = object_mask(depth, np.asarray(frame["transform_matrix"]), meta["camera_angle_x"],
                               spec["cameras"]["target"], radius)
            assert mask.any() and (mask == (alpha > 0.5)).all(), stem
    # a short run on the same scene written as a COLMAP capture, scored against the Blender dir's depth maps
    run = tmp_path / "run"
    cfg = compose_train([*TINY, "data=colmap", f"data.root={simulated_captures['colmap']}", "trainer.max_steps=5",
                         "data.val_views=1", f"paths.cache_dir={scene_cache}", "system.model.lpips_nets=[]"], run)
    (run / ".hydra").mkdir(parents=True)
    OmegaConf.save(cfg, run / ".hydra" / "config.yaml")
    metrics, _ = train(cfg)
    score = score_run(run, blender)
    assert score["views"] == metrics["quality"]["test_views"] == 2
    assert score["whole_psnr"] == pytest.approx(metrics["quality"]["test"]["psnr"], abs=0.05)  # 8-bit PNGs
    assert 0.0 < score["object_share"] < 1.0 and score["object_psnr"] is not None
    assert score["radius"] == pytest.approx(radius)
    assert main([str(run), "--scene", str(blender)]) == 0
    printed = capsys.readouterr().out
    assert f"| run | run | {score['whole_psnr']:.2f} | {score['object_psnr']:.2f} |" in printed
    assert "object psnr (mean over seeds" in printed
    # a user's mistakes: one line each
    bench = ["-m", "nerf_lab.tools.bench_unbounded", str(run)]
    status, err = run_command_line([*bench, "--scene", str(tmp_path / "nowhere")], capsys)
    assert status == 2 and err.splitlines()[-1] == (
        f"error: {tmp_path / 'nowhere'}: not a scene the simulator wrote in the Blender format (no scene.json; "
        "python -m nerf_lab.tools.simulate scene=NAME out=DIR writes one)")
    outside = tmp_path / "outside"
    outside.mkdir()
    far_spec = {**spec, "objects": [{**spec["objects"][0], "position": [9.0, 0.0, 0.0]}]}  # beyond the orbit
    (outside / "scene.json").write_text(json.dumps({"spec": far_spec}))
    for split in ("train", "test"):
        (outside / f"transforms_{split}.json").write_text((blender / f"transforms_{split}.json").read_text())
    status, err = run_command_line([*bench, "--scene", str(outside)], capsys)
    assert status == 2 and err.splitlines()[-1].startswith(
        f"error: no object of scene '{spec['name']}' lies inside the cameras' orbit (radius ")
    (run / "renders" / "test" / "r_1_gt.png").unlink()
    status, err = run_command_line([*bench, "--scene", str(blender)], capsys)
    assert status == 2 and err.splitlines()[-1] == (
        f"error: {run}: expected its test pass's renders/test/r_1_rgb.png and r_1_gt.png at the scene's 16x16 pixels "
        "(a run tested at another data.resolution, or renders removed)")
