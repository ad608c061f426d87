"""Finding runs and what each one was: its experiment, its setting within the sweep, its seed, its status."""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from nerf_lab.errors import UserInputError
from nerf_lab.training.record import read_record, schema_has


@dataclass
class Run:
    """One run dir, read back.

    ``experiment``: the ``experiment=`` it was run under (None for a plain run); ``setting``: its values of
    the keys its sweep swept, seed excluded (``loss=huber``), or the dir name; ``order``: the setting's place
    in the sweep's own listing; ``metrics``: metrics.json (``status`` ``ok``, ``failed`` or ``missing`` for a
    job that never wrote one); ``scene``: the data it trained on (``default``, ``mic at 100 px``);
    ``machine``: where it ran (CPU, cores, threads, torch, device), None where metrics.json does not say."""

    dir: Path
    experiment: str | None
    setting: str
    seed: int | None
    order: int
    metrics: dict[str, Any]
    overrides: list[str] = field(default_factory=list)
    swept: list[str] = field(default_factory=list)
    scene: str = "?"
    machine: str | None = None

    @property
    def ok(self) -> bool:
        return self.metrics.get("status") == "ok"

    def value(self, key: str) -> Any:
        """A dotted key of an ok run's record (``quality.test.psnr``), or None where this run's record lacks
        it; a key that :mod:`nerf_lab.training.record`'s schema does not have is a KeyError (the report asking for
        something no run writes)."""
        if not schema_has(key):
            raise KeyError(f"{key}: not in the schema of a run's record (nerf_lab/training/record.py)")
        value: Any = self.metrics
        for part in key.split("."):
            value = value.get(part) if isinstance(value, dict) else None
        return value


def run_dirs(paths: list[Path]) -> list[Path]:
    """Each path that is a run dir (it has ``.hydra/`` or a metrics.json), or the run dirs under it (a sweep),
    in the order of their names (numbers as numbers)."""
    found: list[Path] = []
    for path in paths:
        path = Path(path)
        if (path / "metrics.json").is_file() or (path / ".hydra" / "config.yaml").is_file():
            found.append(path)
            continue
        jobs = [p for p in path.iterdir() if p.is_dir() and ((p / "metrics.json").is_file()
                or (p / ".hydra" / "config.yaml").is_file())] if path.is_dir() else []
        if not jobs:
            raise UserInputError(f"{path}: not a run dir, and no run dirs in it")
        found.extend(sorted(jobs, key=lambda p: (not p.name.isdigit(), int(p.name) if p.name.isdigit() else 0, p.name)))
    return found


def read_run(run_dir: Path) -> Run:
    metrics = read_record(run_dir) or {"status": "missing", "error": "no metrics.json: the job did not finish"}
    hydra_file, overrides_file = run_dir / ".hydra" / "hydra.yaml", run_dir / ".hydra" / "overrides.yaml"
    overrides = [str(o) for o in OmegaConf.load(overrides_file)] if overrides_file.is_file() else []
    experiment, swept, order, params = None, [], 0, {}
    if hydra_file.is_file():
        hydra_cfg = OmegaConf.load(hydra_file).hydra
        experiment = hydra_cfg.runtime.choices.get("experiment")
        params = dict(OmegaConf.to_container(hydra_cfg.sweeper.params) or {}) if hydra_cfg.get("sweeper") and hydra_cfg.sweeper.get("params") else {}
        swept = [k for k in (params or {}) if k != "seed"]
        multirun = run_dir.parent / "multirun.yaml"  # the sweep's own command line: keys swept there too
        if multirun.is_file():
            for o in OmegaConf.load(multirun).hydra.overrides.task:
                key, _, value = str(o).partition("=")
                key = key.lstrip("+~")
                if _is_sweep(value) and key != "seed" and key not in swept:
                    swept.append(key)
                    params[key] = value
    values = dict(o.split("=", 1) for o in overrides if "=" in o)
    keys = [k for k in values if k.lstrip("+~") in swept]
    if len(keys) == 1:  # one swept key: its value names the setting (loss=huber -> huber)
        setting = values[keys[0]]
    else:
        setting = ",".join(f"{k.lstrip('+~')}={values[k]}" for k in keys) if keys else run_dir.name
    if keys and hydra_file.is_file():
        listing = [str(v) for v in str(params[keys[0].lstrip("+~")]).split(",")]
        order = listing.index(values[keys[0]]) if values[keys[0]] in listing else len(listing)
    # the seed asked for (a collapse-guard restart records the seed of the final weights in the config)
    seed = int(values["seed"]) if "seed" in values else (metrics.get("config") or {}).get("seed")
    return Run(run_dir, experiment, setting, seed, order, metrics, overrides, swept, scene_of(run_dir, metrics),
               machine_of(metrics))


