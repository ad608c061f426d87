"""One training run from a composed config: build everything through ``_target_``, fit, test, and write
the run dir's ``metrics.json`` (quality and cost beside the resolved config)."""

from __future__ import annotations

import logging
import os
import sys
import traceback
from pathlib import Path
from typing import Any

import hydra
import lightning.pytorch as pl
from omegaconf import DictConfig, OmegaConf, open_dict

from nerf_lab.training.callbacks import CollapseGuard, CostMeter
from nerf_lab.training.console import start_line, summary_lines
from nerf_lab.files import write_json
from nerf_lab.training.lightning_private import ddp_child_commands
from nerf_lab.training.distill import Distillation
from nerf_lab.training.record import failed_record, ok_record, stopped_record

log = logging.getLogger(__name__)

def config_groups() -> set[str]:
    """The config groups a command line can choose from (``model``, ``system``, ``hydra/launcher``, ...): the
    dirs of yaml files under conf/, read from it."""
    from nerf_lab.data.scenes import CONF_DIR

    return {p.relative_to(CONF_DIR).as_posix() for p in CONF_DIR.rglob("*") if p.is_dir() and any(p.glob("*.yaml"))}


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
    known = config_groups()
    groups = [o for o in overrides if "." not in o.split("=", 1)[0].lstrip("+~") and o.split("=", 1)[0].lstrip("+~") in known]
    if groups:
        raise UserInputError(f"ckpt_path: a resumed run keeps its config; group overrides {groups} are not allowed")
    from nerf_lab.training.saved_runs import upgrade_recipe

    previous = upgrade_recipe(OmegaConf.load(recipe))
    previous.paths = cfg.paths  # this run's own dir
    merged = OmegaConf.merge(previous, OmegaConf.from_dotlist([o.lstrip("+") for o in overrides]))
    merged.ckpt_path = str(ckpt)
    return merged


#: Settings a run can take from its scene: config key -> key of ``scene_settings``.
SCENE_DERIVED = {"data.background": "background", "data.near": "near", "data.far": "far",
                 "model.field.use_viewdirs": "use_viewdirs", "model.aabb": "aabb",
                 "data.ndc": "ndc", "data.scene_type": "scene_type", "data.contraction": "contraction"}


#: The longest start-up (NeRF's precrop_iters), and the share of a run's length that a start-up takes below it.
STARTUP_MAX_STEPS, STARTUP_SHARE = 500, 0.2


def startup_length(max_steps, max_time) -> tuple[int, float | None]:
    """The start-up's length for ``data.precrop_steps=auto`` / ``data.precrop_seconds=auto``: a fifth of the
    run's steps, at most 500 (a 300-step run crops 60, a 3500-step one 500), and, for a run with a wall-clock
    budget (``trainer.max_time``), also at most a fifth of that budget. Returns (steps, seconds or None)."""
    from nerf_lab.training.schedules import max_time_seconds

    steps = STARTUP_MAX_STEPS
    if isinstance(max_steps, int) and max_steps >= 1:
        steps = min(steps, int(max_steps * STARTUP_SHARE))
    budget = max_time_seconds(max_time)
    return steps, (round(budget * STARTUP_SHARE, 3) if budget else None)


def capture_values(cfg: DictConfig) -> dict:
    """The ``auto`` settings of a real capture (``data.reader`` on ``data.root``), from its camera files
    alone (:func:`nerf_lab.data.captures.capture_settings`): near/far, NDC, the scene type, the box."""
    from hydra.utils import instantiate

    from nerf_lab.data.captures import capture_settings

    capture = instantiate(cfg.data.reader)(cfg.data.root)
    return capture_settings(capture, cfg.data.get("resolution"), OmegaConf.select(cfg, "data.ndc", default="auto"),
                            OmegaConf.select(cfg, "data.scene_type", default="auto"))


