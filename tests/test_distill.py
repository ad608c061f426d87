"""Distillation: the frozen teacher, its cached targets, the objective, and the errors a user can meet."""

from __future__ import annotations

import math
from pathlib import Path

import hydra
import pytest
import torch
from omegaconf import OmegaConf

from conftest import TINY, run_with_recipe
from nerf_lab.training.distill import DistillObjective, Distillation, Teacher, camera_band, novel_poses
from nerf_lab.errors import UserInputError
from nerf_lab.engine.volume_rendering import render_rays
from nerf_lab.training.saved_runs import load_system

QUICK = [*TINY, "data.resolution=32", "system.model.lpips_nets=[]", "system.turntable_frames=0", "callbacks.collapse_guard=null"]


def train_run(overrides: list[str], out: Path, scene_cache: Path) -> dict:
    """A run as train.py makes it: with its recipe in .hydra/config.yaml."""
    return run_with_recipe([*QUICK, *overrides], out, scene_cache)


@pytest.fixture(scope="module")
def teacher_run(tmp_path_factory, scene_cache) -> Path:
    out = tmp_path_factory.mktemp("teacher") / "run"
    train_run(["trainer.max_steps=8"], out, scene_cache)
    return out


def student(teacher: Path, *extra: str) -> list[str]:
    return ["distill=teacher", f"distill.teacher={teacher}", "distill.novel_views=3", *extra]


def test_a_copy_of_the_teacher_has_zero_teacher_loss(teacher_run):
    teacher = Teacher(teacher_run)
    copy, _, _ = load_system(teacher_run)
    rays = torch.Generator().manual_seed(0)
    origins = torch.randn(64, 3, generator=rays) * 0.1 + torch.tensor([0.0, -4.0, 1.0])
    directions = torch.nn.functional.normalize(-origins + torch.randn(64, 3, generator=rays) * 0.1, dim=-1)
    targets = teacher.render(origins, directions)
    with torch.no_grad():
        out = render_rays(copy.model.coarse_field, copy.model.fine_field, origins, directions, copy.model.sampling, copy.model.background,
                          perturb=False, coarse_rgb=True)
    batch = {"origins": origins, "rgb": targets["rgb"], "n_gt": 48,
             **{f"teacher_{k}": v for k, v in targets.items()}}
    objective = DistillObjective(gt_weight=0.0, teacher_rgb=1.0, teacher_novel_rgb=1.0, teacher_depth=1.0,
                                 teacher_opacity=1.0)
    terms = objective.terms(copy.model.loss, out, batch, slice(0, 64), {"coarse": 0.0, "fine": 1.0}, 4.0)
    assert set(terms) == {"teacher_rgb", "teacher_novel_rgb", "teacher_depth", "teacher_opacity"}
    assert all(float(v) == 0.0 for v in terms.values()), terms
    # and a student that is not a copy is not at zero
    torch.manual_seed(1)
    other = hydra.utils.instantiate(teacher.cfg.system)
    with torch.no_grad():
        out = render_rays(other.model.coarse_field, other.model.fine_field, origins, directions, other.model.sampling,
                          other.model.background, perturb=False, coarse_rgb=True)
    assert float(objective.terms(other.model.loss, out, batch, slice(0, 64), {"fine": 1.0}, 4.0)["teacher_rgb"]) > 1e-4


def test_the_teacher_stays_frozen_out_of_the_student_and_a_student_resumes(teacher_run, tmp_path, scene_cache):
    before = torch.load(teacher_run / "checkpoints" / "last.ckpt", weights_only=True)["state_dict"]
    run = train_run(student(teacher_run, "trainer.max_steps=6"), tmp_path / "student", scene_cache)
    distillation = next(c for c in run["trainer"].callbacks if isinstance(c, Distillation))
    teacher = distillation.teacher
    for name, value in teacher.system.state_dict().items():
        assert torch.equal(value, before[name]), name  # bit-identical after the student trained
    assert not teacher.system.training and not any(p.requires_grad for p in teacher.system.parameters())
    system = run["system"]
    assert all(m is not teacher.system for m in system.modules())  # never a submodule
    optimised = {id(p) for group in run["trainer"].optimizers[0].param_groups for p in group["params"]}
    assert optimised == {id(p) for p in system.parameters()}
    saved = torch.load(tmp_path / "student" / "checkpoints" / "last.ckpt", weights_only=False)
    assert set(saved["state_dict"]) == set(system.state_dict())
    assert not any("teacher" in k for k in saved["state_dict"])
    metrics = run["metrics"]
    lean = metrics["distill"]["lean_check"]  # the lean pass's probe renders its rays twice (exact, lean)
    assert lean is not None and lean["probe_rays"] > 0
    assert metrics["distill"]["teacher_rays_rendered"] == metrics["distill"]["target_rays"] + 2 * lean["probe_rays"]
    assert metrics["cost"]["teacher_render_s"] > 0 and metrics["cost"]["cache_hit"] is False
    assert {"train/loss/teacher_rgb", "train/loss/teacher_novel_rgb", "train/loss/rgb_fine"} <= set(
        (tmp_path / "student" / "logs" / "metrics.csv").read_text().splitlines()[0].split(","))
    # resume the student: it goes on from its step, with its teacher's targets from the cache
    resumed = train_run([*student(teacher_run, "trainer.max_steps=9"),
                         f"ckpt_path={tmp_path / 'student' / 'checkpoints' / 'last.ckpt'}"], tmp_path / "resumed", scene_cache)
    assert resumed["trainer"].global_step == 9
    assert resumed["metrics"]["distill"]["cache_hit"] is True


