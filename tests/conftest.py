"""Shared fixtures: the real Hydra config composed and shrunk, and a scene cache per test session."""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import DictConfig, OmegaConf

ROOT = Path(__file__).resolve().parents[1]
CONF_DIR = ROOT / "conf"
sys.path.insert(0, str(Path(__file__).parent))
# model.field.compile=auto runs eagerly in the tests and in the runs they start: on a fresh machine every test process
# would compile the hash encoding afresh (the suite took 13.6 minutes so from a fresh clone); the tests that build
# the encoding with compile=True compile it (tests/test_hashgrid.py)
os.environ.setdefault("NERF_LAB_COMPILE", "0")

#: Overrides that make a run take seconds: the small model, few steps, few views.
TINY = ["model=small", "debug=fast", "model.n_coarse=8", "model.n_fine=8", "model.micro_batch=128",
        "data.batch_size=256"]


@pytest.fixture(autouse=True)
def python_ctrl_c_handler():
    """Each test starts and ends with Python's own Ctrl-C handler. Lightning leaves SIGINT ignored after a
    KeyboardInterrupt in fit (and at SIG_DFL after a DDP teardown); left so in this process, every run a later
    test starts as a subprocess would inherit the ignored SIGINT, and a Ctrl-C test would wait for ever."""
    signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(autouse=True)
def records_fit_the_schema(request):
    """Every metrics.json a test's runs leave in its tmp_path fits ``nerf_lab.training.record``'s schema, whatever the
    status (ok, stopped, interrupted, failed): the schema is checked against every real run the suite makes.
    A test that writes records by hand that are not meant to fit is marked ``records_by_hand``."""
    tmp = request.getfixturevalue("tmp_path") if "tmp_path" in request.fixturenames else None
    yield
    if tmp is None or request.node.get_closest_marker("records_by_hand"):
        return
    import json

    from nerf_lab.training.record import check_record

    for path in sorted(tmp.rglob("metrics.json")):
        try:
            record = json.loads(path.read_text())
        except ValueError:
            pytest.fail(f"{path}: a run left a metrics.json that is not JSON")
        problems = check_record(record)
        assert not problems, f"{path.relative_to(tmp)} does not fit nerf_lab/training/record.py's schema: {problems[:5]}"


def made_up_ok_record(seed: int = 0, psnr: float = 25.0) -> dict:
    """A complete ``ok`` record with made-up values (every section the schema asks for), for tests that
    stand in for a run."""
    check = {"step": 10, "fg_opacity": 0.9, "fg_psnr": 20.0, "fg_background_share": 0.0}
    return {
        "status": "ok",
        "quality": {"test": {"psnr": psnr, "ssim": 0.9, "lpips_alex": 0.1, "lpips_vgg": 0.2},
                    "per_view": [{"view": 0, "psnr": psnr, "ssim": 0.9, "lpips_alex": 0.1, "lpips_vgg": 0.2}],
                    "test_views": 1, "train_mse": 0.001,
                    "metric_sources": {"lpips_alex": {"available": True, "weights": "made up"}}},
        "cost": {"train_wall_s": 10.0, "train_step_s": 9.0, "steps": 10, "rays_trained": 2560, "rays_per_s": 284.4,
                 "skipped_steps": 0, "peak_rss_mb": 500.0, "peak_rss_since": "run start", "peak_cuda_mb": None,
                 "render_s_per_image": 0.1, "world_size": 1, "parameters": 1000,
                 "samples_per_ray": {"train": 16.0, "render": 16.0},
                 "machine": {"cpu": "a made-up CPU", "cores": 2, "threads": 2, "torch": "2.13.0", "device": "cpu"},
                 "restarts_wall_s": 0.0},
        "startup": {"precrop_steps": 0, "precrop_seconds": None, "steps_trained": 0, "loss": None},
        "image_size": [64, 64], "depth_png_range": [2.0, 6.0],
        "config": {"seed": seed, "data": {"scene": "default"}},
        "data_fingerprint": {"poses": "0" * 16, "views": 100, "image_size": [64, 64], "pixels": "0" * 16,
                             "scene_hash": None},
        "collapse_guard": {"collapse_detected": False, "collapse_step": None, "checks": 1, "last_check": check,
                           "final_check": check, "final_looks_empty": False, "final_collapsed": False,
                           "restarts": 0, "attempts": [], "seed": seed, "remedies": []},
    }