def derive_settings(cfg: DictConfig) -> DictConfig:
    """Fill every ``auto`` value of :data:`SCENE_DERIVED` — from the simulated scene's spec
    (``data.scene``), or for real data ``use_viewdirs = true`` and ``model.aabb`` ±(far − near)/2 —, the
    start-up's ``data.precrop_steps`` and ``data.precrop_seconds`` from the run's length
    (:func:`startup_length`), the batches' shape from the loss (:func:`batching_from_loss`), and ``trainer.precision=auto`` from the device
    (:func:`nerf_lab.engine.device.auto_precision`), and record in ``settings_source`` where each value came
    from (``scene``, ``default``, ``run length``, ``loss``, ``device`` or ``config`` for a value the user set)."""
    from nerf_lab.errors import UserInputError

    if cfg.data.get("reader") and not cfg.data.get("root"):  # before its auto values ask for a simulated scene
        raise UserInputError("a real capture's reader (data=llff, colmap, nerfstudio) needs data.root, the capture's dir")
    wanted = [key for key in SCENE_DERIVED if OmegaConf.select(cfg, key) == "auto"]
    scene_values: dict[str, Any] = {}
    if wanted and cfg.data.get("scene"):
        from nerf_lab.data.scenes import load_scene_spec
        from nerf_lab.data.simulator import scene_settings

        scene_values = scene_settings(load_scene_spec(cfg.data.scene))
        if scene_values.get("background") is None:  # transparent scenes are trained against white
            scene_values["background"] = [1.0, 1.0, 1.0]
    ndc_switch = OmegaConf.select(cfg, "data.ndc", default=None)
    if cfg.data.get("reader") and cfg.data.get("root") and (wanted or isinstance(ndc_switch, bool)):
        scene_values = capture_values(cfg)  # a real capture: from its cameras
    sources = {}
    for key, name in SCENE_DERIVED.items():
        if OmegaConf.select(cfg, key, default="__absent__") == "__absent__":
            continue  # a setting this data config does not have (data.ndc of a Blender scene)
        if key == "data.ndc" and isinstance(ndc_switch, bool) and scene_values:  # data.ndc=true/false: its camera
            OmegaConf.update(cfg, key, scene_values["ndc"], merge=False)
            sources[key] = "config"
            continue
        if key not in wanted:
            sources[key] = "config"
        elif name in scene_values:
            OmegaConf.update(cfg, key, scene_values[name], merge=False)
            sources[key] = "scene"
        elif key == "model.field.use_viewdirs":
            OmegaConf.update(cfg, key, True, merge=False)
            sources[key] = "default"
        elif key == "model.aabb":  # real data: the cube the rays sample in, ±(far − near) / 2 about the origin
            half = (float(cfg.data.far) - float(cfg.data.near)) / 2
            OmegaConf.update(cfg, key, [-half] * 3 + [half] * 3, merge=False)
            sources[key] = "default"
        else:
            raise UserInputError(f"{key}=auto needs a simulated scene (data.scene); set it for data.root")
    length = dict(zip(("data.precrop_steps", "data.precrop_seconds"),  # the start-up follows the run's length
                      startup_length(OmegaConf.select(cfg, "trainer.max_steps"), OmegaConf.select(cfg, "trainer.max_time"))))
    for key, value in length.items():
        auto = OmegaConf.select(cfg, key) == "auto"
        if auto:
            OmegaConf.update(cfg, key, value, merge=False)
        sources[key] = "run length" if auto else "config"
    sources.update(batching_from_loss(cfg))
    if OmegaConf.select(cfg, "trainer.precision") == "auto":  # what the device supports, recorded in the recipe
        from nerf_lab.engine.device import auto_precision

        cfg.trainer.precision = auto_precision(OmegaConf.select(cfg, "trainer.accelerator") or "auto")
        sources["trainer.precision"] = "device"
    cfg.settings_source = sources
    return cfg


def batching_from_loss(cfg: DictConfig) -> dict[str, str]:
    """Fill ``data.batch_mode``, ``data.patch_size`` and ``data.n_patches`` where they are ``auto`` from the loss's
    class (``needs_patches``: patches, else rays; its ``patch_size`` and ``n_patches``); returns each key's
    source (``loss`` or ``config``)."""
    import hydra

    try:
        loss_class = hydra.utils.get_class(str(OmegaConf.select(cfg, "loss._target_")))
    except Exception:  # noqa: BLE001 - a loss that cannot be found: the config checks say so, in one line
        loss_class = None
    wants = {"data.batch_mode": "patches" if getattr(loss_class, "needs_patches", False) else "rays",
             "data.patch_size": getattr(loss_class, "patch_size", 32), "data.n_patches": getattr(loss_class, "n_patches", 1)}
    sources = {}
    for key, value in wants.items():
        if OmegaConf.select(cfg, key, default="__absent__") == "__absent__":
            continue
        auto = OmegaConf.select(cfg, key) == "auto"
        if auto:
            OmegaConf.update(cfg, key, value, merge=False)
        sources[key] = "loss" if auto else "config"
    return sources


