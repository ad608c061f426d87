"""The report: run dirs (or sweep dirs) in, tables, plots and an index out. It reads run dirs only and
trains nothing.

    python -m nerf_lab.tools.report RUN_OR_SWEEP_DIR [...] [--out report/]
    python -m nerf_lab.tools.report RUN_OR_SWEEP_DIR [...] --table      # the tables on stdout, nothing written

Writes into ``--out``: per experiment (and scene, where one experiment ran on several) ``<experiment>.md``
and ``<experiment>.csv`` (a row per metric, a column per setting, cost rows beneath, mean ± std over seeds,
the seed report's figures and conclusions beside, the machine the runs ran on and a warning where they
differ), the plots, a panel per table: ``psnr_vs_time.png`` (with the Pareto frontier), ``learning_curves.png``,
``psnr_vs_render.png`` and ``renders.png``, and ``index.md``, which embeds them all with the commands that
made the runs. Runs outside any experiment form the table ``runs``. ``nerf_lab.tools.report.curves`` is the
older single plot of PSNR against training-step time.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from nerf_lab.tools.report.collect import Run, by_experiment, collect_runs, run_dirs
from nerf_lab.tools.report.curves import Curve, read_curve
from nerf_lab.tools.report.tables import build_table, conclusions, csv_text, markdown, table_note

__all__ = ["Curve", "Run", "build_table", "by_experiment", "collect_runs", "command_of", "commands_of", "main", "read_curve", "run_dirs", "write_report"]


def file_stem(title: str) -> str:
    """``loss_zoo (mic at 100 px)`` -> ``loss_zoo_mic_at_100_px``."""
    return "_".join("".join(c if c.isalnum() or c in "-_" else " " for c in title).split())


def machines_line(runs: list[Run]) -> str:
    """Where a table's runs ran; a warning where they did not all run on the same machine."""
    machines: dict[str, list[str]] = {}
    for run in runs:
        if run.metrics.get("status") == "missing":  # a job that has not finished (or never did) ran nowhere yet
            continue
        machines.setdefault(run.machine or "not recorded", []).append(run.dir.name)
    if not machines:
        return f"Machine: not recorded; scene: {runs[0].scene}."
    if len(machines) == 1:
        return f"Machine: {next(iter(machines))}; scene: {runs[0].scene}."
    listing = "; ".join(f"{m} ({', '.join(names)})" for m, names in machines.items())
    return f"**Runs from different machines: compare their times with care.** {listing}; scene: {runs[0].scene}."


def command_of(runs: list[Run]) -> str:
    """The command line that made a sweep's runs: the overrides they share, and each swept key's values."""
    shared = [o for o in runs[0].overrides if all(o in r.overrides for r in runs)]
    swept: dict[str, list[str]] = {}
    for run in runs:
        for o in run.overrides:
            if o not in shared and "=" in o:
                key, value = o.split("=", 1)
                if value not in swept.setdefault(key, []):
                    swept[key].append(value)
    multirun = len(runs) > 1 or bool(runs[0].swept)
    parts = ["python train.py", *(["-m"] if multirun else []), *shared,
             *[f"{k}={','.join(v)}" for k, v in swept.items()]]
    return " ".join(parts)


def commands_of(runs: list[Run]) -> list[str]:
    """The command line of each sweep (the runs' common parent dir) or single run among ``runs``."""
    sweeps: dict[Path, list[Run]] = {}
    for run in runs:
        sweeps.setdefault(run.dir.parent if run.swept else run.dir, []).append(run)
    return list(dict.fromkeys(command_of(group) for group in sweeps.values()))


def write_report(paths: list[Path], out: Path) -> Path:
    """The whole report of the runs under ``paths`` into ``out``. Returns the index's path."""
    from nerf_lab.tools.report import plots
    from nerf_lab.files import write_text_atomically

    runs = collect_runs(paths)
    out.mkdir(parents=True, exist_ok=True)
    sections = ["# nerf_lab report", "", f"{len(runs)} runs from: " + ", ".join(f"`{p}`" for p in paths), ""]
    for title, (experiment, group) in by_experiment(runs).items():
        table = build_table(experiment, group)
        text, machine = markdown(table), machines_line(group)
        if table_note(table):
            text += f"\n{table_note(table)}\n"
        lines = conclusions(table)
        stem = file_stem(title)
        write_text_atomically(out / f"{stem}.md", f"## {title}\n\n{text}\n{machine}\n\n" + "\n".join(lines) + "\n")
        write_text_atomically(out / f"{stem}.csv", csv_text(table))
        sections += [f"## {title}", "", "```bash", *commands_of(group), "```", "", text, machine, ""]
        if lines:
            sections += ["Verdicts (Welch's 95% interval of the difference of seed means):", "", *lines, ""]
        sections += [f"([{stem}.csv]({stem}.csv))", ""]
    tables = {title: group for title, (_, group) in by_experiment(runs).items()}
    pictures = [("Accuracy against its cost in time", plots.psnr_against(
                    tables, "cost.train_wall_s", "training wall-clock time (minutes)", out / "psnr_vs_time.png",
                    scale=1 / 60, frontier=True)),
                ("Learning curves", plots.learning_curves(tables, out / "learning_curves.png")),
                ("Accuracy against render time", plots.psnr_against(
                    tables, "cost.render_s_per_image", "render time per test image (s)", out / "psnr_vs_render.png")),
                ("One test view per setting: ground truth, render, depth", plots.render_grid(tables, out / "renders.png"))]
    for title, path in pictures:
        if path is not None:
            sections += [f"## {title}", "", f"![{title}]({path.name})", ""]
    index = out / "index.md"
    write_text_atomically(index, "\n".join(sections))
    return index


def main(argv: list[str] | None = None) -> int:
    from nerf_lab.tools.user_errors import exit_on_user_error

    parser = argparse.ArgumentParser(prog="python -m nerf_lab.tools.report", description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run dirs or sweep dirs (multiruns/<...>)")
    parser.add_argument("--out", type=Path, default=Path("report"), help="the report's dir (default: report/)")
    parser.add_argument("--table", action="store_true", help="print the tables, write nothing")
    args = parser.parse_args(argv)
    with exit_on_user_error():
        if args.table:
            for title, (experiment, group) in by_experiment(collect_runs(args.runs)).items():
                table = build_table(experiment, group)
                note = f"\n{table_note(table)}\n" if table_note(table) else ""
                print(f"## {title}\n\n{markdown(table)}{note}\n{machines_line(group)}\n")
                print("\n".join(conclusions(table)))
            return 0
        index = write_report(args.runs, args.out)
    print(f"wrote {index}")
    return 0