def test_a_second_student_hits_the_cache_and_renders_nothing(teacher_run, tmp_path, scene_cache):
    first = train_run(student(teacher_run, "distill.novel_seed=7"), tmp_path / "a", scene_cache)["metrics"]
    second = train_run(student(teacher_run, "distill.novel_seed=7", "model.lr=1e-3"), tmp_path / "b", scene_cache)["metrics"]
    assert first["distill"]["cache_hit"] is False and first["distill"]["teacher_rays_rendered"] > 0
    assert second["distill"]["cache_hit"] is True and second["distill"]["teacher_rays_rendered"] == 0
    assert second["distill"]["cache_file"] == first["distill"]["cache_file"]
    assert Path(first["distill"]["cache_file"]).is_file()
    assert not list(Path(first["distill"]["cache_file"]).parent.glob(".*.tmp"))  # written atomically
    # other novel views are another cache entry
    third = train_run(student(teacher_run, "distill.novel_seed=8"), tmp_path / "c", scene_cache)["metrics"]
    assert third["distill"]["cache_file"] != first["distill"]["cache_file"] and third["distill"]["cache_hit"] is False


def test_novel_poses_lie_in_the_training_band_and_are_not_training_poses():
    from nerf_lab.engine.cameras import spherical_pose

    gen = torch.Generator().manual_seed(0)
    train_poses = torch.stack([spherical_pose(2 * math.pi * float(torch.rand((), generator=gen)),
                                              math.radians(15 + 45 * float(torch.rand((), generator=gen))),
                                              3.5 + float(torch.rand((), generator=gen))) for _ in range(40)]).float()
    poses = novel_poses(train_poses, 30, seed=3)
    band, novel = camera_band(train_poses), camera_band(poses)
    assert poses.shape == (30, 4, 4)
    assert band["radius"][0] - 1e-4 <= novel["radius"][0] and novel["radius"][1] <= band["radius"][1] + 1e-4
    assert band["elevation"][0] - 1e-4 <= novel["elevation"][0] and novel["elevation"][1] <= band["elevation"][1] + 1e-4
    distance = torch.cdist(poses[:, :3, 3].double(), train_poses[:, :3, 3].double())
    assert float(distance.min()) > 1e-2  # no novel camera sits on a training camera
    # each looks at the origin: its viewing axis (-z) points from its centre to the origin
    forward = -poses[:, :3, 2]
    to_origin = torch.nn.functional.normalize(-poses[:, :3, 3], dim=-1)
    torch.testing.assert_close((forward * to_origin).sum(-1), torch.ones(30), atol=1e-4, rtol=0)
    jittered = poses[15:]  # the second half are jittered training poses: close to one, not on it
    near = distance[15:].min(dim=1).values
    assert float(near.max()) < 4.5 * math.radians(5.0) * 1.5 and float(near.min()) > 1e-2
    torch.testing.assert_close(novel_poses(train_poses, 30, seed=3), poses)  # reproducible


def one_line(err: pytest.ExceptionInfo) -> str:
    message = str(err.value)
    assert "\n" not in message
    return message


