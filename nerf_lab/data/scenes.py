"""Finding scene specs: a name in ``conf/scene/`` or a path to a YAML file."""

from __future__ import annotations

from pathlib import Path

from omegaconf import OmegaConf

#: The project's Hydra config directory.
CONF_DIR = Path(__file__).resolve().parents[2] / "conf"
SCENE_DIR = CONF_DIR / "scene"


def scene_names() -> list[str]:
    """Names of the scenes in the library (``conf/scene/*.yaml``)."""
    return sorted(p.stem for p in SCENE_DIR.glob("*.yaml"))


def load_scene_spec(name_or_path: str) -> dict:
    """The spec of a library scene by name, or of a YAML file by path, as a plain dict."""
    path = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml"):
        path = SCENE_DIR / f"{name_or_path}.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"unknown scene '{name_or_path}': no {path} (library scenes: {', '.join(scene_names())})")
    return OmegaConf.to_container(OmegaConf.load(path), resolve=True)
