"""Checks of a composed run config before anything trains: a bad value, a checkpoint that cannot be resumed
or an output dir that cannot be written is one :class:`~nerf_lab.errors.UserInputError` that names the key
(or the file), its value and what was expected (``train.py`` prints it as ``error: ...``, exit status 2).

:func:`check_config` runs at the start of :func:`nerf_lab.training.run.train`, right after ``auto`` values are filled
in (``derive_settings``) and before the data module and the system are built; :func:`check_data` runs once
the data is loaded, for the limits that depend on it (rays per batch, patch size).

A key is named as the user sets it: a value reached through an interpolation (``system.model.n_coarse:
${model.n_coarse}``, ``system.model.fine_field: ${model.field}``) is reported under the key it comes from
(``model.n_coarse``, ``model.field.width``).

Decisions:

- ``model.n_fine=0`` is refused while the model has a fine field (``system.model.fine_field``, i.e. ``model.field``):
  the fine field would get no samples, never train, and the test renders fail. A coarse-only model is
  ``system.model.fine_field=null`` (then ``n_fine`` is ignored).
- ``trainer.max_steps=-1`` (Lightning's "no step limit") is allowed only beside ``trainer.max_epochs`` or
  ``trainer.max_time``, something else that ends the run; and not with a scheduler that decays over the step
  count (``scheduler.total_steps``, e.g. ``scheduler=exponential``). ``max_steps=0`` would test an untrained
  model and is refused.
- ``data.near`` must be >= 0 and < ``data.far``.
"""

from __future__ import annotations

import math
import os
import re
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf

from nerf_lab.errors import UserInputError

_REFERENCE = re.compile(r"\$\{([A-Za-z_][\w.]*)\}")
_MISSING = object()


def source_key(cfg: DictConfig, key: str) -> str:
    """The key a user sets to change ``key``: ``key`` with every whole-value interpolation along its path
    followed (``system.model.fine_field.width`` -> ``model.field.width`` when ``system.model.fine_field: ${model.field}``)."""
    resolved: list[str] = []
    for part in key.split("."):
        resolved.append(part)
        for _ in range(32):  # a chain of references (system.model.coarse_field -> model.coarse_field -> model.field)
            parent = cfg if len(resolved) == 1 else OmegaConf.select(cfg, ".".join(resolved[:-1]))
            leaf = resolved[-1]
            if not isinstance(parent, DictConfig) or leaf not in parent or not OmegaConf.is_interpolation(parent, leaf):
                break
            match = _REFERENCE.fullmatch(str(parent._get_node(leaf)._value()))
            if match is None:
                break
            resolved = match.group(1).split(".")
    return ".".join(resolved)


def _shown(value: Any) -> str:
    return repr(value) if isinstance(value, str) else str(value)


