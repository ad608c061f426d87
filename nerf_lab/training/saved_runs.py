"""Reading a finished run back: its recipe, its checkpoint and its system. ``render`` and ``distill`` load
runs through here (a run's metrics.json is read through :mod:`nerf_lab.training.record`).

A run dir is what ``train.py`` wrote: ``.hydra/config.yaml`` (the recipe with every value actually used)
and ``checkpoints/last.ckpt``.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from nerf_lab.errors import UserInputError


def resolve_checkpoint(path: str | Path, checkpoint: str | Path | None = None) -> tuple[Path, Path]:
    """``path`` is a run dir or a ``.ckpt`` file inside one (``<run>/checkpoints/x.ckpt``); ``checkpoint``
    overrides the file. Returns (run dir, checkpoint file); a missing one is a :class:`UserInputError`
    naming the path."""
    path = Path(os.path.normpath(path))
    if path.suffix == ".ckpt" or path.is_file():
        if not path.is_file():
            raise UserInputError(f"{path}: no such checkpoint")
        run_dir = path.parent.parent if path.parent.name == "checkpoints" else path.parent
        ckpt = path
    else:
        if not path.exists():
            raise UserInputError(f"{path}: no such run dir or checkpoint (expected a run dir written by train.py "
                                 "or a .ckpt inside one)")
        run_dir = path
        ckpt = Path(checkpoint) if checkpoint else run_dir / "checkpoints" / "last.ckpt"
    if not (run_dir / ".hydra" / "config.yaml").is_file():
        raise UserInputError(f"{run_dir} is not a run dir: no .hydra/config.yaml")
    if not ckpt.is_file():
        present = sorted(p.name for p in (run_dir / "checkpoints").glob("*.ckpt"))
        found = (f"found {', '.join(present)}: pick one with --checkpoint" if present else
                 "found none: did the run reach its first checkpoint? callbacks.model_checkpoint=null writes none")
        raise UserInputError(f"{run_dir}: no checkpoint at {ckpt} ({found})")
    return run_dir, ckpt


#: The keys a recipe's ``system`` block held before the model had a block of its own (``system.model``).
MODEL_KEYS = ("coarse_field", "fine_field", "loss", "startup_loss", "n_coarse", "n_fine", "near", "far", "ndc",
              "contract", "last_interval", "background", "loss_weights", "render_chunk", "lpips_nets",
              "lpips_weights", "occupancy", "occupancy_grid")


#: Where the modules of the flat package of earlier versions live now (a recipe's ``_target_`` may name them).
MOVED_MODULES = {
    **{m: f"engine.{m}" for m in ("cameras", "encoding", "fields", "hashgrid", "voxels", "occupancy", "sampling",
                                  "volume_rendering", "losses", "metrics", "lpips", "fused", "device")},
    **{m: f"training.{m}" for m in ("system", "callbacks", "run", "distill", "optim", "schedules", "allocator",
                                    "remedies", "record", "lightning_private", "launchers", "resolvers",
                                    "config_checks", "saved_runs", "machine")},
}
#: Names an earlier ``nerf_lab.system`` re-exported for the recipes that named them there.
MOVED_NAMES = {f"nerf_lab.system.{name}": f"nerf_lab.training.schedules.{name}"
               for name in ("exponential_decay", "max_time_seconds", "warmup_factor")}


def upgraded_target(target: str) -> str:
    """A ``_target_`` of an earlier layout as it is named now (``nerf_lab.fields.NeRFField`` ->
    ``nerf_lab.engine.fields.NeRFField``); today's are returned as they are."""
    if target in MOVED_NAMES:
        return MOVED_NAMES[target]
    parts = target.split(".")
    if len(parts) > 2 and parts[0] == "nerf_lab" and parts[1] in MOVED_MODULES:
        return ".".join(["nerf_lab", MOVED_MODULES[parts[1]], *parts[2:]])
    return target


def _upgrade_targets(node):
    """``node`` (a recipe as plain dicts and lists) with each ``_target_`` named as it is now."""
    if isinstance(node, dict):
        return {k: upgraded_target(v) if k == "_target_" and isinstance(v, str) else _upgrade_targets(v)
                for k, v in node.items()}
    if isinstance(node, list):
        return [_upgrade_targets(v) for v in node]
    return node


def upgrade_recipe(cfg: DictConfig) -> DictConfig:
    """A recipe of an earlier layout in today's: each ``_target_`` names the module where its object lives now,
    and where ``system.model`` did not exist yet, the model's keys move from ``system`` into ``system.model`` (a
    NeRFModel). Interpolations stay as they were written; a recipe already so comes back equal."""
    recipe = _upgrade_targets(OmegaConf.to_container(cfg, resolve=False))
    system = recipe.get("system")
    if isinstance(system, dict) and "model" not in system and "coarse_field" in system:
        system["model"] = {"_target_": "nerf_lab.engine.model.NeRFModel",
                           **{key: system.pop(key) for key in MODEL_KEYS if key in system}}
    return OmegaConf.create(recipe)


def load_run_config(run_dir: str | Path) -> DictConfig:
    """The run's recipe (``.hydra/config.yaml``, :func:`upgrade_recipe`'d) with ``paths.output_dir`` pointing at
    the run dir."""
    run_dir = Path(run_dir)
    cfg = OmegaConf.load(run_dir / ".hydra" / "config.yaml")  # resolve_checkpoint has checked it is there
    cfg.paths.output_dir = str(run_dir)
    return upgrade_recipe(cfg)


