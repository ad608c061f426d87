"""The loggers besides CSV (``logger=tensorboard``, ``logger=mlflow``, several at once): what each receives from a
run, read back from what it wrote, and the one line a missing package gives. One tiny run through the command
line with all three loggers serves most tests."""

from __future__ import annotations

import csv
import io
import json
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import TINY, compose_train, run_command_line

from nerf_lab.training.loggers import flat_params, missing_packages, run_label

STEPS = 10  # debug=fast validates every 5 steps: images at steps 5 and 10


class _NoCapture:
    """What :func:`conftest.run_command_line` reads its output through, for a module's fixture (pytest captures
    the output all the same)."""

    @staticmethod
    def readouterr():
        return SimpleNamespace(out="", err="")


@pytest.fixture(scope="module")
def logged_run(tmp_path_factory, scene_cache) -> Path:
    """A tiny run (``python train.py ... logger=[csv,tensorboard,mlflow]``, a real Hydra job) -> its run dir."""
    pytest.importorskip("tensorboard")
    pytest.importorskip("mlflow")
    out = tmp_path_factory.mktemp("loggers") / "run"
    status, err = run_command_line(["train.py", *TINY, f"trainer.max_steps={STEPS}", "system.model.lpips_nets=[alex]",
                                    "logger=[csv,tensorboard,mlflow]", f"paths.cache_dir={scene_cache}",
                                    f"hydra.run.dir={out}"], _NoCapture())
    assert status == 0, err
    return out


def csv_rows(run: Path) -> list[dict[str, str]]:
    with open(run / "logs" / "metrics.csv", newline="") as file:
        return list(csv.DictReader(file))


def csv_series(run: Path, column: str) -> list[tuple[int, float]]:
    return [(int(row["step"]), float(row[column])) for row in csv_rows(run) if row.get(column)]


