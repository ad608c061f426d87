"""The cost figures of metrics.json ("what accuracy costs") against independent counts, the depth errors
against a hand-computed case, and every cell of the report's tables against the metrics.json files.

* One tiny run, its system's ``training_step`` and ``test_step``, its model's ``render_views`` and the fields' trunks
  wrapped: the rays of the batches seen, the time inside the steps by a clock of the test's own, the field
  evaluations, the render times; the process's ``/proc/self/status`` for the memory peak.
* :class:`~nerf_lab.training.callbacks.CostMeter` on its own with a clock the test moves.
* :func:`nerf_lab.engine.metrics.depth_errors` on a 2×3 image worked out by hand.
* Made-up sweep dirs (2 seeds a setting, a value None, NaN or absent in some seeds) through
  :func:`nerf_lab.tools.report.build_table`: each markdown cell and CSV column against means and standard
  deviations computed here.
"""

from __future__ import annotations

import csv
import io
import json
import math
import statistics
import sys
import time
from pathlib import Path

import pytest
import torch
import yaml
from conftest import TINY, compose_train, made_up_ok_record

# ---------------------------------------------------------------------------------------------- one tiny run

N_COARSE, N_FINE, BATCH = 8, 16, 256  # n_fine != n_coarse: the field evaluations tell the two passes apart
# the scene at its own resolution: a resampled one has no exact depth (nerf_lab.data.blender)
RUN = [*TINY, f"model.n_fine={N_FINE}", "system.model.lpips_nets=[]", "system.turntable_frames=0"]


def proc_status_mb(key: str) -> float:
    """``VmRSS`` / ``VmHWM`` of this process, MB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1]) / 1024
    raise KeyError(key)


class Probe:
    """What the test counts for itself while the run trains and tests."""

    def __init__(self) -> None:
        self.phase: str | None = None  # "train" inside a training step, "test" inside a test step
        self.steps, self.rays, self.step_seconds = 0, 0, 0.0
        self.evaluations = {"train": 0, "test": 0}  # positions that went through a field's trunk
        self.test_rays = 0
        self.render_seconds: list[float] = []  # render_views inside test steps, timed here
        self.rss_mb: list[float] = []  # VmRSS after each training step
        self.rss_at_summary: float | None = None

    def count_field(self, field) -> None:
        """Count the positions each call of ``field``'s trunk evaluates (forward and density alike)."""
        if field is None or getattr(field, "_probe_counted", False):
            return
        trunk = field._trunk

        def counted(positions):
            if self.phase is not None:
                self.evaluations[self.phase] += int(positions.shape[0])
            return trunk(positions)

        field._trunk = counted
        field._probe_counted = True


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory, scene_cache):
    from nerf_lab.training.callbacks import CostMeter
    from nerf_lab.training.run import train
    from nerf_lab.engine.model import NeRFModel
    from nerf_lab.training.system import NeRFSystem

    probe = Probe()
    training_step, test_step = NeRFSystem.training_step, NeRFSystem.test_step
    render_views, summary = NeRFModel.render_views, CostMeter.summary

    def timed_training_step(self, batch, batch_idx):
        probe.count_field(self.model.coarse_field)
        probe.count_field(self.model.fine_field)
        probe.phase = "train"
        start = time.perf_counter()
        try:
            return training_step(self, batch, batch_idx)
        finally:
            probe.step_seconds += time.perf_counter() - start
            probe.phase = None
            probe.steps += 1
            probe.rays += int(batch["origins"].shape[0])
            probe.rss_mb.append(proc_status_mb("VmRSS"))

    def counted_test_step(self, batch, batch_idx):
        probe.phase = "test"
        try:
            return test_step(self, batch, batch_idx)
        finally:
            probe.phase = None

    def timed_render_views(self, origins, directions):
        if probe.phase != "test":
            return render_views(self, origins, directions)
        start = time.perf_counter()
        out = render_views(self, origins, directions)
        probe.render_seconds.append(time.perf_counter() - start)
        probe.test_rays += origins.shape[:-1].numel()
        return out

    def summary_after_rss(self, pl_module=None):
        probe.rss_at_summary = proc_status_mb("VmRSS")  # the process as the summary is taken
        return summary(self, pl_module)

    out = tmp_path_factory.mktemp("cost_run") / "run"
    cfg = compose_train([*RUN, f"paths.cache_dir={scene_cache}"], out)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(NeRFSystem, "training_step", timed_training_step)
        mp.setattr(NeRFSystem, "test_step", counted_test_step)
        mp.setattr(NeRFModel, "render_views", timed_render_views)
        mp.setattr(CostMeter, "summary", summary_after_rss)
        start = time.perf_counter()
        _, objects = train(cfg)
        wall = time.perf_counter() - start
    hwm = proc_status_mb("VmHWM")
    return {"metrics": json.loads((out / "metrics.json").read_text()), "probe": probe, "wall_s": wall,
            "hwm_mb": hwm, **objects}


