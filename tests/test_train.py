"""End-to-end: the composed Hydra config trains, resumes, and its run renders novel views."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from conftest import ROOT, TINY, compose_train

from nerf_lab.engine.device import cpu_has_bf16
from nerf_lab.training.run import train


def run_cli(args: list[str], cwd: Path, cache: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "NERF_LAB_CACHE": str(cache)}
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


def test_fast_dev_run_through_the_composed_config(tiny_cfg, tmp_path):
    tiny_cfg.trainer.fast_dev_run = True
    metrics, objects = train(tiny_cfg)
    assert objects["trainer"].global_step == 1
    out = Path(tiny_cfg.paths.output_dir)
    written = json.loads((out / "metrics.json").read_text())
    assert written["status"] == "ok"
    assert written["quality"]["test_views"] == 1  # fast_dev_run tests one batch
    assert 0.0 < written["quality"]["test"]["psnr"] < 100.0
    assert "view" not in written["quality"]["test"] and "depth_pixels" not in written["quality"]["test"]
    assert written["quality"]["test"]["depth_rmse"] is not None  # the simulated scene ships exact depth
    for key in ("train_wall_s", "steps", "rays_per_s", "peak_rss_mb", "render_s_per_image", "parameters"):
        assert written["cost"][key] is not None, key
    assert written["config"]["system"]["model"]["coarse_field"]["depth"] == 2
    assert (out / "renders" / "test" / "r_0_rgb.png").is_file()
    assert (out / "renders" / "test" / "r_0_depth.png").is_file()
    assert (out / "renders" / "test" / "r_0_opacity.png").is_file()
    assert (out / "turntable.gif").is_file()
    # metric networks were loaded for the test pass but are not part of the model or its checkpoints
    assert written["quality"]["metric_sources"]["lpips_alex"]["available"] is True
    assert all(k.startswith(("model.coarse_field.", "model.fine_field.")) for k in objects["system"].state_dict())


def test_lpips_missing_weights_give_null_with_a_reason(tiny_cfg, monkeypatch, caplog):
    import nerf_lab.engine.lpips

    monkeypatch.setattr(nerf_lab.engine.lpips, "load_lpips", lambda net, path=None: (None, f"no {net} weights here"))
    tiny_cfg.trainer.fast_dev_run = True
    metrics, _ = train(tiny_cfg)
    assert metrics["quality"]["test"]["lpips_alex"] is None and metrics["quality"]["test"]["lpips_vgg"] is None
    assert metrics["quality"]["metric_sources"]["lpips_vgg"] == {"available": False, "reason": "no vgg weights here"}
    assert "no alex weights here" in caplog.text


def test_the_batches_take_the_shape_the_loss_asks_for_unless_set(tmp_path):
    from nerf_lab.training.run import derive_settings

    ssim = derive_settings(compose_train(["loss=ssim"], tmp_path))
    assert (ssim.data.batch_mode, ssim.data.patch_size, ssim.data.n_patches) == ("patches", 8, 16)
    assert ssim.settings_source["data.batch_mode"] == "loss"
    huber = derive_settings(compose_train(["loss=huber"], tmp_path))
    assert huber.data.batch_mode == "rays"
    chosen = derive_settings(compose_train(["loss=ssim", "data.patch_size=12", "data.n_patches=4"], tmp_path))
    assert (chosen.data.batch_mode, chosen.data.patch_size, chosen.data.n_patches) == ("patches", 12, 4)
    assert chosen.settings_source["data.patch_size"] == "config" and chosen.settings_source["data.batch_mode"] == "loss"
    patches_mse = derive_settings(compose_train(["data.batch_mode=patches"], tmp_path))
    assert (patches_mse.data.batch_mode, patches_mse.data.patch_size, patches_mse.data.n_patches) == ("patches", 32, 1)


def test_settings_come_from_the_scene_unless_set(tmp_path, scene_cache):
    from conftest import compose_train

    from nerf_lab.training.run import derive_settings

    glossy = derive_settings(compose_train(["data.scene=glossy", "data.near=2.0"], tmp_path))
    assert glossy.model.field.use_viewdirs is True  # specular highlights are view-dependent
    assert glossy.data.near == 2.0 and glossy.data.far > 4.0
    assert glossy.settings_source == {"data.background": "scene", "data.near": "config", "data.far": "scene",
                                      "model.field.use_viewdirs": "scene", "model.aabb": "scene",
                                      "data.precrop_steps": "run length", "data.precrop_seconds": "run length",
                                      "data.batch_mode": "loss", "data.patch_size": "loss", "data.n_patches": "loss",
                                      "trainer.precision": "device"}
    assert (glossy.data.batch_mode, glossy.data.patch_size, glossy.data.n_patches) == ("rays", 32, 1)
    assert len(glossy.model.aabb) == 6 and all(lo < hi for lo, hi in zip(glossy.model.aabb[:3], glossy.model.aabb[3:]))
    assert glossy.trainer.precision == ("bf16-mixed" if cpu_has_bf16() else "32-true")  # on the CPU
    assert derive_settings(compose_train(["trainer.precision=32-true"], tmp_path)).trainer.precision == "32-true"
    default = derive_settings(compose_train([], tmp_path))
    assert default.model.field.use_viewdirs is False and list(default.data.background) == [1.0, 1.0, 1.0]
    assert 2.5 < default.system.model.near < default.system.model.far < 5.5  # the system sees the derived values


def test_cli_trains_resumes_with_its_config_and_renders_novel_views(tmp_path, scene_cache):
    first, second = tmp_path / "first", tmp_path / "second"
    done = run_cli(["train.py", *TINY, f"hydra.run.dir={first}"], ROOT, scene_cache)
    assert done.returncode == 0, done.stderr[-3000:]
    ckpt = first / "checkpoints" / "last.ckpt"
    assert torch.load(ckpt, map_location="cpu", weights_only=True)["global_step"] == 5
    # resume: no model override given, the run keeps the first run's (small) model and continues the count
    done = run_cli(["train.py", f"ckpt_path={ckpt}", "trainer.max_steps=8", f"hydra.run.dir={second}"], ROOT, scene_cache)
    assert done.returncode == 0, done.stderr[-3000:]
    resumed = json.loads((second / "metrics.json").read_text())
    assert resumed["config"]["system"]["model"]["coarse_field"]["depth"] == 2
    assert resumed["cost"]["steps"] == 8
    assert torch.load(second / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)["global_step"] == 8

    # novel views from a poses-only json
    test_meta = json.loads(next(scene_cache.glob("scenes/default-*/transforms_test.json")).read_text())
    poses = {"camera_angle_x": test_meta["camera_angle_x"], "w": 20, "h": 16,
             "frames": [{"transform_matrix": f["transform_matrix"]} for f in test_meta["frames"][:3]]}
    (tmp_path / "poses.json").write_text(json.dumps(poses))
    done = run_cli(["-m", "nerf_lab.tools.render", str(second), str(tmp_path / "poses.json"), "--out", str(tmp_path / "nv")],
                   ROOT, scene_cache)
    assert done.returncode == 0, done.stderr[-3000:]
    assert sorted(p.name for p in (tmp_path / "nv").glob("*_rgb.png")) == ["r_0_rgb.png", "r_1_rgb.png", "r_2_rgb.png"]
    assert len(list((tmp_path / "nv").glob("*_depth.png"))) == 3
    import imageio.v3 as iio
    assert iio.imread(tmp_path / "nv" / "r_0_rgb.png").shape == (16, 20, 3)


def test_bad_input_is_one_line_not_a_traceback(tmp_path, scene_cache):
    done = run_cli(["train.py", "data=blender", f"data.root={tmp_path / 'nowhere'}", f"hydra.run.dir={tmp_path / 'r'}"],
                   ROOT, scene_cache)
    assert done.returncode == 2
    assert "error:" in done.stderr and "transforms_train.json" in done.stderr
    assert "Traceback" not in done.stderr


@pytest.mark.slow
def test_multirun_sweeps_models(tmp_path, scene_cache):
    done = run_cli(["train.py", "-m", *[o for o in TINY if not o.startswith("model=")], "model=small,fast",
                    f"hydra.sweep.dir={tmp_path / 'sweep'}"], ROOT, scene_cache)
    assert done.returncode == 0, done.stderr[-3000:]
    for job in ("0", "1"):
        assert json.loads((tmp_path / "sweep" / job / "metrics.json").read_text())["status"] == "ok"


@pytest.mark.parametrize("experiment", sorted(p.stem for p in (ROOT / "conf" / "experiment").glob("*.yaml")))
def test_every_experiment_config_runs(experiment, tmp_path, scene_cache):
    from conftest import compose_train

    cfg = compose_train([f"experiment={experiment}", "debug=fast", "model.n_coarse=8", "model.n_fine=8",
                         "data.batch_size=256", f"paths.cache_dir={scene_cache}"], tmp_path / "run")
    cfg.trainer.fast_dev_run = True
    cfg.system.model.lpips_nets = []
    metrics, objects = train(cfg)
    assert objects["trainer"].global_step == 1
    assert metrics["status"] == "ok"


def test_trains_on_a_blender_layout(tmp_path, scene_cache):
    from blender_layout import write_sphere_scene
    from conftest import compose_train

    root = write_sphere_scene(tmp_path / "lego_like", size=800, views={"train": 2, "val": 1, "test": 1})
    cfg = compose_train([*TINY, "data=blender", f"data.root={root}", "data.resolution=40"], tmp_path / "run")
    cfg.trainer.fast_dev_run = True
    cfg.system.model.lpips_nets = []
    metrics, objects = train(cfg)
    assert metrics["image_size"] == [40, 40]
    assert metrics["config"]["system"]["model"]["fine_field"]["use_viewdirs"] is True  # real data: view directions on
    assert metrics["config"]["settings_source"]["data.near"] == "config"
    assert objects["datamodule"].splits["train"].images.shape == (2, 40, 40, 3)


@pytest.mark.parametrize("loss", sorted(p.stem for p in (ROOT / "conf" / "loss").glob("*.yaml")))
def test_every_loss_trains(loss, tmp_path, scene_cache):
    from conftest import compose_train

    cfg = compose_train([*TINY, f"loss={loss}", f"paths.cache_dir={scene_cache}"], tmp_path / "run")
    cfg.trainer.max_steps = 3
    cfg.system.model.lpips_nets = []
    metrics, objects = train(cfg)
    assert objects["trainer"].global_step == 3 and metrics["status"] == "ok"
    logged = (tmp_path / "run" / "logs" / "metrics.csv").read_text().splitlines()[0]
    assert "train/loss/rgb_coarse" in logged and "train/loss/rgb_fine" in logged
    if loss == "ssim":  # SSIM switched the data module to patch batches
        assert objects["datamodule"].batch_mode == "patches"


def test_a_failing_sweep_job_is_recorded_and_the_sweep_goes_on(tmp_path, scene_cache):
    done = run_cli(["train.py", "-m", *TINY, "data.scene=nonexistent,default", "system.model.lpips_nets=[]",
                    f"hydra.sweep.dir={tmp_path / 'sweep'}"], ROOT, scene_cache)
    assert done.returncode == 0, done.stderr[-3000:]
    failed = json.loads((tmp_path / "sweep" / "0" / "metrics.json").read_text())
    assert failed["status"] == "failed" and "unknown scene 'nonexistent'" in failed["error"]
    assert json.loads((tmp_path / "sweep" / "1" / "metrics.json").read_text())["status"] == "ok"


def test_validation_logs_time_and_the_report_plots_psnr_against_it(tmp_path, scene_cache):
    from conftest import compose_train

    from nerf_lab.tools.report import curves as report

    cfg = compose_train([*TINY, f"paths.cache_dir={scene_cache}", "trainer.max_steps=6", "trainer.val_check_interval=2",
                         "system.model.lpips_nets=[]"], tmp_path / "run")
    train(cfg)
    curve = report.read_curve(tmp_path / "run", "tiny")
    assert len(curve.minutes) == 3  # validations at steps 2, 4, 6
    assert all(b > a > 0 for a, b in zip(curve.minutes, curve.minutes[1:]))
    assert all(0 < p < 100 for p in curve.val_psnr)
    assert curve.steps == 6 and curve.test_minutes >= curve.minutes[-1] - 0.001 / 60 and curve.test_psnr > 0  # json: ms
    assert curve.psnr_at(0.0) is None and curve.psnr_at(1e9) == curve.val_psnr[-1]

    done = run_cli(["-m", "nerf_lab.tools.report.curves", str(tmp_path / "run"), str(tmp_path / "run"), "--labels", "a,b",
                    "--out", str(tmp_path / "plot.png")], ROOT, scene_cache)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "| a | 6 |" in done.stdout and "val PSNR at 10 min" in done.stdout
    import imageio.v3 as iio
    assert iio.imread(tmp_path / "plot.png").shape[-1] in (3, 4)
    assert len(json.loads((tmp_path / "plot.json").read_text())["curves"]) == 2
    done = run_cli(["-m", "nerf_lab.tools.report.curves", str(tmp_path / "nowhere")], ROOT, scene_cache)
    assert done.returncode == 2 and "error:" in done.stderr and "Traceback" not in done.stderr


def test_peak_rss_restarts_per_run():
    """Runs of a multirun share one process: each starts the peak-RSS count afresh. On Linux a reset that
    fails is the defect (each run's ``peak_rss_mb`` would be the process's), not a reason to skip; elsewhere
    the run records that its peak counts from the process's start."""
    import sys

    from nerf_lab.training.callbacks import peak_rss_bytes, peak_rss_since, reset_peak_rss

    block = torch.ones(50_000_000)  # 200 MB, touched
    block += 1
    high = peak_rss_bytes()
    del block
    reset = reset_peak_rss()
    if sys.platform != "linux":
        assert not reset and peak_rss_since() == "process start"
        return
    assert reset, "Linux did not reset the peak RSS (/proc/self/clear_refs): every run would report the process's peak"
    assert peak_rss_bytes() < high - 150 * 2**20
    assert peak_rss_since() == "run start"


