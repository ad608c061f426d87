"""Render novel views of a trained run: ``python -m nerf_lab.render RUN_DIR POSES_JSON [--out DIR]``.

``POSES_JSON`` is Blender-format (``camera_angle_x`` and ``frames[*].transform_matrix``); it may hold poses
only, with no images. Optional ``w``/``h`` fields give the image size; otherwise the run's training
resolution is used. Writes ``<stem>_rgb.png`` and ``<stem>_depth.png`` per pose, and ``depth.json`` with
the depth colour map's range and the seconds each view took. Renders under the run's own precision
(``trainer.precision``: bf16 autocast for a ``bf16-mixed`` run, as its test pass did; ``--precision 32``
renders in float32), and through the run's occupancy grid where it has one.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

from nerf_lab.cameras import focal_from_fov, rays_from_pose
from nerf_lab.cli import exit_on_user_error
from nerf_lab.data.blender import read_transforms
from nerf_lab.errors import UserInputError
from nerf_lab.runs import load_system, precision_context


def render_poses(system, poses_json: str | Path, out_dir: str | Path, width: int | None = None,
                 height: int | None = None, precision: str | None = None) -> list[Path]:
    """Render every frame of a Blender-format poses file, under ``precision`` (a run's ``trainer.precision``;
    None: float32). Returns the rgb PNG paths written."""
    from nerf_lab.visualize import save_depth_png, save_png

    poses_json = Path(poses_json)
    meta = read_transforms(poses_json)
    if width is None or height is None:
        raise UserInputError("image size unknown: give --width/--height or 'w'/'h' in the poses json")
    focal = focal_from_fov(float(meta["camera_angle_x"]), width)
    out_dir = Path(out_dir)
    renders, seconds = [], []
    for k, frame in enumerate(meta["frames"]):
        origins, directions = rays_from_pose(torch.tensor(frame["transform_matrix"]), height, width, focal)
        start = time.perf_counter()
        with precision_context(precision, system.device.type):
            out = system.render_views(origins, directions)
        seconds.append(round(time.perf_counter() - start, 3))
        renders.append((Path(frame.get("file_path", f"r_{k}")).name or f"r_{k}", out))
    hits = torch.cat([out["depth"][out["opacity"] > 0.5] for _, out in renders])
    depth_range = (float(hits.min()), float(hits.max())) if hits.numel() else (system.sampling.near, system.sampling.far)
    written = []
    for stem, out in renders:
        save_png(out_dir / f"{stem}_rgb.png", out["rgb"])
        save_depth_png(out_dir / f"{stem}_depth.png", out["depth"], out["opacity"], depth_range)
        written.append(out_dir / f"{stem}_rgb.png")
    (out_dir / "depth.json").write_text(json.dumps({"depth_png_range": list(depth_range), "colormap": "turbo",
                                                    "precision": str(precision or "32"), "seconds_per_view": seconds}))
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m nerf_lab.render", description=__doc__.split("\n\n")[0])
    parser.add_argument("run", help="a run dir written by train.py (holds .hydra/ and checkpoints/), or a .ckpt inside one")
    parser.add_argument("poses", help="a Blender-format transforms json (poses only is fine)")
    parser.add_argument("--out", help="output dir (default: <run>/novel_views/<poses file stem>)")
    parser.add_argument("--checkpoint", help="checkpoint file (default: <run>/checkpoints/last.ckpt)")
    parser.add_argument("--width", type=int, help="image width (default: the json's 'w', else the run's training width)")
    parser.add_argument("--height", type=int, help="image height (default: the json's 'h', else square)")
    parser.add_argument("--precision", choices=["run", "32"], default="run",
                        help="run: the run's trainer.precision (bf16 autocast for bf16-mixed, the default); 32: float32")
    args = parser.parse_args(argv)
    with exit_on_user_error():
        meta = read_transforms(args.poses)  # a bad poses file fails before the run is loaded
        system, cfg, ckpt = load_system(args.run, args.checkpoint)
        run_dir = Path(cfg.paths.output_dir)
        width = args.width or meta.get("w") or _training_width(run_dir)
        height = args.height or meta.get("h") or width
        out = args.out or run_dir / "novel_views" / Path(args.poses).stem
        precision = str(cfg.trainer.get("precision") or "32") if args.precision == "run" else "32"
        with torch.no_grad():
            written = render_poses(system, args.poses, out, int(width), int(height), precision)
    print(f"wrote {len(written)} views ({width}x{height}, rgb + depth, precision {precision}) to {out}")
    return 0


def _training_width(run_dir: str | Path) -> int | None:
    metrics = Path(run_dir) / "metrics.json"
    if metrics.is_file():
        width = json.loads(metrics.read_text()).get("image_size", [None, None])[1]
        if width:
            return int(width)
    return None


if __name__ == "__main__":
    sys.exit(main())
