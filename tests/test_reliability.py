"""Reliability: non-finite steps are skipped and counted, runs stop cleanly and say why, signals save a
checkpoint, a resumed run's step count and cost add up, and the same seed gives the same metrics."""

from __future__ import annotations

import copy
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import lightning.pytorch as pl
import pytest
import torch
from conftest import ROOT, TINY

from nerf_lab.errors import RunStopped
from nerf_lab.training.run import train


class PoisonSteps(pl.Callback):
    """Makes the given training batches non-finite: ``output`` multiplies the fine field's rgb by nan or inf,
    ``gradient`` puts nan into one weight's gradient; records whether parameters and Adam state moved."""

    def __init__(self, batches: list[int], where: str = "output", value: str = "nan", from_batch: int | None = None):
        self.batches, self.where, self.value, self.from_batch = set(batches), where, float(value), from_batch
        self.untouched: list[bool] = []
        self._handles = []

    def poisoned(self, batch_idx: int, trainer) -> bool:
        index = trainer.global_step + trainer.lightning_module.skipped_steps
        return index in self.batches or (self.from_batch is not None and index >= self.from_batch)

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if not self.poisoned(batch_idx, trainer):
            return
        self._before = ({k: v.detach().clone() for k, v in pl_module.state_dict().items()},
                        copy.deepcopy(trainer.optimizers[0].state_dict()))
        field = pl_module.model.fine_field
        if self.where == "output":
            self._handles.append(field.register_forward_hook(lambda m, i, out: (out[0] * self.value, out[1])))
        else:
            weight = next(p for p in field.parameters() if p.ndim == 2)
            self._handles.append(weight.register_hook(lambda g: g * float("nan")))

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if not self._handles:
            return
        for handle in self._handles:
            handle.remove()
        self._handles = []
        params, optim = self._before
        same_params = all(torch.equal(params[k], v) for k, v in pl_module.state_dict().items())
        after = trainer.optimizers[0].state_dict()
        same_optim = json.dumps(_plain(optim)) == json.dumps(_plain(after))
        self.untouched.append(same_params and same_optim)


def _plain(state: dict):
    """An optimiser state dict as JSON-able lists (tensors to values)."""
    if isinstance(state, dict):
        return {str(k): _plain(v) for k, v in state.items()}
    if isinstance(state, (list, tuple)):
        return [_plain(v) for v in state]
    if isinstance(state, torch.Tensor):
        return state.tolist()
    return state


def add_poison(cfg, **kwargs) -> None:
    cfg.callbacks.poison = {"_target_": "test_reliability.PoisonSteps", **kwargs}


@pytest.mark.parametrize(("where", "value"), [("output", "nan"), ("output", "inf"), ("gradient", "nan")])
def test_a_non_finite_step_is_skipped_without_touching_weights_or_adam_and_counted(tiny_cfg, where, value):
    add_poison(tiny_cfg, batches=[1, 3], where=where, value=value)
    tiny_cfg.trainer.max_steps = 5
    metrics, objects = train(tiny_cfg)
    poison = next(c for c in objects["trainer"].callbacks if isinstance(c, PoisonSteps))
    assert poison.untouched == [True, True]  # no parameter, no Adam moment, no Adam step count moved
    assert metrics["status"] == "ok"
    assert metrics["cost"]["skipped_steps"] == 2
    assert objects["trainer"].global_step == 5  # max_steps counts the steps that were taken
    assert metrics["cost"]["steps"] == 7  # batches seen, skipped ones included
    log = (Path(tiny_cfg.paths.output_dir) / "logs" / "metrics.csv").read_text().splitlines()
    column = log[0].split(",").index("train/skipped_steps")
    assert max(float(row.split(",")[column]) for row in log[1:] if row.split(",")[column]) == 2.0


def test_non_finite_steps_in_a_row_stop_the_run_keeping_the_last_good_checkpoint(tiny_cfg):
    add_poison(tiny_cfg, batches=[], from_batch=4)
    tiny_cfg.trainer.max_steps = 50
    tiny_cfg.system.max_skipped_in_row = 3
    tiny_cfg.callbacks.model_checkpoint.every_n_train_steps = 2
    with pytest.raises(RunStopped) as stopped:
        train(tiny_cfg)
    message = str(stopped.value)
    assert "\n" not in message and "3 steps in a row" in message and "step 4" in message
    written = json.loads((Path(tiny_cfg.paths.output_dir) / "metrics.json").read_text())
    assert written["status"] == "stopped" and written["error"] == message
    assert written["checkpoint_step"] == 4 and Path(written["checkpoint"]).is_file()
    assert written["cost"]["skipped_steps"] == 3
    kept = torch.load(written["checkpoint"], map_location="cpu", weights_only=False)
    assert all(torch.isfinite(v).all() for v in kept["state_dict"].values())