def test_rays_per_second_is_the_rays_of_the_batches_over_the_time_inside_the_steps(tiny_run):
    cost, probe, trainer = tiny_run["metrics"]["cost"], tiny_run["probe"], tiny_run["trainer"]
    # the rays: every batch the steps saw, steps x batch size
    assert cost["steps"] == probe.steps == trainer.global_step == 5
    assert cost["rays_trained"] == probe.rays == 5 * BATCH
    # rays_per_s is rays_trained over train_step_s (both as written; train_step_s is rounded to 1 ms)
    assert cost["rays_per_s"] == pytest.approx(cost["rays_trained"] / cost["train_step_s"], rel=0.01)
    # the meter's step time holds the test's own timing of training_step, and little besides (its hooks
    # around the step: the autocast context, the other callbacks' batch-start hooks)
    assert probe.step_seconds - 0.0005 <= cost["train_step_s"] <= 1.5 * probe.step_seconds + 0.02
    independent = probe.rays / probe.step_seconds
    assert independent / 1.6 <= cost["rays_per_s"] <= independent * 1.01
    # the wall time holds the steps and lies within the test's timing of the whole train() call
    assert cost["train_step_s"] <= cost["train_wall_s"] <= tiny_run["wall_s"]


def test_render_seconds_per_image_is_a_timed_render_of_a_test_view(tiny_run):
    cost, probe = tiny_run["metrics"]["cost"], tiny_run["probe"]
    system, trainer, datamodule = tiny_run["system"], tiny_run["trainer"], tiny_run["datamodule"]
    assert len(probe.render_seconds) == tiny_run["metrics"]["quality"]["test_views"] == 2
    # the median (the upper one for an even count) of the system's render times ...
    render = sorted(system.render_seconds)
    assert cost["render_s_per_image"] == round(render[len(render) // 2], 4)
    # ... which time the same calls the test timed from outside them
    ours = sorted(probe.render_seconds)[len(probe.render_seconds) // 2]
    assert ours / 1.25 - 0.002 <= cost["render_s_per_image"] <= ours * 1.25 + 0.002
    # and a render of a test view timed afresh (noisy machine: within a factor 4)
    view = datamodule.test_dataloader().dataset[0]
    origins, directions = view["origins"].to(system.device), view["directions"].to(system.device)
    times = []
    for _ in range(3):
        with torch.inference_mode(), trainer.precision_plugin.forward_context():
            start = time.perf_counter()
            system.model.render_views(origins, directions)
            times.append(time.perf_counter() - start)
    assert min(times) / 4 <= cost["render_s_per_image"] <= max(times) * 4, (cost["render_s_per_image"], times)


def test_parameters_are_the_fields_parameters(tiny_run):
    system = tiny_run["system"]
    assert system.model.coarse_field is not system.model.fine_field
    fields = sum(p.numel() for f in (system.model.coarse_field, system.model.fine_field) for p in f.parameters())
    assert tiny_run["metrics"]["cost"]["parameters"] == fields > 0


def test_peak_rss_lies_between_the_run_s_own_rss_and_the_process_high_water_mark(tiny_run):
    peak, probe = tiny_run["metrics"]["cost"]["peak_rss_mb"], tiny_run["probe"]
    rounding = 0.05 + 1e-9  # peak_rss_mb is rounded to 0.1 MB
    assert peak + rounding >= probe.rss_at_summary  # at least what the process held as the peak was read
    assert peak + rounding >= max(probe.rss_mb)  # ... and during every training step
    assert peak <= tiny_run["hwm_mb"] + rounding  # at most the process's own peak (VmHWM) since
    assert tiny_run["metrics"]["cost"]["peak_rss_since"] == ("run start" if sys.platform == "linux" else "process start")


def test_samples_per_ray_are_the_field_evaluations_per_ray(tiny_run):
    samples, probe, system = tiny_run["metrics"]["cost"]["samples_per_ray"], tiny_run["probe"], tiny_run["system"]
    assert system.model.occupancy is None and type(system.model.coarse_field).__name__ == "NeRFField"
    # no occupancy grid: the coarse pass evaluates its n_coarse samples, the fine pass all n_coarse + n_fine
    # samples it composites (NeRF §5.2: 64 + (64 + 128) field evaluations a ray); docs/engine.md: "field evaluations
    # per ray, both passes"
    per_ray = N_COARSE + (N_COARSE + N_FINE)
    assert probe.evaluations["train"] == per_ray * probe.rays
    assert probe.evaluations["test"] == per_ray * probe.test_rays
    assert samples == {"train": per_ray, "render": per_ray}


def test_the_test_depth_errors_are_those_of_the_rendered_test_view(tiny_run):
    metrics, system, trainer = tiny_run["metrics"], tiny_run["system"], tiny_run["trainer"]
    views = tiny_run["datamodule"].test_dataloader().dataset
    for k, record in enumerate(metrics["quality"]["per_view"]):
        view = views[k]
        assert record["view"] == view["index"]
        with torch.inference_mode(), trainer.precision_plugin.forward_context():
            out = system.model.render_views(view["origins"].to(system.device), view["directions"].to(system.device))
        pred, true = out["depth"].double().cpu().numpy(), view["depth"].double().numpy()
        keep = (out["opacity"].cpu().numpy() > 0.5) & (view["alpha"].numpy() > 0.5) & (true > 0)
        assert record["depth_pixels"] == int(keep.sum())
        if keep.any():
            err = pred[keep] - true[keep]
            assert record["depth_abs_rel"] == pytest.approx(float((abs(err) / true[keep]).mean()), rel=1e-4)
            assert record["depth_rmse"] == pytest.approx(float(math.sqrt((err ** 2).mean())), rel=1e-4)
        else:
            assert record["depth_abs_rel"] is None and record["depth_rmse"] is None
    for key in ("depth_abs_rel", "depth_rmse"):  # the test means: over the views that have a value
        values = [r[key] for r in metrics["quality"]["per_view"] if r[key] is not None]
        expected = statistics.fmean(values) if values else None
        assert metrics["quality"]["test"][key] == (pytest.approx(expected) if values else None)


# ---------------------------------------------------------------------------------- the cost meter, clocked

def test_the_cost_meter_counts_rays_and_step_time_by_a_clock_the_test_moves(monkeypatch):
    from types import SimpleNamespace

    import nerf_lab.training.callbacks as callbacks

    now = [100.0]
    monkeypatch.setattr(callbacks.time, "perf_counter", lambda: now[0])
    trainer = SimpleNamespace(world_size=1, global_rank=0, sanity_checking=False, state=SimpleNamespace(fn="fit"))
    module = SimpleNamespace(device=torch.device("cpu"), render_seconds=[0.3, 0.1, 0.2], skipped_steps=1,
                             parameter_count=lambda: 1234, samples_per_ray=lambda: {"train": 24.0, "render": 24.0})
    meter = callbacks.CostMeter()
    meter.on_fit_start(trainer, module)
    for k, (rays, step_s, gap_s) in enumerate([(100, 0.5, 1.0), (100, 0.25, 2.0), (50, 0.75, 0.5)]):
        now[0] += gap_s  # data loading, validation, other callbacks: outside the steps
        meter.on_train_batch_start(trainer, module, {"origins": torch.zeros(rays, 3)}, k)
        now[0] += step_s
        meter.on_train_batch_end(trainer, module, None, {"origins": torch.zeros(rays, 3)}, k)
    now[0] += 1.5
    meter.on_fit_end(trainer, module)
    cost = meter.summary(module)
    assert cost["steps"] == 3 and cost["rays_trained"] == 250
    assert cost["train_step_s"] == 1.5 and cost["train_wall_s"] == 6.5
    assert cost["rays_per_s"] == round(250 / 1.5, 1)
    assert cost["render_s_per_image"] == 0.2  # the median of the test renders
    assert cost["parameters"] == 1234 and cost["skipped_steps"] == 1 and cost["world_size"] == 1
    assert cost["samples_per_ray"] == {"train": 24.0, "render": 24.0}


# ---------------------------------------------------------------------------------------- depth errors

def test_depth_errors_of_a_hand_computed_case():
    from nerf_lab.engine.metrics import depth_errors

    true = torch.tensor([[2.0, 4.0, 0.0], [1.0, 5.0, 3.0]])
    pred = torch.tensor([[3.0, 3.0, 9.0], [1.0, float("nan"), 9.0]])
    opacity = torch.tensor([[0.9, 0.6, 0.9], [0.9, 0.5, 0.9]])
    alpha = torch.tensor([[1.0, 1.0, 1.0], [1.0, 1.0, 0.2]])
    # counted: (0,0) 2 -> 3, (0,1) 4 -> 3, (1,0) 1 -> 1. Left out: (0,2) no true depth (0), (1,1) opacity
    # 0.5 (not above; its NaN depth must not leak in), (1,2) true alpha 0.2
    got = depth_errors(pred, true, opacity, alpha)
    assert got["depth_pixels"] == 3
    assert got["depth_abs_rel"] == pytest.approx((1 / 2 + 1 / 4 + 0) / 3)  # 0.25
    assert got["depth_rmse"] == pytest.approx(math.sqrt((1 + 1 + 0) / 3))
    # exact prediction: no error; bf16 inputs are scored in double
    exact = depth_errors(true.bfloat16(), true, opacity, alpha)
    assert exact["depth_abs_rel"] == 0.0 and exact["depth_rmse"] == 0.0 and exact["depth_pixels"] == 3


def test_depth_errors_with_no_qualifying_pixel_are_none():
    from nerf_lab.engine.metrics import depth_errors

    true, pred = torch.full((4, 4), 3.0), torch.full((4, 4), 2.0)
    empty = torch.zeros(4, 4)
    assert depth_errors(pred, true, empty, torch.ones(4, 4)) == {"depth_abs_rel": None, "depth_rmse": None,
                                                                 "depth_pixels": 0}  # nothing rendered
    assert depth_errors(pred, true, torch.ones(4, 4), empty)["depth_pixels"] == 0  # background only
    assert depth_errors(pred, torch.zeros(4, 4), torch.ones(4, 4), torch.ones(4, 4))["depth_abs_rel"] is None


# ---------------------------------------------------------------------------------- the report's tables

SETTINGS = ["mse", "huber", "log_cosh"]
SEEDS = (0, 1)
#: the rows the loss_zoo table has, in order: (label, dotted key of metrics.json, format)
ROWS = [("PSNR (dB)", "quality.test.psnr", ".2f"), ("SSIM", "quality.test.ssim", ".3f"),
        ("LPIPS alex", "quality.test.lpips_alex", ".3f"), ("LPIPS vgg", "quality.test.lpips_vgg", ".3f"),
        ("train MSE", "quality.train_mse", ".5f"),
        ("train time (s)", "cost.train_wall_s", ".0f"), ("steps", "cost.steps", ".0f"),
        ("rays/s", "cost.rays_per_s", ".0f"), ("peak RAM (MB)", "cost.peak_rss_mb", ".0f"),
        ("render s/image", "cost.render_s_per_image", ".3f"), ("parameters", "cost.parameters", ".0f"),
        ("samples/ray, train", "cost.samples_per_ray.train", ".1f"),
        ("samples/ray, render", "cost.samples_per_ray.render", ".1f")]
#: (setting, seed) -> metric key -> what that run's metrics.json holds instead of a number: None, NaN, or
#: "absent" (the key is not there at all)
GAPS = {("huber", 1): {"quality.test.lpips_alex": None},
        ("log_cosh", 0): {"quality.test.lpips_vgg": math.nan, "cost.render_s_per_image": None},
        ("log_cosh", 1): {"cost.render_s_per_image": None},
        ("mse", 0): {"cost.parameters": "absent"}}  # a key the schema lets a record lack (written before it)


def made_up_value(key: str, setting: int, seed: int) -> float:
    """A value of every metric for every run, none on a rounding edge of its format."""
    base = {"quality.test.psnr": 26.137, "quality.test.ssim": 0.7123, "quality.test.lpips_alex": 0.2114,
            "quality.test.lpips_vgg": 0.3127, "quality.train_mse": 0.001234, "cost.train_wall_s": 612.3,
            "cost.steps": 2000, "cost.rays_per_s": 4321.7, "cost.peak_rss_mb": 1543.2,
            "cost.render_s_per_image": 1.2341, "cost.parameters": 137348, "cost.samples_per_ray.train": 24.0,
            "cost.samples_per_ray.render": 23.8}[key]
    if key in ("cost.steps", "cost.parameters"):  # the same in every seed of a setting
        return base + 1000 * setting
    spread = {"quality.test.psnr": 0.431, "cost.train_wall_s": 37.1, "cost.rays_per_s": 211.3,
              "cost.peak_rss_mb": 12.3, "cost.samples_per_ray.train": 0.73, "cost.samples_per_ray.render": 0.41}
    step = spread.get(key, abs(base) * 0.0731)
    return base + step * (1.7 * setting + seed * (1.0 + 0.37 * setting))


def write_sweep(root: Path) -> dict[tuple[str, int], dict]:
    """A loss_zoo sweep dir as train.py -m writes it, each job's metrics.json made up. Returns the values
    each run holds, (setting, seed) -> key -> float (None where the run has none)."""
    held: dict[tuple[str, int], dict] = {}
    hydra = {"hydra": {"runtime": {"choices": {"experiment": "loss_zoo"}},
                       "sweeper": {"params": {"loss": ",".join(SETTINGS), "seed": "0,1"}}}}
    for job, (i, setting, seed) in enumerate((i, s, k) for i, s in enumerate(SETTINGS) for k in SEEDS):
        metrics: dict = made_up_ok_record(seed)  # complete, then each row's value made up
        held[(setting, seed)] = {}
        for _, key, _ in ROWS:
            value = made_up_value(key, i, seed)
            gap = GAPS.get((setting, seed), {}).get(key, "none")
            if gap == "absent":
                held[(setting, seed)][key] = None
                *parents, last = key.split(".")
                node = metrics
                for part in parents:
                    node = node[part]
                del node[last]
                continue
            if gap != "none":
                value = gap
            held[(setting, seed)][key] = None if value is None or math.isnan(value) else value
            *parents, last = key.split(".")
            node = metrics
            for part in parents:
                node = node.setdefault(part, {})
            node[last] = value
        run = root / str(job)
        (run / ".hydra").mkdir(parents=True)
        (run / "metrics.json").write_text(json.dumps(metrics))  # NaN as JSON's NaN literal
        (run / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(["experiment=loss_zoo", f"loss={setting}",
                                                                       f"seed={seed}"]))
        (run / ".hydra" / "hydra.yaml").write_text(yaml.safe_dump(hydra))
        (run / ".hydra" / "config.yaml").write_text(yaml.safe_dump({"seed": seed, "data": {"scene": "default"}}))
    return held


def expected_cells(held: dict, key: str, setting: str) -> list[float]:
    return [held[(setting, s)][key] for s in SEEDS if held[(setting, s)][key] is not None]


def mean_std(values: list[float]) -> tuple[float | None, float | None]:
    """Computed here: the mean, and the sample standard deviation (n − 1) where there are two values."""
    if not values:
        return None, None
    mean = sum(values) / len(values)
    std = math.sqrt(sum((v - mean) ** 2 for v in values) / (len(values) - 1)) if len(values) > 1 else None
    return mean, std


def welch_ci(a: list[float], b: list[float]) -> tuple[float, float, float]:
    """mean(a) − mean(b) and scipy's Welch 95% interval of it."""
    from scipy import stats

    ci = stats.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
    return statistics.fmean(a) - statistics.fmean(b), float(ci.low), float(ci.high)


@pytest.fixture
def made_up_table(tmp_path):
    from nerf_lab.tools.report import build_table, by_experiment, collect_runs

    held = write_sweep(tmp_path / "zoo")
    (title, (experiment, runs)), = by_experiment(collect_runs([tmp_path / "zoo"])).items()
    assert title == experiment == "loss_zoo"
    return build_table(experiment, runs), held


def markdown_rows(text: str) -> dict[str, list[str]]:
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        rows[cells[0]] = cells[1:]
    return rows


def test_every_markdown_cell_is_the_mean_and_std_of_the_seeds_that_have_the_value(made_up_table):
    from nerf_lab.tools.report.tables import markdown

    table, held = made_up_table
    assert table.settings == SETTINGS and table.seeds == {s: 2 for s in SETTINGS} and not table.failed
    text = markdown(table)
    rows = markdown_rows(text)
    assert rows[""] == SETTINGS  # the header
    assert rows["seeds"] == ["2", "2", "2"]
    best = max(SETTINGS, key=lambda s: statistics.fmean(expected_cells(held, "quality.test.psnr", s)))
    order = ["", "seeds"]  # the separator line aside
    for label, key, spec in ROWS:
        order.append(label)
        cells = []
        for setting in SETTINGS:
            values = expected_cells(held, key, setting)
            mean, std = mean_std(values)
            text_cell = "–" if mean is None else format(mean, spec) if std is None else f"{mean:{spec}} ± {std:{spec}}"
            if 0 < len(values) < 2:
                text_cell += f" ({len(values)} of 2 seeds)"
            cells.append(text_cell)
        assert rows[label] == cells, label
        if key == "quality.test.psnr":
            order.append("PSNR − best (95% interval)")
            interval = []
            for setting in SETTINGS:
                if setting == best:
                    interval.append("best")
                    continue
                d, low, high = welch_ci(expected_cells(held, key, setting), expected_cells(held, key, best))
                interval.append(f"{d:+.2f} [{low:+.2f}, {high:+.2f}]")
            assert rows["PSNR − best (95% interval)"] == interval
            order.append("*PSNR (dB), seed report*")
            assert rows["*PSNR (dB), seed report*"] == ["34.05", "33.96", "34.02"]
        if key in ("quality.test.ssim", "quality.test.lpips_alex"):  # the seed report has MSE's only
            order.append(f"*{label}, seed report*")
            assert rows[f"*{label}, seed report*"] == [{"quality.test.ssim": "0.833", "quality.test.lpips_alex": "0.132"}[key], "", ""]
    lines = text.splitlines()
    assert [markdown_rows(line).popitem()[0] for line in lines[:1] + lines[2:]] == order  # every row, in order


def test_every_csv_column_is_the_mean_and_std_of_the_seeds_that_have_the_value(made_up_table):
    from nerf_lab.tools.report.tables import csv_text

    table, held = made_up_table
    rows = list(csv.reader(io.StringIO(csv_text(table))))
    assert rows[0] == ["metric", *[f"{s} {part}" for s in SETTINGS for part in ("mean", "std")]]
    by_label = {r[0]: r[1:] for r in rows}
    assert len(by_label) == len(rows)  # no label twice
    assert by_label["status"] == ["ok", ""] * 3
    assert by_label["seeds"] == ["2", ""] * 3
    assert by_label["collapsed seeds and restarts"] == ["0", "0"] * 3
    for label, key, _ in ROWS:
        got = by_label[label]
        assert len(got) == 2 * len(SETTINGS), label
        partial = False
        for k, setting in enumerate(SETTINGS):
            values = expected_cells(held, key, setting)
            mean, std = mean_std(values)
            for column, want in zip(got[2 * k: 2 * k + 2], (mean, std)):
                if want is None:
                    assert column == "", (label, setting)
                else:
                    assert float(column) == pytest.approx(want, rel=1e-12, abs=1e-12), (label, setting)
            partial |= 0 < len(values) < 2
        counts = by_label.get(f"{label}, seeds with a value")
        if partial:
            assert counts == [x for s in SETTINGS for x in (str(len(expected_cells(held, key, s))), "")], label
        else:
            assert counts is None, label
    best = max(SETTINGS, key=lambda s: statistics.fmean(expected_cells(held, "quality.test.psnr", s)))
    ends = by_label["PSNR − best 95% interval low, high"]
    for k, setting in enumerate(SETTINGS):
        if setting == best:
            assert ends[2 * k: 2 * k + 2] == ["", ""]
            continue
        _, low, high = welch_ci(expected_cells(held, "quality.test.psnr", setting),
                                expected_cells(held, "quality.test.psnr", best))
        assert [float(x) for x in ends[2 * k: 2 * k + 2]] == pytest.approx([low, high], rel=1e-9)
    labels = [r[0] for r in rows]
    expected = ["metric", "status", "seeds", "collapsed seeds and restarts"]
    for label, key, _ in ROWS:
        expected.append(label)
        if f"{label}, seeds with a value" in by_label:
            expected.append(f"{label}, seeds with a value")
    assert labels == [*expected, "PSNR − best 95% interval low, high"]  # every row, in order


def test_a_value_a_seed_lacks_is_left_out_of_the_mean_and_the_cell_says_over_how_many_seeds(made_up_table):
    from nerf_lab.tools.report.tables import csv_text, markdown

    table, held = made_up_table
    # huber seed 1 has LPIPS alex null (no weights): huber's cell is seed 0's value, over 1 of its 2 seeds
    alex = table.cell("quality.test.lpips_alex", "huber")
    assert alex.values == [held[("huber", 0)]["quality.test.lpips_alex"]] and alex.seeds == 2 and alex.std is None
    assert alex.text(".3f") == f"{held[('huber', 0)]['quality.test.lpips_alex']:.3f} (1 of 2 seeds)"
    # log_cosh seed 0 has LPIPS vgg NaN; mse seed 0 has no cost.parameters at all: likewise
    assert table.cell("quality.test.lpips_vgg", "log_cosh").values == [held[("log_cosh", 1)]["quality.test.lpips_vgg"]]
    assert table.cell("cost.parameters", "mse").values == [held[("mse", 1)]["cost.parameters"]]
    # log_cosh has no render time in either seed: a dash, and no count
    render = table.cell("cost.render_s_per_image", "log_cosh")
    assert render.values == [] and render.text(".3f") == "–" and not render.partial
    # the settings with every seed's value say nothing more
    assert table.cell("quality.test.lpips_alex", "mse").text(".3f").count("seeds") == 0
    text = markdown(table)
    assert "(1 of 2 seeds)" in text and text.count("of 2 seeds") == 3
    sheet = {r[0]: r[1:] for r in csv.reader(io.StringIO(csv_text(table)))}
    assert sheet["LPIPS alex, seeds with a value"] == ["2", "", "1", "", "2", ""]
    assert sheet["LPIPS alex"][2:4] == [repr(alex.mean), ""]  # huber: seed 0's value, no std
    # the interval and the verdicts are over the values there are
    from nerf_lab.tools.report.tables import beats

    verdict = beats("huber", "mse", "quality.test.lpips_alex", higher=False)(table)
    assert "no interval with one seed" in verdict
