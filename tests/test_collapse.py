"""The empty-scene collapse: the guard that detects it and restarts, and the start-up defaults that keep
a mostly-empty scene from collapsing."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from conftest import TINY, compose_train
from omegaconf import OmegaConf

from nerf_lab.training.callbacks import CollapseGuard, foreground_mask
from nerf_lab.data.datamodule import RayBatchSampler, central_ray_indices
from nerf_lab.training.run import train
from nerf_lab.training.schedules import exponential_decay, warmup_factor

#: The guard on a short leash: judge from step 4, two collapsed checks in a row.
QUICK_GUARD = ["callbacks.collapse_guard.check_every=2", "callbacks.collapse_guard.min_step=4",
               "callbacks.collapse_guard.patience=2", "callbacks.collapse_guard.probe_rays=64"]


def zero_density(cfg) -> None:
    for name in ("coarse_field", "fine_field"):
        cfg.system.model[name]._target_ = "collapse_fields.ZeroDensityField"


def test_foreground_mask_needs_alpha_and_a_colour_away_from_the_background():
    images = torch.tensor([[[1.0, 1.0, 1.0], [0.2, 0.2, 0.2], [0.95, 0.95, 0.95], [0.2, 0.2, 0.2]]])
    alphas = torch.tensor([[1.0, 1.0, 1.0, 0.2]])
    mask = foreground_mask(images, alphas, torch.ones(3), colour_tol=0.1)
    assert mask.tolist() == [[False, True, False, False]]
    assert foreground_mask(images, None, torch.ones(3)).tolist() == [[False, True, False, True]]


def test_central_indices_and_the_sampler_crop_only_the_first_steps():
    index = central_ray_indices(2, 4, 6, 0.5)  # 2 views of 4x6: central 2x3 of each
    rows, cols = (index % 24) // 6, index % 6
    assert index.numel() == 12 and rows.min() == 1 and rows.max() == 2 and cols.min() == 1 and cols.max() == 3
    assert set((index // 24).tolist()) == {0, 1}
    sampler = RayBatchSampler(48, 8, precrop=index, precrop_steps=3)
    items = list(sampler)
    assert [startup for _, startup in items] == [True] * 3 + [False] * 3  # each batch says if it is the start-up's
    batches = [rows for rows, _ in items]
    assert len(batches) == 6
    assert all(set(b) <= set(index.tolist()) for b in batches[:3])
    later = [i for b in batches[3:] for i in b]
    assert not set(later) <= set(index.tolist())  # the whole image afterwards
    resumed = RayBatchSampler(48, 8, precrop=index, precrop_steps=3, start_step=3)
    assert not set(i for b, _ in resumed for i in b) <= set(index.tolist())  # a resumed run does not crop again


def test_warmup_rises_from_its_start_ratio_to_one_and_keeps_the_decay():
    assert warmup_factor(0, 100, 0.01) == pytest.approx(0.01)
    assert warmup_factor(50, 100, 0.01) == pytest.approx(0.01 + 0.99 * 2 ** -0.5)
    assert warmup_factor(100, 100, 0.01) == warmup_factor(500, 100, 0.01) == 1.0 == warmup_factor(0, 0, 0.01)
    opt = torch.optim.Adam([torch.zeros(1, requires_grad=True)], lr=1.0)
    sched = exponential_decay(opt, final_ratio=0.1, total_steps=200, warmup_steps=100)
    lrs = []
    for _ in range(200):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    assert lrs == pytest.approx([warmup_factor(k, 100, 0.01) * 0.1 ** (k / 200) for k in range(200)])
    assert lrs[0] == pytest.approx(0.01) and lrs[150] == pytest.approx(0.1 ** 0.75)
    with pytest.raises(ValueError, match="warmup_steps"):
        exponential_decay(opt, 0.1, 200, warmup_steps=-1)


def test_guard_fires_on_a_forced_collapse_and_records_it(tmp_path, scene_cache, caplog):
    cfg = compose_train([*TINY, *QUICK_GUARD, "trainer.max_steps=12", "callbacks.collapse_guard.restart=false",
                         "system.model.lpips_nets=[]", f"paths.cache_dir={scene_cache}"], tmp_path / "run")
    zero_density(cfg)
    metrics, objects = train(cfg)
    guard = metrics["collapse_guard"]
    assert guard["collapse_detected"] is True and guard["collapse_step"] == 4 and guard["restarts"] == 0
    assert objects["trainer"].global_step == 12  # restart=false: warned, training went on
    assert "collapse detected at step 4" in caplog.text and "data.precrop_steps" in caplog.text
    assert caplog.text.count("collapse detected") == 1  # once
    written = json.loads((Path(cfg.paths.output_dir) / "metrics.json").read_text())
    assert written["collapse_guard"]["collapse_detected"] is True


def test_final_collapsed_is_measured_on_the_final_weights(tmp_path, scene_cache):
    """A run that collapses and comes back (training goes on without a restart): the guard records the
    collapse, and its final check on the final weights says they are not empty."""
    cfg = compose_train([*TINY, *QUICK_GUARD, "trainer.max_steps=24", "callbacks.collapse_guard.restart=false",
                         "system.model.lpips_nets=[]", "system.turntable_frames=0", f"paths.cache_dir={scene_cache}"],
                        tmp_path / "run")
    for name in ("coarse_field", "fine_field"):
        cfg.system.model[name]._target_ = "collapse_fields.EmptyAtFirstField"
    guard = train(cfg)[0]["collapse_guard"]
    assert guard["collapse_detected"] is True and guard["collapse_step"] == 4
    assert guard["final_check"]["step"] == 24 and guard["final_check"]["fg_background_share"] < 0.9
    assert guard["final_looks_empty"] is False and guard["final_collapsed"] is False


def test_guard_stays_quiet_on_a_healthy_run(tmp_path, scene_cache):
    cfg = compose_train([*TINY, *QUICK_GUARD, "trainer.max_steps=12", "system.model.lpips_nets=[]",
                         f"paths.cache_dir={scene_cache}"], tmp_path / "run")
    metrics, objects = train(cfg)
    guard = metrics["collapse_guard"]
    assert guard["collapse_detected"] is False and guard["restarts"] == 0 and guard["checks"] == 6
    assert guard["last_check"]["fg_background_share"] < 0.9


def test_a_restart_applies_its_remedy_records_it_and_keeps_the_run_dir_consistent(tmp_path, scene_cache):
    overrides = [*TINY, *QUICK_GUARD, "trainer.max_steps=10", "system.model.lpips_nets=[]", "system.turntable_frames=0",
                 "callbacks.collapse_guard.max_restarts=1", f"paths.cache_dir={scene_cache}"]
    cfg = compose_train(overrides, tmp_path / "run")
    zero_density(cfg)
    out = Path(cfg.paths.output_dir)
    (out / ".hydra").mkdir(parents=True)
    OmegaConf.save(cfg, out / ".hydra" / "config.yaml")
    metrics, objects = train(cfg)
    guard = metrics["collapse_guard"]
    assert guard["restarts"] == 1 and guard["attempts"][0]["seed"] == 0 and guard["attempts"][0]["collapse_step"] == 4
    # the defaults' start-up loss is MSE already, so the ladder's first rung that changes something is the
    # longer start-up: 10 steps' auto start-up of 2 becomes 5 (at most half the run); the seed stays
    assert guard["attempts"][0]["remedy"] == "longer_startup"
    assert guard["attempts"][0]["change"] == "start-up 2 -> 5 steps" and guard["remedies"] == ["start-up 2 -> 5 steps"]
    assert metrics["startup"]["precrop_steps"] == 5 and metrics["startup"]["steps_trained"] == 5
    assert guard["seed"] == 0 and guard["final_collapsed"] is True  # the second attempt collapsed too: no more restarts
    assert guard["final_check"]["step"] == 10 and guard["final_check"]["fg_background_share"] == 1.0
    assert guard["collapse_detected"] is True
    assert metrics["cost"]["restarts_wall_s"] > 0 and metrics["cost"]["steps"] == 10
    # the collapsed attempt's files moved aside; the run dir's own are the final attempt's
    assert (out / "attempts" / "0" / "logs" / "metrics.csv").is_file()
    assert (out / "attempts" / "0" / "checkpoints" / "last.ckpt").is_file()
    assert torch.load(out / "checkpoints" / "last.ckpt", weights_only=False)["global_step"] == 10
    recipe = OmegaConf.load(out / ".hydra" / "config.yaml")
    assert recipe.data.precrop_steps == 5 == metrics["config"]["data"]["precrop_steps"] and recipe.seed == 0
    # a fresh initialisation: the same weights as a run started with the remedied config (with zero density
    # nothing trains, so attempt 0's weights are these too: the seed is the same)
    again = compose_train([*overrides, "data.precrop_steps=5", "callbacks.collapse_guard.restart=false"], tmp_path / "again")
    zero_density(again)
    _, fresh = train(again)
    for name, value in objects["system"].state_dict().items():
        torch.testing.assert_close(value, fresh["system"].state_dict()[name], msg=name)


def test_the_remedy_ladder_changes_the_config_one_rung_at_a_time(tmp_path):
    from nerf_lab.training.remedies import apply_next
    from nerf_lab.training.run import derive_settings

    ladder = ["mse_startup", "longer_startup", "lower_lr", "next_seed"]
    cfg = derive_settings(compose_train(["loss=huber", "system.model.startup_loss=null", "data.precrop_steps=0",
                                         "trainer.max_steps=1000"], tmp_path / "run"))
    assert apply_next(cfg, ladder, 0) == (1, "mse_startup", "start-up loss MSE, start-up of 100 steps")
    assert cfg.system.model.startup_loss._target_ == "nerf_lab.engine.losses.MSELoss" and cfg.data.precrop_steps == 100
    assert apply_next(cfg, ladder, 1) == (2, "longer_startup", "start-up 100 -> 200 steps")
    lr = OmegaConf.select(cfg, "optimizer.lr")
    assert apply_next(cfg, ladder, 2) == (3, "lower_lr", f"lr {lr:g} -> {lr / 2:g}")
    assert OmegaConf.select(cfg, "system.optimizer.lr") == lr / 2  # what the system is built with
    assert apply_next(cfg, ladder, 3) == (4, "next_seed", "seed 0 -> 1") and cfg.seed == 1
    assert apply_next(cfg, ladder, 4) is None
    # a rung already in place is passed over; a start-up at half the run cannot grow
    defaults = derive_settings(compose_train(["trainer.max_steps=10", "data.precrop_steps=5"], tmp_path / "d"))
    assert apply_next(defaults, ["mse_startup", "longer_startup", "next_seed"], 0) == (3, "next_seed", "seed 0 -> 1")
    timed = derive_settings(compose_train(["data.precrop_steps=50", "trainer.max_time=00:00:01:00"], tmp_path / "t"))
    assert apply_next(timed, ["longer_startup"], 0) == (1, "longer_startup", "start-up 50 -> 100 steps, 12 -> 24 s")
    with pytest.raises(Exception, match="unknown \\['louder'\\]"):
        CollapseGuard(remedies=["louder"])


#: 150 steps of the CPU preset on the thin scene at 32 px, tested on 4 views, the guard watching without restarts.
THIN_150 = ["data.scene=thin", "data.resolution=32", "trainer.max_steps=150", "system.model.lpips_nets=[]",
            "system.turntable_frames=0", "data.test_views=4", "data.val_views=1", "trainer.val_check_interval=1000",
            "callbacks.model_checkpoint=null", "callbacks.collapse_guard.restart=false",
            "callbacks.collapse_guard.check_every=25", "callbacks.collapse_guard.min_step=100",
            "callbacks.collapse_guard.patience=2"]


@pytest.mark.slow  # two 150-step runs of the CPU preset (108 s on an AVX2-only CPU)
def test_the_old_preset_collapses_on_a_mostly_empty_scene_and_the_defaults_train(tmp_path, scene_cache):
    """The thin scene (a small dark object, ~5% of the pixels): the CPU preset as it was (paper's infinite
    last interval, no precrop) renders only the background; with the defaults it learns the object."""
    common = [*THIN_150, "data.precrop_steps=75", f"paths.cache_dir={scene_cache}"]
    old, _ = train(compose_train([*common, "model.last_interval=infinite", "data.precrop_steps=0"], tmp_path / "old"))
    new, _ = train(compose_train(common, tmp_path / "new"))
    assert old["collapse_guard"]["collapse_detected"] is True
    assert old["collapse_guard"]["last_check"]["fg_background_share"] > 0.9
    assert new["collapse_guard"]["collapse_detected"] is False
    assert new["collapse_guard"]["last_check"]["fg_background_share"] < 0.5
    assert new["quality"]["test"]["psnr"] > old["quality"]["test"]["psnr"] + 3.0


@pytest.mark.slow  # two 150-step runs of the CPU preset on the thin scene (~75 s each on an AVX2-only CPU, 1 thread)
def test_huber_collapses_without_the_mse_start_up_and_trains_with_it(tmp_path, scene_cache):
    """The cause, at test scale: on the thin scene (a small dark object on white, like mic) Huber caps each
    residual's gradient at delta, so from the first step every ray pulls with the same force, the
    background's many rays outvote the object's few and the field settles on the empty scene. With the
    start-up's loss MSE (the default), whose pull grows with the residual, the object is in the field before
    the zoo loss takes over, and it stays."""
    common = [*THIN_150, "loss=huber", f"paths.cache_dir={scene_cache}"]
    without, _ = train(compose_train([*common, "system.model.startup_loss=null"], tmp_path / "without"))
    with_mse, _ = train(compose_train(common, tmp_path / "with"))
    assert without["startup"]["loss"] is None and with_mse["startup"] == {
        "precrop_steps": 30, "precrop_seconds": None, "steps_trained": 30, "loss": "MSELoss"}
    assert without["collapse_guard"]["collapse_detected"] is True
    assert without["collapse_guard"]["last_check"]["fg_background_share"] > 0.9
    assert with_mse["collapse_guard"]["collapse_detected"] is False
    assert with_mse["collapse_guard"]["last_check"]["fg_background_share"] < 0.5
    assert with_mse["quality"]["test"]["psnr"] > without["quality"]["test"]["psnr"] + 3.0


def background_only_batch_share(views, patch_size: int, n_patches: int, draws: int = 1000) -> float:
    """The share of ``draws`` patch batches (the training sampler's) without one foreground pixel."""
    from nerf_lab.data.datamodule import PatchBatches

    fg = foreground_mask(views.images, views.alphas, torch.ones(3)).float()[..., None]
    batches = PatchBatches(views, patch_size, n_patches, draws, extras={"fg": fg})
    torch.manual_seed(0)
    return sum(float(batches[k]["fg"].sum()) == 0.0 for k in range(draws)) / draws


def test_four_ssim_patches_leave_a_third_of_a_thin_scenes_batches_background_only(tmp_path):
    """SSIM's collapse, its statistic: on the thin scene at 100 px (~4% of the pixels the object), four 16x16
    patches per batch (SSIM's former default) miss the object in about a third of the batches, and an SSIM
    step on background only pulls the field towards the empty scene with nothing pulling back; sixteen 8x8
    patches, the same 1024 rays, miss it in far fewer. The same number of rays lands on the object either way
    (on average): what differs is how often a step holds none."""
    import yaml

    from nerf_lab.data.blender import load_split
    from nerf_lab.data.simulator import simulate_scene

    spec = yaml.safe_load((Path(__file__).parents[1] / "conf" / "scene" / "thin.yaml").read_text())
    spec["cameras"]["views"] = {"train": 20, "val": 1, "test": 1}
    views = load_split(simulate_scene(spec, tmp_path / "thin"), "train", 100)
    four, sixteen = background_only_batch_share(views, 16, 4), background_only_batch_share(views, 8, 16)
    assert four > 0.25 and sixteen < 0.5 * four, (four, sixteen)


#: The thin scene at 100 px for 600 steps (a 120-step MSE start-up), like mic at 100x100, the guard watching
#: without restarts, so that the final weights say whether the field came back.
THIN_100_600 = [*(o for o in THIN_150 if not o.startswith(("data.resolution=", "trainer.max_steps=", "callbacks.collapse_guard.min_step="))),
                "data.resolution=100", "trainer.max_steps=600", "seed=1", "callbacks.collapse_guard.min_step=50",
                "trainer.precision=32-true"]


@pytest.mark.slow  # two 600-step runs of the CPU preset at 100 px (~80 s each, Intel Xeon, 2 cores)
def test_ssim_with_four_patches_collapses_after_the_start_up_and_the_default_patches_train(tmp_path, scene_cache):
    """SSIM's cause, at test scale: with four 16x16 patches per batch, many batches of a mostly empty scene hold
    only background, whose SSIM a white render maximises; once the start-up's central crop ends, the field
    empties (seed 1, measured in bf16-mixed: at step 175, and it stayed empty). The default, sixteen 8x8 patches of the same 1024 rays,
    puts the object in nearly every batch and trains."""
    common = [*THIN_100_600, "loss=ssim", f"paths.cache_dir={scene_cache}"]
    four, _ = train(compose_train([*common, "data.patch_size=16", "data.n_patches=4", "loss.window=11"],
                                  tmp_path / "four"))
    sixteen, _ = train(compose_train(common, tmp_path / "sixteen"))
    assert four["startup"]["steps_trained"] == sixteen["startup"]["steps_trained"] == 120
    assert four["collapse_guard"]["collapse_detected"] is True
    assert four["collapse_guard"]["last_check"]["fg_background_share"] > 0.9
    assert sixteen["collapse_guard"]["collapse_detected"] is False
    assert sixteen["collapse_guard"]["last_check"]["fg_background_share"] < 0.5
    # the four-patch run's final weights render the empty scene (15.75 dB measured in bf16-mixed: the white image)
    assert sixteen["quality"]["test"]["psnr"] > four["quality"]["test"]["psnr"] + 10.0


def test_the_collapse_warning_names_the_loss_where_the_loss_is_the_lever(caplog):
    from types import SimpleNamespace

    from nerf_lab.training.callbacks import loss_hint
    from nerf_lab.engine.losses import HuberLoss, LogCoshLoss, MSELoss, SSIMLoss

    assert "loss.delta=0.1" in loss_hint(HuberLoss(0.1)) and "loss=mse" in loss_hint(HuberLoss(0.1))
    assert "data.n_patches" in loss_hint(SSIMLoss()) and "loss=mse" in loss_hint(SSIMLoss(mse_weight=0.5))
    assert loss_hint(SSIMLoss(mse_weight=1.0)) == loss_hint(MSELoss()) == loss_hint(LogCoshLoss()) == loss_hint(None) == ""
    guard = CollapseGuard(restart=False)
    guard.history = [{"fg_background_share": 1.0, "fg_opacity": 0.0, "fg_psnr": 4.3}]
    trainer = SimpleNamespace(world_size=1, lightning_module=SimpleNamespace(loss=HuberLoss(0.1)))
    with caplog.at_level("WARNING", logger="nerf_lab.training.callbacks"):
        guard.on_collapse(trainer, 200)
    assert "collapse detected at step 200" in caplog.text and "Things to try: loss=mse or loss=log_cosh" in caplog.text


def test_the_start_up_follows_the_runs_length():
    from nerf_lab.training.run import startup_length

    assert startup_length(300, None) == (60, None)  # a fifth of a short run
    assert startup_length(2000, None) == (400, None)
    assert startup_length(3500, None) == (500, None) == startup_length(5000, None)  # at most NeRF's 500
    assert startup_length(1000000, "00:00:05:00") == (500, 60.0)  # a time budget: at most a fifth of it too
    assert startup_length(-1, "00:00:01:00") == (500, 12.0)


def test_auto_start_up_is_resolved_into_the_recipe(tmp_path):
    from nerf_lab.training.run import derive_settings

    cfg = derive_settings(compose_train(["trainer.max_steps=300"], tmp_path / "a"))
    assert (cfg.data.precrop_steps, cfg.data.precrop_seconds) == (60, None)
    assert OmegaConf.to_container(cfg.settings_source)["data.precrop_steps"] == "run length"
    timed = derive_settings(compose_train(["trainer.max_time=00:00:02:00", "data.precrop_steps=100"], tmp_path / "b"))
    assert (timed.data.precrop_steps, timed.data.precrop_seconds) == (100, 24.0)
    assert OmegaConf.to_container(timed.settings_source)["data.precrop_steps"] == "config"


def test_a_time_budgeted_start_up_ends_when_its_share_of_the_clock_is_spent():
    from nerf_lab.data.datamodule import RayBatchSampler, StartupPhase

    now = [0.0]
    phase = StartupPhase(steps=10, seconds=2.5, clock=lambda: now[0])
    seen = []
    for step in range(12):
        seen.append(phase.active(step))
        now[0] += 1.0  # a second a step
    assert seen == [True] * 3 + [False] * 9 and phase.end_step == 3
    assert phase.active(2) and not phase.active(3)  # decided once: it stays ended
    assert StartupPhase(4).end_step == 4 and not StartupPhase(0).active(0)
    # the passes over the rays start where the start-up ended: the first pass covers every ray once
    sampler = RayBatchSampler(48, 8, precrop=torch.arange(6), precrop_steps=10, precrop_seconds=2.5)
    sampler.startup.clock = lambda: now[0]
    items = []
    for item in sampler:
        items.append(item)
        now[0] += 1.0
    assert [s for _, s in items] == [True] * 3 + [False] * 3
    later = RayBatchSampler(48, 8, precrop=torch.arange(6), precrop_steps=10, precrop_seconds=2.5, step_source=lambda: 6)
    later.startup = sampler.startup
    assert sorted(i for rows, _ in [*items[3:], *list(later)[:3]] for i in rows) == list(range(48))


def test_start_up_patches_lie_in_the_centre_of_their_views():
    from nerf_lab.data.blender import ViewSet
    from nerf_lab.data.datamodule import PatchBatches

    n, h, w = 3, 40, 60
    image = torch.zeros(n, h, w, 3)
    image[:, 10:30, 15:45] = 1.0  # the central half
    views = ViewSet(images=image, alphas=torch.ones(n, h, w), poses=torch.eye(4).expand(n, 4, 4).clone(),
                    focal=50.0, height=h, width=w, depths=None)
    patches = PatchBatches(views, patch_size=8, n_patches=64, n_batches=4, precrop_frac=0.5)
    torch.manual_seed(0)
    start = patches[(0, True)]
    assert start["startup"] is True and bool((start["rgb"] == 1.0).all())  # every start-up patch inside the centre
    later = patches[(1, False)]
    assert later["startup"] is False and bool((later["rgb"] == 0.0).any())
    big = PatchBatches(views, patch_size=32, n_patches=8, n_batches=1, precrop_frac=0.25)  # larger than the crop
    assert big._span(h, 0.25) == (4, 5) and big._span(w, 0.25) == (14, 15)


def test_a_start_up_batch_trains_with_the_start_up_loss():
    from nerf_lab.engine.losses import HuberLoss, MSELoss

    system_loss, startup_loss = HuberLoss(0.1), MSELoss()
    from nerf_lab.engine.fields import NeRFField
    from nerf_lab.engine.model import NeRFModel

    field = NeRFField(depth=1, width=8, skips=(), pos_freqs=2, dir_freqs=2)
    model = NeRFModel(field, None, system_loss, n_coarse=4, startup_loss=startup_loss)
    assert model.loss_for({"startup": True}) is startup_loss
    assert model.loss_for({"startup": False}) is system_loss and model.loss_for({}) is system_loss
    model = NeRFModel(field, None, system_loss, n_coarse=4, startup_loss=None)
    assert model.loss_for({"startup": True}) is system_loss