def test_the_command_line_reports_a_stopped_run_in_one_line(capsys):
    from nerf_lab.tools.user_errors import exit_on_user_error

    with pytest.raises(SystemExit) as exited, exit_on_user_error():
        raise RunStopped("run stopped: 3 steps in a row had a non-finite loss")
    assert exited.value.code == 1
    assert capsys.readouterr().err == "error: run stopped: 3 steps in a row had a non-finite loss\n"


def test_max_skipped_in_row_must_be_positive(tiny_cfg):
    from nerf_lab.tools.user_errors import user_error

    tiny_cfg.system.max_skipped_in_row = 0
    with pytest.raises(Exception, match="max_skipped_in_row must be >= 1, got 0") as raised:
        train(tiny_cfg)
    assert user_error(raised.value) is not None  # the command line prints it as one line, exit 2


def test_the_batch_of_a_step_depends_on_the_seed_and_the_step_only(monkeypatch):
    from nerf_lab.data.datamodule import RayBatchSampler

    monkeypatch.setenv("PL_GLOBAL_SEED", "7")
    index = torch.arange(10)
    whole = RayBatchSampler(80, 8, precrop=index, precrop_steps=3)
    first_pass = [b for _, (b, _) in zip(range(10), iter(whole))]
    second_pass = [b for _, (b, _) in zip(range(10), iter(whole))]  # a new epoch goes on from step 10
    torch.manual_seed(123)  # the global generator does not matter
    resumed = RayBatchSampler(80, 8, precrop=index, precrop_steps=3, step_source=lambda: 4)
    assert [b for b, _ in resumed] == (first_pass + second_pass)[4:14]
    steps = first_pass + second_pass
    assert all(set(b) <= set(range(10)) for b in steps[:3]) and steps[3] != steps[13]  # precrop, then passes
    assert sorted(i for b in steps[3:13] for i in b) == list(range(80))  # a pass covers every ray once
    monkeypatch.setenv("PL_GLOBAL_SEED", "8")
    assert [b for _, (b, _) in zip(range(10), iter(RayBatchSampler(80, 8, precrop=index, precrop_steps=3)))] != first_pass


def run_cli(args: list[str], cache: Path, **kwargs) -> subprocess.Popen:
    env = {**os.environ, "NERF_LAB_CACHE": str(cache), "OMP_NUM_THREADS": "1"}
    # the run starts with SIGINT at its default whatever this process did with it (an ignored signal stays
    # ignored across exec, and Python then installs no KeyboardInterrupt handler)
    return subprocess.Popen([sys.executable, "train.py", *args], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL), **kwargs)


def wait_for_checkpoint(directory: Path, proc: subprocess.Popen, timeout: float = 300.0) -> None:
    """Until ``directory`` holds a periodic checkpoint (they replace each other: keep top 1)."""
    start = time.monotonic()
    while not list(directory.glob("step*.ckpt")):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - start < timeout, f"no checkpoint appeared in {directory}"
        time.sleep(0.1)
    time.sleep(1.0)  # the checkpoint and its last.ckpt copy are complete


LONG_TINY = [*TINY, "trainer.max_steps=100000", "trainer.val_check_interval=1000000", "system.model.lpips_nets=[]",
             "callbacks.model_checkpoint.every_n_train_steps=3", "system.turntable_frames=0"]


@pytest.mark.parametrize(("sent", "status"), [(signal.SIGTERM, 143),
                                              pytest.param(signal.SIGINT, 1, marks=pytest.mark.slow)])  # 15 s each
