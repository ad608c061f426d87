"""User errors through the command line, one case each: ``python train.py ...`` (and the other commands) with
one mistake is one line ``error: <message>`` on stderr, exit status 2, no traceback, nothing trained. The
cases run in this process (:func:`conftest.run_command_line`: ``sys.argv`` to the same one-line handler as a
shell's process, without seconds of imports each); together with the other tests' cases they reach every user
error of the package (``tests/test_user_error_walk.py``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pytest
from conftest import run_command_line


@dataclass
class Case:
    """``command`` and the expected message, ``{tmp}`` standing for the test's tmp dir."""

    name: str
    command: list[str]
    message: str
    files: dict[str, str] = field(default_factory=dict)  # {relative path: text} written before the command

    def prepared(self, tmp: Path) -> tuple[list[str], str]:
        for relative, text in self.files.items():
            path = tmp / relative
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
        fill = lambda s: s.replace("{tmp}", str(tmp))  # noqa: E731
        return [fill(a) for a in self.command], fill(self.message)


#: A run dir as far as resuming reads it before loading: its recipe and a checkpoint file.
FAKE_RUN = {"run/.hydra/config.yaml": "seed: 0\n", "run/checkpoints/last.ckpt": "not read before the check\n"}
#: A finished run's metrics.json that says it failed (what the resolvers read).
FAILED_RUN = {"failed/metrics.json": '{"status": "failed", "error": "out of memory"}\n'}

CASES = [
    # resuming
    Case("resume: no checkpoint", ["train.py", "ckpt_path={tmp}/gone.ckpt"], "ckpt_path: no checkpoint at {tmp}/gone.ckpt"),
    Case("resume: a checkpoint outside a run dir", ["train.py", "ckpt_path={tmp}/saved/lone.ckpt"],
         "ckpt_path: {tmp}/saved/lone.ckpt is not inside a run dir (no {tmp}/.hydra/config.yaml)", {"saved/lone.ckpt": "x"}),
    Case("resume: a group override", ["train.py", "ckpt_path={tmp}/run/checkpoints/last.ckpt", "loss=huber"],
         "ckpt_path: a resumed run keeps its config; group overrides ['loss=huber'] are not allowed", FAKE_RUN),
    # the sweep's own values, resolved before any job starts
    Case("seeds=0", ["train.py", "-m", "experiment=loss_zoo", "seeds=0"], "seeds must be a whole number >= 1, got 0"),
    Case("seeds=two", ["train.py", "-m", "experiment=loss_zoo", "seeds=two"], "seeds must be a whole number >= 1, got 'two'"),
    # the trainer, the schedule, the system
    Case("max_time", ["train.py", "trainer.max_time=abc"], "trainer.max_time must be DD:HH:MM:SS, got 'abc'"),
    Case("last_interval", ["train.py", "model.last_interval=foo"], "model.last_interval must be 'infinite' or 'far', got 'foo'"),
    Case("scheduler_interval", ["train.py", "system.scheduler_interval=foo"],
         "system.scheduler_interval must be 'step' or 'epoch', got 'foo'"),
    Case("max_skipped_in_row", ["train.py", "system.max_skipped_in_row=0"], "system.max_skipped_in_row must be >= 1, got 0"),
    Case("warmup", ["train.py", "scheduler.warmup_steps=-1"],
         "scheduler: need warmup_steps >= 0 and 0 < warmup_start_ratio <= 1, got -1, 0.01"),
    Case("occupancy without its grid", ["train.py", "model.occupancy=true", "system.occupancy_grid=null"],
         "model.occupancy=true needs system.occupancy_grid (conf/train.yaml)"),
    Case("threads", ["train.py", "threads=0"], "threads=0: expected auto or a whole number >= 1"),
    Case("collapse guard remedies", ["train.py", "callbacks.collapse_guard.remedies=[foo]"],
         "callbacks.collapse_guard.remedies: unknown ['foo']; the remedies are ['mse_startup', 'longer_startup', "
         "'lower_lr', 'next_seed']"),
    Case("collapse guard patience", ["train.py", "callbacks.collapse_guard.patience=0"],
         "callbacks.collapse_guard: check_every, probe_rays and patience must be >= 1, max_restarts >= 0"),
    # DDP
    Case("DDP with patches", ["train.py", "trainer=ddp", "trainer.devices=2", "loss=ssim", "data.batch_mode=patches"],
         "data.batch_mode=patches is not supported with 2 DDP processes (each would draw the same patches); use "
         "data.batch_mode=rays or trainer.devices=1"),
    # distillation
    Case("distill without a teacher", ["train.py", "distill=teacher"],
         "distill=teacher needs distill.teacher=<a teacher run dir or its .ckpt>"),
    Case("distill novel_views", ["train.py", "distill=teacher", "distill.teacher={tmp}/run", "distill.novel_views=-1"],
         "distill.novel_views must be an integer >= 0, got -1"),
    Case("distill skip_empty_below", ["train.py", "distill=teacher", "distill.teacher={tmp}/run",
                                      "distill.skip_empty_below=2"], "distill.skip_empty_below must be in [0, 1), got 2"),
    Case("distill all weights 0", ["train.py", "distill=teacher", "distill.teacher={tmp}/run", "distill.objective.gt_weight=0",
                                   "distill.objective.teacher_rgb=0", "distill.objective.teacher_novel_rgb=0"],
         "distill: every loss weight is 0 (gt_weight, teacher_rgb, ...): nothing to train on"),
    Case("distill weight", ["train.py", "distill=teacher", "distill.teacher={tmp}/run", "distill.objective.teacher_rgb=-1"],
         "distill.teacher_rgb must be a finite number >= 0, got -1"),
    Case("distill novel_fraction", ["train.py", "distill=teacher", "distill.teacher={tmp}/run", "distill.novel_fraction=1"],
         "distill.novel_fraction must be in [0, 1), got 1"),
    # preprocessing, data
    Case("contrast bias_scale", ["train.py", "preprocess=contrast", "preprocess.bias_scale=0"],
         "preprocess.bias_scale must be > 0, got 0"),
    Case("a capture without its dir", ["train.py", "data=llff"],
         "a real capture's reader (data=llff, colmap, nerfstudio) needs data.root, the capture's dir"),
    Case("data.root and data.scene", ["train.py", "data.root={tmp}"],
         "give exactly one of data.root (a scene dir) or data.scene (a simulated scene)"),
    Case("precrop_frac", ["train.py", "data.precrop_frac=0"],
         "need data.precrop_steps >= 0 (or auto), 0 < data.precrop_frac <= 1 and data.precrop_seconds > 0 or null, "
         "got 500, 0, None"),
]


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_a_user_error_is_one_line_and_exit_status_2(case, tmp_path, capsys, scene_cache):
    command, message = case.prepared(tmp_path)
    status, err = run_command_line([*command, f"hydra.run.dir={tmp_path}/out", f"hydra.sweep.dir={tmp_path}/sweep"],
                                   capsys)
    assert status == 2, err[-3000:]
    assert "Traceback" not in err, err[-3000:]
    assert err.splitlines()[-1] == f"error: {message}"
    assert not (tmp_path / "out" / "metrics.json").exists() and not (tmp_path / "sweep").exists()
