"""What a collapse restart changes: the remedy ladder of ``callbacks.collapse_guard.remedies``.

When the collapse guard (:class:`nerf_lab.training.callbacks.CollapseGuard`) asks for a restart, the run
(:func:`nerf_lab.training.run.fit_with_restarts`) takes the next remedy of the ladder that changes something in the
run's config, applies it on top of the remedies before it, and trains again from a fresh initialisation.
Each remedy is a function ``remedy(cfg) -> description | None`` that edits the composed config in place and
says what it changed (None: it is in place already, so the next one is tried). The seed stays as it was,
except for the ``next_seed`` rung: a restart changes what is thought to cause a collapse, not only the dice.
"""

from __future__ import annotations

from collections.abc import Callable

from omegaconf import DictConfig, OmegaConf

MSE_TARGET = "nerf_lab.engine.losses.MSELoss"
#: The start-up a remedy gives a run that had none (steps).
MIN_STARTUP_STEPS = 100


def mse_startup(cfg: DictConfig) -> str | None:
    """The start-up's loss becomes MSE (``system.model.startup_loss``), and a run without a start-up gets one:
    MSE's pull grows with the large early residuals of the foreground, where Huber's is capped at δ and
    SSIM's is blind to a flat region's colour."""
    changes = []
    startup = OmegaConf.select(cfg, "system.model.startup_loss")
    if startup is None or OmegaConf.select(cfg, "system.model.startup_loss._target_") != MSE_TARGET:
        OmegaConf.update(cfg, "system.model.startup_loss", {"_target_": MSE_TARGET}, merge=False)
        changes.append("start-up loss MSE")
    if int(OmegaConf.select(cfg, "data.precrop_steps") or 0) == 0:
        OmegaConf.update(cfg, "data.precrop_steps", MIN_STARTUP_STEPS, merge=False)
        changes.append(f"start-up of {MIN_STARTUP_STEPS} steps")
    return ", ".join(changes) or None


def longer_startup(cfg: DictConfig) -> str | None:
    """Twice the start-up (its steps, and its share of a time budget), at most half the run's steps."""
    steps = int(OmegaConf.select(cfg, "data.precrop_steps") or 0)
    max_steps = OmegaConf.select(cfg, "trainer.max_steps")
    cap = max_steps // 2 if isinstance(max_steps, int) and max_steps > 0 else None
    longer = max(2 * steps, MIN_STARTUP_STEPS)
    longer = min(longer, cap) if cap is not None else longer
    seconds = OmegaConf.select(cfg, "data.precrop_seconds")
    if longer <= steps:
        return None
    OmegaConf.update(cfg, "data.precrop_steps", longer, merge=False)
    text = f"start-up {steps} -> {longer} steps"
    if seconds:
        OmegaConf.update(cfg, "data.precrop_seconds", 2 * float(seconds), merge=False)
        text += f", {float(seconds):g} -> {2 * float(seconds):g} s"
    return text


def lower_lr(cfg: DictConfig) -> str | None:
    """Half the learning rate (``optimizer.lr``): smaller first steps of Adam."""
    lr = OmegaConf.select(cfg, "optimizer.lr")
    if not isinstance(lr, (int, float)):
        return None
    OmegaConf.update(cfg, "optimizer.lr", lr / 2, merge=False)
    return f"lr {lr:g} -> {lr / 2:g}"


def next_seed(cfg: DictConfig) -> str:
    """Another initialisation: the next seed."""
    cfg.seed = int(cfg.seed) + 1
    return f"seed {cfg.seed - 1} -> {cfg.seed}"


#: The remedies by name, for ``callbacks.collapse_guard.remedies``.
REMEDIES: dict[str, Callable[[DictConfig], str | None]] = {
    "mse_startup": mse_startup, "longer_startup": longer_startup, "lower_lr": lower_lr, "next_seed": next_seed}


def check_ladder(ladder) -> list[str]:
    """``callbacks.collapse_guard.remedies`` as a list, every name a remedy (else a one-line error)."""
    from nerf_lab.errors import UserInputError

    ladder = list(ladder or ())
    unknown = [r for r in ladder if r not in REMEDIES]
    if unknown:
        raise UserInputError(f"callbacks.collapse_guard.remedies: unknown {unknown}; the remedies are {list(REMEDIES)}")
    return ladder


def apply_next(cfg: DictConfig, ladder: list[str], tried: int) -> tuple[int, str, str] | None:
    """Apply the first remedy of ``ladder[tried:]`` that changes ``cfg``. Returns (how many rungs of the
    ladder are used up now, its name, what it changed), or None when none is left that changes anything."""
    for position in range(tried, len(ladder)):
        change = REMEDIES[ladder[position]](cfg)
        if change is not None:
            return position + 1, ladder[position], change
    return None
