"""Look around a trained run in the browser: ``python -m nerf_lab.tools.view RUN [--port 8080]``, then open the
address it prints. The page shows the run's scene from wherever the mouse puts the camera (drag to orbit,
right-drag to pan, scroll to zoom): a low-resolution frame at once while the camera moves (``--preview-size``
pixels on its longest side), a sharper one when it stops (``--refined-size``); rgb, depth or opacity from the
panel; the training cameras as frustums. Works for every model (the MLP presets, the occupancy grid, the hash
grid) and for forward-facing captures rendered in NDC. Needs the viewer extra: ``pip install -e '.[viewer]'``.

The same view of a run while it trains: ``python train.py callbacks.viewer=true`` (``conf/callbacks/viewer.yaml``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from nerf_lab.tools.user_errors import exit_on_user_error
from nerf_lab.training.allocator import apply_run_setting
from nerf_lab.training.saved_runs import load_system, precision_context
from nerf_lab.training.viewer import LiveView, check_listen, check_view_options, require_viser


def open_view(run: str | Path, checkpoint: str | Path | None = None, host: str = "127.0.0.1", port: int = 8080,
              preview_size: int = 96, refined_size: int = 320, precision: str = "run",
              settle_seconds: float = 0.3) -> LiveView:
    """A :class:`~nerf_lab.training.viewer.LiveView` of a run's weights (its last checkpoint, or ``checkpoint``)
    rendering in a thread of its own, under the run's precision (``precision="run"``) or float32 (``"32"``)."""
    from hydra.utils import instantiate

    from nerf_lab.engine.cameras import as_intrinsics

    require_viser()  # before the run is loaded: a missing extra is the first thing said
    system, cfg, _ = load_system(run, checkpoint)
    apply_run_setting(cfg)
    run_precision = str(cfg.trainer.get("precision") or "32") if precision == "run" else "32"
    datamodule = instantiate(cfg.data)  # the training cameras, from the run's data
    datamodule.prepare_data()
    datamodule.setup("fit")
    views = datamodule.train_views
    model = system.model

    def render(origins, directions):
        with precision_context(run_precision, system.device.type):
            return model.render_views(origins.to(system.device), directions.to(system.device))

    view = LiveView(render, views.poses, as_intrinsics(views.cameras, views.height, views.width), views.height,
                    views.width, host=host, port=port, preview_size=preview_size, refined_size=refined_size,
                    settle_seconds=settle_seconds, fallback_range=(model.sampling.near, model.sampling.far),
                    title=Path(cfg.paths.output_dir).name)
    view.start_rendering()
    return view


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m nerf_lab.tools.view", description=__doc__.split("\n\n")[0])
    parser.add_argument("run", help="a run dir written by train.py (holds .hydra/ and checkpoints/), or a .ckpt inside one")
    parser.add_argument("--checkpoint", help="checkpoint file (default: <run>/checkpoints/last.ckpt)")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1; 0.0.0.0 for "
                        "other machines)")
    parser.add_argument("--port", type=int, default=8080, help="port (default 8080; the next free one if taken)")
    parser.add_argument("--preview-size", type=int, default=96, help="longest side in pixels while the camera moves")
    parser.add_argument("--refined-size", type=int, default=320, help="longest side in pixels once it stops")
    parser.add_argument("--precision", choices=["run", "32"], default="run",
                        help="run: the run's trainer.precision (the default); 32: float32")
    args = parser.parse_args(argv)
    if not 0 <= args.port <= 65535:
        parser.error(f"--port must be in 0..65535, got {args.port}")
    with exit_on_user_error():
        check_view_options(args.preview_size, args.refined_size, 0.0)  # before the run loads
        check_listen(args.host)
        view = open_view(args.run, args.checkpoint, args.host, args.port, args.preview_size, args.refined_size,
                         args.precision)
    print(f"viewer of {args.run} at {view.address}  (Ctrl-C to stop)", flush=True)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        view.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