def _is_whole(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _whole_at_least(low: int) -> Callable[[Any], str | None]:
    def rule(value: Any) -> str | None:
        return None if _is_whole(value) and value >= low else f"a whole number >= {low}"
    return rule


def _compile_setting(value: Any) -> str | None:
    """A ``compile`` setting: true, false or auto (the hash encoding's, the occupancy grid's)."""
    return None if value is True or value is False or value == "auto" else "true, false or auto"


def _positive_number(value: Any) -> str | None:
    if not _is_number(value) or not math.isfinite(value) or value <= 0:
        return "a finite number > 0"
    return None


class _Problems:
    """The bad values found, each once under the key the user sets."""

    def __init__(self, cfg: DictConfig) -> None:
        self.cfg, self.messages, self.keys = cfg, [], set()

    def add(self, key: str, value: Any, expected: str, hint: str = "") -> None:
        name = source_key(self.cfg, key)
        if name in self.keys:
            return
        self.keys.add(name)
        self.messages.append(f"{name}={_shown(value)}: expected {expected}" + (f" ({hint})" if hint else ""))

    def check(self, key: str, rule: Callable[[Any], str | None], hint: str = "") -> Any:
        """Apply ``rule`` (None when fine, else what was expected) to the value at ``key`` if it is set."""
        value = OmegaConf.select(self.cfg, key, default=_MISSING)
        if value is _MISSING:
            return _MISSING
        expected = rule(value)
        if expected is not None:
            self.add(key, value, expected, hint)
        return value

    def raise_any(self) -> None:
        if self.messages:
            raise UserInputError("; ".join(self.messages))


def _numbers(node: Any, prefix: str) -> list[tuple[str, float]]:
    """Every float leaf of a resolved container, as (dotted key, value)."""
    if isinstance(node, dict):
        return [item for k, v in node.items() for item in _numbers(v, f"{prefix}{k}.")]
    if isinstance(node, list):
        return [item for i, v in enumerate(node) for item in _numbers(v, f"{prefix}{i}.")]
    return [(prefix[:-1], node)] if isinstance(node, float) else []


def _box(value: Any) -> str | None:
    """A scene box [x_min, y_min, z_min, x_max, y_max, z_max] with each max above its min, or ``auto``."""
    if value == "auto":
        return None
    values = list(value) if isinstance(value, (list, tuple, ListConfig)) else None
    if values is None or len(values) != 6 or not all(_is_number(v) for v in values) \
            or any(hi <= lo for lo, hi in zip(values[:3], values[3:])):
        return "auto or [x_min, y_min, z_min, x_max, y_max, z_max] with each max above its min"
    return None


def _colour(value: Any) -> str | None:
    """An RGB colour: 3 numbers in [0, 1]."""
    values = list(value) if isinstance(value, (list, tuple, ListConfig)) else None
    if values is None or len(values) != 3 or not all(_is_number(v) and 0 <= v <= 1 for v in values):
        return "[r, g, b], 3 numbers in [0, 1]"
    return None


def _target_name(node: Any) -> str:
    """The class name of a config node's ``_target_`` (``HuberLoss``), or ''."""
    return str(node.get("_target_") or "").rsplit(".", 1)[-1] if isinstance(node, DictConfig) else ""


def _check_loss(problems: _Problems, key: str) -> None:
    """The arguments of the loss at ``key`` (``system.model.loss``, named ``loss.*`` as the user sets them)."""
    target = _target_name(OmegaConf.select(problems.cfg, key))
    if target == "HuberLoss":
        problems.check(f"{key}.delta", _positive_number)
    elif target == "SSIMLoss":
        window = problems.check(f"{key}.window", lambda v: None if _is_whole(v) and v >= 1 and v % 2 == 1
                                else "an odd whole number >= 1")
        problems.check(f"{key}.sigma", _positive_number)
        problems.check(f"{key}.mse_weight", lambda v: None if _is_number(v) and 0 <= v <= 1 else "a number in [0, 1]")
        patch = OmegaConf.select(problems.cfg, "data.patch_size", default=None)
        if OmegaConf.select(problems.cfg, "data.batch_mode", default=None) == "patches" and _is_whole(window) \
                and _is_whole(patch) and patch >= 1 and window > patch:
            problems.add(f"{key}.window", window, f"at most {source_key(problems.cfg, 'data.patch_size')}={patch}",
                         "the SSIM window lies inside a patch")


def _check_field(problems: _Problems, field: str) -> None:
    """The arguments of the field at ``field`` (``system.model.coarse_field``, named ``model.field.*`` etc.) that
    its constructor would refuse: NeRFField's, HashGridField's and VoxelGridField's."""
    node = OmegaConf.select(problems.cfg, field)
    for size in ("width", "depth"):
        problems.check(f"{field}.{size}", _whole_at_least(1))
    for freqs in ("pos_freqs", "dir_freqs"):
        problems.check(f"{field}.{freqs}", _whole_at_least(0))
    problems.check(f"{field}.density_activation",
                   lambda v: None if v in ("relu", "softplus") else "'relu' or 'softplus'")
    depth = OmegaConf.select(problems.cfg, f"{field}.depth", default=None)
    if _is_whole(depth) and depth >= 1:
        problems.check(f"{field}.skips", lambda v: None if isinstance(v, (list, tuple, ListConfig))
                       and all(_is_whole(s) and 0 < s < depth for s in v)
                       else f"a list of layers in 1..{depth - 1} (depth {depth})" if depth > 1
                       else "[] (a field of depth 1 has no layer to feed the position again)")
    if "log2_table_size" in node:  # the hash grid (nerf_lab.engine.hashgrid)
        from nerf_lab.engine.hashgrid import METHODS

        problems.check(f"{field}.aabb", _box)
        problems.check(f"{field}.n_levels", _whole_at_least(1))
        problems.check(f"{field}.n_features", _whole_at_least(1))
        problems.check(f"{field}.log2_table_size",
                       lambda v: None if _is_whole(v) and 1 <= v <= 30 else "a whole number in 1..30")
        base = problems.check(f"{field}.base_resolution", _whole_at_least(1))
        if _is_whole(base) and base >= 1:
            problems.check(f"{field}.max_resolution", lambda v: None if _is_whole(v) and v >= base else
                           f"a whole number >= {source_key(problems.cfg, f'{field}.base_resolution')}={base}")
        problems.check(f"{field}.method", lambda v: None if v in METHODS else " or ".join(map(repr, METHODS)))
        problems.check(f"{field}.compile", _compile_setting)
        for key in ("color_layers", "color_width"):
            problems.check(f"{field}.{key}", _whole_at_least(1))
        geo = problems.check(f"{field}.geo_features", _whole_at_least(0))
        if geo == 0 and OmegaConf.select(problems.cfg, f"{field}.use_viewdirs", default=True) is False:
            problems.add(f"{field}.geo_features", geo, "a whole number >= 1 while use_viewdirs is false",
                         "the colour needs geometry features or the view direction")
    if "levels" in node:  # the voxel grid (nerf_lab.engine.voxels)
        problems.check(f"{field}.aabb", _box)
        problems.check(f"{field}.levels", lambda v: None if isinstance(v, (list, tuple, ListConfig)) and v and all(
            isinstance(level, (list, tuple, ListConfig)) and len(level) == 3 and all(_is_whole(n) and n >= 2 for n in level)
            for level in v) else "a list of [nx, ny, nz] vertex counts, each a whole number >= 2")
        problems.check(f"{field}.sh_degree", lambda v: None if v in (0, 1, 2, 3) and _is_whole(v) else "0, 1, 2 or 3")
        problems.check(f"{field}.tv_weight", lambda v: None if isinstance(v, (int, float)) and v >= 0 else "a number >= 0")
        problems.check(f"{field}.tv_vertices", _whole_at_least(1))


def check_values(cfg: DictConfig) -> None:
    """Every config value this module knows a range for; all bad ones in one :class:`UserInputError`."""
    problems = _Problems(cfg)
    # non-finite numbers anywhere (model.lr=nan, data.far=inf, ...)
    resolved = OmegaConf.to_container(cfg, resolve=True)
    for key, value in _numbers({k: v for k, v in resolved.items() if k != "hydra"}, ""):
        if not math.isfinite(value):
            problems.add(key, value, "a finite number")

    _check_model(problems)
    _check_data(problems)
    _check_duration(problems)
    _check_callbacks(problems)
    if "onednn_cache" in problems.cfg:
        problems.check("onednn_cache",
                       lambda v: None if v is None or (_is_whole(v) and v >= 0) else "a whole number >= 0 or null")
    problems.raise_any()


#: The callbacks ``callbacks.<name>=true`` switches on, with their class's defaults (``conf/callbacks/default.yaml``
#: holds each one's options and ``enabled: false``).
SWITCHED_CALLBACKS = {"viewer": "nerf_lab.training.viewer.LiveViewer"}


def _check_callbacks(problems: _Problems) -> None:
    """A callback switched on by name only where it can be, the live viewer's package and options."""
    import importlib.util

    callbacks = OmegaConf.select(problems.cfg, "callbacks", default=None)
    if not isinstance(callbacks, DictConfig):
        return
    for name, node in callbacks.items():
        if node is True and name not in SWITCHED_CALLBACKS:
            problems.add(f"callbacks.{name}", node, "a callback's config or null",
                         f"only {', '.join(sorted(SWITCHED_CALLBACKS))} is switched on by name")
    freed = callbacks.get("freed_memory")
    if isinstance(freed, DictConfig) and freed.get("every_n_steps") is not None:
        problems.check("callbacks.freed_memory.every_n_steps", _whole_at_least(1))
    viewer = callbacks.get("viewer")
    if viewer is True or (isinstance(viewer, DictConfig) and viewer.get("enabled")):
        if importlib.util.find_spec("viser") is None:
            problems.add("callbacks.viewer", True, "the viser package installed", "pip install -e '.[viewer]'")
        if isinstance(viewer, DictConfig):
            problems.check("callbacks.viewer.port", lambda v: None if _is_whole(v) and 0 <= v <= 65535 else "a port in 0..65535")
            for key in ("preview_size", "refined_size"):
                problems.check(f"callbacks.viewer.{key}", _whole_at_least(8))
            problems.check("callbacks.viewer.max_share", lambda v: None if _is_number(v) and 0 < v <= 1 else "in (0, 1]")
            problems.check("callbacks.viewer.settle_seconds", lambda v: None if _is_number(v) and v >= 0 else "a number >= 0")


def _check_model(problems: _Problems) -> None:
    """Sampling, the fields, the scene box and occupancy grid, the render chunk, the lr and the losses."""
    cfg = problems.cfg
    problems.check("system.model.n_coarse", _whole_at_least(1))
    has_fine = OmegaConf.select(cfg, "system.model.fine_field") is not None
    problems.check("system.model.n_fine", _whole_at_least(1 if has_fine else 0),
                   "0 leaves the fine field untrained; for a coarse-only model set system.model.fine_field=null"
                   if has_fine else "")
    for field in ("system.model.coarse_field", "system.model.fine_field"):
        if isinstance(OmegaConf.select(cfg, field), DictConfig):
            _check_field(problems, field)
    problems.check("system.micro_batch", _whole_at_least(1))
    if OmegaConf.select(cfg, "system.micro_batch_samples") is not None:
        problems.check("system.micro_batch_samples", _whole_at_least(1))
    # the scene box (an occupancy grid's, a hash grid's) and the occupancy grid
    problems.check("model.aabb", _box)
    if OmegaConf.select(cfg, "system.model.occupancy", default=False):
        for key in ("resolution", "update_every"):
            problems.check(f"system.model.occupancy_grid.{key}", _whole_at_least(1))
        problems.check("system.model.occupancy_grid.decay", lambda v: None if _is_number(v) and 0 < v <= 1 else "in (0, 1]")
        problems.check("system.model.occupancy_grid.threshold", _positive_number)
        if OmegaConf.select(cfg, "system.model.occupancy_grid.compile") is not None:
            problems.check("system.model.occupancy_grid.compile", _compile_setting)
    if OmegaConf.select(cfg, "system.model.render_chunk") != "auto":
        problems.check("system.model.render_chunk", _whole_at_least(1))
    problems.check("optimizer.lr", _positive_number)
    # the losses' arguments (what their constructors refuse)
    for loss in ("system.model.loss", "system.model.startup_loss"):
        _check_loss(problems, loss)


def _check_data(problems: _Problems) -> None:
    """The batch, working size, background, patches, scene name and near/far."""
    cfg = problems.cfg
    problems.check("data.batch_size", _whole_at_least(1))
    problems.check("data.resolution", lambda v: None if v is None or (_is_whole(v) and v >= 1)
                   else "null (the data's own size) or a whole number of pixels >= 1")
    problems.check("data.batch_mode", lambda v: None if v in ("rays", "patches") else "'rays' or 'patches'")
    # auto is filled in before the check (derive_settings): from the scene, or black for a real capture
    auto = "auto or " if OmegaConf.select(cfg, "data.scene", default=None) or OmegaConf.select(cfg, "data.reader", default=None) else ""
    problems.check("data.background", lambda v: None if v == "auto" or _colour(v) is None else auto + _colour(v))
    problems.check("system.model.background", lambda v: None if v is None or _colour(v) is None
                   else f"null (black) or {_colour(v)}")
    if OmegaConf.select(cfg, "data.batch_mode") == "patches":
        problems.check("data.patch_size", _whole_at_least(1))
        problems.check("data.n_patches", _whole_at_least(1))
    scene = OmegaConf.select(cfg, "data.scene", default=None)
    if scene is not None and OmegaConf.select(cfg, "data.root", default=None) is None:
        from nerf_lab.data.scenes import SCENE_DIR, scene_names

        path = Path(str(scene))
        if not (path if path.suffix in (".yaml", ".yml") else SCENE_DIR / f"{scene}.yaml").is_file():
            problems.add("data.scene", scene, f"one of {', '.join(scene_names())} or a scene .yaml file",
                         f"unknown scene '{scene}'")
    near = problems.check("system.model.near", lambda v: None if _is_number(v) and v >= 0 else "a number >= 0")
    far = problems.check("system.model.far", lambda v: None if _is_number(v) else "a number")
    if _is_number(near) and _is_number(far) and math.isfinite(near) and math.isfinite(far) and near >= far:
        problems.add("system.model.near", near, f"less than {source_key(cfg, 'system.model.far')}={_shown(far)}",
                     "rays are sampled between near and far")


def _check_duration(problems: _Problems) -> None:
    """How long it trains: trainer.max_steps and the schedule's total steps."""
    cfg = problems.cfg
    max_steps = OmegaConf.select(cfg, "trainer.max_steps", default=_MISSING)
    if max_steps is not _MISSING and not (_is_whole(max_steps) and max_steps >= 1):
        other_limit = any(OmegaConf.select(cfg, f"trainer.{k}", default=None) is not None for k in ("max_epochs", "max_time"))
        if not (max_steps == -1 and _is_whole(max_steps) and other_limit):
            problems.add("trainer.max_steps", max_steps, "a whole number >= 1",
                         "-1, no step limit, only beside trainer.max_epochs or trainer.max_time")
    if isinstance(OmegaConf.select(cfg, "scheduler"), DictConfig):
        problems.check("scheduler.total_steps", _whole_at_least(1),
                       "the lr schedule decays over trainer.max_steps steps; use scheduler=constant or "
                       "scheduler=step for a run without a step limit")


def check_output_dir(path: str | Path) -> Path:
    """Make sure this process can write the run dir ``path`` (creating it) and claim it for this process:
    a second process that claims the same dir while the first still runs (two runs started in the same
    microsecond, or two sweeps whose dir names hold only seconds) gets a :class:`UserInputError` instead of
    mixing its files with the first's. The claim is an exclusive ``flock`` on ``<path>/.run.lock``, held
    until the process ends or claims another dir (the next job of a sweep); this process may claim the same
    dir again (a test, a notebook)."""
    out = Path(path)
    what = f"paths.output_dir={out}"
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write_test", dir=out)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise UserInputError(f"{what}: cannot write there ({err.strerror or err}); expected a writable "
                             "directory: give another with hydra.run.dir=... (or fix its permissions)") from None
    key = str(out.resolve())
    if key in _CLAIMED:
        return out
    try:
        import fcntl
    except ImportError:  # no flock (Windows): no claim
        return out
    while _CLAIMED:  # a process trains one run at a time: the previous run (a sweep's last job) has ended
        os.close(_CLAIMED.popitem()[1])
    lock = os.open(out / ".run.lock", os.O_CREAT | os.O_RDWR, 0o644)
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(lock)
        raise UserInputError(f"{what}: another running process is writing this run dir (two runs started at "
                             "the same moment?); expected a dir of its own: start again, or give "
                             "hydra.run.dir=...") from None
    _CLAIMED[key] = lock
    return out


