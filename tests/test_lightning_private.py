"""The private Lightning names nerf_lab uses (nerf_lab/training/lightning_private.py): each still there and doing
what we rely on; and no other module of the package touches a private Lightning name."""

from __future__ import annotations

import re
from pathlib import Path

import lightning.pytorch as pl
import pytest
import torch

from nerf_lab.training import lightning_private

PACKAGE = Path(__file__).resolve().parents[1] / "nerf_lab"
PRIVATE_USES = re.compile(r"\._trainer\b|_checkpoint_connector|_logger_connector|_hydra_subprocess_cmd")


def test_a_module_knows_whether_it_is_attached_to_a_trainer():
    module = pl.LightningModule()
    assert lightning_private.attached_trainer(module) is None
    trainer = pl.Trainer(accelerator="cpu", logger=False, enable_checkpointing=False, enable_progress_bar=False,
                         enable_model_summary=False)
    module.trainer = trainer  # what fit() does
    assert lightning_private.attached_trainer(module) is trainer


def test_the_checkpoint_dict_is_dumped_without_saving(tmp_path):
    class Tiny(pl.LightningModule):
        def __init__(self):
            super().__init__()
            self.layer = torch.nn.Linear(2, 1)

        def training_step(self, batch, batch_idx):
            return self.layer(batch).sum()

        def configure_optimizers(self):
            return torch.optim.SGD(self.parameters(), lr=0.1)

    trainer = pl.Trainer(accelerator="cpu", max_steps=2, logger=False, enable_checkpointing=False,
                         enable_progress_bar=False, enable_model_summary=False, default_root_dir=tmp_path)
    trainer.fit(Tiny(), torch.utils.data.DataLoader(torch.randn(4, 2), batch_size=2))
    checkpoint = lightning_private.dump_checkpoint(trainer)
    assert checkpoint["global_step"] == 2 and "layer.weight" in checkpoint["state_dict"]
    assert not list(tmp_path.rglob("*.ckpt"))


class _Recorder(pl.LightningModule):
    """Records, at each step's on_train_batch_end, whether the loggers write that step."""

    def __init__(self):
        super().__init__()
        self.layer = torch.nn.Linear(2, 1)
        self.written: list[bool] = []

    def training_step(self, batch, batch_idx):
        return self.layer(batch).sum()

    def on_train_batch_end(self, outputs, batch, batch_idx):
        self.written.append(lightning_private.logs_this_step(self.trainer))

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.1)


class _StopAt(pl.Callback):
    def __init__(self, step: int):
        self.step = step

    def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx):
        trainer.should_stop = trainer.should_stop or trainer.global_step >= self.step


@pytest.mark.parametrize("stop_at, written", [(None, [False, False, True, False, False, True, False]),
                                              (5, [False, False, True, False, True])])
def test_a_step_is_known_to_be_logged_every_n_steps_and_when_the_trainer_stops(tmp_path, stop_at, written):
    module = _Recorder()
    trainer = pl.Trainer(accelerator="cpu", max_steps=7, log_every_n_steps=3, logger=False,
                         enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
                         default_root_dir=tmp_path, callbacks=[_StopAt(stop_at)] if stop_at else [])
    trainer.fit(module, torch.utils.data.DataLoader(torch.randn(16, 2), batch_size=2))
    assert module.written == written


def test_the_ddp_launcher_takes_our_command_and_gets_its_own_back():
    from lightning.pytorch.strategies.launchers import subprocess_script

    original = subprocess_script._hydra_subprocess_cmd
    assert callable(original)

    def ours(local_rank: int):
        return ["python", "x.py"], "."

    with lightning_private.ddp_child_commands(ours):
        assert subprocess_script._hydra_subprocess_cmd is ours
    assert subprocess_script._hydra_subprocess_cmd is original


def test_no_other_module_touches_a_private_lightning_name():
    uses = [f"{path.relative_to(PACKAGE.parent)}:{n}" for path in PACKAGE.rglob("*.py")
            if path.name != "lightning_private.py"
            for n, line in enumerate(path.read_text().splitlines(), 1) if PRIVATE_USES.search(line)]
    assert uses == []
