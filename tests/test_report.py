"""The report: tables from run dirs (a failed job, several seeds), checked against the metrics.json files."""

from __future__ import annotations

import csv
import json
import statistics
from pathlib import Path

import pytest

from conftest import TINY
from test_train import ROOT, run_cli

QUICK = [*TINY, "system.model.lpips_nets=[]", "system.turntable_frames=1", "trainer.max_steps=3", "data.test_views=1"]


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory, scene_cache) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("sweeps")
    zoo = run_cli(["train.py", "-m", "experiment=loss_zoo", *QUICK, "loss=mse,huber", "seed=0,1",
                   f"hydra.sweep.dir={root / 'zoo'}"], ROOT, scene_cache)
    assert zoo.returncode == 0, zoo.stderr[-3000:]
    bad = run_cli(["train.py", "-m", *QUICK, "model.lr=0.001,-1.0", f"hydra.sweep.dir={root / 'bad'}"], ROOT, scene_cache)
    assert bad.returncode == 0, bad.stderr[-3000:]
    return {"zoo": root / "zoo", "bad": root / "bad"}


def metrics_of(sweep: Path) -> dict[str, dict]:
    return {d.name: json.loads((d / "metrics.json").read_text()) for d in sweep.iterdir() if (d / "metrics.json").is_file()}


def test_the_table_holds_the_runs_means_and_spreads(sweeps):
    from nerf_lab.tools.report import build_table, collect_runs
    from nerf_lab.tools.report.tables import markdown

    runs = collect_runs([sweeps["zoo"]])
    assert {(r.setting, r.seed) for r in runs} == {("mse", 0), ("mse", 1), ("huber", 0), ("huber", 1)}
    table = build_table("loss_zoo", runs)
    assert table.settings == ["mse", "huber"] and table.seeds == {"mse": 2, "huber": 2}
    metrics = metrics_of(sweeps["zoo"])
    for loss in ("mse", "huber"):
        psnr = [metrics[f"{loss}_s{s}"]["quality"]["test"]["psnr"] for s in (0, 1)]
        cell = table.cell("quality.test.psnr", loss)
        assert cell.mean == pytest.approx(statistics.fmean(psnr)) and cell.std == pytest.approx(statistics.stdev(psnr))
        steps = table.cell("cost.steps", loss)
        assert steps.values == [3.0, 3.0]
    text = markdown(table)
    mean, std = table.cell("quality.test.psnr", "mse").mean, table.cell("quality.test.psnr", "mse").std
    assert f"{mean:.2f} ± {std:.2f}" in text
    assert "| *PSNR (dB), seed report* | 34.05 | 33.96 |" in text  # the published row beside ours


def test_a_failed_job_is_a_column_with_its_error(sweeps):
    from nerf_lab.tools.report import build_table, collect_runs
    from nerf_lab.tools.report.tables import markdown

    runs = collect_runs([sweeps["bad"]])
    table = build_table("runs", runs)
    assert table.settings == ["0.001", "-1.0"]
    assert "-1.0" in table.failed and "model.lr=-1.0: expected a finite number > 0" in table.failed["-1.0"]
    assert "**failed: " in markdown(table) and table.cell("quality.test.psnr", "-1.0").values == []