#: Run dirs this process has claimed (resolved path -> the open, flock'ed lock file).
_CLAIMED: dict[str, int] = {}


def check_resume_checkpoint(cfg: DictConfig) -> None:
    """``ckpt_path`` must be a full Lightning checkpoint whose weights fit the model ``cfg`` builds (every
    key and shape), checked here so that a bad one is one line before Lightning reads it."""
    import hydra

    from nerf_lab.training.saved_runs import read_checkpoint, state_mismatch

    ckpt = Path(str(cfg.ckpt_path))
    checkpoint = read_checkpoint(ckpt)
    if "optimizer_states" not in checkpoint or "global_step" not in checkpoint:
        raise UserInputError(f"ckpt_path={ckpt}: holds weights only (no optimizer_states/global_step); expected "
                             "the full checkpoint of a run (checkpoints/last.ckpt) to resume from")
    from nerf_lab.training.system import upgrade_state_dict

    system = hydra.utils.instantiate(cfg.system, output_dir=None)
    problem = state_mismatch(system, upgrade_state_dict(checkpoint["state_dict"]))
    if problem:
        raise UserInputError(f"ckpt_path={ckpt} does not fit the resumed run's config: {problem}")


def check_loggers(cfg: DictConfig) -> None:
    """Every logger of ``cfg.logger`` (``logger=[csv,tensorboard]``) can be built: the package a TensorBoard or
    MLflow logger needs is installed (:func:`nerf_lab.training.loggers.missing_packages`)."""
    from nerf_lab.training.loggers import missing_packages

    missing = missing_packages(cfg.get("logger"))
    if missing:
        raise UserInputError("; ".join(f"logger={name} needs the {package} package: pip install -e '.[{extra}]'"
                                       for name, package, extra in missing))