def scene_of(run_dir: Path, metrics: dict) -> str:
    """The data a run trained on: the scene dir's name (or the simulator's scene) and the working width."""
    config_file = run_dir / ".hydra" / "config.yaml"
    data = (metrics.get("config") or {}).get("data")
    if not data and config_file.is_file():
        data = OmegaConf.to_container(OmegaConf.load(config_file).get("data") or {}, resolve=False)
    data = data or {}
    root = data.get("root")
    name = Path(str(root)).name if root else str(data.get("scene") or "?")
    resolution = data.get("resolution")
    return f"{name} at {resolution} px" if isinstance(resolution, int) else name


def machine_of(metrics: dict) -> str | None:
    machine = (metrics.get("cost") or {}).get("machine")
    if not isinstance(machine, dict):
        return None
    return (f"{machine.get('cpu')}, {machine.get('cores')} cores, {machine.get('threads')} threads, "
            f"torch {machine.get('torch')}, {machine.get('device')}")


def _is_sweep(value: str) -> bool:
    """Whether an override's value sweeps (``a,b``, ``range(...)``, ``choice(...)``): a comma outside brackets
    and quotes, or a sweep function."""
    if value.startswith(("range(", "choice(", "glob(", "interval(")):
        return True
    depth, quote = 0, None
    for ch in value:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "[({":
            depth += 1
        elif ch in "])}":
            depth -= 1
        elif ch == "," and depth == 0:
            return True
    return False


def collect_runs(paths: list[Path]) -> list[Run]:
    """Every run under ``paths`` (run dirs or sweep dirs)."""
    return [read_run(d) for d in run_dirs(paths)]


def by_experiment(runs: list[Run]) -> dict[str, tuple[str, list[Run]]]:
    """The runs in tables: one per experiment and scene. Title -> (experiment, its runs); the title is the
    experiment's name, with the scene after it where the experiment ran on more than one. Within a table the
    settings are named by what tells them apart (``short_names``)."""
    groups: dict[tuple[str, str], list[Run]] = {}
    for run in sorted(runs, key=lambda r: (r.order, r.seed if r.seed is not None else -1)):
        groups.setdefault((run.experiment or "runs", run.scene), []).append(run)
    scenes: dict[str, int] = {}
    for experiment, _ in groups:
        scenes[experiment] = scenes.get(experiment, 0) + 1
    named = {}
    for (experiment, scene), group in groups.items():
        settings = distinguishing_settings(group)
        names = short_names(settings)
        named[experiment if scenes[experiment] == 1 else f"{experiment} ({scene})"] = (
            experiment, [replace(r, setting=names[s]) for r, s in zip(group, settings)])
    return named


#: Overrides that say how a sweep ran its settings, not what a setting is: the seed, how many seeds, and the
#: list of budgets a budget or frontier sweep covers (each run's own budget is ``grid.budget``), so that one
#: setting from sweeps of other budgets is one curve.
SWEEP_ONLY_KEYS = ("seed", "seeds", "grid.budgets", "grid.frontier_budgets")
#: Overrides whose value is a path: two spellings of one dir (relative to where the sweep ran, or absolute)
#: are one setting.
PATH_KEYS = ("data.root",)


