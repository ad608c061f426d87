"""Reading a finished run back: its recipe, its checkpoint and its system. ``render``, ``distill`` and
``report`` all load runs through here.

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
    if path.suffix == ".ckpt":
        if not path.is_file():
            raise UserInputError(f"{path}: no such checkpoint")
        run_dir = path.parent.parent if path.parent.name == "checkpoints" else path.parent
        ckpt = path
    else:
        run_dir = path
        ckpt = Path(checkpoint) if checkpoint else run_dir / "checkpoints" / "last.ckpt"
    if not (run_dir / ".hydra" / "config.yaml").is_file():
        raise UserInputError(f"{run_dir} is not a run dir: no .hydra/config.yaml")
    if not ckpt.is_file():
        raise UserInputError(f"{run_dir}: no checkpoint at {ckpt}")
    return run_dir, ckpt


def load_run_config(run_dir: str | Path) -> DictConfig:
    """The run's recipe (``.hydra/config.yaml``) with ``paths.output_dir`` pointing at the run dir."""
    run_dir = Path(run_dir)
    recipe = run_dir / ".hydra" / "config.yaml"
    if not recipe.is_file():
        raise UserInputError(f"{run_dir} is not a run dir: no .hydra/config.yaml")
    cfg = OmegaConf.load(recipe)
    cfg.paths.output_dir = str(run_dir)
    return cfg


def file_digest(path: str | Path, length: int = 16) -> str:
    """The first ``length`` hex digits of the file's SHA-256."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()[:length]


def load_state_strictly(module: torch.nn.Module, state: dict[str, torch.Tensor], source: str | Path) -> None:
    """``module.load_state_dict(state)`` where every key and shape must match; otherwise one
    :class:`UserInputError` that names ``source`` and lists the missing, unexpected and mis-shaped keys
    (expected vs found)."""
    expected = module.state_dict()
    missing = [k for k in expected if k not in state]
    unexpected = [k for k in state if k not in expected]
    shapes = [f"{k}: expected {tuple(expected[k].shape)}, found {tuple(state[k].shape)}"
              for k in expected if k in state and tuple(expected[k].shape) != tuple(state[k].shape)]
    if missing or unexpected or shapes:
        parts = []
        if shapes:
            parts.append("shapes differ: " + "; ".join(shapes[:6]) + (" ..." if len(shapes) > 6 else ""))
        if missing:
            parts.append(f"missing keys: {', '.join(missing[:6])}" + (" ..." if len(missing) > 6 else ""))
        if unexpected:
            parts.append(f"unexpected keys: {', '.join(unexpected[:6])}" + (" ..." if len(unexpected) > 6 else ""))
        raise UserInputError(f"{source} does not fit its run's config: " + " | ".join(parts))
    module.load_state_dict(state, strict=True)


def load_system(path: str | Path, checkpoint: str | Path | None = None):
    """Rebuild a run's NeRFSystem from its recipe and load its weights strictly (CPU, eval mode).

    ``path``: a run dir or a ``.ckpt`` inside one. Returns (system, config, checkpoint path)."""
    import hydra

    run_dir, ckpt = resolve_checkpoint(path, checkpoint)
    cfg = load_run_config(run_dir)
    cfg.system.output_dir = None
    system = hydra.utils.instantiate(cfg.system)
    try:
        state = torch.load(ckpt, map_location="cpu", weights_only=True)["state_dict"]
    except (RuntimeError, KeyError, EOFError) as err:
        raise UserInputError(f"{ckpt}: not a readable Lightning checkpoint ({type(err).__name__}: {err})") from None
    load_state_strictly(system, state, ckpt)
    return system.eval(), cfg, ckpt



def read_metrics(run_dir: str | Path) -> dict | None:
    """A run's metrics.json (``status`` ``ok`` or ``failed``), or None when the run has not written one."""
    import json

    path = Path(run_dir) / "metrics.json"
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise UserInputError(f"{path}: not valid JSON ({err})") from None
