"""The loggers a run writes to besides the CSV: ``logger=tensorboard``, ``logger=mlflow``, or several at once
(``logger=[csv,tensorboard,mlflow]``; ``conf/logger/``). Every logger gets the scalars the system logs
(``self.log``: Lightning hands them to each); this module gives the others what each one can show:

- the first validation view, render | ground truth and its colour-mapped depth, at every validation
  (:func:`log_validation_images`; TensorBoard's Images tab, MLflow's image charts);
- after the test pass (:func:`log_final`), the run's hyper-parameters with its final metrics: TensorBoard's
  HParams tab then compares a sweep's runs (``tensorboard --logdir multiruns/<stamp>``); MLflow gets the
  flattened config as params, the final metrics, and the run's outputs as artifacts (metrics.json, the test
  renders, the turntable, the recipe).

Where they write: TensorBoard in ``<run dir>/logs/tensorboard/`` (beside the CSV's ``logs/metrics.csv``, so a
collapse restart moves a collapsed attempt's curves to ``attempts/<k>/`` with the CSV's), MLflow in an SQLite
store ``mlflow.db`` with its artifacts in ``mlartifacts/``, in the run dir, or in a multirun in the sweep dir,
shared by its runs so that MLflow's UI compares them: MLflow 3 refuses its
filesystem store (``file:./mlruns``) unless ``MLFLOW_ALLOW_FILE_STORE=true`` and recommends a database, and
SQLite needs no server. A logger whose package is missing is one line before anything trains
(:func:`missing_packages`, checked by :func:`nerf_lab.training.config_checks.check_loggers`).
"""

from __future__ import annotations

import importlib.util
import json
import logging
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from lightning.pytorch.utilities import rank_zero_only
from torch import Tensor

log = logging.getLogger(__name__)

#: The package a logger needs, by the class (or factory) its ``_target_`` names: (modules, any one of which
#: is enough; the package named in the message; the pip extra that installs it).
LOGGER_PACKAGES: dict[str, tuple[tuple[str, ...], str, str]] = {
    "TensorBoardLogger": (("tensorboard", "tensorboardX"), "tensorboard", "tensorboard"),
    "MLFlowLogger": (("mlflow",), "mlflow", "mlflow"),
    "mlflow_logger": (("mlflow",), "mlflow", "mlflow"),
}
#: Where the TensorBoard event files and the MLflow store of a run are (``conf/logger/``), below its run dir.
TENSORBOARD_DIR = Path("logs") / "tensorboard"
MLFLOW_DB = "mlflow.db"
#: The config keys (beside the Hydra group choices and the keys a command line set) that TensorBoard's
#: HParams tab shows for every run: what sweeps vary.
HPARAM_KEYS = ("seed", "data.scene", "data.resolution", "data.batch_size", "optimizer.lr", "trainer.max_steps",
               "trainer.precision", "model.n_coarse", "model.n_fine")
#: Group choices that say where a run writes, not what it trains.
NOT_HPARAM_GROUPS = ("paths", "logger", "callbacks")


def _importable(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):  # a parent that is not a package, a module without a spec
        return False


def missing_packages(loggers: Mapping[str, Any] | None) -> list[tuple[str, str, str]]:
    """(its key in ``cfg.logger``, the package, the pip extra) for each configured logger whose package cannot
    be imported; loggers this module does not know are left to their own import."""
    missing = []
    for name, node in (loggers or {}).items():
        target = str((node or {}).get("_target_") or "") if hasattr(node, "get") else ""
        known = LOGGER_PACKAGES.get(target.rsplit(".", 1)[-1])
        if known is not None and not any(_importable(module) for module in known[0]):
            missing.append((str(name), known[1], known[2]))
    return missing


def run_label(run_dir: str | Path) -> str:
    """A run's name from its dir: ``runs/<stamp>`` -> ``<stamp>``; a sweep's job ``multiruns/<stamp>/3`` ->
    ``<stamp>/3`` (a job's own dir name alone, a number, would not say which sweep)."""
    path = Path(run_dir)
    return f"{path.parent.name}/{path.name}" if path.name.isdigit() and path.parent.name else path.name


def mlflow_logger(run_dir: str, run_name: str | None = None, **kwargs: Any):
    """Lightning's ``MLFlowLogger`` with ``kwargs``, its run named after the run dir (:func:`run_label`) unless
    ``run_name`` is given."""
    from lightning.pytorch.loggers import MLFlowLogger

    return MLFlowLogger(run_name=run_name or run_label(run_dir), **kwargs)


def _kinds(loggers: Iterable[Any]) -> tuple[list[Any], list[Any]]:
    """(the TensorBoard loggers, the MLflow loggers) of ``loggers``."""
    from lightning.pytorch.loggers import MLFlowLogger, TensorBoardLogger

    loggers = list(loggers)
    return ([lg for lg in loggers if isinstance(lg, TensorBoardLogger)],
            [lg for lg in loggers if isinstance(lg, MLFlowLogger)])