def test_the_report_writes_tables_plots_and_an_index(sweeps, tmp_path):
    done = run_cli(["-m", "nerf_lab.tools.report", str(sweeps["zoo"]), str(sweeps["bad"]), "--out", str(tmp_path / "report")],
                   ROOT, Path("."))
    assert done.returncode == 0, done.stderr[-3000:]
    out = tmp_path / "report"
    index = (out / "index.md").read_text()
    for name in ("loss_zoo.md", "loss_zoo.csv", "runs.md", "runs.csv", "psnr_vs_time.png", "psnr_vs_render.png",
                 "renders.png"):
        assert (out / name).is_file(), name
    assert "python train.py -m experiment=loss_zoo" in index and "loss=mse,huber" in index and "seed=0,1" in index
    assert "![Accuracy against its cost in time](psnr_vs_time.png)" in index
    assert "- MSE gives the best PSNR: " in index
    rows = list(csv.reader((out / "loss_zoo.csv").open()))
    assert rows[0][:3] == ["metric", "mse mean", "mse std"]
    psnr_row = next(r for r in rows if r[0] == "PSNR (dB)")
    metrics = metrics_of(sweeps["zoo"])
    assert float(psnr_row[1]) == pytest.approx(statistics.fmean(metrics[f"mse_s{s}"]["quality"]["test"]["psnr"] for s in (0, 1)))
    import imageio.v3 as iio

    assert iio.imread(out / "renders.png").shape[-1] in (3, 4)


def test_pareto_front_keeps_the_runs_nothing_beats():
    from nerf_lab.tools.report.plots import pareto_front

    points = [(1.0, 20.0), (2.0, 19.0), (3.0, 25.0), (4.0, 24.0), (5.0, 26.0)]
    assert pareto_front(points) == [(1.0, 20.0), (3.0, 25.0), (5.0, 26.0)]


def test_a_report_of_nothing_is_a_one_line_error(tmp_path):
    done = run_cli(["-m", "nerf_lab.tools.report", str(tmp_path)], ROOT, Path("."))
    assert done.returncode == 2 and "error:" in done.stderr and "Traceback" not in done.stderr


def test_one_experiment_on_two_scenes_makes_two_tables_and_the_machine_is_named(sweeps, tmp_path):
    import shutil

    from nerf_lab.tools.report import by_experiment, collect_runs, machines_line

    elsewhere = tmp_path / "zoo_mic"
    shutil.copytree(sweeps["zoo"], elsewhere)
    for run in elsewhere.iterdir():
        if (run / "metrics.json").is_file():
            metrics = json.loads((run / "metrics.json").read_text())
            metrics["config"]["data"].update(root="/data/mic", resolution=100)
            metrics["cost"]["machine"]["cpu"] = "Another CPU"
            (run / "metrics.json").write_text(json.dumps(metrics))
    groups = by_experiment(collect_runs([sweeps["zoo"], elsewhere]))
    assert set(groups) == {"loss_zoo (default)", "loss_zoo (mic at 100 px)"}
    assert all(experiment == "loss_zoo" and len(runs) == 4 for experiment, runs in groups.values())
    here = groups["loss_zoo (default)"][1]
    assert machines_line(here).startswith("Machine: ") and "threads" in machines_line(here)
    mixed = machines_line([*here, *groups["loss_zoo (mic at 100 px)"][1]])
    assert "Runs from different machines" in mixed and "Another CPU" in mixed
    from dataclasses import replace

    running = replace(here[0], metrics={"status": "missing"}, machine=None)  # a job still training
    assert machines_line([*here, running]) == machines_line(here)
    done = run_cli(["-m", "nerf_lab.tools.report", str(sweeps["zoo"]), str(elsewhere), "--out", str(tmp_path / "report")],
                   ROOT, Path("."))
    assert done.returncode == 0, done.stderr[-3000:]
    assert (tmp_path / "report" / "loss_zoo_mic_at_100_px.csv").is_file()
    assert "## loss_zoo (mic at 100 px)" in (tmp_path / "report" / "index.md").read_text()


