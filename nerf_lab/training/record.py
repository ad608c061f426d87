"""One record of a run: ``metrics.json``, its schema, where it is assembled and how it is read back.

A run dir's ``metrics.json`` says what became of the run in its ``status``, and holds what that status's
schema class below lists:

- ``ok`` (:class:`OkRecord`): trained and tested: the test quality, the cost, the start-up, the collapse
  guard, the training data's fingerprint and the resolved config; a distilled run its ``distill`` part, a
  preprocessed one its ``preprocess`` part;
- ``stopped`` (:class:`StoppedRecord`): the run stopped itself (non-finite steps in a row);
- ``interrupted`` (:class:`InterruptedRecord`): Ctrl-C or SIGTERM during fit, with the command that resumes;
- ``failed`` (:class:`FailedRecord`): a sweep's job that raised, with its error and traceback.

Each value comes from the part that owns it, through its public ``summary()``: the cost meter
(``nerf_lab.training.callbacks.CostMeter``), the test pass (``NeRFSystem.test_summary``), the start-up
(``NeRFDataModule.startup_summary`` and ``NeRFSystem.startup_summary``), the guard
(``nerf_lab.training.callbacks.CollapseGuard``), distillation (``nerf_lab.training.distill.Distillation``) and the preprocessing
transform. :func:`ok_record` and its siblings assemble the records (the only places metrics.json's layout is
spelled out), :func:`check_record` lists where a dict departs from its status's schema, and
:func:`read_record` reads a run's record through it (the report, the render CLI, the teacher lookup and the
collapse bench all read runs so).

To add a field to metrics.json: add it to its section's class here (with a default where records written
before it lack it), then return it from the part that owns it; ``tests/test_record.py`` checks the records of
real runs (every status) and the kept records under ``docs/runs/`` against the schema.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from nerf_lab.errors import UserInputError

__all__ = ["OkRecord", "StoppedRecord", "InterruptedRecord", "FailedRecord", "SCHEMAS", "check_record",
           "read_record", "schema_has", "ok_record", "stopped_record", "interrupted_record", "failed_record"]


# ================================================================================================ the schema
@dataclass
class Machine:
    """Where the run ran (``nerf_lab.training.machine.machine_info``)."""
    cpu: str
    cores: int | None
    threads: int
    torch: str
    device: str


@dataclass
class SamplesPerRay:
    """Field evaluations per ray, both passes (None: no such pass was counted)."""
    train: float | None
    render: float | None


@dataclass
class Cost:
    """What the run cost (``CostMeter.summary``): times in seconds, memory in MiB; under DDP the job's, with
    each rank's in ``ranks``."""
    train_wall_s: float
    train_step_s: float
    steps: int
    rays_trained: int
    rays_per_s: float | None
    skipped_steps: int
    peak_rss_mb: float
    peak_rss_since: str
    peak_cuda_mb: float | None
    render_s_per_image: float | None
    world_size: int
    machine: Machine
    parameters: int | None = None
    samples_per_ray: SamplesPerRay | None = None
    ranks: list[dict[str, Any]] | None = None
    restarts_wall_s: float = 0.0               # the collapsed attempts' training time (an ok record's)
    teacher_render_s: float | None = None      # distillation: rendering the teacher's targets
    teacher_rays_rendered: int | None = None
    cache_hit: bool | None = None              # distillation: the targets came from the cache


@dataclass
class MetricSource:
    """Where a learned metric's weights came from, or why it is null."""
    available: bool
    weights: str | None = None
    reason: str | None = None


@dataclass
class Quality:
    """The test pass (``NeRFSystem.test_summary``): the mean of each metric over the test views, each view's,
    and the training MSE of the last steps."""
    test: dict[str, float | None]
    per_view: list[dict[str, int | float | None]]
    test_views: int
    train_mse: float | None
    metric_sources: dict[str, MetricSource]


@dataclass
class Startup:
    """The start-up (docs/startup.md): its length as asked for and the steps it trained, and its loss."""
    precrop_steps: int | None
    precrop_seconds: float | None
    steps_trained: int
    loss: str | None


@dataclass
class Fingerprint:
    """What identifies the training data (``nerf_lab.data.fingerprint``)."""
    poses: str
    views: int
    image_size: list[int]
    pixels: str | None     # None: a split without images
    scene_hash: str | None


