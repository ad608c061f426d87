"""The report's pictures (matplotlib, written atomically): accuracy against its cost in time, learning
curves, accuracy against render time, and one test view per run beside the ground truth."""

from __future__ import annotations

from pathlib import Path

from nerf_lab.tools.report.collect import Run


def _panels(n: int, width: float = 4.2, height: float = 3.2):
    """A figure of ``n`` panels, up to three a row."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = min(n, 3)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), dpi=110, squeeze=False)
    for ax in axes.flat[n:]:
        ax.axis("off")
    return plt, fig, list(axes.flat[:n])


def _save(plt, fig, path: Path) -> Path:
    from nerf_lab.visualize import save_figure

    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path


def label(run: Run) -> str:
    name = run.setting if run.experiment is None else f"{run.experiment}: {run.setting}"
    return name if run.seed is None else f"{name} (seed {run.seed})"


def _colours(runs: list[Run]) -> dict[str, tuple]:
    """One colour per setting (its seeds share it), in the table's column order."""
    import matplotlib

    settings = list(dict.fromkeys(r.setting for r in runs))
    cmap = matplotlib.colormaps["tab10"]
    return {s: cmap(i % 10) for i, s in enumerate(settings)}


def budget_family(setting: str) -> tuple[str, str | None]:
    """A setting of a sweep over wall-clock budgets split into its family and its budget:
    ``budget_setting=fast,budget=00:00:01:00`` -> (``budget_setting=fast``, ``00:00:01:00``); (setting, None)
    where it names no budget. The value alone where one key is left (``fast``)."""
    from nerf_lab.tools.report.collect import setting_parts

    parts = setting_parts(setting)
    budget = next((p.split("=", 1)[1] for p in parts if p.split("=", 1)[0].rsplit(".", 1)[-1] == "budget"), None)
    rest = [p for p in parts if p.split("=", 1)[0].rsplit(".", 1)[-1] != "budget"]
    if budget is None or not rest:
        return setting, None
    return (rest[0].split("=", 1)[-1] if len(rest) == 1 else ",".join(rest)), budget


