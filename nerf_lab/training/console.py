"""What a run prints: the libraries' noise silenced precisely (each by its message and the module that raises
it, never all warnings; nerf_lab's own warnings stay), one line when a run starts and a summary when it ends."""

from __future__ import annotations

import logging
import warnings
from pathlib import Path
from typing import Any

#: Warnings of the libraries nerf_lab calls that say nothing to its users: (message regex, category, module regex
#: of where the warning is attributed).
LIBRARY_WARNINGS = (
    # torch deprecates LeafSpec; Lightning's own pytree helper still uses it, once per checkpoint
    (r"`isinstance\(treespec, LeafSpec\)` is deprecated", FutureWarning, r"lightning\.pytorch\.utilities\._pytree"),
    # Lightning's advice for manual optimisation, with a code example in the message: nerf_lab checkpoints the
    # weights after the step on purpose (a resumed run continues from them)
    (r"Using ModelCheckpoint with manual optimization and every_n_train_steps", UserWarning, r"lightning\.pytorch"),
)
#: The loggers Lightning gives console handlers of their own at import.
LIGHTNING_LOGGERS = ("lightning", "lightning.pytorch", "lightning.fabric")
#: Log lines of the libraries that advertise rather than inform: logger name -> message prefixes.
LIBRARY_LOG_LINES = {"lightning.pytorch.utilities.rank_zero": ("💡 Tip:",),
                     # logger=mlflow: every run's store (<run dir>/mlflow.db) is new, so every run MLflow creates
                     # its tables (on stderr, past Hydra's log) and Lightning its experiment
                     "mlflow.store.db.utils": ("Creating initial MLflow database tables", "Updating database tables"),
                     "lightning.pytorch.loggers.mlflow": ("Experiment with name ",)}


class _DropPrefixes(logging.Filter):
    def __init__(self, prefixes: tuple[str, ...]) -> None:
        super().__init__()
        self.prefixes = prefixes

    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.getMessage()).startswith(self.prefixes)


def quiet_libraries() -> None:
    """Silence :data:`LIBRARY_WARNINGS` and :data:`LIBRARY_LOG_LINES` in this process (idempotent)."""
    for message, category, module in LIBRARY_WARNINGS:
        warnings.filterwarnings("ignore", message=message, category=category, module=module)
    for name, prefixes in LIBRARY_LOG_LINES.items():
        logger = logging.getLogger(name)
        if not any(isinstance(f, _DropPrefixes) for f in logger.filters):
            logger.addFilter(_DropPrefixes(prefixes))


def one_console_for_lightning() -> None:
    """Under Hydra, whose logging config gives the root logger a console and a file handler, Lightning's own
    console handler (added at its import, when the root had none) would print each of its lines a second
    time: Lightning's lines then go through the root's handlers alone (the console once, and the run's log)."""
    if not logging.getLogger().handlers:
        return
    for name in LIGHTNING_LOGGERS:
        logger = logging.getLogger(name)
        for handler in list(logger.handlers):
            if type(handler) is logging.StreamHandler:
                logger.removeHandler(handler)
        logger.propagate = True



def start_line(cfg, choices: dict[str, Any] | None = None) -> str:
    """One line naming what a run trains: the scene, the model preset, the loss, the precision, the run dir."""
    data = cfg.get("data") or {}
    scene = f"capture {data.get('root')}" if data.get("root") else f"scene {data.get('scene')} (simulated)"
    choices = choices or {}
    model = choices.get("model") or _short_target(cfg.get("model", {}).get("field") or cfg.get("model", {}).get("fine_field"))
    loss = choices.get("loss") or _short_target(cfg.get("loss"))
    precision = (cfg.get("trainer") or {}).get("precision")
    return f"nerf_lab: {scene}, model {model}, loss {loss}, precision {precision}, run dir {cfg.paths.output_dir}"


def _short_target(node) -> str:
    target = (node or {}).get("_target_") if hasattr(node, "get") else None
    return str(target).rsplit(".", 1)[-1] if target else "?"


def summary_lines(metrics: dict[str, Any], run_dir: str | Path) -> list[str]:
    """A finished run in three lines: what it reached, what it cost, where its outputs are; then the commands
    that open its TensorBoard logs and MLflow store, where it has them (``logger=tensorboard``, ``logger=mlflow``)."""
    test = (metrics.get("quality") or {}).get("test") or {}
    cost = metrics.get("cost") or {}

    def number(value, digits: int, unit: str = "") -> str:
        return "n/a" if value is None else f"{value:,.{digits}f}{unit}"

    run_dir = Path(run_dir)
    lpips = test.get("lpips_alex")
    outputs = [f"metrics {run_dir / 'metrics.json'}", f"renders {run_dir / 'renders' / 'test'}"]
    turntable = [run_dir / name for name in ("turntable.gif", "turntable.mp4") if (run_dir / name).is_file()]
    if turntable:  # the GIF and its MP4 (the same frames), as far as the test pass wrote them
        outputs.append("turntable " + " and ".join(str(path) for path in turntable))
    from nerf_lab.training.loggers import logger_commands

    return [
        f"test: PSNR {number(test.get('psnr'), 2, ' dB')}, SSIM {number(test.get('ssim'), 3)}, "
        f"LPIPS (alex) {number(lpips, 3)}",
        f"cost: {number(cost.get('train_wall_s'), 0, ' s')} training, {number(cost.get('steps'), 0)} steps, "
        f"{number(cost.get('rays_per_s'), 0)} rays/s, peak RSS {number(cost.get('peak_rss_mb'), 0, ' MB')}",
        "outputs: " + ", ".join(outputs),
        *logger_commands(run_dir),
    ]
