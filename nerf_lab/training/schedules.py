"""Learning-rate schedules (``conf/scheduler``) and Lightning's ``trainer.max_time`` in seconds."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import torch


def warmup_factor(step: int, warmup_steps: int, start_ratio: float) -> float:
    """mip-NeRF's learning-rate delay: from ``start_ratio`` up to 1 over ``warmup_steps`` along a quarter sine
    (1 from ``warmup_steps`` on; 1 always when ``warmup_steps`` is 0)."""
    if warmup_steps <= 0:
        return 1.0
    return start_ratio + (1.0 - start_ratio) * math.sin(0.5 * math.pi * min(step / warmup_steps, 1.0))


def max_time_seconds(max_time) -> float | None:
    """Lightning's ``trainer.max_time`` (``"DD:HH:MM:SS"``, a dict of timedelta fields, or None) in seconds."""
    if max_time is None:
        return None
    if isinstance(max_time, str):
        from nerf_lab.errors import UserInputError

        parts = max_time.split(":")
        if len(parts) != 4 or not all(p.strip().isdigit() for p in parts):
            raise UserInputError(f"trainer.max_time must be DD:HH:MM:SS, got {max_time!r}")
        days, hours, minutes, seconds = (int(p) for p in parts)
        return float(((days * 24 + hours) * 60 + minutes) * 60 + seconds)
    import datetime

    return datetime.timedelta(**dict(max_time)).total_seconds()


def exponential_decay(optimizer: torch.optim.Optimizer, final_ratio: float, total_steps: int,
                      warmup_steps: int = 0, warmup_start_ratio: float = 0.01, time_budget=None,
                      clock: Callable[[], float] = time.monotonic) -> torch.optim.lr_scheduler.LambdaLR:
    """Learning rate decayed exponentially from its initial value to ``final_ratio`` × it at ``total_steps``
    (NeRF decays to 0.1× over its run), times a warm-up over the first ``warmup_steps`` that starts at
    ``warmup_start_ratio`` × (mip-NeRF's ``lr_delay_steps``/``lr_delay_mult``; it keeps the first large
    Adam steps from pushing a background-heavy scene into the empty-scene collapse).

    ``time_budget`` (``trainer.max_time``'s value): the decay's progress is the larger of the steps' and
    the wall clock's (``clock``, from the scheduler's creation) share of their budgets, so that a run cut
    by the clock ends decayed to ``final_ratio`` as one cut by its steps does."""
    if not 0 < final_ratio <= 1 or total_steps < 1:
        raise ValueError(f"need 0 < final_ratio <= 1 and total_steps >= 1, got {final_ratio}, {total_steps}")
    if warmup_steps < 0 or not 0 < warmup_start_ratio <= 1:
        from nerf_lab.errors import UserInputError

        raise UserInputError(f"scheduler: need warmup_steps >= 0 and 0 < warmup_start_ratio <= 1, got {warmup_steps}, {warmup_start_ratio}")
    budget_s = max_time_seconds(time_budget)
    start = clock()

    def factor(step: int) -> float:
        # with a time budget (the run's trainer.max_time), the decay follows whichever of the steps and the
        # clock is further along, so a run that the clock stops has decayed all the same
        progress = min(step, total_steps) / total_steps
        if budget_s:
            progress = max(progress, min(1.0, (clock() - start) / budget_s))
        return final_ratio ** progress * warmup_factor(step, warmup_steps, warmup_start_ratio)

    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