def test_a_seed_conclusion_holds_fails_or_is_not_distinguishable_by_its_interval():
    from nerf_lab.tools.report.tables import Cell, Table, beats

    def table(b: list[float], c: list[float]) -> Table:
        cells = {"B": Cell(b), "C": Cell(c), "A": Cell([b[0] + 5.0])}
        return Table("settings_abc", ["A", "B", "C"], {}, [("PSNR (dB)", "quality.test.psnr", ".2f", True, cells)],
                     {"A": 1, "B": len(b), "C": len(c)})

    held = beats("B", "C")(table([30.0, 30.2, 30.1], [25.0, 25.3, 25.1]))
    assert held.startswith("held (30.1 against C's 25.1; difference +4.97, 95% interval [+4.")
    assert "(Welch, 3 seeds each)" in held
    assert beats("B", "C")(table([25.0, 25.2, 25.1], [30.0, 30.3, 30.1])).startswith("did not hold")
    # a mean 0.3 dB ahead whose seeds spread over 1 dB: the interval holds 0
    assert beats("B", "C")(table([30.0, 31.0, 30.5], [30.2, 30.9, 29.5])).startswith("not distinguishable at 3 seeds")
    one = beats("B", "C")(table([30.0], [25.0]))
    assert one.startswith("not distinguishable at 1 seed (") and "no interval with one seed" in one
    assert beats("B", None)(table([30.0], [25.0])).startswith("not distinguishable at 1 seed (30 against A's 35")
    assert beats("B", "D")(table([30.0], [25.0])) == "not run here"
    # lower is better (LPIPS): B's smaller values beat C's
    cells = {"B": Cell([0.10, 0.11, 0.12]), "C": Cell([0.30, 0.31, 0.29])}
    lpips = Table("contrast", ["B", "C"], {}, [("LPIPS alex", "quality.test.lpips_alex", ".3f", False, cells)],
                  {"B": 3, "C": 3})
    assert beats("B", "C", "quality.test.lpips_alex", higher=False)(lpips).startswith("held (0.11 against C's 0.3; difference -0.19")


def test_welch_interval_matches_the_textbook_and_scipy():
    from scipy import stats

    from nerf_lab.tools.report.stats import welch_interval

    d = welch_interval([1.0, 2.0, 3.0], [4.0, 5.0, 6.0])
    # se = sqrt(1/3 + 1/3), Welch-Satterthwaite dof = 4, t(4, 0.975) = 2.776445
    half = 2.776445 * (2 / 3) ** 0.5
    assert d.diff == -3.0 and d.low == pytest.approx(-3 - half, abs=1e-5) and d.high == pytest.approx(-3 + half, abs=1e-5)
    assert d.verdict() == "did not hold"
    a, b = [28.1, 28.4, 27.9, 28.3], [27.6, 28.2, 27.1]
    ci = stats.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
    got = welch_interval(a, b)
    assert (got.low, got.high) == pytest.approx((ci.low, ci.high), rel=1e-9)
    assert welch_interval([1.0], [0.0]).low is None and welch_interval([1.0], [0.0]).verdict() == "not distinguishable at 1 seed"
    assert welch_interval([2.0, 2.0], [1.0, 1.0]).verdict() == "held"  # no spread at all: the difference is exact
    with pytest.raises(ValueError):
        welch_interval([], [1.0])


def test_the_95_percent_interval_covers_the_true_difference_95_percent_of_the_time():
    import numpy as np

    from nerf_lab.tools.report.stats import welch_interval

    rng = np.random.default_rng(0)
    trials, covered, decided_wrong = 4000, 0, 0
    for _ in range(trials):
        a, b = rng.normal(1.0, 0.5, 3), rng.normal(0.0, 1.5, 3)  # true difference 1, unequal spreads
        d = welch_interval(a.tolist(), b.tolist())
        covered += d.low <= 1.0 <= d.high
        decided_wrong += d.verdict() == "did not hold"
    assert 0.93 <= covered / trials <= 0.975
    assert decided_wrong / trials < 0.01  # "did not hold" for a true +1 is the rare far tail