def launched_rank_zero() -> bool:
    """Whether this process is rank 0 of its job as far as the environment says, before any trainer exists:
    true for the process the user started (also after it launched DDP processes, which set ``LOCAL_RANK=0``
    in it) and for a run without DDP; false for the other processes, which Lightning's launcher starts with
    ``LOCAL_RANK`` (and a cluster's launcher with ``RANK``, ``NODE_RANK`` or ``SLURM_PROCID``) > 0."""
    for key in ("RANK", "LOCAL_RANK", "NODE_RANK", "SLURM_PROCID"):
        value = os.environ.get(key, "0")
        if value.isdigit() and int(value) > 0:
            return False
    return True


def train(cfg: DictConfig) -> tuple[dict[str, Any], dict[str, Any]]:
    """Fit and test one run. Returns (metrics written to metrics.json, the objects built).

    Under DDP (``trainer=ddp``) every process runs this with the same config; only rank 0 writes the run
    dir (the recipe, metrics.json; the callbacks and the system gate their own files), and the launching
    process waits for the DDP processes it started before it returns (see :class:`DistributedJob`)."""
    with DistributedJob() as job:
        return _train(cfg, job)


def _train(cfg: DictConfig, job: "DistributedJob") -> tuple[dict[str, Any], dict[str, Any]]:
    from nerf_lab.training.callbacks import reset_peak_rss
    from nerf_lab.training.config_checks import check_config, check_data

    reset_peak_rss()  # this run's own peak, also in a multirun that shares the process
    with open_dict(cfg):
        cfg = derive_settings(cfg)
    rank_zero = launched_rank_zero()
    if rank_zero:
        check_config(cfg)  # a bad value, checkpoint or output dir: one line before anything is built
    else:  # rank 0 has claimed the run dir (check_output_dir's lock) and writes it: the others only check
        import copy

        checked = copy.deepcopy(cfg)
        with open_dict(checked):
            checked.paths.output_dir = None
        check_config(checked)
    recipe = Path(cfg.paths.output_dir) / ".hydra" / "config.yaml"
    if recipe.is_file() and rank_zero:  # the run's recipe holds the values actually used
        OmegaConf.save(cfg, recipe)
    if rank_zero:
        log.info(start_line(cfg, hydra_choices()))
    from nerf_lab.training.allocator import apply_run_setting

    apply_run_setting(cfg)
    preprocess = hydra.utils.instantiate(cfg.preprocess) if cfg.get("preprocess") else None
    datamodule = hydra.utils.instantiate(cfg.data, preprocess=preprocess)
    datamodule.prepare_data()
    datamodule.setup("fit")
    check_data(cfg, datamodule)  # limits that depend on the data: rays per batch, patch size
    if preprocess is not None and cfg.system.model.get("background") is not None:
        with open_dict(cfg):  # the model composites against the background as its training pixels show it
            import torch

            cfg.system.model.background = preprocess.forward(torch.tensor(list(cfg.system.model.background))).tolist()
    with open_dict(cfg):  # what identifies the training data, for a later run to compare (a student's teacher)
        cfg.data_fingerprint = datamodule.fingerprint
    if recipe.is_file() and rank_zero:
        OmegaConf.save(cfg, recipe)
    system, trainer, callbacks, restarts = fit_with_restarts(cfg, datamodule, recipe, job)
    if trainer.world_size > 1 and trainer.is_global_zero and recipe.is_file():
        # again: a DDP process started on a resumed run (train.py's ckpt_path) saves its unresolved recipe
        OmegaConf.save(cfg, recipe)
    if system.stop_reason is not None:  # non-finite steps in a row: no test of weights that stopped learning
        raise stopped_run(system, trainer, callbacks, cfg)
    trainer.test(system, datamodule=datamodule, verbose=False)
    metrics = ok_record(system, datamodule, OmegaConf.to_container(cfg, resolve=True),
                        cost=find_callback(callbacks, CostMeter), guard=find_callback(callbacks, CollapseGuard),
                        distillation=find_callback(callbacks, Distillation), preprocess=preprocess,
                        attempts=restarts, seed=cfg.seed)
    if trainer.is_global_zero:
        write_json(Path(cfg.paths.output_dir) / "metrics.json", metrics)
        from nerf_lab.training.loggers import log_final

        log_final(trainer.loggers, cfg, metrics)  # TensorBoard's hparams, MLflow's params and artifacts
        for line in summary_lines(metrics, cfg.paths.output_dir):
            log.info(line)
    return metrics, {"datamodule": datamodule, "system": system, "trainer": trainer}