def _canonical(run: Run, override: str) -> str:
    """``override`` as the setting it names: a path key's value resolved against the dir the run was
    launched from (Hydra's ``runtime.cwd``), so that ``data.root=../data/mic`` and ``data.root=/x/data/mic``
    of one dir compare equal."""
    key, value = override.split("=", 1)
    if key.lstrip("+~") not in PATH_KEYS:
        return override
    hydra_file = run.dir / ".hydra" / "hydra.yaml"
    cwd = None
    if hydra_file.is_file():
        cwd = OmegaConf.select(OmegaConf.load(hydra_file), "hydra.runtime.cwd", default=None)
    path = Path(value) if Path(value).is_absolute() or cwd is None else Path(cwd) / value
    return f"{key}={os.path.normpath(path)}"


def distinguishing_settings(group: list[Run]) -> list[str]:
    """Each run's setting within its table: where the runs came from more than one sweep, its overrides that
    not every run of the table shares, seed excluded, sorted (so that one setting from two sweeps, ``seed=1``
    given apart, is one setting); within one sweep (or for a lone run) ``Run.setting``, from its swept keys."""
    if len(group) < 2 or (len({r.dir.parent for r in group}) == 1 and all(r.swept for r in group)):
        return [r.setting for r in group]

    def parts(run: Run) -> list[str]:
        return sorted(_canonical(run, o) for o in run.overrides
                      if "=" in o and o.split("=", 1)[0].lstrip("+~") not in SWEEP_ONLY_KEYS)

    common = set(parts(group[0])).intersection(*(set(parts(r)) for r in group[1:]))
    return [",".join(p for p in parts(r) if p not in common) or r.setting for r in group]


def setting_parts(setting: str) -> list[str]:
    """``a=1,b=x,y`` -> ``["a=1", "b=x,y"]``: a comma starts a new part only where a ``key=`` follows."""
    parts: list[str] = []
    for piece in setting.split(","):
        if parts and "=" not in piece:
            parts[-1] += "," + piece
        else:
            parts.append(piece)
    return parts


def short_names(settings: list[str]) -> dict[str, str]:
    """Each setting's name within its table: the ``key=value`` parts that every setting shares dropped (a
    one-valued key of the sweep, ``grid.budget=00:00:10:00``), the value alone of the one key that every
    setting sets (``frontier_setting=mlp`` -> ``mlp``), other keys by their last dotted name where that is
    unique (``max_resolution=64``); Hydra's ``\\:`` unescaped. Names that would no longer differ keep their full form."""
    unique = list(dict.fromkeys(settings))
    if len(unique) == 1:
        return {unique[0]: unique[0].replace("\\:", ":")}
    parts = {s: setting_parts(s) for s in unique}
    common = {p for p in parts[unique[0]] if "=" in p and all(p in ps for ps in parts.values())}
    kept = {s: [p for p in ps if p not in common] or ps for s, ps in parts.items()}
    keys = list(dict.fromkeys(p.split("=", 1)[0] for ps in kept.values() for p in ps if "=" in p))
    everywhere = [k for k in keys if all(any(p.startswith(k + "=") for p in ps) for ps in kept.values())]
    bare = everywhere[0] if len(everywhere) == 1 else None  # the one key every setting sets: its value alone
    last_names = len({k.rsplit(".", 1)[-1] for k in keys}) == len(keys)

    def label(part: str) -> str:
        if "=" not in part:
            return part
        key, value = part.split("=", 1)
        return value if key == bare else (key.rsplit(".", 1)[-1] if last_names else key) + "=" + value

    kept = {s: [label(p) for p in ps] for s, ps in kept.items()}
    short = {s: ",".join(ps).replace("\\:", ":") for s, ps in kept.items()}
    if len(set(short.values())) < len(unique):
        return {s: s for s in unique}
    return short
