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
    from nerf_lab.run import train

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
    from nerf_lab.simulate import capture_writers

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
