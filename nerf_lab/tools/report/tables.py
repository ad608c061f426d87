"""Tables laid out as the seed report's: a row per metric, a column per setting, cost rows beneath; mean ±
standard deviation where a setting ran with several seeds; each setting's PSNR difference from the best with
its 95% interval; the seed's published figures beside ours; and a line per seed conclusion and per "best
setting" saying, from Welch's interval of the difference (:mod:`nerf_lab.tools.report.stats`), whether it held."""

from __future__ import annotations

import csv
import io
import math
import statistics
from collections.abc import Callable
from dataclasses import dataclass

from nerf_lab.tools.report.collect import Run
from nerf_lab.tools.report.stats import Difference, welch_interval

#: (row label, metrics.json key, format, higher is better)
QUALITY_ROWS = [("PSNR (dB)", "quality.test.psnr", ".2f", True), ("SSIM", "quality.test.ssim", ".3f", True),
                ("LPIPS alex", "quality.test.lpips_alex", ".3f", False), ("LPIPS vgg", "quality.test.lpips_vgg", ".3f", False),
                ("train MSE", "quality.train_mse", ".5f", False)]
COST_ROWS = [("train time (s)", "cost.train_wall_s", ".0f", False), ("steps", "cost.steps", ".0f", None),
             ("rays/s", "cost.rays_per_s", ".0f", True), ("peak RAM (MB)", "cost.peak_rss_mb", ".0f", False),
             ("render s/image", "cost.render_s_per_image", ".3f", False), ("parameters", "cost.parameters", ".0f", None),
             ("samples/ray, train", "cost.samples_per_ray.train", ".1f", False),
             ("samples/ray, render", "cost.samples_per_ray.render", ".1f", False)]
EXTRA_ROWS = {
    "contrast": [("PSNR, original space", "quality.test.psnr_original", ".2f", True),
                 ("PSNR, enhanced space", "quality.test.psnr_enhanced", ".2f", True),
                 ("LPIPS alex, original space", "quality.test.lpips_alex_original", ".3f", False),
                 ("clipped, train", "preprocess.clipped_fraction.train", ".4f", False),
                 ("test pixels with inexact inverse", "preprocess.test_pixels_inexact_inverse", ".4f", False)],
    "distillation": [("teacher render (s)", "cost.teacher_render_s", ".0f", False)],
}

#: Where a table's settings differ in more than the one thing its columns name: a line under the table.
TABLE_NOTES: dict[str, str] = {
    "settings_abc": "The seed's settings differ in several things at once: A is the 8x256 field for 16 epochs at "
                    "1024 rays; B has 4 layers and no skip, C 7 position and 7 direction frequencies, both 8 epochs "
                    "at 512 rays. A verdict is about the whole setting, not one of its factors.",
    "loss_zoo": "SSIM trains on patches (data.n_patches patches of data.patch_size^2 pixels) where the other losses "
                "train on as many random rays: the batch's layout comes with the loss. Every loss has the same "
                "start-up (MSE on the central crop, data.precrop_steps).",
    "budget": "Each setting is a whole preset at equal wall-clock time: field, samples per ray, batch and lr differ "
              "between them (conf/budget_setting/).",
    "frontier": "Each setting is a whole preset at equal wall-clock time: field, samples per ray, batch and lr differ "
                "between them (conf/frontier_setting/).",
    "distillation": "The teachers are whole presets (the 8x256 field with 32+32 samples and 256-ray batches; the hash "
                    "grid with its occupancy grid); every student is the 2x128 field with model=small's settings.",
}

#: The seed report's published figures: experiment -> setting -> metric key -> value.
SEED_RESULTS: dict[str, dict[str, dict[str, float]]] = {
    "loss_zoo": {"mse": {"quality.test.psnr": 34.05, "quality.test.ssim": 0.833, "quality.test.lpips_alex": 0.132},
                 "huber": {"quality.test.psnr": 33.96}, "log_cosh": {"quality.test.psnr": 34.02},
                 "ssim": {"quality.test.psnr": 33.92}},
    "settings_abc": {"A": {"quality.test.psnr": 43.71, "quality.test.ssim": 0.994, "quality.test.lpips_alex": 0.101},
                     "B": {"quality.test.psnr": 43.15}, "C": {"quality.test.psnr": 33.35}},
    "contrast": {"original": {"quality.test.psnr": 32.83, "quality.test.lpips_alex": 0.090},
                 "gain2": {"quality.test.psnr": 32.57, "quality.test.lpips_alex": 0.174}},
}


