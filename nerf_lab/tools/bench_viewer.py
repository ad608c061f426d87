"""What the live viewer costs: ``python -m nerf_lab.tools.bench_viewer frames RUN... `` and
``python -m nerf_lab.tools.bench_viewer training [TRAIN_OVERRIDES...]``.

``frames``: each run's viewer frame time at the preview and the refined size (``--preview-size``,
``--refined-size``; the viewer's defaults), the median over ``--frames`` cameras on an orbit through the
training cameras' centre, rendered as the viewer renders them (the run's precision, its occupancy grid), plus
the JPEG encoding that sends a frame.

``training``: train rays/s over the fit's wall time (which counts the viewer's frames; ``cost.rays_per_s``, over
the steps' own time, does not) of one config with ``callbacks.viewer`` off and on, alternately ``--repeats`` times
each in this process, with a simulated page on the viewer that moves its camera after every step (so a frame is
always owed; its frames are encoded and broadcast as to a page). Prints each run's rays/s, the medians and their
ratio. Both print the machine.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path


def frame_times(run: str | Path, n_frames: int, preview_size: int, refined_size: int) -> dict:
    """Median seconds of a viewer frame (render + picture + JPEG) at each size for ``run``."""
    from nerf_lab.engine.cameras import orbit_path
    from nerf_lab.tools.view import open_view
    from nerf_lab.training.viewer import vertical_fov, viewer_from_pose

    view = open_view(run, port=0, preview_size=preview_size, refined_size=refined_size)
    try:
        poses = orbit_path(view.poses.float(), n_frames + 1)[1:]
        fov, aspect = vertical_fov(view.intrinsics[0], view.height), view.width / view.height
        view.render_frame(*viewer_from_pose(poses[0]), fov, aspect, preview_size)  # warm-up (and the depth range)
        result = {}
        for level, size in (("preview", preview_size), ("refined", refined_size)):
            seconds = []
            for pose in poses:
                start = time.perf_counter()
                image, _ = view.render_frame(*viewer_from_pose(pose), fov, aspect, size)
                view.server.scene.set_background_image(image, format="jpeg", jpeg_quality=90)  # as a page is sent it
                seconds.append(time.perf_counter() - start)
            result[level] = {"size": list(image.shape[:2]), "median_ms": 1000 * statistics.median(seconds),
                             "rays": int(image.shape[0] * image.shape[1])}
        return result
    finally:
        view.close()


class MovingPage:
    """A page on a :class:`~nerf_lab.training.viewer.LiveView` whose camera orbits a little after every step
    (a Lightning callback; put it before the viewer's). Its frames go to the server's scene (encoded and
    broadcast as a page's are)."""

    def __init__(self) -> None:
        import lightning.pytorch as pl

        outer = self

        class _Callback(pl.Callback):
            def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
                outer.step(trainer)

        self.callback = _Callback()
        self.state = None

    def step(self, trainer) -> None:
        from types import SimpleNamespace

        from nerf_lab.training.viewer import ClientState, LiveViewer, vertical_fov, viewer_from_pose

        viewer = next((c for c in trainer.callbacks if isinstance(c, LiveViewer)), None)
        if viewer is None or viewer.view is None:
            return
        view = viewer.view
        if self.state is None:
            wxyz, position = viewer_from_pose(view.poses[0])
            camera = SimpleNamespace(wxyz=wxyz, position=position, fov=vertical_fov(view.intrinsics[0], view.height),
                                     aspect=view.width / view.height, image_width=640, image_height=480)
            client = SimpleNamespace(client_id=-1, camera=camera, scene=view.server.scene)
            self.state = ClientState(client)
            with view._lock:
                view._clients[-1] = self.state
        self.state.client.camera.position = self.state.client.camera.position * 0.999 + 0.001
        with view._lock:
            self.state.version += 1
            self.state.moved_at = time.monotonic()


def training_cost(overrides: list[str], repeats: int) -> dict:
    """Train rays/s with the viewer off and on (a moving page), alternately ``repeats`` times each."""
    import tempfile

    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from omegaconf import OmegaConf

    from nerf_lab.training import run as run_module

    conf = Path(__file__).resolve().parents[2] / "conf"
    rays = {"off": [], "on": []}
    frames = []
    with tempfile.TemporaryDirectory() as scratch:
        for k in range(repeats):
            for mode in ("off", "on"):
                GlobalHydra.instance().clear()
                extra = ["callbacks.viewer.enabled=true", "callbacks.viewer.port=0"] if mode == "on" else []
                with initialize_config_dir(str(conf), version_base="1.3"):
                    cfg = compose("train", overrides=[*overrides, *extra, "system.turntable_frames=0",
                                                      f"paths.output_dir={scratch}/{mode}{k}"])
                OmegaConf.set_struct(cfg, False)
                page = MovingPage()
                original = run_module.build_callbacks

                def with_page(*args, **kwargs):
                    return [page.callback, *original(*args, **kwargs)]

                run_module.build_callbacks = with_page
                try:
                    metrics, objects = run_module.train(cfg)
                finally:
                    run_module.build_callbacks = original
                cost = metrics["cost"]  # over the fit's wall time: the viewer's frames count (its steps' rays/s do not)
                rays[mode].append(cost["rays_trained"] / cost["train_wall_s"])
                if mode == "on":
                    viewer = next(c for c in objects["trainer"].callbacks if c.__class__.__name__ == "LiveViewer")
                    frames.append({"render_s": round(viewer.render_seconds, 2),
                                   "train_s": metrics["cost"].get("train_wall_s"),
                                   "frames": {level: len(s) for level, s in viewer.frame_seconds.items()},
                                   "median_ms": {level: round(1000 * statistics.median(s)) if s else None
                                                 for level, s in viewer.frame_seconds.items()}})
                print(f"  viewer {mode}: {rays[mode][-1]:,.0f} rays/s over the fit's wall time", flush=True)
    off, on = statistics.median(rays["off"]), statistics.median(rays["on"])
    return {"rays_per_s": rays, "median_off": off, "median_on": on, "ratio_on_off": on / off, "viewer": frames}


def main(argv: list[str] | None = None) -> int:
    from nerf_lab.training.console import quiet_libraries
    from nerf_lab.training.machine import machine_info

    quiet_libraries()

    parser = argparse.ArgumentParser(prog="python -m nerf_lab.tools.bench_viewer", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="what", required=True)
    frames = sub.add_parser("frames", help="viewer frame times of trained runs")
    frames.add_argument("runs", nargs="+")
    frames.add_argument("--frames", type=int, default=9)
    frames.add_argument("--preview-size", type=int, default=96)
    frames.add_argument("--refined-size", type=int, default=320)
    training = sub.add_parser("training", help="train rays/s with callbacks.viewer off and on")
    training.add_argument("overrides", nargs="*", help="train.py overrides (e.g. trainer.max_steps=300)")
    training.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args(argv)
    print("machine:", machine_info())
    if args.what == "frames":
        for run in args.runs:
            result = frame_times(run, args.frames, args.preview_size, args.refined_size)
            cells = "  ".join(f"{level} {r['size'][1]}x{r['size'][0]}: {r['median_ms']:.0f} ms"
                              for level, r in result.items())
            print(f"{run}: {cells}", flush=True)
        return 0
    result = training_cost(args.overrides, args.repeats)
    print(f"median rays/s: viewer off {result['median_off']:,.0f}, on {result['median_on']:,.0f}; "
          f"ratio on/off {result['ratio_on_off']:.3f}; viewer render seconds {result['viewer']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