@dataclass
class GuardCheck:
    """One measure of the collapse guard's probe rays."""
    step: int
    fg_opacity: float
    fg_psnr: float
    fg_background_share: float


@dataclass
class Attempt:
    """A collapsed attempt the guard restarted after, with the remedy applied after it."""
    seed: int
    collapse_step: int | None
    dir: str
    train_wall_s: float
    train_step_s: float
    last_check: GuardCheck | None
    remedy: str
    change: str


@dataclass
class Guard:
    """The collapse guard (``CollapseGuard.summary``) over every attempt: ``final_collapsed`` is whether the
    tested weights render the probe rays as background."""
    collapse_detected: bool
    final_collapsed: bool
    restarts: int
    attempts: list[Attempt]
    seed: int
    remedies: list[str]
    enabled: bool = True
    collapse_step: int | None = None
    checks: int = 0
    last_check: GuardCheck | None = None
    final_check: GuardCheck | None = None
    final_looks_empty: bool | None = None


@dataclass
class TeacherModel:
    field: str
    depth: int | None
    width: int | None
    n_coarse: int
    n_fine: int
    loss: str | None


@dataclass
class LeanCheck:
    used: bool
    probe_rays: int | None = None
    mean_abs_rgb_error: float | None = None


@dataclass
class Distill:
    """Distillation (``Distillation.summary``): the teacher, its targets and their cost."""
    teacher: str
    teacher_checkpoint: str | None
    teacher_digest: str | None
    teacher_model: TeacherModel | None
    cache_hit: bool | None
    cache_file: str | None
    teacher_render_s: float
    teacher_rays_rendered: int
    target_rays: int
    novel_views: int
    skip_empty_below: float | None
    lean_check: LeanCheck | None
    novel_fraction: float


@dataclass
class Preprocess:
    """The preprocessing transform (``ContrastTransform.summary``) and the share of values it clipped."""
    gain: float
    bias: float
    bias_scale: float
    offset: float
    clip: bool
    evaluate_in: str
    background: list[float]
    clipped_fraction: dict[str, float]
    test_pixels_inexact_inverse: float | None


@dataclass
class OkRecord:
    """A run that trained and was tested."""
    status: Literal["ok"]
    quality: Quality
    cost: Cost
    startup: Startup
    image_size: list[int]
    depth_png_range: list[float] | None
    config: dict[str, Any]
    data_fingerprint: Fingerprint
    collapse_guard: Guard
    distill: Distill | None = None
    preprocess: Preprocess | None = None


@dataclass
class StoppedRecord:
    """A run that stopped itself; ``checkpoint``: the last good one it keeps (None: none saved)."""
    status: Literal["stopped"]
    error: str
    step: int
    checkpoint: str | None
    checkpoint_step: int | None
    cost: Cost | dict[str, Any]
    config: dict[str, Any]


@dataclass
class InterruptedRecord:
    """A run stopped by Ctrl-C or SIGTERM during fit: the checkpoint at the step reached and the command that
    resumes it."""
    status: Literal["interrupted"]
    signal: str
    step: int
    checkpoint: str
    resume: str


@dataclass
class FailedRecord:
    """A sweep's job that raised (a single run lets the error reach the user instead)."""
    status: Literal["failed"]
    error: str
    config: dict[str, Any]
    traceback: str | None = None


#: The schema class of each status.
SCHEMAS: dict[str, type] = {"ok": OkRecord, "stopped": StoppedRecord, "interrupted": InterruptedRecord,
                            "failed": FailedRecord}


# ================================================================================================ checking
def check_record(record: Any) -> list[str]:
    """Where ``record`` (a parsed metrics.json) departs from the schema its ``status`` names: one line per
    problem (``cost.steps: expected an integer, found a string``), none for a record that fits. A field the
    schema does not list is a problem (a new field goes into the schema first), one it gives a default may
    be absent (records written before it)."""
    if not isinstance(record, dict):
        return [f"expected a JSON object, found {_found(record)}"]
    status = record.get("status")
    if status not in SCHEMAS:
        return [f"status: expected one of {', '.join(SCHEMAS)}, found {status!r}"]
    problems: list[str] = []
    _check(record, SCHEMAS[status], "", problems)
    return problems


