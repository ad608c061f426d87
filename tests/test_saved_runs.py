"""A run saved by an earlier layout of the package still loads: its recipe's flat ``system`` block and module
paths, and its checkpoint's weight names, are read as today's."""

from __future__ import annotations

from pathlib import Path

import torch
import yaml
from conftest import TINY, run_with_recipe

from nerf_lab.training.saved_runs import MOVED_MODULES, load_system, upgraded_target

QUICK = [*TINY, "data.resolution=16", "system.model.lpips_nets=[]", "system.turntable_frames=0",
         "callbacks.collapse_guard=null", "trainer.max_steps=2", "data.test_views=1"]


def earlier_target(target: str) -> str:
    for old, new in MOVED_MODULES.items():
        if target.startswith(f"nerf_lab.{new}."):
            return target.replace(f"nerf_lab.{new}.", f"nerf_lab.{old}.", 1)
    return target


def as_earlier_layout(node):
    """A recipe node written back as the flat package had it: ``nerf_lab.engine.fields.X`` -> ``nerf_lab.fields.X``."""
    if isinstance(node, dict):
        return {k: earlier_target(v) if k == "_target_" else as_earlier_layout(v) for k, v in node.items()}
    if isinstance(node, list):
        return [as_earlier_layout(v) for v in node]
    return node


def test_a_run_of_the_earlier_layout_loads_and_renders_as_it_did(tmp_path, scene_cache):
    run_dir = tmp_path / "run"
    run_with_recipe(QUICK, run_dir, scene_cache)
    today, _, _ = load_system(run_dir)
    # the same run as the earlier layout wrote it: flat system keys, flat module paths, unprefixed weights
    old_dir = tmp_path / "old"
    (old_dir / ".hydra").mkdir(parents=True)
    (old_dir / "checkpoints").mkdir()
    recipe = yaml.safe_load((run_dir / ".hydra" / "config.yaml").read_text())
    model = recipe["system"].pop("model")
    model.pop("_target_")
    recipe["system"].update(model)
    recipe["callbacks"].pop("viewer")  # the live viewer came after that layout: its recipes have none
    recipe = as_earlier_layout(recipe)
    assert recipe["system"]["_target_"] == "nerf_lab.system.NeRFSystem"
    text = yaml.safe_dump(recipe)
    assert "nerf_lab.fields.NeRFField" in text and "nerf_lab.engine" not in text and "nerf_lab.training" not in text
    (old_dir / ".hydra" / "config.yaml").write_text(text)
    checkpoint = torch.load(run_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    checkpoint["state_dict"] = {k.removeprefix("model."): v for k, v in checkpoint["state_dict"].items()}
    assert not any(k.startswith("model.") for k in checkpoint["state_dict"])
    torch.save(checkpoint, old_dir / "checkpoints" / "last.ckpt")

    earlier, cfg, _ = load_system(old_dir)
    assert cfg.system.model._target_ == "nerf_lab.engine.model.NeRFModel"
    rays = torch.Generator().manual_seed(0)
    origins = torch.tensor([0.0, -4.0, 1.0]) + 0.1 * torch.randn(4, 4, 3, generator=rays)
    directions = torch.nn.functional.normalize(-origins, dim=-1)
    with torch.no_grad():
        a, b = today.model.render_views(origins, directions), earlier.model.render_views(origins, directions)
    assert torch.equal(a["rgb"], b["rgb"]) and torch.equal(a["depth"], b["depth"])


def test_each_earlier_target_names_todays_module():
    assert upgraded_target("nerf_lab.fields.HashGridField") == "nerf_lab.engine.fields.HashGridField"
    assert upgraded_target("nerf_lab.system.exponential_decay") == "nerf_lab.training.schedules.exponential_decay"
    assert upgraded_target("nerf_lab.data.contrast.ContrastTransform") == "nerf_lab.data.contrast.ContrastTransform"
    assert upgraded_target("torch.optim.Adam") == "torch.optim.Adam"
    import importlib

    for old, new in MOVED_MODULES.items():  # every module the map names is there
        importlib.import_module(f"nerf_lab.{new}")
    assert Path(importlib.import_module("nerf_lab.engine.model").__file__).parent.name == "engine"