@dataclass
class Cell:
    """A setting's values of one metric over its seeds: ``values`` those of its seeds that have one (a
    None or NaN is no value), ``seeds`` how many seeds the setting ran (None: as many as ``values``)."""

    values: list[float]
    seeds: int | None = None

    @property
    def mean(self) -> float | None:
        return statistics.fmean(self.values) if self.values else None

    @property
    def std(self) -> float | None:
        return statistics.stdev(self.values) if len(self.values) >= 2 else None

    @property
    def partial(self) -> bool:
        """Whether some of the setting's seeds have no value of this metric (but not all of them)."""
        return self.seeds is not None and 0 < len(self.values) < self.seeds

    def text(self, spec: str) -> str:
        if not self.values:
            return "–"
        text = format(self.mean, spec) if self.std is None else f"{format(self.mean, spec)} ± {format(self.std, spec)}"
        # the mean (and std) are over the seeds that have a value: the cell says how many those are
        return f"{text} ({len(self.values)} of {self.seeds} seeds)" if self.partial else text


@dataclass
class Table:
    experiment: str
    settings: list[str]
    failed: dict[str, str]
    rows: list[tuple[str, str, str, bool | None, dict[str, Cell]]]
    seeds: dict[str, int]
    collapsed: dict[str, tuple[int, int]] | None = None  # setting -> (its seeds whose final weights collapsed, restarts)

    def cell(self, key: str, setting: str) -> Cell:
        return next(cells[setting] for _, k, _, _, cells in self.rows if k == key)


def build_table(experiment: str, runs: list[Run]) -> Table:
    """The table of one experiment's runs (a failed setting keeps its column, with its error)."""
    settings = sorted({r.setting for r in runs}, key=lambda s: (min(r.order for r in runs if r.setting == s), s))
    failed = {}
    for s in settings:
        bad = [r for r in runs if r.setting == s and not r.ok]
        if bad and not any(r.ok for r in runs if r.setting == s):
            failed[s] = f"{bad[0].metrics.get('status')}: {str(bad[0].metrics.get('error', ''))[:120]}"
    seeds = {s: sum(1 for r in runs if r.setting == s and r.ok) for s in settings}
    rows = []
    for label, key, spec, higher in [*QUALITY_ROWS, *EXTRA_ROWS.get(experiment, []), *COST_ROWS]:
        # a seed whose value is None, NaN or missing has no value here: the cell counts the seeds that have one
        cells = {s: Cell([float(v) for r in runs if r.setting == s and r.ok and isinstance(v := r.value(key), (int, float))
                          and math.isfinite(v)], seeds[s]) for s in settings}
        if any(c.values for c in cells.values()):
            rows.append((label, key, spec, higher, cells))
    collapsed = {s: (sum(1 for r in runs if r.setting == s and r.ok and r.value("collapse_guard.final_collapsed") is True),
                     sum(int(r.value("collapse_guard.restarts") or 0) for r in runs if r.setting == s and r.ok))
                 for s in settings}
    return Table(experiment, settings, failed, rows, seeds, collapsed)


def collapse_text(collapsed: int, seeds: int, restarts: int) -> str:
    """``**1 of 1** (2 restarts)``: how many of a setting's seeds ended as the empty scene (the collapse guard)."""
    count = f"**{collapsed} of {seeds}**" if collapsed else f"0 of {seeds}"
    return count + (f" ({restarts} restart{'s' if restarts != 1 else ''})" if restarts else "")


def markdown(table: Table) -> str:
    """A row per metric, a column per setting; under a metric the seed report's figure where it has one."""
    published = SEED_RESULTS.get(table.experiment, {})
    head = "| | " + " | ".join(table.settings) + " |"
    lines = [head, "|---|" + "---:|" * len(table.settings)]
    if table.failed:
        lines.append("| status | " + " | ".join(f"**{table.failed[s]}**" if s in table.failed else "ok"
                                               for s in table.settings) + " |")
    lines.append("| seeds | " + " | ".join(str(table.seeds[s]) for s in table.settings) + " |")
    if table.collapsed and any(c or r for c, r in table.collapsed.values()):
        lines.append("| collapsed to the empty scene | " + " | ".join(
            collapse_text(table.collapsed[s][0], table.seeds[s], table.collapsed[s][1]) for s in table.settings) + " |")
    interval = interval_row(table)
    for label, key, spec, _, cells in table.rows:
        lines.append(f"| {label} | " + " | ".join(cells[s].text(spec) for s in table.settings) + " |")
        if key == "quality.test.psnr" and interval is not None:
            lines.append(f"| {interval[0]} | " + " | ".join(interval_cell(interval[1][s], bool(cells[s].values))
                                                            for s in table.settings) + " |")
        if any(key in published.get(s, {}) for s in table.settings):
            lines.append(f"| *{label}, seed report* | " + " | ".join(
                format(published[s][key], spec) if key in published.get(s, {}) else "" for s in table.settings) + " |")
    return "\n".join(lines) + "\n"


