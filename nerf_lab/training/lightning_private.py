"""Every use of a private Lightning name, in one place, each with a test (tests/test_lightning_private.py)
that fails loudly when a Lightning release changes it. Nothing else in the package touches Lightning's
private names."""

from __future__ import annotations

import logging
from collections.abc import Callable
from contextlib import contextmanager

import lightning.pytorch as pl

log = logging.getLogger(__name__)


def attached_trainer(module: pl.LightningModule) -> pl.Trainer | None:
    """The trainer ``module`` is attached to, or None (``module.trainer`` raises when there is none)."""
    return module._trainer


def logs_this_step(trainer: pl.Trainer) -> bool:
    """Whether the loggers write the metrics of the training step under way (every ``log_every_n_steps``, and
    the step after which the trainer stops): asked from ``on_train_batch_end``, after the callbacks' own (the
    timer's ``max_time`` stop among them)."""
    return trainer._logger_connector.should_update_logs


def dump_checkpoint(trainer: pl.Trainer) -> dict:
    """The checkpoint dict ``trainer.save_checkpoint`` would write, without its collective barrier: for one
    process saving alone (a signal handler under DDP)."""
    return trainer._checkpoint_connector.dump_checkpoint()


@contextmanager
def ddp_child_commands(command: Callable[[int], tuple[list[str], str]]):
    """Within it, Lightning's DDP launcher starts the processes of a Hydra job with ``command(local_rank)``
    (the command line and working dir) in place of its own ``_hydra_subprocess_cmd``."""
    from lightning.pytorch.strategies.launchers import subprocess_script

    original = getattr(subprocess_script, "_hydra_subprocess_cmd", None)
    if original is None:  # another Lightning: its own command (wrong inside a multirun)
        log.warning("lightning has no _hydra_subprocess_cmd: DDP processes get Lightning's own command line")
        yield
        return
    subprocess_script._hydra_subprocess_cmd = command
    try:
        yield
    finally:
        subprocess_script._hydra_subprocess_cmd = original