def check_config(cfg: DictConfig) -> None:
    """All checks that need no data: the values (:func:`check_values`), the loggers' packages
    (:func:`check_loggers`), the output dir (:func:`check_output_dir`) and, for a resumed run, its checkpoint
    (:func:`check_resume_checkpoint`)."""
    check_values(cfg)
    check_loggers(cfg)
    output_dir = OmegaConf.select(cfg, "paths.output_dir", default=None)
    if output_dir:
        check_output_dir(output_dir)
    if cfg.get("ckpt_path"):
        check_resume_checkpoint(cfg)


def check_data(cfg: DictConfig, datamodule) -> None:
    """The limits that depend on the loaded data (after ``datamodule.setup``): a ray batch no larger than
    the training rays, a patch no larger than the training images."""
    views = datamodule.splits["train"]
    n_views, height, width = views.images.shape[:3] if views.images is not None else (len(views.poses), views.height, views.width)
    if datamodule.batch_mode == "rays":
        n_rays = n_views * height * width
        if datamodule.batch_size > n_rays:
            raise UserInputError(f"{source_key(cfg, 'data.batch_size')}={datamodule.batch_size}: expected at most "
                                 f"the {n_rays} training rays ({n_views} views of {height}x{width} pixels); lower "
                                 "it or raise data.resolution")
    elif datamodule.patch_size > min(height, width):
        raise UserInputError(f"{source_key(cfg, 'data.patch_size')}={datamodule.patch_size}: expected at most "
                             f"{min(height, width)}, the training images' smaller side ({height}x{width} pixels); "
                             "lower it or raise data.resolution")
