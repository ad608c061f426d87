"""Render novel views of a trained run: ``python -m nerf_lab.tools.render RUN_DIR POSES_JSON [--out DIR]``, or
along a camera path made from the run's training cameras: ``python -m nerf_lab.tools.render RUN_DIR --path spiral``
(LLFF's spiral, for forward-facing captures) or ``--path orbit`` (a turntable, for 360° captures and object
scenes), ``--frames 120``: each frame's PNGs, an animated GIF of the path (``path.gif``, rgb | depth, at
``--fps``, default 30), the path's poses (``poses.json``, nerfstudio's intrinsics ``fl_x fl_y cx cy w h`` beside
Blender's ``camera_angle_x``) and a summary (``path.json``: seconds per frame, the files).

``POSES_JSON`` is Blender-format (``camera_angle_x`` and ``frames[*].transform_matrix``); it may hold poses
only, with no images. Optional ``w``/``h`` fields give the image size; otherwise the run's training
resolution is used. Writes ``<stem>_rgb.png`` and ``<stem>_depth.png`` per pose, and ``depth.json`` with
the depth colour map's range and the seconds each view took. Renders under the run's own precision
(``trainer.precision``: bf16 autocast for a ``bf16-mixed`` run, as its test pass did; ``--precision 32``
renders in float32), and through the run's occupancy grid where it has one.

``--video`` also writes an H.264 MP4 of the frames (rgb | depth, as ``path.gif``): ``path.mp4`` for ``--path``,
``<poses stem>.mp4`` for a poses json (its frames in the file's order); ``--fps`` (default: 30 for a path, the
run's ``system.video_fps`` for a poses json) and ``--quality`` (imageio's 0-10, default the run's
``system.video_quality``) set it (:func:`nerf_lab.visualize.save_mp4`: an odd size is padded to even).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import torch
from torch import Tensor

from nerf_lab.training.allocator import apply_run_setting
from nerf_lab.engine.cameras import focal_from_fov, rays_from_pose
from nerf_lab.tools.user_errors import exit_on_user_error
from nerf_lab.data.blender import read_transforms
from nerf_lab.errors import UserInputError
from nerf_lab.training.saved_runs import load_system, precision_context


def render_poses(system, poses_json: str | Path, out_dir: str | Path, width: int | None = None,
                 height: int | None = None, precision: str | None = None,
                 video: tuple[float, float] | None = None) -> list[Path]:
    """Render every frame of a Blender-format poses file, under ``precision`` (a run's ``trainer.precision``;
    None: float32); with ``video=(fps, quality)`` also ``<poses stem>.mp4``, each frame (H, 2W, 3) the colour
    beside its colour-mapped depth, in the file's order. Returns the rgb PNG paths written."""
    from nerf_lab.visualize import beside_depth, save_depth_png, save_mp4, save_png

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
            out = system.model.render_views(origins, directions)
        seconds.append(round(time.perf_counter() - start, 3))
        renders.append((Path(frame.get("file_path", f"r_{k}")).name or f"r_{k}", out))
    hits = torch.cat([out["depth"][out["opacity"] > 0.5] for _, out in renders])
    depth_range = (float(hits.min()), float(hits.max())) if hits.numel() else (system.model.sampling.near, system.model.sampling.far)
    written = []
    for stem, out in renders:
        save_png(out_dir / f"{stem}_rgb.png", out["rgb"])
        save_depth_png(out_dir / f"{stem}_depth.png", out["depth"], out["opacity"], depth_range)
        written.append(out_dir / f"{stem}_rgb.png")
    mp4 = f"{poses_json.stem}.mp4" if video is not None else None
    if mp4 is not None:
        save_mp4(out_dir / mp4, [beside_depth(out, depth_range) for _, out in renders], *video)
    (out_dir / "depth.json").write_text(json.dumps({"depth_png_range": list(depth_range), "colormap": "turbo",
                                                    "precision": str(precision or "32"), "seconds_per_view": seconds,
                                                    "mp4": mp4, "fps": video[0] if video else None,
                                                    "mp4_quality": video[1] if video else None}))
    return written


PATHS = ("spiral", "orbit")


