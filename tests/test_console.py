"""What a run prints: the libraries' noise gone (and only theirs), a start line, a summary at the end."""

from __future__ import annotations

import logging
import warnings

from conftest import TINY, made_up_ok_record, run_command_line

from nerf_lab.training.console import quiet_libraries, summary_lines

LEAFSPEC = "`isinstance(treespec, LeafSpec)` is deprecated, use `isinstance(treespec, TreeSpec) and treespec.is_leaf()`"


def warned(message: str, category: type[Warning], module: str) -> list[str]:
    """The warnings that reach the user when ``module`` warns ``message``, with the libraries quieted."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        quiet_libraries()
        warnings.warn_explicit(message, category, "somewhere.py", 1, module=module)
    return [str(w.message) for w in caught]


def test_a_library_warning_is_silenced_by_its_message_and_module_only():
    assert warned(LEAFSPEC, FutureWarning, "lightning.pytorch.utilities._pytree") == []
    assert warned(LEAFSPEC, FutureWarning, "nerf_lab.training.system") == [LEAFSPEC]  # not from Lightning: kept
    assert warned("some other deprecation", FutureWarning, "lightning.pytorch.utilities._pytree") != []
    manual = "Using ModelCheckpoint with manual optimization and every_n_train_steps, but no pre-optimization state"
    assert warned(manual, UserWarning, "lightning.pytorch.callbacks.model_checkpoint") == []
    assert warned("step 3 skipped: non-finite loss", UserWarning, "nerf_lab.training.system") != []  # ours stay


def test_the_tip_is_dropped_and_lightnings_other_lines_kept(caplog):
    quiet_libraries()
    quiet_libraries()  # idempotent: one filter
    logger = logging.getLogger("lightning.pytorch.utilities.rank_zero")
    assert len(logger.filters) == 1
    with caplog.at_level("INFO", logger="lightning.pytorch.utilities.rank_zero"):
        logger.info("💡 Tip: For seamless cloud logging and experiment tracking, try installing [litlogger]")
        logger.info("GPU available: False, used: False")
    assert "Tip" not in caplog.text and "GPU available" in caplog.text


def test_the_summary_says_what_a_run_reached_cost_and_wrote(tmp_path):
    lines = summary_lines(made_up_ok_record(psnr=27.125), tmp_path)
    assert lines[0] == "test: PSNR 27.12 dB, SSIM 0.900, LPIPS (alex) 0.100"
    assert lines[1] == "cost: 10 s training, 10 steps, 284 rays/s, peak RSS 500 MB"
    assert lines[2] == f"outputs: metrics {tmp_path / 'metrics.json'}, renders {tmp_path / 'renders' / 'test'}"
    (tmp_path / "turntable.gif").write_bytes(b"GIF89a")
    assert summary_lines(made_up_ok_record(), tmp_path)[2].endswith(f"turntable {tmp_path / 'turntable.gif'}")
    (tmp_path / "turntable.mp4").write_bytes(b"\x00\x00\x00\x18ftypisom")  # its video, the same frames
    assert summary_lines(made_up_ok_record(), tmp_path)[2].endswith(
        f"renders {tmp_path / 'renders' / 'test'}, turntable {tmp_path / 'turntable.gif'} and {tmp_path / 'turntable.mp4'}")


def test_a_run_prints_its_start_line_and_summary_and_no_library_noise(tmp_path, scene_cache, capsys):
    out = tmp_path / "run"
    status, err = run_command_line(["train.py", *TINY, "trainer.max_steps=3", "system.model.lpips_nets=[alex]",
                                  f"paths.cache_dir={scene_cache}", f"hydra.run.dir={out}"], capsys)
    assert status == 0, err
    log = (out / "train.log").read_text()  # what the console showed, as Hydra's log keeps it
    assert "nerf_lab: scene default (simulated), model small, loss mse, precision" in log
    assert f"run dir {out}" in log
    assert "test: PSNR " in log and "cost: " in log and f"outputs: metrics {out / 'metrics.json'}" in log
    for noise in ("💡 Tip", "LeafSpec", "saved_models"):
        assert noise not in log + err, noise
    # Lightning's own lines are printed once (through Hydra's logging, on stdout), not again on stderr
    assert log.count("`Trainer.fit` stopped: `max_steps=3` reached.") == 1
    assert "Trainer.fit" not in err and "GPU available" not in err


def test_the_summary_names_the_tensorboard_and_mlflow_commands_of_a_run_that_has_them(tmp_path):
    assert len(summary_lines(made_up_ok_record(), tmp_path)) == 3  # a CSV-only run: nothing more
    (tmp_path / "logs" / "tensorboard").mkdir(parents=True)
    (tmp_path / "mlflow.db").write_bytes(b"")
    assert summary_lines(made_up_ok_record(), tmp_path)[3:] == [
        f"tensorboard: tensorboard --logdir {tmp_path / 'logs' / 'tensorboard'}",
        f"mlflow: mlflow ui --backend-store-uri sqlite:///{tmp_path / 'mlflow.db'}"]


def test_mlflows_store_set_up_lines_are_dropped_and_its_other_lines_kept():
    quiet_libraries()
    for name, message, dropped in (
            ("mlflow.store.db.utils", "Creating initial MLflow database tables...", True),
            ("mlflow.store.db.utils", "Updating database tables", True),
            ("mlflow.store.db.utils", "Create SQLAlchemy engine with pool options {}", False),
            ("lightning.pytorch.loggers.mlflow", "Experiment with name train not found. Creating it.", True),
            ("lightning.pytorch.loggers.mlflow", "Discarding metric with string value a=b.", False),
            ("nerf_lab.training.run", "Updating database tables", False)):  # the same words elsewhere: kept
        record = logging.LogRecord(name, logging.INFO, "x.py", 1, message, None, None)
        assert bool(logging.getLogger(name).filter(record)) is not dropped, (name, message)


def test_a_run_with_tensorboard_and_mlflow_prints_no_library_noise(tmp_path, scene_cache, capsys):
    import sys

    import pytest

    pytest.importorskip("tensorboard")
    pytest.importorskip("mlflow")
    import mlflow  # noqa: F401 - its own console handler (stderr, not Hydra's log), pointed at this test's stderr

    for handler in logging.getLogger("mlflow").handlers:
        if type(handler) is logging.StreamHandler:
            handler.stream = sys.stderr
    out = tmp_path / "run"
    status, err = run_command_line(["train.py", *TINY, "trainer.max_steps=3", "system.model.lpips_nets=[]",
                                    "logger=[csv,tensorboard,mlflow]", f"paths.cache_dir={scene_cache}",
                                    f"hydra.run.dir={out}"], capsys)
    assert status == 0, err
    log = (out / "train.log").read_text()
    assert "tensorboard: tensorboard --logdir" in log and "mlflow: mlflow ui --backend-store-uri" in log
    for noise in ("MLflow database tables", "Updating database tables", "Experiment with name", "TensorFlow installation",
                  "filesystem tracking backend", "FutureWarning", "💡 Tip"):
        assert noise not in log + err, noise
