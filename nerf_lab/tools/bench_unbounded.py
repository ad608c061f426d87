"""The object's test PSNR in a simulated 360° capture, with the contraction and without it:
``python -m nerf_lab.tools.bench_unbounded RUN_OR_SWEEP... --scene BLENDER_DIR``.

A 360° capture's whole-image PSNR mixes the object in the middle with the room around it. This scores each
run's test renders (``renders/test/r_<k>_rgb.png`` against ``r_<k>_gt.png``, the 8-bit images the test pass
wrote) over the pixels that show the scene's objects: those whose exact surface point lies within
``--radius`` of the orbit target. The surface points come from the simulator's depth maps of the same scene
written in the Blender format (``BLENDER_DIR``: ``python -m nerf_lab.tools.simulate scene=room out=DIR``; its views
are the capture's, the COLMAP writer's image names say which), and the radius by default holds the objects
that lie inside the cameras' orbit (for ``scene=room``: the three primitives, not the walls and floor).
Prints one row per run and, per setting, the mean over seeds with Welch's 95% interval against the best.

    python -m nerf_lab.tools.simulate scene=room out=data/room
    python -m nerf_lab.tools.simulate scene=room out=data/room_colmap format=colmap
    python train.py -m data=colmap data.root=data/room_colmap model=hashgrid data.scene_type=360,object seed=0,1 ...
    python -m nerf_lab.tools.bench_unbounded multiruns/<sweep> --scene data/room
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import re
import statistics
import sys
from pathlib import Path

import numpy as np
import torch

from nerf_lab.errors import UserInputError

#: The COLMAP writer's image names: ``{k:04d}_{split}_{stem}.png`` (``nerf_lab.data.colmap.write_colmap``).
_WRITTEN_NAME = re.compile(r"\d+_(train|val|test)_(.+)")


def object_radius(spec: dict) -> float:
    """The radius about the cameras' target holding every object of the resolved ``spec`` that lies inside the
    cameras' orbit (the room's walls and floor reach beyond it), with a margin of 1e-3."""
    from nerf_lab.data.scene_spec import object_extent

    target, orbit = spec["cameras"]["target"], float(spec["cameras"]["radius"])
    inside = [object_extent(o, target) for o in spec["objects"] if object_extent(o, target) < orbit]
    if not inside:
        raise UserInputError(f"no object of scene '{spec.get('name')}' lies inside the cameras' orbit "
                             f"(radius {orbit:g}): give --radius")
    return max(inside) + 1e-3


def object_mask(depth: np.ndarray, pose: np.ndarray, camera_angle_x: float, target, radius: float) -> np.ndarray:
    """(H, W) bool: pixels whose surface point (``depth``: distance along the unit pixel-centre ray, 0 where
    nothing is hit; ``pose``: the view's OpenGL camera-to-world) lies within ``radius`` of ``target``."""
    from nerf_lab.engine.cameras import camera_directions, focal_from_fov

    height, width = depth.shape
    dirs = camera_directions(height, width, focal_from_fov(camera_angle_x, width), dtype=torch.float64).numpy()
    dirs = dirs / np.linalg.norm(dirs, axis=-1, keepdims=True)
    points = (dirs @ pose[:3, :3].T) * depth[..., None] + pose[:3, 3]
    return (depth > 0) & (np.linalg.norm(points - np.asarray(target, dtype=np.float64), axis=-1) < radius)


def masked_psnr(render: np.ndarray, truth: np.ndarray, mask: np.ndarray) -> float | None:
    """PSNR (dB, images in [0, 1]) over the pixels of ``mask``; None where it holds none."""
    if not mask.any():
        return None
    mse = float(np.mean((render[mask] - truth[mask]) ** 2))
    return 10.0 * math.log10(1.0 / max(mse, 1e-10))


@functools.lru_cache(maxsize=4)
def read_scene(scene_dir: Path) -> tuple[dict, dict[str, dict]]:
    """A scene the simulator wrote in the Blender format: its resolved spec and its train and test
    transforms (read once for all the runs scored against it; not to be modified)."""
    if not (scene_dir / "scene.json").is_file():
        raise UserInputError(f"{scene_dir}: not a scene the simulator wrote in the Blender format (no scene.json; "
                             "python -m nerf_lab.tools.simulate scene=NAME out=DIR writes one)")
    spec = json.loads((scene_dir / "scene.json").read_text())["spec"]
    return spec, {split: json.loads((scene_dir / f"transforms_{split}.json").read_text()) for split in ("train", "test")}


def _image(path: Path) -> np.ndarray | None:
    import imageio.v3 as iio

    return iio.imread(path)[..., :3].astype(np.float64) / 255.0 if path.is_file() else None


def score_run(run_dir: Path, scene_dir: Path, radius: float | None = None) -> dict:
    """A run's whole-image and object PSNR over its test views (means), and the object's share of the pixels."""
    import hydra

    from nerf_lab.training.saved_runs import load_run_config

    cfg = load_run_config(run_dir)
    datamodule = hydra.utils.instantiate(cfg.data)  # the test views as the run read them, in its order
    datamodule.prepare_data()
    datamodule.setup("test")
    names = datamodule.splits["test"].names or []
    views = [_WRITTEN_NAME.fullmatch(name) for name in names]
    if not names or not all(views):
        raise UserInputError(f"{run_dir}: its test views ({', '.join(names[:3])}, ...) are not images the simulator's "
                             "capture writers named (<k>_<split>_<stem>.png): was this run trained on a simulated "
                             "capture (python -m nerf_lab.tools.simulate ... format=colmap)?")
    spec, metas = read_scene(scene_dir)
    radius = object_radius(spec) if radius is None else radius
    whole, inside, share = [], [], []
    for k, view in enumerate(views):
        split, stem = view.groups()
        meta = metas[split]
        frame = next(f for f in meta["frames"] if Path(f["file_path"]).name == stem)
        depth = np.load(scene_dir / split / f"{stem}_depth.npy").astype(np.float64)
        render, truth = (_image(run_dir / "renders" / "test" / f"r_{k}_{kind}.png") for kind in ("rgb", "gt"))
        if render is None or truth is None or render.shape[:2] != depth.shape or truth.shape != render.shape:
            raise UserInputError(f"{run_dir}: expected its test pass's renders/test/r_{k}_rgb.png and r_{k}_gt.png at "
                                 f"the scene's {depth.shape[1]}x{depth.shape[0]} pixels (a run tested at another "
                                 "data.resolution, or renders removed)")
        mask = object_mask(depth, np.asarray(frame["transform_matrix"], dtype=np.float64), meta["camera_angle_x"],
                           spec["cameras"]["target"], radius)
        whole.append(masked_psnr(render, truth, np.ones(mask.shape, dtype=bool)))
        if (value := masked_psnr(render, truth, mask)) is not None:
            inside.append(value)
        share.append(float(mask.mean()))
    return {"run": run_dir.name, "whole_psnr": statistics.fmean(whole), "object_psnr":
            statistics.fmean(inside) if inside else None, "object_share": statistics.fmean(share),
            "views": len(whole), "radius": radius}


def main(argv: list[str] | None = None) -> int:
    from nerf_lab.tools.user_errors import exit_on_user_error
    from nerf_lab.tools.report.collect import collect_runs
    from nerf_lab.tools.report.stats import welch_interval

    parser = argparse.ArgumentParser(prog="python -m nerf_lab.tools.bench_unbounded", description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="run dirs or sweep dirs")
    parser.add_argument("--scene", required=True, help="the scene simulated in the Blender format (depth maps)")
    parser.add_argument("--radius", type=float, help="object radius about the target (default: from the scene)")
    args = parser.parse_args(argv)
    with exit_on_user_error():
        settings: dict[str, list[dict]] = {}
        print("| run | setting | test PSNR, whole | test PSNR, object | object pixels |")
        print("|---|---|---:|---:|---:|")
        for run in collect_runs([Path(p) for p in args.runs]):
            if not run.ok:
                print(f"| {run.dir.name} | {run.setting} | {run.metrics.get('status')} | | |")
                continue
            score = score_run(run.dir, Path(args.scene), args.radius)
            settings.setdefault(run.setting, []).append(score)
            obj = "–" if score["object_psnr"] is None else f"{score['object_psnr']:.2f}"
            print(f"| {run.dir.name} | {run.setting} | {score['whole_psnr']:.2f} | {obj} | {score['object_share']:.1%} |")
        for key in ("object_psnr", "whole_psnr"):
            values = {s: [r[key] for r in rs if r[key] is not None] for s, rs in settings.items()}
            values = {s: v for s, v in values.items() if v}
            if not values:
                continue
            best = max(values, key=lambda s: statistics.fmean(values[s]))
            print(f"\n{key.replace('_', ' ')} (mean over seeds; difference to the best, Welch's 95% interval):")
            for s, v in values.items():
                spread = f" ± {statistics.stdev(v):.2f}" if len(v) > 1 else ""
                against = "best" if s == best else welch_interval(v, values[best]).text()
                print(f"- {s}: {statistics.fmean(v):.2f}{spread} dB over {len(v)} seed(s); {against}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
