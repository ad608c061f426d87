"""Tables laid out as the seed report's: a row per metric, a column per setting, cost rows beneath; mean ±
standard deviation where a setting ran with several seeds; the seed's published figures beside ours; and a
line per seed conclusion saying whether its direction held here."""

from __future__ import annotations

import csv
import io
import math
import statistics
from collections.abc import Callable
from dataclasses import dataclass

from nerf_lab.report.collect import Run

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
    """A setting's values of one metric over its seeds."""

    values: list[float]

    @property
    def mean(self) -> float | None:
        return statistics.fmean(self.values) if self.values else None

    @property
    def std(self) -> float | None:
        return statistics.stdev(self.values) if len(self.values) >= 2 else None

    def text(self, spec: str) -> str:
        if not self.values:
            return "–"
        if self.std is None:
            return format(self.mean, spec)
        return f"{format(self.mean, spec)} ± {format(self.std, spec)}"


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
    rows = []
    for label, key, spec, higher in [*QUALITY_ROWS, *EXTRA_ROWS.get(experiment, []), *COST_ROWS]:
        cells = {s: Cell([float(v) for r in runs if r.setting == s and r.ok and isinstance(v := r.value(key), (int, float))
                          and math.isfinite(v)]) for s in settings}
        if any(c.values for c in cells.values()):
            rows.append((label, key, spec, higher, cells))
    seeds = {s: sum(1 for r in runs if r.setting == s and r.ok) for s in settings}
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
    for label, key, spec, _, cells in table.rows:
        lines.append(f"| {label} | " + " | ".join(cells[s].text(spec) for s in table.settings) + " |")
        if any(key in published.get(s, {}) for s in table.settings):
            lines.append(f"| *{label}, seed report* | " + " | ".join(
                format(published[s][key], spec) if key in published.get(s, {}) else "" for s in table.settings) + " |")
    return "\n".join(lines) + "\n"


def csv_text(table: Table) -> str:
    """The same table as CSV: per setting a mean column and a std column."""
    out = io.StringIO()
    writer = csv.writer(out)
    writer.writerow(["metric", *[f"{s} {part}" for s in table.settings for part in ("mean", "std")]])
    writer.writerow(["status", *[x for s in table.settings for x in (table.failed.get(s, "ok"), "")]])
    if table.collapsed:
        writer.writerow(["collapsed seeds and restarts", *[x for s in table.settings for x in table.collapsed[s]]])
    for label, _, _, _, cells in table.rows:
        writer.writerow([label, *[("" if v is None else repr(v)) for s in table.settings
                                  for v in (cells[s].mean, cells[s].std)]])
    return out.getvalue()


# ------------------------------------------------------------------ the seed's conclusions
@dataclass
class Conclusion:
    experiment: str
    claim: str
    verdict: Callable[[Table], str]


def best_is(setting: str, key: str = "quality.test.psnr", higher: bool = True) -> Callable[[Table], str]:
    """Held when ``setting`` has the best mean of ``key``; within noise when its gap to the best other is
    under their combined seed spread; with one seed per setting there is no spread to judge by."""
    return beats(setting, None, key, higher)


def beats(setting: str, other: str | None, key: str = "quality.test.psnr", higher: bool = True) -> Callable[[Table], str]:
    """Held when ``setting``'s mean of ``key`` is better than ``other``'s (None: than every other setting's);
    within noise when the gap is under their combined seed spread."""
    def verdict(table: Table) -> str:
        cells = {s: table.cell(key, s) for s in table.settings if table.cell(key, s).values}
        if setting not in cells or len(cells) < 2 or (other is not None and other not in cells):
            return "not run here"
        sign = 1 if higher else -1
        rival = other if other is not None else max((s for s in cells if s != setting), key=lambda s: sign * cells[s].mean)
        gap = sign * (cells[setting].mean - cells[rival].mean)
        spreads = [c.std for c in (cells[setting], cells[rival]) if c.std is not None]
        noise = math.sqrt(sum(x * x for x in spreads)) if len(spreads) == 2 else None
        detail = f"{cells[setting].mean:.3g} against {rival}'s {cells[rival].mean:.3g}"
        if noise is not None and abs(gap) <= noise:
            return f"within noise ({detail}, seed spread {noise:.2g})"
        word = "held" if gap > 0 else "did not hold"
        return f"{word} ({detail}" + (", one seed each: no noise estimate)" if noise is None else f", seed spread {noise:.2g})")
    return verdict


CONCLUSIONS = [
    Conclusion("loss_zoo", "MSE gives the best PSNR", best_is("mse")),
    Conclusion("settings_abc", "setting A gives the best PSNR", best_is("A")),
    Conclusion("settings_abc", "B (4 layers) is better than C (8 layers, frequencies 7/7): the frequencies matter "
               "more than the depth", beats("B", "C")),
    Conclusion("architecture", "the 8x256 field is more accurate than the 2x128 at 10N steps (the premise of "
               "distilling it)", beats("teacher_10N", "student_10N")),
    Conclusion("architecture", "the 8x256 field is more accurate than the 2x128 at N steps",
               beats("teacher_N", "student_N")),
    Conclusion("contrast", "the original images give the best PSNR (no contrast setting helps)", best_is("original")),
    Conclusion("contrast", "the original images give the best LPIPS", best_is("original", "quality.test.lpips_alex", higher=False)),
]


def conclusions(table: Table) -> list[str]:
    return [f"- {c.claim}: {c.verdict(table)}" for c in CONCLUSIONS if c.experiment == table.experiment]