@pytest.fixture(scope="session")
def scene_cache(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("scene_cache")
    os.environ["NERF_LAB_CACHE"] = str(path)
    return path


def compose_train(overrides: list[str], output_dir: Path) -> DictConfig:
    """The real `train` config with ``overrides``, writing into ``output_dir``."""
    GlobalHydra.instance().clear()
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        cfg = compose("train", overrides=[*overrides, f"paths.output_dir={output_dir}"])
    OmegaConf.set_struct(cfg, False)  # tests patch values freely
    cfg.paths.output_dir = str(output_dir)
    return cfg


@pytest.fixture
def tiny_cfg(tmp_path, scene_cache) -> DictConfig:
    return compose_train([*TINY, f"paths.cache_dir={scene_cache}"], tmp_path / "run")


def run_with_recipe(overrides: list[str], out: Path, scene_cache: Path) -> dict:
    """A run as train.py makes it, with its recipe in ``.hydra/config.yaml`` (what ``load_system`` and a
    distillation's teacher read): ``{"metrics": ..., "system": ..., "trainer": ..., ...}``."""
    from nerf_lab.training.run import train

    cfg = compose_train([*overrides, f"paths.cache_dir={scene_cache}"], out)
    (out / ".hydra").mkdir(parents=True, exist_ok=True)
    OmegaConf.save(cfg, out / ".hydra" / "config.yaml")
    metrics, objects = train(cfg)
    return {"metrics": metrics, **objects}


@pytest.fixture(scope="session")
def simulated_captures(tmp_path_factory) -> dict[str, Path]:
    """The default scene at 16 px (8 train, 1 val, 2 test views), simulated once and written in every
    layout: ``blender`` (the simulator's own), ``llff``, ``colmap``, ``nerfstudio`` -> its dir; and seen
    forward-facing (``forward_blender``, ``forward_llff``: 10 train views on a 40° arc)."""
    import copy

    import yaml

    from nerf_lab.data.simulator import simulate_scene
    from nerf_lab.tools.simulate import capture_writers

    spec = copy.deepcopy(yaml.safe_load((CONF_DIR / "scene" / "default.yaml").read_text()))
    spec["cameras"].update(resolution=16, views={"train": 8, "val": 1, "test": 2})
    root = tmp_path_factory.mktemp("captures")
    dirs = {"blender": simulate_scene(spec, root / "blender")}
    for name, write in capture_writers().items():
        dirs[name] = Path(write(dirs["blender"], root / name))
        if dirs[name].is_file():  # a writer that returns its json
            dirs[name] = dirs[name].parent
    # the same scene as a forward-facing capture (LLFF's kind): the cameras on a 40-degree arc facing one way
    spec["cameras"].update(azimuth_deg=[10.0, 50.0], elevation_deg=[5.0, 20.0],
                           views={"train": 10, "val": 1, "test": 2})
    dirs["forward_blender"] = simulate_scene(spec, root / "forward_blender")
    dirs["forward_llff"] = Path(capture_writers()["llff"](dirs["forward_blender"], root / "forward_llff"))
    return dirs


# ------------------------------------------------------------------------- the walk over every user error
#: The test that checks every user error of the package was reached through the command line in this run.
USER_ERROR_WALK = "tests/test_user_error_walk.py"
WHOLE_DEFAULT_SUITE = pytest.StashKey[bool]()
OWN_ERROR_LOG = pytest.StashKey[str]()


def pytest_configure(config):
    """Every user error the command line reports in this session (in this process or a subprocess) appends its
    site to one file, which the walk reads at the end."""
    import tempfile

    from nerf_lab.errors import REPORTED_ERRORS_ENV

    if os.environ.get(REPORTED_ERRORS_ENV):  # a log the caller keeps (tests/error_table.py reads it)
        return
    handle, path = tempfile.mkstemp(prefix="nerf_lab_reported_errors_", suffix=".jsonl")
    os.close(handle)
    os.chmod(path, 0o666)  # a test runs a command as another uid (nobody), whose errors count too
    os.environ[REPORTED_ERRORS_ENV] = path
    config.stash[OWN_ERROR_LOG] = path


def pytest_unconfigure(config):
    path = config.stash.get(OWN_ERROR_LOG, None)
    if path:
        Path(path).unlink(missing_ok=True)


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(session, config, items):
    """The walk runs last, after every test that reaches a user error; it judges only a whole default run."""
    walk = [item for item in items if item.nodeid.startswith(USER_ERROR_WALK)]
    items[:] = [item for item in items if item not in walk] + walk
    targets = {Path(arg.split("::")[0]).resolve() for arg in config.args} or {Path.cwd().resolve()}
    config.stash[WHOLE_DEFAULT_SUITE] = (
        targets <= {ROOT, ROOT / "tests"} and not config.option.keyword and not config.option.deselect
        and (config.option.markexpr or "not slow") == "not slow" and not config.getoption("lf", False))


def _streams_to_this_test(logging) -> None:
    """Console log handlers made during an earlier test (Lightning's, at its import) hold that test's captured,
    since closed, stream: point them at this test's."""
    loggers = [logging.root, *(v for v in logging.Logger.manager.loggerDict.values() if isinstance(v, logging.Logger))]
    for logger in loggers:
        for handler in logger.handlers:
            if type(handler) is logging.StreamHandler and getattr(handler.stream, "closed", False):
                handler.stream = sys.stderr  # (setStream would flush the closed one)


def run_command_line(command: list[str], capsys) -> tuple[int, str]:
    """``python <command>`` run in this process, as the shell would run it: ``["train.py", "loss=l1"]`` or
    ``["-m", "nerf_lab.tools.render", RUN, POSES]``. Returns (exit status, stderr). A second process would cost
    seconds of imports per case; the code path from ``sys.argv`` to the one-line error is the same."""
    import importlib
    import logging
    import runpy

    if command[0] == "-m":
        module, args = command[1], command[2:]
        entry = importlib.import_module(module)
        argv0 = str(Path(entry.__file__))

        def call() -> int | None:
            return entry.main(args)
    else:  # the script as __main__ (Hydra finds conf/ beside the file it was called from)
        script, args = ROOT / command[0], command[1:]
        argv0 = str(script)

        def call() -> None:
            runpy.run_path(str(script), run_name="__main__")

    saved_argv, saved_handlers, saved_level = sys.argv, logging.root.handlers[:], logging.root.level
    sys.argv = [argv0, *args]
    capsys.readouterr()
    _streams_to_this_test(logging)
    GlobalHydra.instance().clear()
    try:
        status = call() or 0
    except SystemExit as stop:
        status = stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
    finally:  # Hydra set up logging for the run: its handlers write to this test's captured streams
        sys.argv = saved_argv
        logging.root.handlers[:] = saved_handlers
        logging.root.setLevel(saved_level)
        GlobalHydra.instance().clear()
    return status, capsys.readouterr().err


def reader_error(fmt: str, root, *options: str, capsys) -> str:
    """The one-line message of ``python -m nerf_lab.tools.check_data FORMAT ROOT [option=value ...]`` (run in this
    process) for a dir that the reader refuses: exit status 2, ``error: <message>`` and nothing else on stderr."""
    status, err = run_command_line(["-m", "nerf_lab.tools.check_data", fmt, str(root), *options], capsys)
    assert status == 2, f"status {status}: {err[-2000:]}"
    assert err.startswith("error: ") and err.count("\n") == 1, err[-2000:]
    return err[len("error: "):-1]
