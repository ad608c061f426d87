"""Learning curves: PSNR against training time, the time-to-accuracy picture of a set of runs (reads run
dirs, trains nothing).

    python -m nerf_lab.tools.report.curves RUN_DIR [RUN_DIR ...] [--labels a,b] [--out docs/psnr_vs_time.png]

Each run's ``logs/metrics.csv`` holds ``val/psnr`` beside ``time/train_step_s`` (seconds inside training
steps when that validation ran, logged by ``CostMeter``), and its ``metrics.json`` the final test PSNR and
the total step time. Writes the plot (val PSNR against minutes, the final test PSNR as a star), a JSON of
the points beside it, and prints a markdown table.
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import asdict, dataclass
from pathlib import Path

from nerf_lab.errors import UserInputError
from nerf_lab.training.record import read_record


@dataclass
class Curve:
    label: str
    run_dir: str
    minutes: list[float]  # training-step time at each validation
    val_psnr: list[float]
    test_psnr: float | None
    test_minutes: float | None
    steps: int | None

    def psnr_at(self, minutes: float) -> float | None:
        """The last validation PSNR reached within ``minutes`` of training-step time."""
        reached = [p for m, p in zip(self.minutes, self.val_psnr) if m <= minutes]
        return reached[-1] if reached else None


def logged_by_step(log: Path, keys: tuple[str, ...]) -> dict[int, dict[str, float]]:
    """The values of ``keys`` that a run's ``logs/metrics.csv`` holds, by step."""
    by_step: dict[int, dict[str, float]] = {}
    with open(log, newline="") as f:
        for row in csv.DictReader(f):
            values = {k: float(v) for k, v in row.items() if k in keys and v}
            if values and row.get("step"):
                by_step.setdefault(int(row["step"]), {}).update(values)
    return by_step


def read_curve(run_dir: Path, label: str | None = None) -> Curve:
    log = run_dir / "logs" / "metrics.csv"
    if not log.is_file():
        raise UserInputError(f"{run_dir}: no logs/metrics.csv (not a run dir, or a run without the csv logger)")
    by_step = logged_by_step(log, ("val/psnr", "time/train_step_s"))
    points = sorted((v["time/train_step_s"] / 60.0, v["val/psnr"]) for v in by_step.values()
                    if "val/psnr" in v and "time/train_step_s" in v)
    if not points:
        raise UserInputError(f"{log}: no validation rows with val/psnr and time/train_step_s")
    test_psnr = test_minutes = steps = None
    result = read_record(run_dir)
    if result is not None:
        if result.get("status") == "ok":
            test_psnr = result["quality"]["test"].get("psnr")
            test_minutes = result["cost"]["train_step_s"] / 60.0
            steps = result["cost"]["steps"]
    return Curve(label or run_dir.name, str(run_dir), [m for m, _ in points], [p for _, p in points],
                 test_psnr, test_minutes, steps)


def plot(curves: list[Curve], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from nerf_lab.visualize import save_figure

    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    for i, curve in enumerate(curves):
        (line,) = ax.plot(curve.minutes, curve.val_psnr, marker=".", label=curve.label)
        if curve.test_psnr is not None:
            ax.plot([curve.test_minutes], [curve.test_psnr], marker="*", markersize=12, color=line.get_color(),
                    linestyle="none", label="test PSNR (end)" if i == 0 else None)
    ax.set_xlabel("training-step time (minutes)")
    ax.set_ylabel("PSNR (dB)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def markdown(curves: list[Curve], marks: tuple[float, ...] = (2.0, 5.0, 10.0)) -> str:
    head = "| run | steps | step minutes | " + " | ".join(f"val PSNR at {m:g} min" for m in marks) + " | test PSNR |"
    lines = [head, "|---|---:|---:|" + "---:|" * len(marks) + "---:|"]
    fmt = lambda v, spec=".2f": "–" if v is None else format(v, spec)  # noqa: E731
    for c in curves:
        lines.append(f"| {c.label} | {fmt(c.steps, 'd')} | {fmt(c.test_minutes, '.1f')} | "
                     + " | ".join(fmt(c.psnr_at(m)) for m in marks) + f" | {fmt(c.test_psnr)} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    from nerf_lab.tools.user_errors import exit_on_user_error

    parser = argparse.ArgumentParser(prog="python -m nerf_lab.tools.report.curves", description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run dirs (runs/<stamp> or multiruns/<stamp>/<n>)")
    parser.add_argument("--labels", help="comma-separated legend labels, one per run (default: the dir names)")
    parser.add_argument("--out", type=Path, default=Path("psnr_vs_time.png"), help="the plot; a .json goes beside it")
    args = parser.parse_args(argv)
    labels = args.labels.split(",") if args.labels else [None] * len(args.runs)
    if len(labels) != len(args.runs):
        parser.error(f"--labels gives {len(labels)} labels for {len(args.runs)} runs")
    with exit_on_user_error():
        curves = [read_curve(run, label) for run, label in zip(args.runs, labels)]
    plot(curves, args.out)
    from nerf_lab.files import write_json

    write_json(args.out.with_suffix(".json"), {"curves": [asdict(c) for c in curves]})
    print(markdown(curves))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