def test_the_table_gives_each_setting_its_interval_to_the_best_and_a_best_line():
    from nerf_lab.tools.report.tables import Cell, Table, best_lines, csv_text, markdown

    cells = {"mse": Cell([28.0, 28.1, 27.9]), "huber": Cell([28.6, 28.5, 28.7]), "ssim": Cell([27.0])}
    table = Table("loss_zoo", ["mse", "huber", "ssim"], {}, [("PSNR (dB)", "quality.test.psnr", ".2f", True, cells)],
                  {"mse": 3, "huber": 3, "ssim": 1})
    text = markdown(table)
    row = next(line for line in text.splitlines() if line.startswith("| PSNR − best (95% interval)"))
    assert row.split(" | ")[1:] == ["-0.60 [-0.83, -0.37]", "best", "-1.60 (no interval: one seed) |"]
    assert best_lines(table) == ["- PSNR (dB): **huber** best, ahead of mse (28.6 against 28; difference +0.6, "
                                 "95% interval [+0.373, +0.827] (Welch, 3 seeds each))"]
    assert "PSNR − best 95% interval low, high" in csv_text(table)
    close = Table("loss_zoo", ["mse", "huber"], {}, [("PSNR (dB)", "quality.test.psnr", ".2f", True,
                  {"mse": Cell([28.0, 28.9, 27.5]), "huber": Cell([28.2, 27.6, 28.8])})], {"mse": 3, "huber": 3})
    assert "best by mean, not distinguishable from" in best_lines(close)[0]


def test_settings_are_named_by_what_tells_them_apart():
    from nerf_lab.tools.report.collect import short_names

    frontier = ["frontier_setting=mlp,grid.budget=00\\:00\\:10\\:00", "frontier_setting=hashgrid,grid.budget=00\\:00\\:10\\:00",
                "frontier_setting=hashgrid,grid.budget=00\\:00\\:10\\:00,model.field.max_resolution=64"]
    assert list(short_names(frontier).values()) == ["mlp", "hashgrid", "hashgrid,max_resolution=64"]
    two_keys = ["frontier_setting=mlp,grid.budget=00\\:00\\:02\\:00", "frontier_setting=mlp,grid.budget=00\\:00\\:05\\:00"]
    assert list(short_names(two_keys).values()) == ["00:00:02:00", "00:00:05:00"]
    both_vary = ["frontier_setting=mlp,grid.budget=2", "frontier_setting=hashgrid,grid.budget=5"]
    assert list(short_names(both_vary).values()) == ["frontier_setting=mlp,budget=2", "frontier_setting=hashgrid,budget=5"]
    same_last_name = ["model.lr=1,optimizer.lr=2", "model.lr=2,optimizer.lr=2", "model.lr=3,optimizer.lr=1"]
    assert short_names(same_last_name) == {s: s for s in same_last_name}  # lr=… twice would say nothing
    assert short_names(["mse", "huber"]) == {"mse": "mse", "huber": "huber"}
    assert short_names(["model.lr=0.1"]) == {"model.lr=0.1": "model.lr=0.1"}  # a lone run keeps its whole name


def test_each_sweep_of_a_table_keeps_its_own_command(tmp_path):
    from nerf_lab.tools.report import Run, commands_of

    def run(sweep: str, seed: int, loss: str) -> Run:
        return Run(tmp_path / sweep / f"{loss}_s{seed}", "loss_zoo", loss, seed, 0, {"status": "ok"},
                   [f"seed={seed}", f"loss={loss}", "experiment=loss_zoo"], ["loss"])

    commands = commands_of([run("a", 0, "mse"), run("a", 0, "huber"), run("b", 1, "mse")])
    assert commands == ["python train.py -m seed=0 experiment=loss_zoo loss=mse,huber",
                        "python train.py -m seed=1 loss=mse experiment=loss_zoo"]