def hydra_choices() -> dict[str, Any]:
    """The config groups' choices of the Hydra job this process runs (``model``: ``fast``, ...); empty outside one."""
    from hydra.core.hydra_config import HydraConfig

    if not HydraConfig.initialized():
        return {}
    return dict(HydraConfig.get().runtime.choices)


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
    cost = find_callback(callbacks, CostMeter)
    message = f"run stopped: {system.stop_reason}"
    if kept is not None and kept_step is not None:
        message += f"; last good checkpoint {kept} (step {kept_step})"
    if trainer.is_global_zero:
        write_json(Path(cfg.paths.output_dir) / "metrics.json",
                   stopped_record(message, trainer.global_step, str(kept) if kept_step is not None else None,
                                  kept_step, cost.summary(system) if cost else {},
                                  OmegaConf.to_container(cfg, resolve=True)))
    return RunStopped(message)


def find_callback(callbacks: list[pl.Callback], kind: type):
    """The first of ``callbacks`` that is a ``kind``, or None."""
    return next((c for c in callbacks if isinstance(c, kind)), None)


def fit_with_restarts(cfg: DictConfig, datamodule, recipe: Path, job: "DistributedJob | None" = None):
    """Build the system, callbacks and trainer from ``cfg`` and fit. When the collapse guard asks for a
    restart, the collapsed attempt's ``checkpoints/``, ``logs/`` and ``renders/`` move to
    ``attempts/<k>/``, the next remedy of the guard's ladder (:mod:`nerf_lab.training.remedies`) changes ``cfg``, and
    everything is built again from a fresh initialisation, as a run started with the changed config would
    be (``cfg`` and the saved recipe then hold the config that made the final weights); under DDP the
    guard does not restart (:class:`~nerf_lab.training.callbacks.CollapseGuard`). Returns (system, trainer,
    callbacks, the collapsed attempts, each with the remedy applied after it)."""
    from nerf_lab.training.remedies import apply_next

    out = Path(cfg.paths.output_dir)
    attempts: list[dict[str, Any]] = []
    rungs_used = 0  # of the guard's remedy ladder
    ckpt_path = cfg.get("ckpt_path")
    distillation = None
    while True:
        pl.seed_everything(cfg.seed, workers=True, verbose=False)
        if cfg.get("distill"):  # the teacher loads once, even across restarts
            distillation = distillation or hydra.utils.instantiate(cfg.distill)
        model = hydra.utils.instantiate(cfg.system.model, preprocess=getattr(datamodule, "preprocess", None),
                                        distill_objective=distillation.objective if distillation else None)
        system = hydra.utils.instantiate(cfg.system, model=model)
        callbacks = build_callbacks(cfg, len(attempts), rungs_used)
        if distillation is not None:
            callbacks.append(distillation)
        loggers = [hydra.utils.instantiate(c) for c in (cfg.get("logger") or {}).values() if c is not None]
        trainer: pl.Trainer = hydra.utils.instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False)
        guard = find_callback(callbacks, CollapseGuard)
        if trainer.world_size > 1:  # one line before any DDP process is started
            check_distributed(trainer.world_size, datamodule, distillation)
        if job is not None:
            job.track(trainer)
        with hydra_ddp_children():
            trainer.fit(system, datamodule=datamodule, ckpt_path=ckpt_path)
        if guard is None or not guard.restart_requested:
            return system, trainer, callbacks, attempts
        cost = find_callback(callbacks, CostMeter)
        attempt_dir = out / "attempts" / str(len(attempts))
        attempt_dir.mkdir(parents=True, exist_ok=True)
        for name in ("checkpoints", "logs", "renders"):
            if (out / name).exists():
                os.replace(out / name, attempt_dir / name)
        attempt = {"seed": int(cfg.seed), "collapse_step": guard.collapse_step, "dir": str(attempt_dir),
                   "train_wall_s": round(cost.fit_seconds, 3) if cost else 0.0,
                   "train_step_s": round(cost.step_seconds, 3) if cost else 0.0,
                   "last_check": guard.history[-1] if guard.history else None}
        rungs_used, remedy, change = apply_next(cfg, guard.remedies, rungs_used)
        take_startup(cfg, datamodule)
        attempts.append({**attempt, "remedy": remedy, "change": change})
        ckpt_path = None  # a fresh start, not a resume of the collapsed weights
        if recipe.is_file():
            OmegaConf.save(cfg, recipe)
        log.warning("restart %d after a collapse: %s", len(attempts), change)


