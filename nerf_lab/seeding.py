"""Randomness as a function of (run seed, what is drawn, step): a run resumed from a checkpoint draws the
same rays and the same stratified jitter as the uninterrupted run would have at that step."""

from __future__ import annotations

import os

MASK64 = (1 << 64) - 1

#: the streams drawn per step, one seed each
RAY_ORDER, PRECROP_RAYS, STEP_JITTER, OCCUPANCY_CELLS, REGULARIZED_VERTICES = 1, 2, 3, 4, 5


def run_seed() -> int:
    """The seed ``lightning.seed_everything`` set for this run (0 when none was set)."""
    return int(os.environ.get("PL_GLOBAL_SEED", 0))


def derived_seed(*parts: int) -> int:
    """A 63-bit seed mixed from integers (SplitMix64 finaliser per part): nearby inputs give unrelated seeds."""
    state = 0x9E3779B97F4A7C15
    for part in parts:
        state = (state ^ (int(part) & MASK64)) & MASK64
        state = (state + 0x9E3779B97F4A7C15) & MASK64
        z = state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
        state = z ^ (z >> 31)
    return state >> 1


def batches_trained(trainer) -> int:
    """Training batches a trainer has been through: optimiser steps taken plus steps skipped for a
    non-finite loss or gradient (``NeRFSystem.skipped_steps``)."""
    return int(trainer.global_step) + int(getattr(trainer.lightning_module, "skipped_steps", 0) or 0)