def path_cameras(cfg, kind: str, n_frames: int) -> tuple[Tensor, Tensor, int, int]:
    """The camera path ``kind`` (:data:`PATHS`) for a run's data (``cfg.data``, read again: its training
    cameras): poses (n_frames, 4, 4), the first training view's intrinsics (4,) at the working resolution,
    height, width. ``spiral`` needs a capture's depth bounds (a real capture's reader); ``orbit`` circles the
    origin (a 360° capture is normalised about it, an object scene is built about it)."""
    from hydra.utils import instantiate

    from nerf_lab.engine.cameras import as_intrinsics, orbit_path, spiral_path

    datamodule = instantiate(cfg.data)
    datamodule.prepare_data()
    datamodule.setup("fit")
    views = datamodule.train_views
    camera = as_intrinsics(views.camera(0), views.height, views.width)
    if kind == "orbit":
        return orbit_path(views.poses, n_frames), camera, views.height, views.width
    capture = datamodule.capture
    if capture is None:
        raise UserInputError("--path spiral is LLFF's path for a forward-facing capture (data=llff, colmap or "
                             "nerfstudio); use --path orbit for this run's scene")
    return spiral_path(views.poses, capture.near, capture.far, n_frames), camera, views.height, views.width


def render_path(system, poses: Tensor, camera: Tensor, height: int, width: int, out_dir: str | Path,
                precision: str | None = None, fps: float = 30.0, video_quality: float | None = None) -> dict:
    """Render a camera path: ``frame_<k>_rgb.png`` and ``frame_<k>_depth.png`` per pose, ``path.gif``
    (rgb | depth, each frame (H, 2W, 3)) at ``fps``, with ``video_quality`` (imageio's 0-10) also ``path.mp4``
    of the same frames at ``fps``, ``poses.json``; returns the summary written to ``path.json`` (frames,
    seconds and field evaluations per ray per frame, the files)."""
    from tqdm import tqdm

    from nerf_lab.files import write_text_atomically
    from nerf_lab.visualize import beside_depth, save_depth_png, save_gif, save_mp4, save_png

    out_dir = Path(out_dir)
    renders, seconds, samples = [], [], []
    for pose in tqdm(poses, desc="path", unit="frame", leave=False):
        origins, directions = rays_from_pose(pose, height, width, camera)
        start = time.perf_counter()
        with precision_context(precision, system.device.type):
            out = system.model.render_views(origins.to(system.device), directions.to(system.device))
        seconds.append(round(time.perf_counter() - start, 3))
        samples.append(round(float(out["samples_per_ray"]), 2))
        renders.append({k: v.float().cpu() for k, v in out.items() if k in ("rgb", "depth", "opacity")})
    hits = torch.cat([r["depth"][r["opacity"] > 0.5] for r in renders])
    depth_range = (float(hits.min()), float(hits.max())) if hits.numel() else (system.model.sampling.near, system.model.sampling.far)
    frames = []
    for k, r in enumerate(renders):
        save_png(out_dir / f"frame_{k:03d}_rgb.png", r["rgb"])
        save_depth_png(out_dir / f"frame_{k:03d}_depth.png", r["depth"], r["opacity"], depth_range)
        frames.append(beside_depth(r, depth_range))
    save_gif(out_dir / "path.gif", frames, fps=fps)
    if video_quality is not None:
        save_mp4(out_dir / "path.mp4", frames, fps, video_quality)
    fx, fy, cx, cy = (float(v) for v in camera)
    poses_json = {"camera_angle_x": 2 * math.atan(0.5 * width / fx), "fl_x": fx, "fl_y": fy, "cx": cx, "cy": cy,
                  "w": width, "h": height,
                  "frames": [{"file_path": f"frame_{k:03d}_rgb", "transform_matrix": pose.tolist()}
                             for k, pose in enumerate(poses.to(torch.float64))]}
    write_text_atomically(out_dir / "poses.json", json.dumps(poses_json, indent=1))
    summary = {"frames": len(renders), "size": [height, width], "seconds_per_frame": seconds,
               "seconds_total": round(sum(seconds), 3), "samples_per_ray": samples, "depth_png_range": list(depth_range),
               "precision": str(precision or "32"), "video": "path.gif", "fps": fps,
               "mp4": "path.mp4" if video_quality is not None else None, "mp4_quality": video_quality,
               "poses": "poses.json"}
    write_text_atomically(out_dir / "path.json", json.dumps(summary, indent=1))
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m nerf_lab.tools.render", description=__doc__.split("\n\n")[0])
    parser.add_argument("run", help="a run dir written by train.py (holds .hydra/ and checkpoints/), or a .ckpt inside one")
    parser.add_argument("poses", nargs="?", help="a Blender-format transforms json (poses only is fine); or --path")
    parser.add_argument("--path", choices=PATHS, help="render a camera path made from the run's training cameras "
                        "instead: spiral (forward-facing captures) or orbit (360° captures, object scenes)")
    parser.add_argument("--frames", type=int, default=120, help="frames of --path (default 120)")
    parser.add_argument("--out", help="output dir (default: <run>/novel_views/<poses file stem>)")
    parser.add_argument("--checkpoint", help="checkpoint file (default: <run>/checkpoints/last.ckpt)")
    parser.add_argument("--width", type=int, help="image width (default: the json's 'w', else the run's training width)")
    parser.add_argument("--height", type=int, help="image height (default: the json's 'h', else square)")
    parser.add_argument("--precision", choices=["run", "32"], default="run",
                        help="run: the run's trainer.precision (bf16 autocast for bf16-mixed, the default); 32: float32")
    parser.add_argument("--video", action="store_true", help="also an H.264 MP4 of the frames (rgb | depth): "
                        "path.mp4 for --path, <poses stem>.mp4 for a poses json")
    parser.add_argument("--fps", type=float, help="frames per second of --path's path.gif and of --video (default: 30 "
                        "for --path; the run's system.video_fps, else 24, for a poses json)")
    parser.add_argument("--quality", type=float, help="--video's quality on imageio's 0-10 scale, 10 best (default: "
                        "the run's system.video_quality, else 8)")
    args = parser.parse_args(argv)
    if (args.poses is None) == (args.path is None):
        parser.error("give a poses json or --path spiral|orbit (one of them)")
    if args.path is not None:
        if args.frames < 1:
            parser.error(f"--frames must be >= 1, got {args.frames}")
        with exit_on_user_error():
            _check_video_flags(args)  # before the run is loaded
            system, cfg, ckpt = load_system(args.run, args.checkpoint)
            apply_run_setting(cfg)  # memory set up as training did, so that a render's time is the test pass's
            run_dir = Path(cfg.paths.output_dir)
            out = args.out or run_dir / "novel_views" / args.path
            precision = str(cfg.trainer.get("precision") or "32") if args.precision == "run" else "32"
            poses, camera, height, width = path_cameras(cfg, args.path, args.frames)
            fps = args.fps if args.fps is not None else 30.0
            quality = _run_video_quality(system, args) if args.video else None
            with torch.no_grad():
                summary = render_path(system, poses, camera, height, width, out, precision, fps, quality)
        videos = " and ".join(name for name in (summary["video"], summary["mp4"]) if name)
        print(f"wrote a {args.path} of {summary['frames']} frames ({width}x{height}, rgb + depth, "
              f"{summary['seconds_total']:.1f} s) and {videos} ({fps:g} fps) to {out}")
        return 0
    with exit_on_user_error():
        _check_video_flags(args)
        meta = read_transforms(args.poses)  # a bad poses file fails before the run is loaded
        system, cfg, ckpt = load_system(args.run, args.checkpoint)
        apply_run_setting(cfg)
        run_dir = Path(cfg.paths.output_dir)
        width = args.width or meta.get("w") or _training_width(run_dir)  # None: an interrupted run, no size
        height = args.height or meta.get("h") or width
        out = args.out or run_dir / "novel_views" / Path(args.poses).stem
        precision = str(cfg.trainer.get("precision") or "32") if args.precision == "run" else "32"
        video = None
        if args.video:
            video = (args.fps if args.fps is not None else float(getattr(system, "video_fps", 24.0)),
                     _run_video_quality(system, args))
        with torch.no_grad():  # an unknown size is render_poses's one-line error
            written = render_poses(system, args.poses, out, width and int(width), height and int(height), precision,
                                   video)
    made = f" and {Path(args.poses).stem}.mp4 ({video[0]:g} fps)" if video else ""
    print(f"wrote {len(written)} views ({width}x{height}, rgb + depth, precision {precision}){made} to {out}")
    return 0


def _check_video_flags(args) -> None:
    """``--fps`` and ``--quality``, where given, as :func:`nerf_lab.visualize.save_mp4` takes them (one line
    otherwise), before anything is loaded or rendered."""
    from nerf_lab.visualize import check_video

    check_video(30.0 if args.fps is None else args.fps, 8.0 if args.quality is None else args.quality,
                "--fps", "--quality")


def _run_video_quality(system, args) -> float:
    """``--quality``, else the run's ``system.video_quality`` (8 for a run from before it had one)."""
    return args.quality if args.quality is not None else float(getattr(system, "video_quality", 8.0))


def _training_width(run_dir: str | Path) -> int | None:
    """The run's test width from its metrics.json; None where it has none (an interrupted or failed run, or
    a record that is not one: rendering does not need it)."""
    from nerf_lab.errors import UserInputError
    from nerf_lab.training.record import read_record

    try:
        record = read_record(run_dir)
    except UserInputError:
        return None
    return record["image_size"][1] if record is not None and record["status"] == "ok" else None

if __name__ == "__main__":
    sys.exit(main())