def csv_text(table: Table) -> str:
    """The same table as CSV: per setting a mean column and a std column; a ``seeds`` row (the setting's
    seeds, in its mean column) and, under a metric that some seeds lack (None or NaN), the row
    ``<metric>, seeds with a value``: how many seeds its mean and std are over."""
    out = io.StringIO()
    writer = csv.writer(out)
    writer.writerow(["metric", *[f"{s} {part}" for s in table.settings for part in ("mean", "std")]])
    writer.writerow(["status", *[x for s in table.settings for x in (table.failed.get(s, "ok"), "")]])
    writer.writerow(["seeds", *[x for s in table.settings for x in (table.seeds[s], "")]])
    if table.collapsed:
        writer.writerow(["collapsed seeds and restarts", *[x for s in table.settings for x in table.collapsed[s]]])
    for label, _, _, _, cells in table.rows:
        writer.writerow([label, *[("" if v is None else repr(v)) for s in table.settings
                                  for v in (cells[s].mean, cells[s].std)]])
        if any(cells[s].partial for s in table.settings):  # some seeds have no value: over how many the mean is
            writer.writerow([f"{label}, seeds with a value", *[x for s in table.settings
                                                               for x in (len(cells[s].values), "")]])
    interval = interval_row(table)
    if interval is not None:  # the interval's two ends, in a setting's mean and std columns
        label, diffs = interval
        ends = [("", "") if d is None or not d.has_interval else (repr(d.low), repr(d.high)) for d in diffs.values()]
        writer.writerow([label.replace("(95% interval)", "95% interval low, high"), *[x for pair in ends for x in pair]])
    return out.getvalue()


# ------------------------------------------------------------------ the seed's conclusions
@dataclass
class Conclusion:
    experiment: str
    claim: str
    verdict: Callable[[Table], str]


def best_is(setting: str, key: str = "quality.test.psnr", higher: bool = True) -> Callable[[Table], str]:
    """The claim that ``setting`` has the best ``key``: judged against the best of the others (by mean)."""
    return beats(setting, None, key, higher)


def beats(setting: str, other: str | None, key: str = "quality.test.psnr", higher: bool = True) -> Callable[[Table], str]:
    """The claim that ``setting``'s ``key`` is better than ``other``'s (None: than the best other setting's by
    mean), judged by Welch's 95% interval of the difference of their seed means
    (:func:`nerf_lab.tools.report.stats.welch_interval`): ``held`` where the interval lies on the claim's side of 0,
    ``did not hold`` where it lies on the other side, else ``not distinguishable at K seeds`` (also with one
    seed a setting, where there is no interval)."""
    def verdict(table: Table) -> str:
        cells = {s: table.cell(key, s) for s in table.settings if table.cell(key, s).values}
        if setting not in cells or len(cells) < 2 or (other is not None and other not in cells):
            return "not run here"
        sign = 1 if higher else -1
        rival = other if other is not None else max((s for s in cells if s != setting), key=lambda s: sign * cells[s].mean)
        diff = welch_interval([sign * v for v in cells[setting].values], [sign * v for v in cells[rival].values])
        detail = f"{cells[setting].mean:.3g} against {rival}'s {cells[rival].mean:.3g}"
        return f"{diff.verdict()} ({detail}; {interval_text(diff, sign)})"
    return verdict


def cost_ratio_at_most(setting: str, other: str, limit: float, key: str = "cost.train_wall_s") -> Callable[[Table], str]:
    """The claim that ``setting``'s mean ``key`` (a cost: time) is at most ``limit`` × ``other``'s."""
    def verdict(table: Table) -> str:
        if setting not in table.settings or other not in table.settings:
            return "not run here"
        a, b = table.cell(key, setting), table.cell(key, other)
        if not a.values or not b.values or not b.mean:
            return "not run here"
        ratio = a.mean / b.mean
        word = "held" if ratio <= limit else "did not hold"
        return f"{word} ({ratio:.2f}x: {a.mean:.0f} s against {other}'s {b.mean:.0f} s, seed means)"
    return verdict


def interval_text(diff: Difference, sign: int = 1) -> str:
    """``difference +0.57, 95% interval [+0.21, +0.93] (Welch, 3 and 3 seeds)``, in the metric's own
    direction (``sign`` −1: the difference was taken of negated values, lower-is-better)."""
    d = sign * diff.diff
    if not diff.has_interval:
        return f"difference {d:+.3g}, no interval with one seed"
    low, high = sorted((sign * diff.low, sign * diff.high))
    seeds = f"{diff.n_a} seeds each" if diff.n_a == diff.n_b else f"{diff.n_a} and {diff.n_b} seeds"
    return f"difference {d:+.3g}, {round(100 * diff.level)}% interval [{low:+.3g}, {high:+.3g}] (Welch, {seeds})"


