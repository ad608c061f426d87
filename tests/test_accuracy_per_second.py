"""The hash-grid model and empty-space skipping through everything else: training from the composed config
(fp32 and bf16-mixed), checkpoints, rendering a run, distillation either way, contrast preprocessing."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from conftest import TINY, run_with_recipe
from nerf_lab.training.saved_runs import load_system

QUICK = [*TINY, "data.resolution=24", "system.model.lpips_nets=[]", "system.turntable_frames=0",
         "callbacks.collapse_guard=null", "data.test_views=1"]
# a small hash grid, eager (the compiled encoding is tested in tests/test_hashgrid.py), a grid updated
# every step
HASHGRID = ["model=hashgrid", "model.field.compile=false", "model.field.log2_table_size=12",
            "model.field.max_resolution=64", "model.n_coarse=24", "system.model.occupancy_grid.update_every=1",
            "system.model.occupancy_grid.resolution=16"]
OCCUPANCY = ["model.occupancy=true", "system.model.occupancy_grid.update_every=1", "system.model.occupancy_grid.resolution=16"]


def train_run(overrides: list[str], out: Path, scene_cache: Path) -> dict:
    return run_with_recipe([*QUICK, *overrides], out, scene_cache)


@pytest.mark.parametrize("precision", ["32-true", "bf16-mixed"])
def test_the_hash_grid_trains_skips_empty_space_and_records_its_samples(precision, tmp_path, scene_cache):
    run = train_run([*HASHGRID, "trainer.max_steps=4", f"trainer.precision={precision}"], tmp_path / "run",
                    scene_cache)
    metrics, system = run["metrics"], run["system"]
    assert metrics["status"] == "ok" and run["trainer"].global_step == 4
    assert system.model.fine_field is None and type(system.model.coarse_field).__name__ == "HashGridField"
    assert system.model.occupancy is not None and system.model.occupancy.active
    # the scene's box is the simulator's bounding box: samples outside it are never evaluated
    samples = metrics["cost"]["samples_per_ray"]
    assert 0 < samples["train"] < 24 and 0 < samples["render"] < 24
    assert metrics["config"]["settings_source"]["model.aabb"] == "scene"
    assert torch.isfinite(torch.tensor(metrics["quality"]["test"]["psnr"]))
    # the checkpoint holds the grid: a run rebuilt from its dir renders what its test pass rendered
    state = torch.load(tmp_path / "run" / "checkpoints" / "last.ckpt", weights_only=False)["state_dict"]
    assert {"model.occupancy.values", "model.occupancy.occupied", "model.occupancy.skipping"} <= set(state)
    loaded, _, _ = load_system(tmp_path / "run")
    assert torch.equal(loaded.model.occupancy.occupied, system.model.occupancy.occupied)


def test_the_mlp_with_occupancy_evaluates_fewer_samples_than_without(tmp_path, scene_cache):
    plain = train_run(["trainer.max_steps=3"], tmp_path / "plain", scene_cache)["metrics"]
    skipping = train_run([*OCCUPANCY, "trainer.max_steps=3"], tmp_path / "skip", scene_cache)["metrics"]
    full = 2 * 8 + 8  # TINY: 8 coarse samples, then 8 + 8 in the fine pass
    assert plain["cost"]["samples_per_ray"]["train"] == full
    assert skipping["status"] == "ok" and skipping["cost"]["samples_per_ray"]["train"] < full


def test_render_cli_renders_a_hash_grid_run_under_its_precision(tmp_path, scene_cache):
    from nerf_lab.tools.render import main as render_main

    run_dir = tmp_path / "run"
    train_run([*HASHGRID, "trainer.max_steps=2", "trainer.precision=bf16-mixed"], run_dir, scene_cache)
    poses = tmp_path / "poses.json"
    poses.write_text(json.dumps({"camera_angle_x": 0.7, "frames": [{"transform_matrix": [
        [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 4], [0, 0, 0, 1]]}]}))
    assert render_main([str(run_dir), str(poses), "--out", str(tmp_path / "views"), "--width", "16"]) == 0
    info = json.loads((tmp_path / "views" / "depth.json").read_text())
    assert info["precision"] == "bf16-mixed" and len(info["seconds_per_view"]) == 1
    assert render_main([str(run_dir), str(poses), "--out", str(tmp_path / "views32"), "--width", "16",
                        "--precision", "32"]) == 0
    assert json.loads((tmp_path / "views32" / "depth.json").read_text())["precision"] == "32"


@pytest.mark.parametrize("teacher, student", [([], HASHGRID), (HASHGRID, [])], ids=["mlp-to-hashgrid", "hashgrid-to-mlp"])
def test_distillation_works_between_the_mlp_and_the_hash_grid(teacher, student, tmp_path, scene_cache):
    train_run([*teacher, "trainer.max_steps=2"], tmp_path / "teacher", scene_cache)
    run = train_run([*student, "distill=teacher", f"distill.teacher={tmp_path / 'teacher'}", "distill.novel_views=2",
                     "trainer.max_steps=2"], tmp_path / "student", scene_cache)
    metrics = run["metrics"]
    assert metrics["status"] == "ok" and metrics["distill"]["teacher_rays_rendered"] > 0
    teacher_field = "HashGridField" if teacher else "NeRFField"
    assert metrics["distill"]["teacher_model"]["field"] == teacher_field


def test_the_hash_grid_trains_on_contrast_preprocessed_images(tmp_path, scene_cache):
    run = train_run([*HASHGRID, "preprocess=contrast", "trainer.max_steps=2"], tmp_path / "run", scene_cache)
    quality = run["metrics"]["quality"]["test"]
    assert run["metrics"]["status"] == "ok" and "psnr_enhanced" in quality and "psnr_original" in quality
