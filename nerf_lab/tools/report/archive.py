"""Keep a sweep's record without its checkpoints: what the report reads of each run dir (metrics.json, the
Hydra recipe and overrides, the CSV log, the first test view's renders) and the sweep's multirun.yaml, copied
into another dir. A later report over the copy gives the same tables, curves and pictures, so sweeps of
different days (seeds 0-2 this week, 3-4 the next) can be reported together, and shared, at a few hundred
kilobytes a run.

    python -m nerf_lab.tools.report.archive SWEEP_OR_RUN_DIR [...] --out docs/runs/<name>
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from nerf_lab.tools.report.collect import run_dirs

#: What is kept of a run dir (globs relative to it).
KEPT = ("metrics.json", ".hydra/*.yaml", "logs/metrics.csv", "renders/test/r_0_*.png")


def archive(paths: list[Path], out: Path) -> list[Path]:
    """Copy the record of every run under ``paths`` into ``out/<sweep name>/<run name>/`` (a lone run:
    ``out/<run name>/``), with each sweep's ``multirun.yaml``. Returns the run dirs written."""
    written = []
    for run in run_dirs(paths):
        sweep = run.parent if (run.parent / "multirun.yaml").is_file() else None
        target = out / sweep.name / run.name if sweep is not None else out / run.name
        for pattern in KEPT:
            for source in run.glob(pattern):
                destination = target / source.relative_to(run)
                destination.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(source, destination)
        if sweep is not None:
            shutil.copy2(sweep / "multirun.yaml", out / sweep.name / "multirun.yaml")
        written.append(target)
    return written


def main(argv: list[str] | None = None) -> int:
    from nerf_lab.tools.user_errors import exit_on_user_error

    parser = argparse.ArgumentParser(prog="python -m nerf_lab.tools.report.archive", description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run dirs or sweep dirs (multiruns/<...>)")
    parser.add_argument("--out", type=Path, required=True, help="where the records go")
    args = parser.parse_args(argv)
    with exit_on_user_error():
        written = archive(args.runs, args.out)
    print(f"kept the record of {len(written)} runs in {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