def best_lines(table: Table) -> list[str]:
    """A line per quality metric naming the best setting by mean and whether it is distinguishable from
    the runner-up (Welch's 95% interval of their difference)."""
    lines = []
    for label, key, _, higher, cells in table.rows:
        if key not in BEST_KEYS or higher is None:
            continue
        ran = {s: c for s, c in cells.items() if c.values}
        if len(ran) < 2:
            continue
        sign = 1 if higher else -1
        order = sorted(ran, key=lambda s: -sign * ran[s].mean)
        best, runner_up = order[0], order[1]
        diff = welch_interval([sign * v for v in ran[best].values], [sign * v for v in ran[runner_up].values])
        word = "best, ahead of" if diff.verdict() == "held" else "best by mean, not distinguishable from"
        lines.append(f"- {label}: **{best}** {word} {runner_up} ({ran[best].mean:.3g} against "
                     f"{ran[runner_up].mean:.3g}; {interval_text(diff, sign)})")
    return lines


def interval_row(table: Table, key: str = "quality.test.psnr") -> tuple[str, dict[str, Difference | None]] | None:
    """The row ``<metric> − best (95% interval)``: each setting's difference from the best setting by mean,
    with Welch's interval (None for the best and for a setting without values); None where the table has
    fewer than two settings with values."""
    row = next(((label, higher, cells) for label, k, _, higher, cells in table.rows if k == key), None)
    if row is None:
        return None
    label, higher, cells = row
    ran = {s: c for s, c in cells.items() if c.values}
    if len(ran) < 2:
        return None
    best = max(ran, key=lambda s: (1 if higher else -1) * ran[s].mean)
    return f"{label.split(' (')[0]} − best (95% interval)", {
        s: welch_interval(ran[s].values, ran[best].values) if s in ran and s != best else None for s in table.settings}


def interval_cell(diff: Difference | None, has_values: bool) -> str:
    return diff.text() if diff is not None else ("best" if has_values else "–")


#: The quality metrics that get a "best setting" line.
BEST_KEYS = ("quality.test.psnr", "quality.test.ssim", "quality.test.lpips_alex")


CONCLUSIONS = [
    Conclusion("loss_zoo", "MSE gives the best PSNR", best_is("mse")),
    Conclusion("settings_abc", "setting A gives the best PSNR", best_is("A")),
    Conclusion("settings_abc", "B (4 layers) is better than C (8 layers, frequencies 7/7): the frequencies matter "
               "more than the depth", beats("B", "C")),
    Conclusion("architecture", "the 8x256 field is more accurate than the 2x128 at 10N steps (the premise of "
               "distilling it)", beats("teacher_10N", "student_10N")),
    Conclusion("architecture", "the 8x256 field is more accurate than the 2x128 at N steps",
               beats("teacher_N", "student_N")),
    Conclusion("distillation", "the student distilled from the 10N teacher beats the student alone at N steps",
               beats("distilled_10N", "student_N")),
    Conclusion("distillation", "at equal wall time, the student distilled from the 10N 8x256 teacher beats the student "
               "alone", beats("distilled_10N", "student_time_10N")),
    Conclusion("distillation", "at equal wall time, the student distilled from the hash-grid teacher beats the student "
               "alone", beats("distilled_hashgrid_10N", "student_time_hashgrid_10N")),
    Conclusion("distillation", "distilling from the hash-grid teacher costs at most 1.5x the student alone's wall time "
               "at N, teacher pass included", cost_ratio_at_most("distilled_hashgrid_10N", "student_N", 1.5)),
    Conclusion("contrast", "the original images give the best PSNR (no contrast setting helps)", best_is("original")),
    Conclusion("contrast", "the original images give the best LPIPS", best_is("original", "quality.test.lpips_alex", higher=False)),
]


def table_note(table: Table) -> str | None:
    """The line under a table saying what its settings differ in besides what its columns name, or None."""
    return TABLE_NOTES.get(table.experiment)


def conclusions(table: Table) -> list[str]:
    """A line per seed conclusion of the table's experiment, then a line per "best setting"; every verdict
    from Welch's 95% interval of the difference of seed means."""
    return [f"- {c.claim}: {c.verdict(table)}" for c in CONCLUSIONS if c.experiment == table.experiment] + best_lines(table)