def _check(value: Any, kind: Any, where: str, problems: list[str]) -> None:
    """Append to ``problems`` where ``value`` is not of the type ``kind`` (a schema class, a builtin, a
    ``list[...]``, ``dict[str, ...]``, union or ``Literal``); ``where`` is its dotted place in the record."""
    origin = typing.get_origin(kind)
    if kind is Any:
        return
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(kind)
        if any(not _problems(value, option, where) for option in options):
            return
        real = [o for o in options if o is not type(None)]
        if len(real) == 1 and value is not None and (dataclasses.is_dataclass(real[0])
                                                     or typing.get_origin(real[0]) in (list, dict)):
            _check(value, real[0], where, problems)  # an object or list that is not quite one: say where inside
        else:
            problems.append(f"{where}: expected {_expected(kind)}, found {_found(value)}")
    elif origin is Literal:
        if value not in typing.get_args(kind):
            problems.append(f"{where}: expected {_expected(kind)}, found {value!r}")
    elif dataclasses.is_dataclass(kind):
        if not isinstance(value, dict):
            problems.append(f"{where or 'the record'}: expected an object ({kind.__name__}), found {_found(value)}")
            return
        hints = typing.get_type_hints(kind)
        fields = {f.name: f for f in dataclasses.fields(kind)}
        prefix = f"{where}." if where else ""
        for name, spec in fields.items():
            if name in value:
                _check(value[name], hints[name], prefix + name, problems)
            elif spec.default is dataclasses.MISSING and spec.default_factory is dataclasses.MISSING:
                problems.append(f"{prefix}{name}: missing")
        problems.extend(f"{prefix}{name}: not in the schema ({kind.__name__}, nerf_lab/training/record.py)"
                        for name in value if name not in fields)
    elif origin is dict:
        if not isinstance(value, dict):
            problems.append(f"{where}: expected an object, found {_found(value)}")
            return
        item = typing.get_args(kind)[1]
        for key, entry in value.items():
            _check(entry, item, f"{where}.{key}", problems)
    elif origin is list:
        if not isinstance(value, list):
            problems.append(f"{where}: expected a list, found {_found(value)}")
            return
        item = typing.get_args(kind)[0]
        for index, entry in enumerate(value):
            _check(entry, item, f"{where}[{index}]", problems)
    elif not _is_a(value, kind):
        problems.append(f"{where}: expected {_expected(kind)}, found {_found(value)}")


def _problems(value: Any, kind: Any, where: str) -> list[str]:
    found: list[str] = []
    _check(value, kind, where, found)
    return found


def _is_a(value: Any, kind: type) -> bool:
    """JSON's scalar types: an integer is a number too, a bool is neither."""
    if kind is type(None):
        return value is None
    if kind is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, kind)


_NAMES = {str: "a string", int: "an integer", float: "a number", bool: "true or false", type(None): "null",
          dict: "an object", list: "a list"}


def _expected(kind: Any) -> str:
    if typing.get_origin(kind) in (typing.Union, types.UnionType):
        return " or ".join(_expected(option) for option in typing.get_args(kind))
    if typing.get_origin(kind) is Literal:
        return " or ".join(repr(v) for v in typing.get_args(kind))
    if dataclasses.is_dataclass(kind):
        return f"an object ({kind.__name__})"
    return _NAMES.get(typing.get_origin(kind) or kind, str(kind))


def _found(value: Any) -> str:
    return _NAMES.get(type(value), type(value).__name__)


@functools.lru_cache(maxsize=None)
def schema_has(key: str, status: str = "ok") -> bool:
    """Whether the dotted ``key`` (``cost.rays_per_s``, ``quality.test.psnr``) names a place in the schema
    of ``status``'s records: what a reader of runs may ask for."""
    kind: Any = SCHEMAS[status]
    for part in key.split("."):
        while typing.get_origin(kind) in (typing.Union, types.UnionType):  # X | None: the X
            kind = next(o for o in typing.get_args(kind) if o is not type(None))
        if dataclasses.is_dataclass(kind):
            hints = typing.get_type_hints(kind)
            if part not in hints:
                return False
            kind = hints[part]
        elif typing.get_origin(kind) is dict:
            kind = typing.get_args(kind)[1]
        else:
            return kind is Any
    return True


# ================================================================================================ reading
def read_record(run_dir: str | Path) -> dict[str, Any] | None:
    """A run's metrics.json, checked against its schema; None when the run has not written one. A file that
    is not JSON or does not fit the schema is one :class:`UserInputError` naming it and the first problems."""
    path = Path(run_dir) / "metrics.json"
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise UserInputError(f"{path}: not valid JSON ({err})") from None
    problems = check_record(record)
    if problems:
        more = f"; and {len(problems) - 3} more" if len(problems) > 3 else ""
        raise UserInputError(f"{path}: not a nerf_lab run record ({'; '.join(problems[:3])}{more})")
    return record