def test_a_teacher_dir_without_a_checkpoint_is_an_error_naming_it(teacher_run, tmp_path, scene_cache):
    empty = tmp_path / "no_ckpt"
    (empty / ".hydra").mkdir(parents=True)
    (empty / ".hydra" / "config.yaml").write_text((teacher_run / ".hydra" / "config.yaml").read_text())
    with pytest.raises(UserInputError) as err:
        train_run(student(empty), tmp_path / "s", scene_cache)
    assert str(empty) in one_line(err) and "no checkpoint" in str(err.value)
    with pytest.raises(UserInputError) as err:
        train_run(student(tmp_path / "nowhere"), tmp_path / "s2", scene_cache)
    assert str(tmp_path / "nowhere") in one_line(err)


def test_a_checkpoint_that_does_not_fit_its_config_lists_expected_and_found_shapes(teacher_run, tmp_path):
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(teacher_run, bad)
    recipe = OmegaConf.load(bad / ".hydra" / "config.yaml")
    recipe.system.model.fine_field.width = 96  # the weights were trained at 128
    OmegaConf.save(recipe, bad / ".hydra" / "config.yaml")
    with pytest.raises(UserInputError) as err:
        load_system(bad)
    message = one_line(err)
    assert str(bad / "checkpoints" / "last.ckpt") in message
    assert "expected (96," in message and "found (128," in message


def test_a_teacher_of_another_scene_is_an_error_unless_allowed(teacher_run, tmp_path, scene_cache):
    with pytest.raises(UserInputError) as err:
        train_run(student(teacher_run, "data.scene=thin"), tmp_path / "s", scene_cache)
    message = one_line(err)
    assert str(teacher_run) in message and "another scene" in message
    run = train_run(student(teacher_run, "data.scene=thin", "distill.allow_other_scene=true"), tmp_path / "ok", scene_cache)
    assert run["metrics"]["status"] == "ok"
    assert run["metrics"]["data_fingerprint"]["scene_hash"] != OmegaConf.load(
        teacher_run / ".hydra" / "config.yaml").data_fingerprint.scene_hash


def test_ssim_students_learn_from_teacher_patches(teacher_run, tmp_path, scene_cache):
    run = train_run(student(teacher_run, "loss=ssim", "data.batch_mode=patches", "data.patch_size=12",
                            "data.n_patches=4", "distill.novel_fraction=0.5"), tmp_path / "ssim", scene_cache)
    assert run["metrics"]["status"] == "ok"
    header = (tmp_path / "ssim" / "logs" / "metrics.csv").read_text().splitlines()[0].split(",")
    assert "train/loss/teacher_rgb" in header


def test_bad_distill_values_are_named():
    with pytest.raises(UserInputError, match="distill.teacher_rgb"):
        DistillObjective(teacher_rgb=-1.0)
    with pytest.raises(UserInputError, match="distill.teacher="):
        Distillation(teacher=None, objective=DistillObjective())
    with pytest.raises(UserInputError, match="distill.novel_fraction"):
        Distillation(teacher="x", objective=DistillObjective(), novel_fraction=1.0)


@pytest.mark.slow  # 93 s on an AVX2-only CPU: the whole grid, every job
def test_the_distillation_grid_runs_in_order_and_times_the_matched_student(tmp_path, scene_cache):
    """``python train.py -m experiment=distillation``, shrunk: every job ends ok, the distilled students read
    their teachers' dirs, and the time-matched students train for as long as their distilled runs took."""
    import json

    from test_train import ROOT, run_cli

    sweep = tmp_path / "grid"
    done = run_cli(["train.py", "-m", "experiment=distillation", "grid.N=4", "grid.N10=8", "grid.teacher_n_coarse=8",
                    "grid.teacher_n_fine=8", "model.n_coarse=8", "model.n_fine=8", "data.resolution=24",
                    "data.test_views=1", "data.val_views=1", "system.model.lpips_nets=[]", "system.turntable_frames=0",
                    f"hydra.sweep.dir={sweep}"], ROOT, scene_cache)
    assert done.returncode == 0, done.stderr[-3000:]
    jobs = ["teacher_N", "teacher_10N", "teacher_hashgrid_10N", "student_N", "student_10N", "distilled_N", "distilled_10N",
            "distilled_10N_no_novel", "distilled_hashgrid_10N", "student_time_N", "student_time_10N",
            "student_time_hashgrid_10N"]
    metrics = {job: json.loads((sweep / f"{job}_s0" / "metrics.json").read_text()) for job in jobs}
    assert {job: m["status"] for job, m in metrics.items()} == dict.fromkeys(jobs, "ok")
    assert metrics["teacher_10N"]["cost"]["steps"] == 8 and metrics["student_N"]["cost"]["steps"] == 4
    assert metrics["teacher_N"]["config"]["system"]["model"]["fine_field"]["width"] == 256
    assert metrics["teacher_hashgrid_10N"]["config"]["system"]["model"]["coarse_field"]["_target_"] == "nerf_lab.engine.fields.HashGridField"
    assert metrics["distilled_hashgrid_10N"]["distill"]["teacher_model"]["field"] == "HashGridField"
    assert metrics["student_N"]["config"]["system"]["model"]["fine_field"]["width"] == 128
    assert metrics["distilled_10N_no_novel"]["distill"]["target_rays"] < metrics["distilled_10N"]["distill"]["target_rays"]
    from nerf_lab.tools.report import build_table, collect_runs

    table = build_table("distillation", collect_runs([sweep]))
    assert table.settings == jobs and not table.failed
    assert table.cell("cost.teacher_render_s", "distilled_N").values == [metrics["distilled_N"]["cost"]["teacher_render_s"]]
    for t in ("N", "10N", "hashgrid_10N"):
        assert Path(metrics[f"distilled_{t}"]["distill"]["teacher"]) == sweep / f"teacher_{t}_s0"
        seconds = max(1, round(metrics[f"distilled_{t}"]["cost"]["train_wall_s"]))
        h, m, s = (int(x) for x in metrics[f"student_time_{t}"]["config"]["trainer"]["max_time"].split(":")[1:])
        assert h * 3600 + m * 60 + s == seconds
        # one factor: its lr decays over the matched time, as the distilled run's does over its N steps
        assert metrics[f"student_time_{t}"]["config"]["scheduler"]["time_budget"] == \
            metrics[f"student_time_{t}"]["config"]["trainer"]["max_time"]
        assert metrics[f"student_time_{t}"]["quality"]["train_mse"] is not None


