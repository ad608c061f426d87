"""Reading a finished run back: its recipe, its checkpoint and its system. ``render`` and ``distill`` load
runs through here (a run's metrics.json is read through :mod:`nerf_lab.record`).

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


def load_run_config(run_dir: str | Path) -> DictConfig:
    """The run's recipe (``.hydra/config.yaml``) with ``paths.output_dir`` pointing at the run dir."""
    run_dir = Path(run_dir)
    cfg = OmegaConf.load(run_dir / ".hydra" / "config.yaml")  # resolve_checkpoint has checked it is there
    cfg.paths.output_dir = str(run_dir)
    return cfg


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
    state = read_checkpoint(ckpt)["state_dict"]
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