def events(run: Path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    accumulator = EventAccumulator(str(run / "logs" / "tensorboard"),
                                   size_guidance={"scalars": 0, "images": 0, "tensors": 0})
    accumulator.Reload()
    return accumulator


def record(run: Path) -> dict:
    return json.loads((run / "metrics.json").read_text())


def test_tensorboard_holds_the_csv_scalars(logged_run):
    accumulator = events(logged_run)
    columns = set(csv_rows(logged_run)[0]) - {"step"}
    assert {"train/loss", "train/psnr", "val/psnr"} <= columns
    assert columns <= set(accumulator.Tags()["scalars"]), columns - set(accumulator.Tags()["scalars"])
    for tag in ("train/loss", "val/psnr"):
        written = [(s.step, s.value) for s in accumulator.Scalars(tag)]
        expected = csv_series(logged_run, tag)
        assert len(expected) >= (STEPS if tag == "train/loss" else 2)
        assert [step for step, _ in written] == [step for step, _ in expected], tag
        assert [value for _, value in written] == pytest.approx([value for _, value in expected], rel=1e-6), tag


def test_tensorboard_holds_the_validation_images(logged_run):
    import imageio.v3 as iio
    from PIL import Image

    accumulator = events(logged_run)
    assert set(accumulator.Tags()["images"]) == {"val/render_gt", "val/depth"}
    shown = accumulator.Images("val/render_gt")
    assert [image.step for image in shown] == [5, 10]
    for image in shown:  # the pixels of the PNG the run saved at that step
        pixels = np.asarray(Image.open(io.BytesIO(image.encoded_image_string)).convert("RGB"))
        saved = iio.imread(logged_run / "renders" / "val" / f"step{image.step:06d}.png")
        assert pixels.shape == saved.shape and pixels.shape[1] == 2 * pixels.shape[0]  # render | ground truth
        assert np.array_equal(pixels, saved)
    depth = accumulator.Images("val/depth")[-1]
    pixels = np.asarray(Image.open(io.BytesIO(depth.encoded_image_string)).convert("RGB"))
    assert depth.step == 10 and pixels.shape == (saved.shape[0], saved.shape[0], 3)
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 1  # colour-mapped, not one flat colour


def test_tensorboard_hparams_hold_the_run_choices_and_final_metrics(logged_run):
    from tensorboard.plugins.hparams import plugin_data_pb2

    accumulator = events(logged_run)
    content = accumulator.PluginTagToContent("hparams")
    assert {"_hparams_/experiment", "_hparams_/session_start_info", "_hparams_/session_end_info"} <= set(content)
    session = plugin_data_pb2.HParamsPluginData.FromString(content["_hparams_/session_start_info"]).session_start_info
    values = {key: value.string_value or value.number_value for key, value in session.hparams.items()}
    assert values["model"] == "small" and values["loss"] == "mse" and values["data"] == "synthetic"
    assert values["seed"] == 0 and values["trainer.max_steps"] == STEPS
    assert values["model.micro_batch"] == 128  # a key the command line set
    assert "paths" not in values and "logger" not in values and len(values) < 40  # a short list, not the config
    experiment = plugin_data_pb2.HParamsPluginData.FromString(content["_hparams_/experiment"]).experiment
    tags = {info.name.tag for info in experiment.metric_infos}
    assert {"test/psnr", "test/ssim", "test/lpips_alex", "cost/train_wall_s", "cost/rays_per_s",
            "cost/peak_rss_mb"} <= tags
    test, cost = record(logged_run)["quality"]["test"], record(logged_run)["cost"]
    assert test["lpips_alex"] is not None
    for tag, expected in (("test/psnr", test["psnr"]), ("test/ssim", test["ssim"]),
                          ("test/lpips_alex", test["lpips_alex"]), ("cost/rays_per_s", cost["rays_per_s"])):
        final = accumulator.Scalars(tag)
        assert len(final) == 1 and final[0].step == STEPS, tag
        assert final[0].value == pytest.approx(expected, rel=1e-6), tag


def test_the_mlflow_store_holds_one_run_with_params_metrics_and_artifacts(logged_run):
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=f"sqlite:///{logged_run / 'mlflow.db'}")
    experiment = client.get_experiment_by_name("train")
    runs = client.search_runs([experiment.experiment_id])
    assert len(runs) == 1
    run = runs[0]
    assert run.info.status == "FINISHED" and run.info.run_name == "run"  # named after the run dir
    written = record(logged_run)
    params = run.data.params
    assert params["choice/model"] == "small" and params["choice/loss"] == "mse"
    assert params["seed"] == "0" and params["model.micro_batch"] == "128"
    assert params["trainer.max_steps"] == str(STEPS)
    assert set(flat_params(written["config"])) <= set(params)  # every leaf of the resolved config
    assert json.loads(params["model.aabb"]) == written["config"]["model"]["aabb"]
    for key, expected in (("test/psnr", written["quality"]["test"]["psnr"]),
                          ("test/lpips_alex", written["quality"]["test"]["lpips_alex"]),
                          ("cost/train_wall_s", written["cost"]["train_wall_s"]),
                          ("cost/peak_rss_mb", written["cost"]["peak_rss_mb"])):
        assert run.data.metrics[key] == pytest.approx(expected, rel=1e-12), key
    history = [(m.step, m.value) for m in client.get_metric_history(run.info.run_id, "train/loss")]
    expected = csv_series(logged_run, "train/loss")
    assert len(expected) >= STEPS and [step for step, _ in sorted(history)] == [step for step, _ in expected]
    assert [value for _, value in sorted(history)] == pytest.approx([value for _, value in expected], rel=1e-6)
    listed = {a.path for a in client.list_artifacts(run.info.run_id)}
    assert {"metrics.json", "renders", "turntable.gif", "hydra", "images"} <= listed
    for name in ("turntable.mp4",):  # where the run wrote it
        assert (name in listed) == (logged_run / name).is_file()
    renders = {Path(a.path).name for a in client.list_artifacts(run.info.run_id, "renders/test")}
    assert renders == {p.name for p in (logged_run / "renders" / "test").iterdir()} and "r_0_rgb.png" in renders
    images = [Path(a.path).name for a in client.list_artifacts(run.info.run_id, "images")]
    for key in ("val~render_gt", "val~depth"):
        for step in (5, 10):
            assert any(name.startswith(f"{key}+step+{step}+") and name.endswith(".png") for name in images), (key, step)
    artifacts = Path(run.info.artifact_uri.removeprefix("file://"))
    assert artifacts.is_relative_to(logged_run / "mlartifacts")  # inside the run dir
    assert (artifacts / "metrics.json").read_bytes() == (logged_run / "metrics.json").read_bytes()


