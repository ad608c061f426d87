"""The experiments' grids: each varies only what its table compares (one factor per comparison)."""

from __future__ import annotations

import pytest
from conftest import compose_train
from omegaconf import OmegaConf


def flat(cfg, prefix: str = "") -> dict[str, object]:
    """A resolved config as dotted key -> leaf value."""
    out: dict[str, object] = {}
    for key, value in cfg.items():
        path = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flat(value, path + "."))
        else:
            out[path] = value
    return out


def job(tmp_path, experiment: str, *overrides: str) -> dict[str, object]:
    cfg = compose_train([f"experiment={experiment}", *overrides], tmp_path / "run")  # one dir: nothing is written
    resolved = OmegaConf.to_container(cfg, resolve=False)
    resolved.pop("hydra", None)
    cfg = OmegaConf.create(resolved)
    return flat(OmegaConf.to_container(cfg, resolve=True))


FIELD_KEYS = ("model.field.", "model.coarse_field.", "model.fine_field.", "system.model.coarse_field.", "system.model.fine_field.")


@pytest.mark.parametrize("steps", ["N", "10N"])
def test_the_architecture_grids_fields_differ_only_in_the_field(tmp_path, steps):
    small = job(tmp_path, "architecture", f"distill_grid=student_{steps}")
    paper = job(tmp_path, "architecture", f"distill_grid=teacher_{steps}")
    differ = sorted(k for k in set(small) | set(paper) if small.get(k) != paper.get(k))
    assert differ, "the two jobs should differ in their fields"
    assert all(k.startswith(FIELD_KEYS) for k in differ), \
        [k for k in differ if not k.startswith(FIELD_KEYS)]
    # what the field is: 2x128 against 8x256, with the same encoding and density
    assert (small["model.field.depth"], small["model.field.width"]) == (2, 128)
    assert (paper["model.field.depth"], paper["model.field.width"]) == (8, 256)
    for key in ("data.batch_size", "system.model.n_coarse", "system.model.n_fine", "optimizer.lr", "data.precrop_steps",
                "scheduler._target_", "system.model.last_interval", "model.field.pos_freqs", "model.field.density_activation"):
        assert small[key] == paper[key], key


def test_the_architecture_grids_step_counts_are_its_only_other_factor(tmp_path):
    n, n10 = job(tmp_path, "architecture", "distill_grid=student_N"), job(tmp_path, "architecture", "distill_grid=student_10N")
    differ = sorted(k for k in set(n) | set(n10) if n.get(k) != n10.get(k))
    # the lr schedule decays over the run's steps: its length follows them
    assert differ == ["scheduler.total_steps", "system.scheduler.total_steps", "trainer.max_steps"]
    assert (n["trainer.max_steps"], n10["trainer.max_steps"]) == (500, 5000) == (n["scheduler.total_steps"], n10["scheduler.total_steps"])


def test_the_budget_grid_sweeps_five_settings_at_four_budgets(tmp_path):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from conftest import CONF_DIR

    GlobalHydra.instance().clear()
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        cfg = compose("train", overrides=["experiment=budget"], return_hydra_config=True)
        params = cfg.hydra.sweeper.params
        assert params.budget_setting.split(",") == ["fast", "small", "paper_cpu", "fast_occupancy", "hashgrid"]
        assert params["grid.budget"] == "00:00:01:00,00:00:02:00,00:00:05:00,00:00:10:00"
    fast = job(tmp_path, "budget", "budget_setting=fast", "grid.budget=00:00:01:00")
    grid = job(tmp_path, "budget", "budget_setting=fast_occupancy", "grid.budget=00:00:01:00")
    differ = sorted(k for k in set(fast) | set(grid) if fast.get(k) != grid.get(k))
    assert differ == ["model.occupancy", "system.model.occupancy"]  # the preset with and without empty-space skipping
    assert fast["trainer.max_time"] == fast["scheduler.time_budget"] == "00:00:01:00"