def takes_images(loggers: Iterable[Any]) -> bool:
    """Whether any of ``loggers`` shows images (TensorBoard, MLflow; not the CSV logger)."""
    return any(_kinds(loggers))


def _mlflow_image_key_supported(client) -> bool:
    """MLflow >= 2.12 logs an image under a key and a step (its image charts); older ones by artifact file."""
    import inspect

    return "key" in inspect.signature(client.log_image).parameters


@rank_zero_only
def log_validation_images(trainer, images: Mapping[str, Tensor], step: int) -> None:
    """Each of ``images`` (tag -> (H, W, 3) in [0, 1]) at ``step`` to each of ``trainer.loggers`` that shows
    images: TensorBoard (``add_image``), MLflow (``log_image`` under the tag and step, or as
    ``<tag>/step<N>.png`` where MLflow is older); the CSV logger has none. The pixels are those of the PNGs
    the run saves (:func:`nerf_lab.visualize.to_uint8`)."""
    tensorboards, mlflows = _kinds(trainer.loggers)
    from nerf_lab.visualize import to_uint8

    pixels = {tag: to_uint8(image) for tag, image in images.items()}
    for logger in tensorboards:
        for tag, image in pixels.items():
            logger.experiment.add_image(tag, image, step, dataformats="HWC")
    for logger in mlflows:
        client = logger.experiment
        by_key = _mlflow_image_key_supported(client)
        for tag, image in pixels.items():
            if by_key:
                client.log_image(logger.run_id, image, key=tag, step=int(step))
            else:
                client.log_image(logger.run_id, image, artifact_file=f"{tag}/step{int(step):06d}.png")


def final_metrics(metrics: Mapping[str, Any]) -> dict[str, float]:
    """The numbers a finished run is compared by, from its metrics.json (``nerf_lab.training.record.ok_record``):
    every test metric (``test/psnr``, ``test/ssim``, ``test/lpips_alex``, ...) and the cost's
    ``cost/train_wall_s``, ``cost/rays_per_s``, ``cost/peak_rss_mb``, ``cost/render_s_per_image``,
    ``cost/steps``; null ones (a metric that could not be computed) left out."""
    test = (metrics.get("quality") or {}).get("test") or {}
    cost = metrics.get("cost") or {}
    numbers = {f"test/{key}": value for key, value in test.items()}
    numbers.update({f"cost/{key}": cost.get(key) for key in
                    ("train_wall_s", "rays_per_s", "peak_rss_mb", "render_s_per_image", "steps")})
    return {key: float(value) for key, value in numbers.items()
            if isinstance(value, (int, float)) and not isinstance(value, bool)}


def _select(config: Mapping[str, Any], key: str, default: Any = None) -> Any:
    node: Any = config
    for part in key.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return default
        node = node[part]
    return node


def _scalar(value: Any) -> str | int | float | bool:
    """A value TensorBoard's HParams can show: numbers, strings and booleans as they are, the rest as text."""
    if isinstance(value, (bool, int, float, str)):
        return value
    return "null" if value is None else json.dumps(value, default=str)


def _job() -> tuple[dict[str, Any], list[str]]:
    """(the Hydra group choices, the command line's overrides) of the Hydra job this process runs; empty outside one."""
    from hydra.core.hydra_config import HydraConfig

    if not HydraConfig.initialized():
        return {}, []
    hc = HydraConfig.get()
    return dict(hc.runtime.choices), list(hc.overrides.task)


def run_hparams(config: Mapping[str, Any], choices: Mapping[str, Any] | None = None,
                overrides: Sequence[str] = ()) -> dict[str, str | int | float | bool]:
    """The short list of a run's settings that TensorBoard's HParams tab shows: the Hydra group choices (``model``,
    ``loss``, ``data``, ...; not Hydra's own, nor ``paths``, ``logger``, ``callbacks``), the values of
    :data:`HPARAM_KEYS`, and the value of every key the command line set (a sweep's ``loss.delta=0.5,1``), each
    from the resolved ``config``."""
    params: dict[str, str | int | float | bool] = {}
    for group, choice in (choices or {}).items():  # an optional group left unset (debug, experiment) says nothing
        if not group.startswith("hydra") and group not in NOT_HPARAM_GROUPS and choice is not None:
            params[group] = _scalar(choice)
    set_keys = []
    for override in overrides:
        key = override.split("=", 1)[0].lstrip("+~")
        if "=" in override and key not in params and key not in HPARAM_KEYS and key not in set_keys \
                and not key.startswith(("hydra.", "paths.", "logger", "callbacks.")) and key not in (choices or {}):
            set_keys.append(key)
    for key in (*HPARAM_KEYS, *set_keys):
        value = _select(config, key, default=KeyError)
        if value is not KeyError and (value is not None or key in set_keys):  # a null default: not a setting
            params[key] = _scalar(value)
    return params