def test_a_signal_saves_a_checkpoint_and_the_run_resumes_from_it(tmp_path, scene_cache, sent, status):
    first = tmp_path / "first"
    proc = run_cli([*LONG_TINY, f"hydra.run.dir={first}"], scene_cache)
    wait_for_checkpoint(first / "checkpoints", proc)
    proc.send_signal(sent)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == status, err
    written = json.loads((first / "metrics.json").read_text())
    assert written["status"] == "interrupted" and written["step"] >= 3
    saved = torch.load(first / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    assert saved["global_step"] == written["step"]
    assert f"resume with: python train.py ckpt_path={first / 'checkpoints' / 'last.ckpt'}" in err
    # resume to a few steps further: the count goes on and the cost adds up across the pieces
    second = tmp_path / "second"
    end = written["step"] + 2
    resumed = run_cli([f"ckpt_path={first / 'checkpoints' / 'last.ckpt'}", f"trainer.max_steps={end}",
                       f"hydra.run.dir={second}"], scene_cache)
    _, err = resumed.communicate(timeout=240)
    assert resumed.returncode == 0, err
    done = json.loads((second / "metrics.json").read_text())
    assert done["status"] == "ok" and done["cost"]["steps"] == end
    first_piece = saved["callbacks"]["CostMeter"]["fit_seconds"]
    assert first_piece > 0 and done["cost"]["train_wall_s"] > first_piece


class SignalsOnCollect:
    """An object whose finalizer sends this process SIGINT: Python's own handler would raise the
    KeyboardInterrupt inside ``__del__``, where it is printed as "Exception ignored" and lost."""

    def __del__(self) -> None:
        os.kill(os.getpid(), signal.SIGINT)


def test_a_ctrl_c_that_lands_in_a_finalizer_still_stops_the_fit_at_the_next_batch():
    from nerf_lab.training.callbacks import InterruptCheckpoint

    guard = InterruptCheckpoint()
    guard.on_fit_start(None, None)
    try:
        assert signal.getsignal(signal.SIGINT) == guard._on_sigint
        SignalsOnCollect()  # collected at once: the signal arrives inside its finalizer
        time.sleep(0.01)
        assert guard.sigint_received
        with pytest.raises(KeyboardInterrupt):
            guard.on_train_batch_end(None, None, None, None, 0)
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # a later Ctrl-C acts at once
    finally:
        guard._restore_handler()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_second_ctrl_c_stops_at_once_and_a_finished_fit_gives_the_handler_back():
    from nerf_lab.training.callbacks import InterruptCheckpoint

    guard = InterruptCheckpoint()
    guard.on_fit_start(None, None)
    try:
        guard._on_sigint(signal.SIGINT, None)
        with pytest.raises(KeyboardInterrupt):
            guard._on_sigint(signal.SIGINT, None)
    finally:
        guard._restore_handler()
    guard.on_fit_start(None, None)
    guard.on_fit_end(None, None)  # no Ctrl-C: the fit ends and Python's handler is back for the test pass
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


@pytest.mark.parametrize("precision", ["32-true", "bf16-mixed"])
def test_the_same_seed_gives_the_same_metrics(tmp_path, scene_cache, precision):
    from conftest import compose_train

    runs = []
    for k in range(2):
        cfg = compose_train([*TINY, f"paths.cache_dir={scene_cache}", "trainer.max_steps=6", "system.model.lpips_nets=[]",
                             "system.turntable_frames=0", f"trainer.precision={precision}"], tmp_path / f"run{k}")
        runs.append(train(cfg)[0])
    a, b = (r["quality"] for r in runs)
    if precision == "32-true":  # float32 CPU kernels at a fixed thread count: bit for bit
        assert a["per_view"] == b["per_view"] and a["train_mse"] == b["train_mse"]
    else:  # oneDNN's bf16 kernels are not promised to be bitwise reproducible (docs/reliability.md: Determinism)
        assert abs(a["test"]["psnr"] - b["test"]["psnr"]) < 0.1


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["bf16-mixed", "32-true"])
def test_a_run_killed_with_sigkill_and_resumed_ends_where_the_uninterrupted_run_does(tmp_path, scene_cache, precision):
    steps = ["trainer.max_steps=90", "callbacks.model_checkpoint.every_n_train_steps=30",
             "trainer.val_check_interval=1000000", "system.model.lpips_nets=[]", "system.turntable_frames=0",
             f"trainer.precision={precision}"]
    whole = run_cli([*TINY, *steps, f"hydra.run.dir={tmp_path / 'whole'}"], scene_cache)
    _, err = whole.communicate(timeout=600)
    assert whole.returncode == 0, err
    killed = run_cli([*TINY, *steps, f"hydra.run.dir={tmp_path / 'killed'}"], scene_cache)
    wait_for_checkpoint(tmp_path / "killed" / "checkpoints", killed)
    killed.send_signal(signal.SIGKILL)
    killed.communicate(timeout=60)
    assert not (tmp_path / "killed" / "metrics.json").exists()  # nothing that looks like a finished run
    last = torch.load(tmp_path / "killed" / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    assert 30 <= last["global_step"] < 90  # killed mid-run; at most the steps since the last checkpoint are lost
    resumed = run_cli([f"ckpt_path={tmp_path / 'killed' / 'checkpoints' / 'last.ckpt'}",
                       f"hydra.run.dir={tmp_path / 'resumed'}"], scene_cache)
    _, err = resumed.communicate(timeout=600)
    assert resumed.returncode == 0, err
    a = json.loads((tmp_path / "whole" / "metrics.json").read_text())
    b = json.loads((tmp_path / "resumed" / "metrics.json").read_text())
    assert b["cost"]["steps"] == a["cost"]["steps"] == 90
    same = lambda cfg: {k: v for k, v in cfg["trainer"].items() if k != "default_root_dir"}  # noqa: E731
    assert same(b["config"]) == same(a["config"]) and b["config"]["model"] == a["config"]["model"]
    assert abs(a["quality"]["test"]["psnr"] - b["quality"]["test"]["psnr"]) < 0.1
    if precision == "32-true":  # ray batches and jitter are functions of (seed, step): bit for bit
        assert a["quality"]["per_view"] == b["quality"]["per_view"]
