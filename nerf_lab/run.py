"""One training run from a composed config: build everything through ``_target_``, fit, test, and write
the run dir's ``metrics.json`` (quality and cost beside the resolved config)."""

from __future__ import annotations

import json
import logging
import os
import traceback
from pathlib import Path
from typing import Any

import hydra
import lightning.pytorch as pl
from omegaconf import DictConfig, OmegaConf, open_dict

from nerf_lab.callbacks import CollapseGuard
from nerf_lab.distill import Distillation

log = logging.getLogger(__name__)

CONFIG_GROUPS = ("data", "preprocess", "model", "loss", "scheduler", "trainer", "callbacks", "distill", "logger",
                 "paths", "hydra", "experiment", "debug", "scale", "seeds", "distill_grid", "contrast_case",
                 "abc_setting", "budget_setting")


def write_json(path: str | Path, payload: dict) -> None:
    """Write JSON through a temporary file and a rename: readers never see half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(payload, indent=2, default=str, allow_nan=False)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:  # a failed write (a full disk) leaves the previous file as it was, and no temporary file
        tmp.write_text(text)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def resume_config(cfg: DictConfig, overrides: list[str]) -> DictConfig:
    """The config of the run that wrote ``cfg.ckpt_path``, with this command's value overrides on top.

    A checkpoint at ``<run>/checkpoints/last.ckpt`` belongs to ``<run>/.hydra/config.yaml``; resuming with a
    different model or loss would not load, so group overrides (``model=small``) are refused."""
    from nerf_lab.errors import UserInputError

    ckpt = Path(cfg.ckpt_path)
    if not ckpt.is_file():
        raise UserInputError(f"ckpt_path: no checkpoint at {ckpt}")
    recipe = ckpt.resolve().parent.parent / ".hydra" / "config.yaml"
    if not recipe.is_file():
        raise UserInputError(f"ckpt_path: {ckpt} is not inside a run dir (no {recipe})")
    groups = [o for o in overrides if "." not in o.split("=", 1)[0].lstrip("+~") and o.split("=", 1)[0].lstrip("+~") in CONFIG_GROUPS]
    if groups:
        raise UserInputError(f"ckpt_path: a resumed run keeps its config; group overrides {groups} are not allowed")
    previous = OmegaConf.load(recipe)
    previous.paths = cfg.paths  # this run's own dir
    merged = OmegaConf.merge(previous, OmegaConf.from_dotlist([o.lstrip("+") for o in overrides]))
    merged.ckpt_path = str(ckpt)
    return merged


#: Settings a run can take from its scene: config key -> key of ``scene_settings``.
SCENE_DERIVED = {"data.background": "background", "data.near": "near", "data.far": "far",
                 "model.field.use_viewdirs": "use_viewdirs"}


def derive_settings(cfg: DictConfig) -> DictConfig:
    """Fill every ``auto`` value of :data:`SCENE_DERIVED` — from the simulated scene's spec
    (``data.scene``), or for real data ``use_viewdirs = true`` — and ``trainer.precision=auto`` from the
    device (:func:`nerf_lab.device.auto_precision`), and record in ``settings_source`` where each value came
    from (``scene``, ``default``, ``device`` or ``config`` for a value the user set)."""
    from nerf_lab.errors import UserInputError

    wanted = [key for key in SCENE_DERIVED if OmegaConf.select(cfg, key) == "auto"]
    scene_values: dict[str, Any] = {}
    if wanted and cfg.data.get("scene"):
        from nerf_lab.data.scenes import load_scene_spec
        from nerf_lab.data.simulator import scene_settings

        scene_values = scene_settings(load_scene_spec(cfg.data.scene))
        if scene_values.get("background") is None:  # transparent scenes are trained against white
            scene_values["background"] = [1.0, 1.0, 1.0]
    sources = {}
    for key, name in SCENE_DERIVED.items():
        if key not in wanted:
            sources[key] = "config"
        elif name in scene_values:
            OmegaConf.update(cfg, key, scene_values[name], merge=False)
            sources[key] = "scene"
        elif key == "model.field.use_viewdirs":
            OmegaConf.update(cfg, key, True, merge=False)
            sources[key] = "default"
        else:
            raise UserInputError(f"{key}=auto needs a simulated scene (data.scene); set it for data.root")
    if OmegaConf.select(cfg, "trainer.precision") == "auto":  # what the device supports, recorded in the recipe
        from nerf_lab.device import auto_precision

        cfg.trainer.precision = auto_precision(OmegaConf.select(cfg, "trainer.accelerator") or "auto")
        sources["trainer.precision"] = "device"
    cfg.settings_source = sources
    return cfg


def train(cfg: DictConfig) -> tuple[dict[str, Any], dict[str, Any]]:
    """Fit and test one run. Returns (metrics written to metrics.json, the objects built)."""
    from nerf_lab.callbacks import reset_peak_rss
    from nerf_lab.config_checks import check_config, check_data

    reset_peak_rss()  # this run's own peak, also in a multirun that shares the process
    with open_dict(cfg):
        cfg = derive_settings(cfg)
    check_config(cfg)  # a bad value, checkpoint or output dir: one line before anything is built
    recipe = Path(cfg.paths.output_dir) / ".hydra" / "config.yaml"
    if recipe.is_file():  # the run's recipe holds the values actually used
        OmegaConf.save(cfg, recipe)
    if cfg.get("allocator") is not None:
        hydra.utils.call(cfg.allocator)
    preprocess = hydra.utils.instantiate(cfg.preprocess) if cfg.get("preprocess") else None
    datamodule = hydra.utils.instantiate(cfg.data, preprocess=preprocess)
    datamodule.prepare_data()
    datamodule.setup("fit")
    check_data(cfg, datamodule)  # limits that depend on the data: rays per batch, patch size
    if preprocess is not None and cfg.system.get("background") is not None:
        with open_dict(cfg):  # the model composites against the background as its training pixels show it
            import torch

            cfg.system.background = preprocess.forward(torch.tensor(list(cfg.system.background))).tolist()
    with open_dict(cfg):  # what identifies the training data, for a later run to compare (a student's teacher)
        cfg.data_fingerprint = datamodule.fingerprint
    if recipe.is_file():
        OmegaConf.save(cfg, recipe)
    system, trainer, callbacks, restarts = fit_with_restarts(cfg, datamodule, recipe)
    if system.stop_reason is not None:  # non-finite steps in a row: no test of weights that stopped learning
        raise stopped_run(system, trainer, callbacks, cfg)
    trainer.test(system, datamodule=datamodule, verbose=False)
    cost = next((c for c in callbacks if hasattr(c, "summary") and hasattr(c, "fit_seconds")), None)
    cost_summary = cost.summary(system) if cost else {}
    cost_summary["restarts_wall_s"] = round(sum(a["train_wall_s"] for a in restarts), 3)
    distillation = next((c for c in callbacks if isinstance(c, Distillation)), None)
    if distillation is not None:
        summary = distillation.summary()
        cost_summary.update({k: summary[k] for k in ("teacher_render_s", "teacher_rays_rendered", "cache_hit")})
    metrics = collect_metrics(system, datamodule, cfg, cost_summary)
    metrics["data_fingerprint"] = datamodule.fingerprint
    if preprocess is not None:
        metrics["preprocess"] = {**preprocess.summary(), "background": list(cfg.system.background or []),
                                 "clipped_fraction": {k: v for k, v in datamodule.clipped_fractions.items()
                                                      if k != "test_pixels"},
                                 "test_pixels_inexact_inverse": datamodule.clipped_fractions.get("test_pixels")}
    if distillation is not None:
        metrics["distill"] = summary
    guard = next((c for c in callbacks if isinstance(c, CollapseGuard)), None)
    final = guard.summary() if guard else {"collapse_detected": False, "enabled": False}
    # collapse_detected: in any attempt; final_collapsed: the attempt whose weights were tested
    metrics["collapse_guard"] = {**final, "collapse_detected": final["collapse_detected"] or bool(restarts),
                                 "final_collapsed": final["collapse_detected"],
                                 "restarts": len(restarts), "attempts": restarts, "seed": cfg.seed}
    if trainer.is_global_zero:
        write_json(Path(cfg.paths.output_dir) / "metrics.json", metrics)
    return metrics, {"datamodule": datamodule, "system": system, "trainer": trainer}


def stopped_run(system, trainer, callbacks, cfg: DictConfig) -> "RunStopped":
    """Write metrics.json for a run that stopped itself (``status: stopped``, why, the checkpoint it keeps and
    its cost so far) and return the error that reports it."""
    from nerf_lab.errors import RunStopped

    checkpoint = trainer.checkpoint_callback
    kept = Path(checkpoint.last_model_path) if checkpoint is not None and checkpoint.last_model_path else None
    kept_step = None
    if kept is not None and kept.is_file():
        import torch

        kept_step = int(torch.load(kept, map_location="cpu", weights_only=False)["global_step"])
    cost = next((c for c in callbacks if hasattr(c, "summary") and hasattr(c, "fit_seconds")), None)
    message = f"run stopped: {system.stop_reason}"
    if kept is not None and kept_step is not None:
        message += f"; last good checkpoint {kept} (step {kept_step})"
    if trainer.is_global_zero:
        write_json(Path(cfg.paths.output_dir) / "metrics.json",
                   {"status": "stopped", "error": message, "step": trainer.global_step,
                    "checkpoint": str(kept) if kept_step is not None else None, "checkpoint_step": kept_step,
                    "cost": cost.summary(system) if cost else {},
                    "config": OmegaConf.to_container(cfg, resolve=True)})
    return RunStopped(message)


def fit_with_restarts(cfg: DictConfig, datamodule, recipe: Path):
    """Build the system, callbacks and trainer from ``cfg`` and fit. When the collapse guard asks for a
    restart, the collapsed attempt's ``checkpoints/``, ``logs/`` and ``renders/`` move to
    ``attempts/<k>/`` and everything is built again from a fresh initialisation with the next seed, as a
    run started with that seed would be (``cfg.seed`` and the saved recipe then hold the seed that made
    the final weights). Returns (system, trainer, callbacks, the collapsed attempts)."""
    out = Path(cfg.paths.output_dir)
    attempts: list[dict[str, Any]] = []
    ckpt_path = cfg.get("ckpt_path")
    distillation = None
    while True:
        pl.seed_everything(cfg.seed, workers=True, verbose=False)
        system = hydra.utils.instantiate(cfg.system)
        system.preprocess = getattr(datamodule, "preprocess", None)
        callbacks = [hydra.utils.instantiate(c) for c in (cfg.get("callbacks") or {}).values() if c is not None]
        if cfg.get("distill"):  # the teacher loads once, even across restarts
            distillation = distillation or hydra.utils.instantiate(cfg.distill)
            callbacks.append(distillation)
        loggers = [hydra.utils.instantiate(c) for c in (cfg.get("logger") or {}).values() if c is not None]
        trainer: pl.Trainer = hydra.utils.instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False)
        trainer.collapse_restarts = len(attempts)  # read by the guard: may it restart again?
        trainer.fit(system, datamodule=datamodule, ckpt_path=ckpt_path)
        guard = next((c for c in callbacks if isinstance(c, CollapseGuard)), None)
        if guard is None or not guard.restart_requested:
            return system, trainer, callbacks, attempts
        cost = next((c for c in callbacks if hasattr(c, "fit_seconds")), None)
        attempt_dir = out / "attempts" / str(len(attempts))
        attempt_dir.mkdir(parents=True, exist_ok=True)
        for name in ("checkpoints", "logs", "renders"):
            if (out / name).exists():
                os.replace(out / name, attempt_dir / name)
        attempts.append({"seed": int(cfg.seed), "collapse_step": guard.collapse_step, "dir": str(attempt_dir),
                         "train_wall_s": round(cost.fit_seconds, 3) if cost else 0.0,
                         "train_step_s": round(cost.step_seconds, 3) if cost else 0.0,
                         "last_check": guard.history[-1] if guard.history else None})
        cfg.seed = int(cfg.seed) + 1
        ckpt_path = None  # a fresh start, not a resume of the collapsed weights
        if recipe.is_file():
            OmegaConf.save(cfg, recipe)
        log.warning("restart %d: seed %d", len(attempts), cfg.seed)


def collect_metrics(system, datamodule, cfg: DictConfig, cost: dict) -> dict[str, Any]:
    """metrics.json: per-view test metrics, their means, the cost, and the resolved config."""
    records = system.test_records
    # means of the metrics; the view index and pixel counts (ints) are not averaged
    keys = [k for k, v in (records[0] if records else {}).items() if not isinstance(v, int)]
    means = {}
    for key in keys:
        values = [r[key] for r in records if r.get(key) is not None]
        means[key] = sum(values) / len(values) if values else None
    recent = list(getattr(system, "recent_train_mse", []) or [])
    quality = {"test": means, "per_view": records, "test_views": len(records),
               "train_mse": sum(recent) / len(recent) if recent else None}  # the last 50 steps' mean
    quality["metric_sources"] = dict(getattr(system, "metric_notes", {}) or {})
    return {"status": "ok", "quality": quality, "cost": cost,
            "image_size": [datamodule.splits["test"].height, datamodule.splits["test"].width],
            "depth_png_range": list(getattr(system, "depth_range", ()) or ()) or None,
            "config": OmegaConf.to_container(cfg, resolve=True)}


def run_or_record_failure(cfg: DictConfig, in_multirun: bool) -> dict[str, Any] | None:
    """``train`` for one job; in a multirun a failing job writes its error to metrics.json and the sweep
    goes on, while a single run lets the error reach the user."""
    from nerf_lab.errors import RunStopped

    try:
        metrics, _ = train(cfg)
        return metrics
    except Exception as err:  # noqa: BLE001 - a sweep records every kind of failure
        if not in_multirun:
            raise
        if isinstance(err, RunStopped):  # its metrics.json already says why
            log.error("job stopped: %s", err)
            return None
        out = Path(cfg.paths.output_dir)
        log.error("job failed: %s", err)
        write_json(out / "metrics.json", {"status": "failed", "error": f"{type(err).__name__}: {err}",
                                           "traceback": traceback.format_exc(),
                                           "config": OmegaConf.to_container(cfg, resolve=False)})
        return None