def test_a_setting_run_apart_with_its_own_override_is_its_own_column(tmp_path):
    from nerf_lab.tools.report import Run, by_experiment

    def run(sweep: str, seed: int, overrides: list[str]) -> Run:
        setting = overrides[0].split("=", 1)[1]  # what the sweep's one swept key says
        return Run(tmp_path / sweep / f"{setting}_s{seed}", "frontier", setting, seed, 0, {"status": "ok"},
                   [f"seed={seed}", *overrides, "experiment=frontier", "data.scene=glossy"], ["frontier_setting"])

    base = run("a", 0, ["frontier_setting=hashgrid"])
    small = run("b", 0, ["frontier_setting=hashgrid", "model.field.max_resolution=64"])
    small_again = run("c", 1, ["frontier_setting=hashgrid", "model.field.max_resolution=64"])
    mlp = run("a", 0, ["frontier_setting=mlp"])
    (_, group), = by_experiment([base, small, small_again, mlp]).values()
    assert sorted({(r.setting, r.seed) for r in group}) == [
        ("hashgrid", 0), ("hashgrid,max_resolution=64", 0), ("hashgrid,max_resolution=64", 1), ("mlp", 0)]


def test_one_setting_from_sweeps_with_other_seed_counts_and_root_spellings_is_one_column(tmp_path):
    """loss=mse from a sweep run with seeds=3 in one dir and data.root relative, and from one with seed=1,2
    launched elsewhere with the same dir absolute: one column of three seeds (seeds and seed say how the
    sweep ran, the root names one dir); another loss stays its own column."""
    from omegaconf import OmegaConf

    from nerf_lab.tools.report import Run, by_experiment

    data = tmp_path / "data" / "mic"
    data.mkdir(parents=True)

    def run(sweep: str, seed: int, cwd: Path, root: str, extra: list[str], loss: str = "mse") -> Run:
        run_dir = tmp_path / sweep / f"{loss}_s{seed}"
        (run_dir / ".hydra").mkdir(parents=True)
        OmegaConf.save(OmegaConf.create({"hydra": {"runtime": {"cwd": str(cwd)}}}), run_dir / ".hydra" / "hydra.yaml")
        return Run(run_dir, "loss_zoo", loss, seed, 0, {"status": "ok"},
                   ["experiment=loss_zoo", "data=blender", f"data.root={root}", f"loss={loss}", *extra], ["loss"])

    here, elsewhere = tmp_path / "main", tmp_path / "copy"
    runs = [run("first", 0, here, "../data/mic", ["seeds=3"]),
            run("second", 1, elsewhere, str(data), ["seed=1"]), run("second", 2, elsewhere, str(data), ["seed=2"]),
            run("first", 0, here, "../data/mic", ["seeds=3"], loss="huber")]
    (_, group), = by_experiment(runs).values()
    assert sorted({r.setting for r in group}) == ["huber", "mse"]
    assert sorted(r.seed for r in group if r.setting == "mse") == [0, 1, 2]


def test_a_collapsed_run_is_marked_with_its_restarts(tmp_path):
    from nerf_lab.tools.report import Run, build_table
    from nerf_lab.tools.report.tables import csv_text, markdown

    def run(loss: str, seed: int, collapsed: bool, restarts: int) -> Run:
        metrics = {"status": "ok", "quality": {"test": {"psnr": 13.48 if collapsed else 26.8}},
                   "collapse_guard": {"final_collapsed": collapsed, "restarts": restarts}}
        return Run(tmp_path / f"{loss}_s{seed}", "loss_zoo", loss, seed, 0, metrics, [], ["loss"])

    table = build_table("loss_zoo", [run("mse", 0, False, 0), run("mse", 1, False, 1), run("huber", 0, True, 2),
                                     run("huber", 1, False, 0)])
    assert table.collapsed == {"mse": (0, 1), "huber": (1, 2)}
    assert table.settings == ["huber", "mse"]
    assert "| collapsed to the empty scene | **1 of 2** (2 restarts) | 0 of 2 (1 restart) |" in markdown(table)
    assert "collapsed seeds and restarts,1,2,0,1" in csv_text(table)
    calm = build_table("loss_zoo", [run("mse", 0, False, 0)])
    assert "collapsed" not in markdown(calm)  # no row where no run collapsed or restarted