def test_every_run_records_the_machine(tiny_cfg):
    import os

    tiny_cfg.trainer.fast_dev_run = True
    tiny_cfg.system.model.lpips_nets = []
    metrics, _ = train(tiny_cfg)
    machine = metrics["cost"]["machine"]
    assert machine["torch"] == torch.__version__ and machine["device"] == "cpu"
    assert machine["threads"] == torch.get_num_threads() and 1 <= machine["cores"] <= (os.cpu_count() or 1)
    assert machine["cpu"] and isinstance(machine["cpu"], str)


def test_the_lr_decay_follows_a_time_budget():
    from nerf_lab.training.schedules import exponential_decay, max_time_seconds

    assert max_time_seconds("00:00:10:00") == 600 and max_time_seconds({"minutes": 2}) == 120
    assert max_time_seconds(None) is None
    now = [0.0]
    params = [torch.nn.Parameter(torch.zeros(1))]
    optimizer = torch.optim.SGD(params, lr=1.0)
    scheduler = exponential_decay(optimizer, 0.1, total_steps=1000, time_budget="00:00:01:40", clock=lambda: now[0])
    now[0] = 50.0  # half the 100 s budget gone after 10 of 1000 steps: the clock leads
    for _ in range(10):
        optimizer.step()
        scheduler.step()
    assert optimizer.param_groups[0]["lr"] == pytest.approx(0.1 ** 0.5)
    now[0] = 500.0  # past the budget: fully decayed, and no further
    optimizer.step()
    scheduler.step()
    assert optimizer.param_groups[0]["lr"] == pytest.approx(0.1)
    steps_only = exponential_decay(torch.optim.SGD(params, lr=1.0), 0.1, total_steps=1000, clock=lambda: 1e9)
    assert steps_only.get_last_lr()[0] == pytest.approx(1.0)  # no budget: the clock is ignored


