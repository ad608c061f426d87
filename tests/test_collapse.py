"""The empty-scene collapse: the guard that detects it and restarts, and the start-up defaults that keep
a mostly-empty scene from collapsing."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from conftest import TINY, compose_train
from omegaconf import OmegaConf

from nerf_lab.callbacks import CollapseGuard, foreground_mask
from nerf_lab.data.datamodule import RayBatchSampler, central_ray_indices
from nerf_lab.run import train
from nerf_lab.system import exponential_decay, warmup_factor

#: The guard on a short leash: judge from step 4, two collapsed checks in a row.
QUICK_GUARD = ["callbacks.collapse_guard.check_every=2", "callbacks.collapse_guard.min_step=4",
               "callbacks.collapse_guard.patience=2", "callbacks.collapse_guard.probe_rays=64"]


def zero_density(cfg) -> None:
    for name in ("field", "coarse_field"):
        cfg.system[f"{name}" if name == "coarse_field" else "fine_field"]._target_ = "collapse_fields.ZeroDensityField"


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
    batches = list(sampler)
    assert len(batches) == 6
    assert all(set(b) <= set(index.tolist()) for b in batches[:3])
    later = [i for b in batches[3:] for i in b]
    assert not set(later) <= set(index.tolist())  # the whole image afterwards
    resumed = RayBatchSampler(48, 8, precrop=index, precrop_steps=3, start_step=3)
    assert not set(i for b in resumed for i in b) <= set(index.tolist())  # a resumed run does not crop again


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
                         "system.lpips_nets=[]", f"paths.cache_dir={scene_cache}"], tmp_path / "run")
    zero_density(cfg)
    metrics, objects = train(cfg)
    guard = metrics["collapse_guard"]
    assert guard["collapse_detected"] is True and guard["collapse_step"] == 4 and guard["restarts"] == 0
    assert objects["trainer"].global_step == 12  # restart=false: warned, training went on
    assert "collapse detected at step 4" in caplog.text and "data.precrop_steps" in caplog.text
    assert caplog.text.count("collapse detected") == 1  # once
    written = json.loads((Path(cfg.paths.output_dir) / "metrics.json").read_text())
    assert written["collapse_guard"]["collapse_detected"] is True


def test_guard_stays_quiet_on_a_healthy_run(tmp_path, scene_cache):
    cfg = compose_train([*TINY, *QUICK_GUARD, "trainer.max_steps=12", "system.lpips_nets=[]",
                         f"paths.cache_dir={scene_cache}"], tmp_path / "run")
    metrics, objects = train(cfg)
    guard = metrics["collapse_guard"]
    assert guard["collapse_detected"] is False and guard["restarts"] == 0 and guard["checks"] == 6
    assert guard["last_check"]["fg_background_share"] < 0.9


def test_a_restart_starts_fresh_with_the_next_seed_and_keeps_the_run_dir_consistent(tmp_path, scene_cache):
    overrides = [*TINY, *QUICK_GUARD, "trainer.max_steps=10", "system.lpips_nets=[]", "system.turntable_frames=0",
                 "callbacks.collapse_guard.max_restarts=1", f"paths.cache_dir={scene_cache}"]
    cfg = compose_train(overrides, tmp_path / "run")
    zero_density(cfg)
    out = Path(cfg.paths.output_dir)
    (out / ".hydra").mkdir(parents=True)
    OmegaConf.save(cfg, out / ".hydra" / "config.yaml")
    metrics, objects = train(cfg)
    guard = metrics["collapse_guard"]
    assert guard["restarts"] == 1 and guard["attempts"][0]["seed"] == 0 and guard["attempts"][0]["collapse_step"] == 4
    assert guard["seed"] == 1 and guard["final_collapsed"] is True  # the second attempt collapsed too: no more restarts
    assert guard["collapse_detected"] is True
    assert metrics["cost"]["restarts_wall_s"] > 0 and metrics["cost"]["steps"] == 10
    # the collapsed attempt's files moved aside; the run dir's own are the final attempt's
    assert (out / "attempts" / "0" / "logs" / "metrics.csv").is_file()
    assert (out / "attempts" / "0" / "checkpoints" / "last.ckpt").is_file()
    assert torch.load(out / "checkpoints" / "last.ckpt", weights_only=False)["global_step"] == 10
    assert OmegaConf.load(out / ".hydra" / "config.yaml").seed == 1 == metrics["config"]["seed"]
    # a fresh initialisation: the same weights as a run started with seed 1 (and not those of attempt 0)
    again = compose_train([*overrides, "seed=1", "callbacks.collapse_guard.restart=false"], tmp_path / "again")
    zero_density(again)
    _, fresh = train(again)
    first = torch.load(out / "attempts" / "0" / "checkpoints" / "last.ckpt", weights_only=False)["state_dict"]
    for name, value in objects["system"].state_dict().items():
        torch.testing.assert_close(value, fresh["system"].state_dict()[name], msg=name)
    assert any(not torch.equal(first[n], v) for n, v in objects["system"].state_dict().items())


@pytest.mark.slow  # two 150-step runs of the CPU preset (108 s on an AVX2-only CPU)
def test_the_old_preset_collapses_on_a_mostly_empty_scene_and_the_defaults_train(tmp_path, scene_cache):
    """The thin scene (a small dark object, ~5% of the pixels): the CPU preset as it was (paper's infinite
    last interval, no precrop) renders only the background; with the defaults it learns the object."""
    common = ["data.scene=thin", "data.resolution=32", "trainer.max_steps=150", "data.precrop_steps=75",
              "system.lpips_nets=[]", "system.turntable_frames=0", "data.test_views=4", "data.val_views=1",
              "trainer.val_check_interval=1000", "callbacks.model_checkpoint=null",
              "callbacks.collapse_guard.restart=false", "callbacks.collapse_guard.check_every=25",
              "callbacks.collapse_guard.min_step=100", "callbacks.collapse_guard.patience=2",
              f"paths.cache_dir={scene_cache}"]
    old, _ = train(compose_train([*common, "model.last_interval=infinite", "data.precrop_steps=0"], tmp_path / "old"))
    new, _ = train(compose_train(common, tmp_path / "new"))
    assert old["collapse_guard"]["collapse_detected"] is True
    assert old["collapse_guard"]["last_check"]["fg_background_share"] > 0.9
    assert new["collapse_guard"]["collapse_detected"] is False
    assert new["collapse_guard"]["last_check"]["fg_background_share"] < 0.5
    assert new["quality"]["test"]["psnr"] > old["quality"]["test"]["psnr"] + 3.0


def test_the_collapse_warning_names_the_loss_where_the_loss_is_the_lever(caplog):
    from types import SimpleNamespace

    from nerf_lab.callbacks import loss_hint
    from nerf_lab.losses import HuberLoss, LogCoshLoss, MSELoss, SSIMLoss

    assert "loss.delta=0.1" in loss_hint(HuberLoss(0.1)) and "loss=mse" in loss_hint(HuberLoss(0.1))
    assert "loss=mse" in loss_hint(SSIMLoss()) and "loss=mse" in loss_hint(SSIMLoss(mse_weight=0.5))
    assert loss_hint(SSIMLoss(mse_weight=1.0)) == loss_hint(MSELoss()) == loss_hint(LogCoshLoss()) == loss_hint(None) == ""
    guard = CollapseGuard(restart=False)
    guard.history = [{"fg_background_share": 1.0, "fg_opacity": 0.0, "fg_psnr": 4.3}]
    trainer = SimpleNamespace(world_size=1, lightning_module=SimpleNamespace(loss=HuberLoss(0.1)))
    with caplog.at_level("WARNING", logger="nerf_lab.callbacks"):
        guard.on_collapse(trainer, 200)
    assert "collapse detected at step 200" in caplog.text and "Things to try: loss=mse or loss=log_cosh" in caplog.text