def file_digest(path: str | Path, length: int = 16) -> str:
    """The first ``length`` hex digits of the file's SHA-256."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()[:length]


def read_checkpoint(path: str | Path) -> dict:
    """The contents of a Lightning ``.ckpt`` (read with ``weights_only=True``, on the CPU). A file that is
    missing, not a checkpoint (a text file, random bytes, another pickle) or holds no ``state_dict`` of
    tensors is one :class:`UserInputError` naming the file, what was expected and what was found (its callers
    have checked that the file is there)."""
    path = Path(path)
    import warnings

    try:
        with warnings.catch_warnings(record=True) as caught:  # torch warns about the junk it was given
            warnings.simplefilter("always")
            checkpoint = torch.load(path, map_location="cpu", weights_only=True)
        for warning in caught:  # a file that loads: its warnings are worth seeing
            warnings.warn_explicit(warning.message, warning.category, warning.filename, warning.lineno)
    except OSError as err:
        raise UserInputError(f"{path}: cannot read the checkpoint ({err.strerror or err})") from None
    except Exception as err:  # noqa: BLE001 - whatever the bytes make torch.load raise (UnpicklingError, ...)
        size = path.stat().st_size
        raise UserInputError(f"{path}: not a checkpoint (expected a .ckpt written by train.py, found a "
                             f"{size}-byte file torch.load cannot read: {type(err).__name__})") from None
    if not isinstance(checkpoint, dict) or "state_dict" not in checkpoint:
        found = (f"a dict with keys {', '.join(map(str, list(checkpoint)[:6]))}" if isinstance(checkpoint, dict)
                 else f"a {type(checkpoint).__name__}")
        raise UserInputError(f"{path}: not a Lightning checkpoint (expected a dict with 'state_dict', found {found})")
    state = checkpoint["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise UserInputError(f"{path}: not a Lightning checkpoint (expected 'state_dict' to map names to tensors, "
                             f"found a {type(state).__name__})")
    return checkpoint


def state_mismatch(module: torch.nn.Module, state: dict[str, torch.Tensor]) -> str | None:
    """What keeps ``state`` from loading strictly into ``module``: the mis-shaped keys (expected vs found),
    the missing and the unexpected ones, in one line; None when every key and shape matches."""
    expected = module.state_dict()
    missing = [k for k in expected if k not in state]
    unexpected = [k for k in state if k not in expected]
    shapes = [f"{k}: expected {tuple(expected[k].shape)}, found {tuple(state[k].shape)}"
              for k in expected if k in state and tuple(expected[k].shape) != tuple(state[k].shape)]
    if not (missing or unexpected or shapes):
        return None
    parts = []
    if shapes:
        parts.append("shapes differ: " + "; ".join(shapes[:6]) + (f" ... ({len(shapes)} in all)" if len(shapes) > 6 else ""))
    if missing:
        parts.append(f"missing keys: {', '.join(missing[:6])}" + (f" ... ({len(missing)} in all)" if len(missing) > 6 else ""))
    if unexpected:
        parts.append(f"unexpected keys: {', '.join(unexpected[:6])}"
                     + (f" ... ({len(unexpected)} in all)" if len(unexpected) > 6 else ""))
    return " | ".join(parts)


def load_state_strictly(module: torch.nn.Module, state: dict[str, torch.Tensor], source: str | Path) -> None:
    """``module.load_state_dict(state)`` where every key and shape must match; otherwise one
    :class:`UserInputError` that names ``source`` and lists the missing, unexpected and mis-shaped keys
    (expected vs found)."""
    problem = state_mismatch(module, state)
    if problem:
        raise UserInputError(f"{source} does not fit its run's config: {problem}")
    module.load_state_dict(state, strict=True)


def load_system(path: str | Path, checkpoint: str | Path | None = None):
    """Rebuild a run's NeRFSystem from its recipe and load its weights strictly (CPU, eval mode).

    ``path``: a run dir or a ``.ckpt`` inside one. Returns (system, config, checkpoint path)."""
    import hydra

    run_dir, ckpt = resolve_checkpoint(path, checkpoint)
    cfg = load_run_config(run_dir)
    cfg.system.output_dir = None
    from nerf_lab.training.system import upgrade_state_dict

    state = upgrade_state_dict(read_checkpoint(ckpt)["state_dict"])
    system = hydra.utils.instantiate(cfg.system)
    load_state_strictly(system, state, ckpt)
    return system.eval(), cfg, ckpt


def precision_context(precision: str | int | None, device: str = "cpu"):
    """The region a run's forward passes ran in under its ``trainer.precision``, from Lightning's own
    precision plugin, for rendering it as it was trained and tested: autocast for ``bf16-mixed`` and
    ``16-mixed``, nothing for anything else (``32``, ``32-true``, None)."""
    from lightning.pytorch.plugins.precision import MixedPrecision, Precision

    precision = str(precision or "32")
    plugin = MixedPrecision(precision, device) if precision in ("bf16-mixed", "16-mixed") else Precision()
    return plugin.forward_context()