#: the sweeps the default run keeps (the rest are slow: 9-31 s each on a 2-core AMD EPYC, 86 s in all)
DEFAULT_RUN_SWEEPS = {"quick", "frontier"}


@pytest.mark.parametrize("experiment", [
    pytest.param(name, marks=() if name in DEFAULT_RUN_SWEEPS else pytest.mark.slow)
    for name in sorted(p.stem for p in (ROOT / "conf" / "experiment").glob("*.yaml"))
    if name != "distillation"])  # tests/test_distill.py sweeps that one
def test_every_experiment_sweeps_end_to_end(experiment, tmp_path, scene_cache):
    """``python train.py -m experiment=<name> debug=fast``, shrunk: every job of the sweep ends ok."""
    done = run_cli(["train.py", "-m", f"experiment={experiment}", "debug=fast", "model.n_coarse=8", "model.n_fine=8",
                    "data.batch_size=128", "data.resolution=24", "system.model.lpips_nets=[]", "system.turntable_frames=0",
                    "data.test_views=1", f"hydra.sweep.dir={tmp_path / 'sweep'}"], ROOT, scene_cache)
    assert done.returncode == 0, done.stderr[-3000:]
    jobs = [d for d in (tmp_path / "sweep").iterdir() if d.is_dir()]
    assert jobs
    status = {d.name: json.loads((d / "metrics.json").read_text()).get("status") for d in jobs}
    assert set(status.values()) == {"ok"}, status