def test_the_summary_names_the_tensorboard_and_mlflow_commands(logged_run):
    log = (logged_run / "train.log").read_text()
    assert f"tensorboard: tensorboard --logdir {logged_run / 'logs' / 'tensorboard'}" in log
    assert f"mlflow: mlflow ui --backend-store-uri sqlite:///{logged_run / 'mlflow.db'}" in log


def test_several_loggers_compose_from_the_command_line(tmp_path):
    cfg = compose_train(["logger=[csv,tensorboard]"], tmp_path / "run")
    assert list(cfg.logger) == ["csv", "tensorboard"]
    assert cfg.logger.csv._target_.endswith(".CSVLogger")
    assert cfg.logger.tensorboard._target_.endswith(".TensorBoardLogger")
    assert cfg.logger.tensorboard.save_dir == f"{tmp_path / 'run'}/logs"
    assert list(compose_train([], tmp_path / "run").logger) == ["csv"]  # the default stays the CSV alone
    assert compose_train(["~logger"], tmp_path / "run").get("logger") is None


def test_a_run_is_named_after_its_dir():
    assert run_label("runs/2026-01-02_03-04-05_000006") == "2026-01-02_03-04-05_000006"
    assert run_label("/x/multiruns/2026-01-02_03-04-05_000006/3") == "2026-01-02_03-04-05_000006/3"
    assert run_label("multiruns/loss_zoo/stamp/huber_s1") == "huber_s1"


def test_loggers_whose_packages_are_installed_need_nothing(tmp_path):
    pytest.importorskip("tensorboard")
    pytest.importorskip("mlflow")
    assert missing_packages(compose_train(["logger=[csv,tensorboard,mlflow]"], tmp_path / "run").logger) == []


@pytest.mark.parametrize("name, modules", [("tensorboard", ["tensorboard", "tensorboardX"]), ("mlflow", ["mlflow"])])
def test_a_logger_whose_package_is_missing_is_one_line(name, modules, tmp_path, capsys, monkeypatch, scene_cache):
    for module in modules:  # as if it were not installed: its import fails, find_spec finds nothing
        monkeypatch.setitem(sys.modules, module, None)
    status, err = run_command_line(["train.py", *TINY, "trainer.max_steps=1", f"logger=[csv,{name}]",
                                    f"paths.cache_dir={scene_cache}", f"hydra.run.dir={tmp_path}/out"], capsys)
    assert status == 2, err[-3000:]
    assert "Traceback" not in err, err[-3000:]
    assert err.splitlines()[-1] == f"error: logger={name} needs the {name} package: pip install -e '.[{name}]'"
    assert not (tmp_path / "out" / "checkpoints").exists() and not (tmp_path / "out" / "metrics.json").exists()


def test_a_sweeps_runs_share_one_mlflow_store_in_the_sweep_dir(tmp_path, scene_cache):
    """In a multirun the MLflow store is the sweep dir's, so that MLflow's UI lists (and compares) its runs."""
    pytest.importorskip("mlflow")
    from mlflow.tracking import MlflowClient

    sweep = tmp_path / "sweep"
    status, err = run_command_line(["train.py", "-m", *TINY, "trainer.max_steps=2", "system.turntable_frames=0",
                                    "system.model.lpips_nets=[]", "logger=mlflow", "seed=0,1",
                                    f"paths.cache_dir={scene_cache}", f"hydra.sweep.dir={sweep}"], _NoCapture())
    assert status == 0, err
    assert not (sweep / "0" / "mlflow.db").exists()
    client = MlflowClient(tracking_uri=f"sqlite:///{sweep / 'mlflow.db'}")
    runs = [r for e in client.search_experiments() for r in client.search_runs([e.experiment_id])]
    by_seed = {r.data.params["seed"]: r for r in runs}
    assert sorted(by_seed) == ["0", "1"]
    for seed, run in by_seed.items():
        record = json.loads((sweep / seed / "metrics.json").read_text())
        assert run.data.metrics["test/psnr"] == pytest.approx(record["quality"]["test"]["psnr"], abs=1e-6)