def pareto_front(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The points no other beats on both axes (less time, more PSNR), in order of time. points: (time, psnr)."""
    front, best = [], float("-inf")
    for t, p in sorted(points, key=lambda x: (x[0], -x[1])):
        if p > best:
            front.append((t, p))
            best = p
    return front


def psnr_against(tables: dict[str, list[Run]], key: str, xlabel: str, path: Path, scale: float = 1.0,
                 frontier: bool = False) -> Path | None:
    """Test PSNR against a cost of each run (``key`` of metrics.json, times ``scale``), one panel per table
    (its runs share a scene, so their costs compare); a setting's seeds share a colour and its label sits
    at their mean. With ``frontier`` each panel's Pareto frontier (the runs no other in it is both cheaper
    and better than) is a dashed line. Where the settings are one family at several wall-clock budgets
    (``budget_setting=fast,budget=...``: :func:`budget_family`), a family is one colour and one curve through
    its budgets' seed means."""
    panels = {}
    for title, runs in tables.items():
        points = [(float(r.value(key)) * scale, float(r.value("quality.test.psnr")), r) for r in runs
                  if r.ok and r.value(key) is not None and r.value("quality.test.psnr") is not None]
        if points:
            panels[title] = points
    if not panels:
        return None
    plt, fig, axes = _panels(len(panels))
    for ax, (title, points) in zip(axes, panels.items()):
        families = {r.setting: budget_family(r.setting) for _, _, r in points}
        if any(budget is not None for _, budget in families.values()):
            _budget_curves(ax, points, families)
        else:
            _setting_points(ax, points)
        if frontier and len(points) > 1:
            front = pareto_front([(x, y) for x, y, _ in points])
            ax.plot([x for x, _ in front], [y for _, y in front], color="black", linewidth=0.8, linestyle="--",
                    label="Pareto frontier")
            ax.legend(fontsize=6, loc="lower right")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel(xlabel, fontsize=8)
        ax.set_ylabel("test PSNR (dB)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.margins(x=0.15, y=0.1)
        ax.grid(alpha=0.3)
    return _save(plt, fig, path)


def _setting_points(ax, points: list[tuple[float, float, Run]]) -> None:
    """A setting's seeds in one colour, labelled at their mean."""
    for setting, colour in _colours([r for _, _, r in points]).items():
        mine = [(x, y) for x, y, r in points if r.setting == setting]
        ax.scatter([x for x, _ in mine], [y for _, y in mine], s=26, color=colour)
        mx, my = sum(x for x, _ in mine) / len(mine), sum(y for _, y in mine) / len(mine)
        ax.annotate(setting + (f" ×{len(mine)}" if len(mine) > 1 else ""), (mx, my), fontsize=7,
                    xytext=(4, 3), textcoords="offset points", color=colour)


def _budget_curves(ax, points: list[tuple[float, float, Run]], families: dict[str, tuple[str, str | None]]) -> None:
    """A family's runs in one colour, a curve through its budgets' seed means (in order of time), named in
    the legend."""
    import matplotlib

    cmap = matplotlib.colormaps["tab10"]
    names = list(dict.fromkeys(family for family, _ in families.values()))
    for i, family in enumerate(names):
        colour = cmap(i % 10)
        mine = [(x, y, families[r.setting][1]) for x, y, r in points if families[r.setting][0] == family]
        ax.scatter([x for x, _, _ in mine], [y for _, y, _ in mine], s=18, color=colour, alpha=0.6)
        means = []
        for budget in dict.fromkeys(b for _, _, b in mine):
            at = [(x, y) for x, y, b in mine if b == budget]
            means.append((sum(x for x, _ in at) / len(at), sum(y for _, y in at) / len(at)))
        means.sort()
        ax.plot([x for x, _ in means], [y for _, y in means], color=colour, linewidth=1.2, marker="o", markersize=3,
                label=family)
    ax.legend(fontsize=6, loc="lower right")


def learning_curves(tables: dict[str, list[Run]], path: Path) -> Path | None:
    """Validation PSNR against wall-clock seconds of training (``time/train_wall_s``, logged at each
    validation), one panel per table, a setting's seeds in one colour."""
    from nerf_lab.tools.report.curves import logged_by_step

    panels = {}
    for title, runs in tables.items():
        curves = []
        for run in runs:
            log = run.dir / "logs" / "metrics.csv"
            if not log.is_file():
                continue
            points = logged_by_step(log, ("val/psnr", "time/train_wall_s"))
            curve = sorted((v["time/train_wall_s"], v["val/psnr"]) for v in points.values()
                           if "val/psnr" in v and "time/train_wall_s" in v)
            if curve:
                curves.append((run, curve))
        if curves:
            panels[title] = curves
    if not panels:
        return None
    plt, fig, axes = _panels(len(panels))
    for ax, (title, curves) in zip(axes, panels.items()):
        colours = _colours([r for r, _ in curves])
        named = set()
        for run, curve in curves:
            ax.plot([t for t, _ in curve], [p for _, p in curve], marker=".", markersize=3, linewidth=1,
                    color=colours[run.setting], label=None if run.setting in named else run.setting)
            named.add(run.setting)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("training wall-clock time (s)", fontsize=8)
        ax.set_ylabel("validation PSNR (dB)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    return _save(plt, fig, path)


def render_grid(tables: dict[str, list[Run]], path: Path, view: int = 0) -> Path | None:
    """One test view per setting (its first seed), a pair of rows per table: the ground truth and each
    setting's render above, its depth below (``renders/test/r_<view>_*.png``)."""
    import imageio.v3 as iio

    blocks = []
    for title, runs in tables.items():
        first = {}
        for run in runs:
            if run.ok and run.setting not in first and (run.dir / "renders" / "test" / f"r_{view}_rgb.png").is_file():
                first[run.setting] = run
        if first:
            blocks.append((title, list(first.values())))
    if not blocks:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = 1 + max(len(runs) for _, runs in blocks)
    fig, axes = plt.subplots(2 * len(blocks), cols, figsize=(1.7 * cols, 3.6 * len(blocks)), dpi=100, squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for b, (title, runs) in enumerate(blocks):
        top, bottom = axes[2 * b], axes[2 * b + 1]
        truth = next((p for r in runs if (p := r.dir / "renders" / "test" / f"r_{view}_gt.png").is_file()), None)
        if truth is not None:
            top[0].imshow(iio.imread(truth))
        top[0].set_title(f"{title}\n" + ("ground truth" if truth is not None else "(no ground truth saved)"),
                         fontsize=7, loc="left")
        for k, run in enumerate(runs, start=1):
            d = run.dir / "renders" / "test"
            top[k].imshow(iio.imread(d / f"r_{view}_rgb.png"))
            psnr = run.value("quality.test.psnr")
            collapsed = run.value("collapse_guard.final_collapsed") is True
            top[k].set_title(run.setting + ("" if psnr is None else f"\n{psnr:.2f} dB (all views)")
                             + (", collapsed" if collapsed else ""), fontsize=7)
            if (d / f"r_{view}_depth.png").is_file():
                bottom[k].imshow(iio.imread(d / f"r_{view}_depth.png"))
                bottom[k].set_title("depth", fontsize=7)
    return _save(plt, fig, path)
