"""The report's pictures (matplotlib, written atomically): accuracy against its cost in time, learning
curves, accuracy against render time, and one test view per run beside the ground truth."""

from __future__ import annotations

from pathlib import Path

from nerf_lab.report.collect import Run


def _figure(width: float = 6.4, height: float = 4.0):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt, *plt.subplots(figsize=(width, height), dpi=120)


def _save(plt, fig, path: Path) -> Path:
    from nerf_lab.visualize import save_figure

    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path


def label(run: Run) -> str:
    name = run.setting if run.experiment is None else f"{run.experiment}: {run.setting}"
    return name if run.seed is None else f"{name} (seed {run.seed})"


def pareto_front(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The points no other beats on both axes (less time, more PSNR), in order of time. points: (time, psnr)."""
    front, best = [], float("-inf")
    for t, p in sorted(points, key=lambda x: (x[0], -x[1])):
        if p > best:
            front.append((t, p))
            best = p
    return front


def psnr_against(runs: list[Run], key: str, xlabel: str, path: Path, scale: float = 1.0, frontier: bool = False) -> Path | None:
    """Test PSNR against a cost of each run (``key`` of metrics.json, times ``scale``); with ``frontier``
    the Pareto frontier (the runs no other is both cheaper and better than) as a line."""
    points = [(float(r.value(key)) * scale, float(r.value("quality.test.psnr")), r) for r in runs
              if r.ok and r.value(key) is not None and r.value("quality.test.psnr") is not None]
    if not points:
        return None
    plt, fig, ax = _figure()
    for x, y, run in points:
        ax.scatter([x], [y], s=28)
        ax.annotate(label(run), (x, y), fontsize=6, xytext=(3, 3), textcoords="offset points")
    if frontier:
        front = pareto_front([(x, y) for x, y, _ in points])
        ax.plot([x for x, _ in front], [y for _, y in front], color="black", linewidth=1, linestyle="--",
                label="Pareto frontier")
        ax.legend(fontsize=7)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("test PSNR (dB)")
    ax.grid(alpha=0.3)
    return _save(plt, fig, path)


def learning_curves(runs: list[Run], path: Path) -> Path | None:
    """Validation PSNR against wall-clock seconds of training (``time/train_wall_s``, logged at each
    validation)."""
    from nerf_lab.report.curves import logged_by_step

    plt, fig, ax = _figure()
    drawn = 0
    for run in runs:
        log = run.dir / "logs" / "metrics.csv"
        if not log.is_file():
            continue
        points = logged_by_step(log, ("val/psnr", "time/train_wall_s"))
        curve = sorted((v["time/train_wall_s"], v["val/psnr"]) for v in points.values()
                       if "val/psnr" in v and "time/train_wall_s" in v)
        if curve:
            ax.plot([t for t, _ in curve], [p for _, p in curve], marker=".", label=label(run))
            drawn += 1
    if not drawn:
        plt.close(fig)
        return None
    ax.set_xlabel("training wall-clock time (s)")
    ax.set_ylabel("validation PSNR (dB)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6)
    return _save(plt, fig, path)


def render_grid(runs: list[Run], path: Path, view: int = 0) -> Path | None:
    """One test view per run: its render and depth beside the ground truth (``renders/test/r_<view>_*.png``)."""
    import imageio.v3 as iio

    rows = [(run, run.dir / "renders" / "test") for run in runs if run.ok]
    rows = [(run, d) for run, d in rows if (d / f"r_{view}_rgb.png").is_file()]
    if not rows:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(rows), 3, figsize=(7.5, 2.4 * len(rows)), dpi=100, squeeze=False)
    for (run, d), (a_rgb, a_depth, a_gt) in zip(rows, axes):
        for ax, name, title in ((a_rgb, "rgb", "render"), (a_depth, "depth", "depth"), (a_gt, "gt", "ground truth")):
            image = d / f"r_{view}_{name}.png"
            if image.is_file():
                ax.imshow(iio.imread(image))
            ax.set_title(f"{label(run)}: {title}" if name == "rgb" else title, fontsize=7)
            ax.axis("off")
    return _save(plt, fig, path)