def build_callbacks(cfg: DictConfig, restarts_done: int, rungs_used: int) -> list[pl.Callback]:
    """``cfg.callbacks``, built; the collapse guard with the restarts this run has had and what its next
    restart would change (the next rung of its ladder that changes ``cfg``, worked out on a copy)."""
    import copy

    from nerf_lab.training.config_checks import SWITCHED_CALLBACKS
    from nerf_lab.training.remedies import apply_next, check_ladder

    built = []
    for name, node in (cfg.get("callbacks") or {}).items():
        if node is None or node is False or (isinstance(node, DictConfig) and node.get("enabled") is False):
            continue
        if node is True:  # a switch (callbacks.viewer=true; check_config refused any other): the class's defaults
            built.append(hydra.utils.get_class(SWITCHED_CALLBACKS[name])())
            continue
        if isinstance(node, DictConfig) and "enabled" in node:
            node = OmegaConf.masked_copy(node, [k for k in node if k != "enabled"])
        if str(node.get("_target_", "")).endswith(".CollapseGuard"):
            ladder = check_ladder(node.get("remedies", CollapseGuard.DEFAULT_REMEDIES))
            pending = apply_next(copy.deepcopy(cfg), ladder, rungs_used)
            built.append(hydra.utils.instantiate(node, restarts_done=restarts_done,
                                                 next_remedy=pending[2] if pending is not None else None))
        else:
            built.append(hydra.utils.instantiate(node))
    return built


def take_startup(cfg: DictConfig, datamodule) -> None:
    """After a remedy, the data module (its views loaded once) takes the start-up of ``cfg.data``."""
    datamodule.use_startup(cfg.data.get("precrop_steps") or 0, cfg.data.get("precrop_seconds"))


def check_distributed(world_size: int, datamodule, distillation=None) -> None:
    """What DDP with ``world_size`` processes needs of the run (``data.batch_size`` splits into equal
    shares, ray batches, no distillation novel rays), as one :class:`~nerf_lab.errors.UserInputError`."""
    novel = 0.0
    if distillation is not None and distillation.novel_views > 0 and getattr(distillation.objective, "teacher_novel_rgb", True):
        novel = distillation.novel_fraction
    datamodule.check_world_size(world_size, novel_fraction=novel)


#: What Lightning's DDP launcher sets in the environment of the process that starts the others.
LAUNCHER_ENV = ("MASTER_ADDR", "MASTER_PORT", "NODE_RANK", "LOCAL_RANK", "WORLD_SIZE", "OMP_NUM_THREADS")


class DistributedJob:
    """One run's DDP processes, seen from the process that started them.

    Lightning's launcher starts the other processes in the first ``trainer.fit`` and leaves ``LOCAL_RANK``,
    ``MASTER_PORT`` and the rest in this process's environment, where a later trainer takes them for a
    sign that its processes exist already; the process group stays initialised. That is right within a run
    (the test pass uses the same processes) and wrong for the next job of a multirun, which shares this
    process: so at the end of a run this waits for the processes it started (killing them when the run
    failed here: they would wait in a collective for ever), destroys the process group and restores the
    environment and torch's thread count as they were before the run. In the processes Lightning started,
    and in a run without DDP, it does nothing."""

    def __init__(self) -> None:
        self.trainers: list = []

    def __enter__(self) -> "DistributedJob":
        import torch

        self._env = {key: os.environ.get(key) for key in LAUNCHER_ENV}
        self._threads = torch.get_num_threads()
        return self

    def track(self, trainer) -> None:
        self.trainers.append(trainer)

    def __exit__(self, kind, error, tb) -> None:
        children = []
        for trainer in self.trainers:
            procs = getattr(trainer.strategy.launcher, "procs", None)
            if procs:
                children += procs
                # Lightning's process observer watches this very list and, should a process end with an error
                # status (or be ended here), kills this process: past the run's last collective it has done its
                # job, and an empty list ends it
                procs.clear()
        if not children:
            return
        import torch

        for proc in children:
            if error is None:
                try:
                    proc.wait(timeout=600)
                except Exception:  # noqa: BLE001 - a process that hangs is ended below
                    pass
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        if torch.distributed.is_available() and torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()
        for key, value in self._env.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        torch.set_num_threads(self._threads)
        failed = [proc.returncode for proc in children if proc.returncode]
        if error is None and failed:
            log.warning("DDP processes ended with exit status %s", failed)