def flat_params(config: Mapping[str, Any], prefix: str = "") -> dict[str, str]:
    """Every leaf of a resolved config as ``{"model.field.width": "64", ...}`` (lists as JSON), for MLflow's params."""
    flat: dict[str, str] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            flat.update(flat_params(value, f"{name}."))
        elif isinstance(value, str):
            flat[name] = value
        else:
            flat[name] = "null" if value is None else json.dumps(value, default=str)
    return flat


@rank_zero_only
def log_final(loggers: Iterable[Any], cfg, metrics: Mapping[str, Any]) -> None:
    """A finished run's hyper-parameters and final metrics (:func:`final_metrics`, from ``metrics``, its
    metrics.json), to each of ``loggers`` that takes them, which are then flushed and closed:

    - TensorBoard: ``log_hyperparams`` with :func:`run_hparams` and the final metrics at the last step (the
      HParams tab's session: one row per run of a sweep);
    - MLflow: every leaf of the resolved config as params (``choice/<group>`` for the Hydra choices), cut to
      MLflow's lengths, the final metrics at the last step, and as artifacts metrics.json, ``renders/test/``,
      ``turntable.gif`` / ``turntable.mp4`` and the recipe (``.hydra/``) where they exist.

    The CSV logger gets nothing more. A logger that fails here is a warning: the run's results are in
    metrics.json already."""
    tensorboards, mlflows = _kinds(loggers)
    if not tensorboards and not mlflows:
        return
    config = metrics.get("config") or {}
    choices, overrides = _job()
    numbers = final_metrics(metrics)
    step = int((metrics.get("cost") or {}).get("steps") or 0)
    run_dir = Path(str(cfg.paths.output_dir))
    for logger in tensorboards:
        try:
            logger.log_hyperparams(run_hparams(config, choices, overrides), metrics=numbers, step=step)
            logger.finalize("success")
        except Exception as err:  # noqa: BLE001 - the run is done and recorded
            log.warning("could not log the final results to TensorBoard (%s): %s", logger.log_dir, err)
    for logger in mlflows:
        try:
            _mlflow_final(logger, config, choices, numbers, step, run_dir)
            logger.finalize("success")
        except Exception as err:  # noqa: BLE001 - the run is done and recorded
            log.warning("could not log the final results to MLflow (run %s): %s", logger.run_id, err)


def _mlflow_final(logger, config: Mapping[str, Any], choices: Mapping[str, Any], numbers: dict[str, float],
                  step: int, run_dir: Path) -> None:
    """The params, final metrics and artifacts of :func:`log_final` to one MLflow logger's run."""
    from mlflow.entities import Metric, Param
    from mlflow.utils.validation import MAX_PARAM_VAL_LENGTH, MAX_PARAMS_TAGS_PER_BATCH

    try:
        from mlflow.utils.validation import MAX_ENTITY_KEY_LENGTH
    except ImportError:  # older MLflow
        MAX_ENTITY_KEY_LENGTH = 250
    client, run_id = logger.experiment, logger.run_id
    params = {f"choice/{group}": "null" if choice is None else str(choice) for group, choice in choices.items()
              if not group.startswith("hydra")}
    params.update(flat_params(config))
    listed = [Param(key[:MAX_ENTITY_KEY_LENGTH], value[:MAX_PARAM_VAL_LENGTH]) for key, value in params.items()]
    for start in range(0, len(listed), MAX_PARAMS_TAGS_PER_BATCH):
        client.log_batch(run_id, params=listed[start:start + MAX_PARAMS_TAGS_PER_BATCH])
    import time

    stamp = int(time.time() * 1000)
    client.log_batch(run_id, metrics=[Metric(key, value, stamp, step) for key, value in numbers.items()])
    for name in ("metrics.json", "turntable.gif", "turntable.mp4"):
        if (run_dir / name).is_file():
            client.log_artifact(run_id, str(run_dir / name))
    for folder, artifact_path in (("renders/test", "renders/test"), (".hydra", "hydra")):
        if (run_dir / folder).is_dir():
            client.log_artifacts(run_id, str(run_dir / folder), artifact_path=artifact_path)


def logger_commands(run_dir: str | Path) -> list[str]:
    """The commands that open a run's TensorBoard logs and MLflow store, where the run has them (the console
    summary's last lines)."""
    run_dir = Path(run_dir)
    lines = []
    if (run_dir / TENSORBOARD_DIR).is_dir():
        lines.append(f"tensorboard: tensorboard --logdir {run_dir / TENSORBOARD_DIR}")
    from nerf_lab.training.resolvers import sweep_or_run_dir

    store = Path(sweep_or_run_dir(str(run_dir))) / MLFLOW_DB  # a multirun's runs share the sweep dir's
    if store.is_file():
        lines.append(f"mlflow: mlflow ui --backend-store-uri sqlite:///{store}")
    return lines