def test_an_archived_sweep_reports_the_same_tables_without_its_checkpoints(sweeps, tmp_path):
    from nerf_lab.tools.report import build_table, by_experiment, collect_runs, markdown
    from nerf_lab.tools.report.archive import archive

    kept = tmp_path / "kept"
    written = archive([sweeps["zoo"]], kept)
    assert len(written) == 4 and all(p.parent == kept / sweeps["zoo"].name for p in written)
    assert not list(kept.rglob("*.ckpt")) and (kept / sweeps["zoo"].name / "multirun.yaml").is_file()
    assert all((p / "metrics.json").is_file() and (p / ".hydra" / "overrides.yaml").is_file() for p in written)

    def tables(path):
        return {title: markdown(build_table(experiment, group))
                for title, (experiment, group) in by_experiment(collect_runs([path])).items()}

    assert tables(kept / sweeps["zoo"].name) == tables(sweeps["zoo"])


def test_the_archives_documented_destination_is_kept_by_git():
    """The records the docs name (docs/experiments.md, docs/captures.md) live under docs/runs/<experiment>/: a
    record git ignores is lost with the machine (an unanchored `runs/` pattern once ignored every archived
    sweep)."""
    import shutil
    import subprocess

    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout: nothing to ask git about")
    from nerf_lab.tools.report.archive import KEPT

    record = "docs/runs/loss_zoo/sweep/mse_s0/"
    paths = [record + pattern.replace("*", "x") for pattern in KEPT] + ["docs/runs/loss_zoo/sweep/multirun.yaml"]
    ignored = subprocess.run(["git", "check-ignore", "--no-index", *paths], cwd=ROOT, capture_output=True, text=True)
    assert ignored.stdout.split() == [], f"git ignores part of an archived record: {ignored.stdout}"
    scratch = subprocess.run(["git", "check-ignore", "--no-index", "runs/x/metrics.json", "multiruns/x/metrics.json"],
                             cwd=ROOT, capture_output=True, text=True)
    assert scratch.stdout.split() == ["runs/x/metrics.json", "multiruns/x/metrics.json"]  # train.py's own dirs stay out


def test_a_table_whose_settings_differ_in_several_things_says_so_under_it(sweeps, tmp_path):
    from nerf_lab.tools.report import write_report

    write_report([sweeps["zoo"]], tmp_path / "report")
    text = (tmp_path / "report" / "loss_zoo.md").read_text()
    assert "SSIM trains on patches" in text and "Every loss has the same start-up" in text
    index = (tmp_path / "report" / "index.md").read_text()
    assert "Verdicts (Welch's 95% interval of the difference of seed means):" in index
    assert "PSNR − best (95% interval)" in text


def test_one_setting_from_budget_sweeps_of_other_budgets_is_one_curve(tmp_path):
    """A budget sweep over 1 and 2 minutes and another over 5 and 10 (grid.budgets differs, the list a sweep
    covers): each setting is named by its own budget alone, so the two sweeps' runs of one setting make one
    curve of four points."""
    from nerf_lab.tools.report import Run, by_experiment

    def run(sweep: str, setting: str, budget: str, budgets: str) -> Run:
        return Run(tmp_path / sweep / f"{setting}_{budget}", "budget", f"budget_setting={setting},grid.budget={budget}",
                   0, 0, {"status": "ok"}, ["seed=0", "experiment=budget", f"grid.budgets='{budgets}'",
                                            f"budget_setting={setting}", f"grid.budget={budget}"],
                   ["budget_setting", "grid.budget"])

    runs = [run(sweep, setting, budget, budgets) for sweep, budgets in (("a", "1,2"), ("b", "5,10"))
            for setting in ("fast", "hashgrid") for budget in budgets.split(",")]
    (_, group), = by_experiment(runs).values()
    assert sorted({r.setting for r in group}) == [f"budget_setting={s},budget={b}" for s in ("fast", "hashgrid")
                                                  for b in ("1", "10", "2", "5")]