@pytest.mark.parametrize("teacher_setting", [pytest.param(["model=default", "model.n_coarse=8", "model.n_fine=8"],
                                                          marks=pytest.mark.slow),  # the 8x256 teacher's test pass
                                             ["loss=huber"],
                                             ["loss=ssim", "data.batch_mode=patches", "data.patch_size=12"]])
def test_any_teacher_architecture_and_loss_works(teacher_setting, tmp_path, scene_cache):
    teacher = tmp_path / "teacher"
    train_run([*teacher_setting, "trainer.max_steps=2"], teacher, scene_cache)
    run = train_run(student(teacher, "trainer.max_steps=2"), tmp_path / "student", scene_cache)
    assert run["metrics"]["status"] == "ok" and run["metrics"]["distill"]["teacher_rays_rendered"] > 0
    expected_width = 256 if "model=default" in teacher_setting else 128
    assert run["metrics"]["distill"]["teacher_model"]["width"] == expected_width


def test_the_lean_teacher_pass_is_dropped_where_the_coarse_field_misses_the_scene():
    """A teacher whose coarse field sees nothing where its fine one sees a sphere: the lean pass would teach
    an empty scene, so the probe turns it off; with a faithful coarse field it stays on."""
    from test_rendering import _SphereField

    from nerf_lab.engine.cameras import rays_from_pose, spherical_pose
    from nerf_lab.engine.volume_rendering import RaySamplingConfig, render_image

    class Blind(_SphereField):
        def density(self, positions):
            return torch.zeros(positions.shape[:-1])

    class StubTeacher:
        def __init__(self, coarse):
            self.coarse, self.fine = coarse, _SphereField()

        def render(self, origins, directions, chunk=4096, skip_empty_below=0.0):
            return render_image(self.coarse, self.fine, origins, directions,
                                RaySamplingConfig(n_coarse=16, n_fine=16, near=2.0, far=6.0, last_delta=None),
                                torch.ones(3), chunk=chunk, skip_empty_below=skip_empty_below)

    origins, directions = rays_from_pose(spherical_pose(0.3, 0.4, 4.0), 32, 32, 40.0)
    distillation = Distillation(teacher="x", objective=DistillObjective(), skip_empty_below=1e-3, lean_probe_rays=512)
    assert distillation.check_lean_pass(StubTeacher(Blind()), origins.reshape(-1, 3), directions.reshape(-1, 3)) == 0.0
    assert distillation.lean_check["used"] is False and distillation.lean_check["mean_abs_rgb_error"] > 0.005
    assert distillation.check_lean_pass(StubTeacher(_SphereField()), origins.reshape(-1, 3), directions.reshape(-1, 3)) == 1e-3
    assert distillation.lean_check == {"probe_rays": 512, "mean_abs_rgb_error": 0.0, "used": True}