# ================================================================================================ assembling
def ok_record(system, datamodule, config: dict[str, Any], *, cost, guard=None, distillation=None, preprocess=None,
              attempts: list[dict[str, Any]] = (), seed: int) -> dict[str, Any]:
    """The record of a run that trained and was tested, from the parts that own its values.

    Args:
        system: the tested NeRFSystem (``test_summary``, ``startup_summary``, ``depth_range``).
        datamodule: its NeRFDataModule (``startup_summary``, ``fingerprint``, ``splits``, ``clipped_fractions``).
        config: the run's resolved config, as a dict.
        cost: the run's ``CostMeter`` (None: no cost recorded, an empty cost section is then a schema problem).
        guard: its ``CollapseGuard`` (None: the guard was off).
        distillation: its ``Distillation`` callback, or None.
        preprocess: the preprocessing transform, or None.
        attempts: the collapsed attempts restarted after (``fit_with_restarts``).
        seed: the seed of the final weights.
    """
    cost_part = cost.summary(system) if cost is not None else {}
    cost_part["restarts_wall_s"] = round(sum(a["train_wall_s"] for a in attempts), 3)
    record: dict[str, Any] = {
        "status": "ok", "quality": system.test_summary(), "cost": cost_part,
        "startup": {**datamodule.startup_summary(), **system.startup_summary()},
        "image_size": [datamodule.splits["test"].height, datamodule.splits["test"].width],
        "depth_png_range": list(getattr(system, "depth_range", ()) or ()) or None,
        "config": config, "data_fingerprint": datamodule.fingerprint,
        "collapse_guard": guard_part(guard, attempts, seed)}
    if distillation is not None:
        record["distill"] = distill_part = distillation.summary()
        cost_part.update({k: distill_part[k] for k in ("teacher_render_s", "teacher_rays_rendered", "cache_hit")})
    if preprocess is not None:
        clipped = datamodule.clipped_fractions
        record["preprocess"] = {**preprocess.summary(), "background": list(config["system"]["model"].get("background") or []),
                                "clipped_fraction": {k: v for k, v in clipped.items() if k != "test_pixels"},
                                "test_pixels_inexact_inverse": clipped.get("test_pixels")}
    return record


def guard_part(guard, attempts: list[dict[str, Any]], seed: int) -> dict[str, Any]:
    """The collapse guard's section: what it saw in the attempt tested, and the collapsed attempts before it.
    ``collapse_detected``: in any attempt; ``final_collapsed``: the tested weights render the probe rays as
    background (measured when training ended; without that measure, whether the tested attempt collapsed)."""
    seen = guard.summary() if guard is not None else {
        "enabled": False, "collapse_detected": False, "collapse_step": None, "checks": 0, "last_check": None,
        "final_check": None, "final_looks_empty": None}
    final_empty = seen.get("final_looks_empty")
    return {**seen, "collapse_detected": seen["collapse_detected"] or bool(attempts),
            "final_collapsed": seen["collapse_detected"] if final_empty is None else final_empty,
            "restarts": len(attempts), "attempts": list(attempts), "seed": seed,
            "remedies": [a["change"] for a in attempts]}


def stopped_record(message: str, step: int, checkpoint: str | None, checkpoint_step: int | None,
                   cost: dict[str, Any], config: dict[str, Any]) -> dict[str, Any]:
    """The record of a run that stopped itself (``error``: why, with the checkpoint it keeps)."""
    return {"status": "stopped", "error": message, "step": step, "checkpoint": checkpoint,
            "checkpoint_step": checkpoint_step, "cost": cost, "config": config}


def interrupted_record(signal: str, step: int, checkpoint: str, resume: str) -> dict[str, Any]:
    """The record of a run stopped by a signal during fit."""
    return {"status": "interrupted", "signal": signal, "step": step, "checkpoint": checkpoint, "resume": resume}


def failed_record(error: BaseException, traceback: str | None, config: dict[str, Any]) -> dict[str, Any]:
    """The record of a sweep's job that raised ``error``."""
    return {"status": "failed", "error": f"{type(error).__name__}: {error}", "traceback": traceback,
            "config": config}