def ddp_child_command(local_rank: int) -> tuple[list[str], str]:
    """The command line (and working dir) of DDP process ``local_rank`` of this Hydra job, for Lightning's
    launcher (:func:`hydra_ddp_children`).

    Lightning's own re-runs ``sys.argv`` with ``hydra.run.dir=<hydra.run.dir>``.
    In a multirun that starts the whole sweep again (``-m seed=0,1``) in every DDP process, and
    ``hydra.run.dir`` is not the job's dir (a fresh ``runs/<timestamp>``); in a job that a launcher plugin
    runs in a worker (joblib), ``sys.argv`` is the worker's. This one is a single run of this job: the
    script Hydra named the job after (else this project's ``train.py``), the job's config and overrides
    (the swept values included; the sweep's and launcher's own ``hydra.*`` overrides left out), in the
    job's output dir, with no ``.hydra/`` of its own (``hydra.output_subdir=null``) and its log in
    ``train_ddp_process_<rank>.log``."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.utils import get_original_cwd

    hc = HydraConfig.get()
    main = sys.modules.get("__main__")
    script, spec = getattr(main, "__file__", None), getattr(main, "__spec__", None)
    if spec is not None and spec.name.rsplit(".", 1)[-1] == hc.job.name:
        command = [sys.executable, "-m", spec.name]
    elif script and Path(script).stem == hc.job.name:
        command = [sys.executable, str(Path(script).resolve())]
    else:
        command = [sys.executable, str(Path(__file__).resolve().parents[2] / "train.py")]
    for source in hc.runtime.config_sources:
        if source.provider == "main":
            where = source.path if source.schema == "file" else f"{source.schema}://{source.path}"
            command.append(f"--config-path={where}")
    command.append(f"--config-name={hc.job.config_name}")
    dropped = {"hydra.mode", "hydra.run.dir", "hydra.job.name", "hydra.output_subdir", "hydra.job.num", "hydra.job.id",
               "hydra/launcher", "hydra/sweeper"}
    kept = [o for o in hc.overrides.hydra
            if (key := o.split("=", 1)[0].lstrip("+~")) not in dropped
            and not key.startswith(("hydra.sweep.", "hydra.launcher.", "hydra.sweeper."))]
    out = str(hc.runtime.output_dir)
    quoted = f"'{out}'" if "'" not in out else f'"{out}"'
    command += [*hc.overrides.task, *kept, f"hydra.run.dir={quoted}", f"hydra.job.name=train_ddp_process_{local_rank}",
                "hydra.output_subdir=null"]
    return command, get_original_cwd()


def hydra_ddp_children():
    """Within it, Lightning's DDP launcher starts the DDP processes of a Hydra job with
    :func:`ddp_child_command`."""
    return ddp_child_commands(ddp_child_command)


def run_or_record_failure(cfg: DictConfig, in_multirun: bool) -> dict[str, Any] | None:
    """``train`` for one job; in a multirun a failing job writes its error to metrics.json and the sweep
    goes on, while a single run lets the error reach the user."""
    from nerf_lab.errors import RunStopped

    try:
        metrics, _ = train(cfg)
        return metrics
    except Exception as err:  # noqa: BLE001 - a sweep records every kind of failure
        if isinstance(err, RunStopped) and not launched_rank_zero():
            # a DDP process: every rank stopped at the same step (the skip is collective) and rank 0 reports
            # it; exiting with an error would make Lightning's launcher kill rank 0 before it has
            log.info("DDP process stopped with rank 0: %s", err)
            return None
        if not in_multirun:
            raise
        if isinstance(err, RunStopped):  # its metrics.json already says why
            log.error("job stopped: %s", err)
            return None
        out = Path(cfg.paths.output_dir)
        log.error("job failed: %s", err)
        write_json(out / "metrics.json", failed_record(err, traceback.format_exc(),
                                                       OmegaConf.to_container(cfg, resolve=False)))
        return None
