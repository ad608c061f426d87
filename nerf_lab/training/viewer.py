"""A live view of a radiance field in the browser, through viser (``pip install -e '.[viewer]'``).

:class:`LiveView` serves a web page that shows the scene from wherever the browser's camera is: a frame at
``preview_size`` pixels (its longest side) as soon as the camera moves, and one at ``refined_size`` once the
camera has stood still for ``settle_seconds``; rgb, depth or opacity, chosen on the page; the training cameras
drawn as frustums. It renders nothing by itself: whoever owns the model calls :meth:`LiveView.render_due` — the
viewer's own thread in ``python -m nerf_lab.tools.view RUN`` (:meth:`LiveView.start_rendering`), or the training
loop between steps in :class:`LiveViewer` (``callbacks.viewer=true``), which renders on the current weights only
while rendering has taken less than ``max_share`` of the training time, so that it cannot slow training by
more than that.

Cameras: viser's are OpenCV's (+Z forward, +Y down, ``wxyz`` the camera-to-world rotation, vertical ``fov``);
the engine's are OpenGL's (-Z forward, +Y up): :func:`pose_from_viewer` and :func:`viewer_from_pose` convert.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import lightning.pytorch as pl
import numpy as np
import torch
from torch import Tensor

from nerf_lab.engine.cameras import rays_from_pose
from nerf_lab.errors import UserInputError
from nerf_lab.visualize import depth_to_rgb, to_uint8

log = logging.getLogger(__name__)

#: What the page can show.
OUTPUTS = ("rgb", "depth", "opacity")
#: OpenGL camera axes (x right, y up, looking down -z) -> OpenCV's (x right, y down, looking down +z).
_GL_TO_CV = torch.diag(torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64))


def require_viser():
    """The viser module, or a one-line :class:`UserInputError` naming the extra to install."""
    try:
        import viser
    except ImportError:
        raise UserInputError("the live viewer needs the viser package: pip install -e '.[viewer]'") from None
    return viser


def check_view_options(preview_size: int, refined_size: int, settle_seconds: float) -> None:
    """The frame sizes (whole numbers of pixels >= 8) and the settle time (>= 0 s), or a one-line error."""
    for name, value in (("preview size", preview_size), ("refined size", refined_size)):
        if not float(value).is_integer() or value < 8:
            raise UserInputError(f"the viewer's {name} must be a whole number of pixels >= 8, got {value}")
    if not settle_seconds >= 0:
        raise UserInputError(f"the viewer's settle time must be >= 0 seconds, got {settle_seconds}")


def check_listen(host: str) -> None:
    """That this machine can listen on ``host``, or a one-line error (viser itself would try port after port
    for ever on an address that is not this machine's)."""
    import socket

    try:
        family = socket.getaddrinfo(host, None)[0][0]
        with socket.socket(family, socket.SOCK_STREAM) as probe:
            probe.bind((host, 0))
    except OSError as err:
        raise UserInputError(f"the viewer cannot listen on {host}: {err.strerror or err}") from None


def pose_from_viewer(wxyz, position) -> Tensor:
    """A viser camera (``wxyz`` (4,) its camera-to-world rotation, OpenCV axes; ``position`` (3,)) as the engine's
    camera-to-world matrix (4, 4) float64 (OpenGL axes)."""
    w, x, y, z = (float(v) for v in wxyz)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    rotation_cv = torch.tensor([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]], dtype=torch.float64)
    pose = torch.eye(4, dtype=torch.float64)
    pose[:3, :3] = rotation_cv @ _GL_TO_CV
    pose[:3, 3] = torch.as_tensor(np.asarray(position, dtype=np.float64))
    return pose


def viewer_from_pose(pose: Tensor) -> tuple[np.ndarray, np.ndarray]:
    """The engine's camera-to-world (4, 4) or (3, 4) as viser's (``wxyz`` (4,), ``position`` (3,)): the inverse of
    :func:`pose_from_viewer`."""
    r = (pose[:3, :3].to(torch.float64) @ _GL_TO_CV).numpy()
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = (0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s)
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = ((r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s)
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = ((r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = ((r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s)
    return np.asarray(q, dtype=np.float64), pose[:3, 3].to(torch.float64).numpy().copy()


def frame_camera(fov: float, aspect: float, longest_side: int) -> tuple[int, int, Tensor]:
    """A frame's (height, width, intrinsics (4,) float64 fx fy cx cy) for a camera of vertical field of view
    ``fov`` (radians) and ``aspect`` = width / height, its longest side ``longest_side`` pixels, square pixels."""
    if aspect >= 1.0:
        width, height = longest_side, max(1, round(longest_side / aspect))
    else:
        height, width = longest_side, max(1, round(longest_side * aspect))
    focal = 0.5 * height / math.tan(0.5 * fov)
    return height, width, torch.tensor([focal, focal, 0.5 * width, 0.5 * height], dtype=torch.float64)


def vertical_fov(intrinsics: Tensor, height: int) -> float:
    """The vertical field of view (radians) of a camera with intrinsics (4,) fx fy cx cy and ``height`` pixels."""
    return 2.0 * math.atan(0.5 * height / float(intrinsics[1]))


def picture(out: dict[str, Tensor], output: str, depth_range: tuple[float, float]) -> np.ndarray:
    """A render ({"rgb" (H, W, 3), "depth" (H, W), "opacity" (H, W)}) as the uint8 (H, W, 3) picture of ``output``:
    the colour, the depth colour-mapped over ``depth_range`` (turbo; white where opacity < 0.5), or the opacity."""
    if output == "rgb":
        return to_uint8(out["rgb"].float())
    if output == "depth":
        return to_uint8(depth_to_rgb(out["depth"].float(), out["opacity"].float(), depth_range))
    return to_uint8(out["opacity"].float()[..., None].expand(*out["opacity"].shape, 3))


@dataclass
class ClientState:
    """One browser tab: the version of its camera (one more at each move), when it last moved, and the
    versions its preview and refined frames were rendered at."""

    client: object
    version: int = 0
    moved_at: float = 0.0
    preview_version: int = -1
    refined_version: int = -1


class LiveView:
    """A viser server showing a radiance field from each browser's camera.

    Args:
        render: ``render(origins, directions)`` for rays (H, W, 3) -> {"rgb" (H, W, 3), "depth", "opacity" (H, W)}.
        poses: (n, 4, 4) the training cameras' camera-to-world (drawn as frustums; the first is where a new
            tab's camera starts).
        intrinsics: (n, 4) or (4,) their fx fy cx cy at ``height`` x ``width``.
        host, port: where to serve (port 0: a free one).
        preview_size, refined_size: the longest side in pixels of a frame while the camera moves, and once it
            has stood still for ``settle_seconds``.
        depth_range: the depth colour map's range (None: the first training view's rendered depth where it is
            opaque, else ``fallback_range``).
    """

    def __init__(self, render: Callable[[Tensor, Tensor], dict[str, Tensor]], poses: Tensor, intrinsics: Tensor,
                 height: int, width: int, host: str = "127.0.0.1", port: int = 8080, preview_size: int = 96,
                 refined_size: int = 320, settle_seconds: float = 0.3, depth_range: tuple[float, float] | None = None,
                 fallback_range: tuple[float, float] = (0.0, 1.0), title: str = "nerf_lab") -> None:
        check_view_options(preview_size, refined_size, settle_seconds)
        viser = require_viser()
        check_listen(host)
        self._render = render
        self.poses = poses.to(torch.float64)
        self.intrinsics = intrinsics.to(torch.float64).expand(len(poses), 4) if intrinsics.dim() == 1 \
            else intrinsics.to(torch.float64)
        self.height, self.width = int(height), int(width)
        self.preview_size, self.refined_size = int(preview_size), int(refined_size)
        self.settle_seconds = float(settle_seconds)
        self.fallback_range = fallback_range
        self.depth_range = depth_range
        self.output = "rgb"
        self.frame_seconds: dict[str, list[float]] = {"preview": [], "refined": []}  # each frame's, by level
        self.frames_sent = 0
        self.last_image: np.ndarray | None = None  # the last frame sent
        self._clients: dict[int, ClientState] = {}
        self._lock = threading.Lock()  # the client table
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.server = viser.ViserServer(host=host, port=port, label=title, verbose=False)  # a taken port: the next
        self._draw_scene()
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)

    # ------------------------------------------------------------------ the page
    @property
    def port(self) -> int:
        return int(self.server.get_port())

    @property
    def address(self) -> str:
        host = self.server.get_host()
        return f"http://{'localhost' if host in ('0.0.0.0', '127.0.0.1', '') else host}:{self.port}"

    def _draw_scene(self) -> None:
        """The up direction (the cameras' mean up), the training cameras' frustums, the first camera as the
        start, and the page's controls."""
        up = self.poses[:, :3, 1].mean(0)
        up = up / up.norm().clamp_min(1e-9)
        self.server.scene.set_up_direction(tuple(float(v) for v in up))
        centres = self.poses[:, :3, 3]
        spread = float((centres - centres.mean(0)).norm(dim=-1).max()) if len(centres) > 1 else 1.0
        scale = 0.03 * max(spread, 1e-3)
        self.frustums = []
        for k, (pose, k_intrinsics) in enumerate(zip(self.poses, self.intrinsics)):
            wxyz, position = viewer_from_pose(pose)
            self.frustums.append(self.server.scene.add_camera_frustum(
                f"/training_cameras/{k:03d}", fov=vertical_fov(k_intrinsics, self.height),
                aspect=self.width / self.height, scale=scale, thickness=0.02 * scale, color=(60, 110, 200),
                wxyz=wxyz, position=position))
        start = self.server.initial_camera  # a step behind the first training camera, looking where it looks
        forward = -self.poses[0, :3, 2].numpy()
        position = self.poses[0, :3, 3].numpy() - 2.0 * scale * forward
        start.position = position
        start.look_at = position + forward * max(spread, 1.0)
        start.up = up.numpy()
        start.fov = vertical_fov(self.intrinsics[0], self.height)
        gui = self.server.gui
        self.output_choice = gui.add_dropdown("Show", OUTPUTS, initial_value="rgb")
        self.output_choice.on_update(lambda _: self._set_output(self.output_choice.value))
        self.frustums_shown = gui.add_checkbox("Training cameras", initial_value=True)

        @self.frustums_shown.on_update
        def _(_) -> None:
            for frustum in self.frustums:
                frustum.visible = self.frustums_shown.value

        self.status = gui.add_markdown("Waiting for the first frame ...")

    def _set_output(self, output: str) -> None:
        self.output = output
        with self._lock:
            for state in self._clients.values():
                state.version += 1
                state.moved_at = 0.0  # a new output is not a move: refine at once
        self._wake.set()

    def _connect(self, client) -> None:
        state = ClientState(client, version=0, moved_at=time.monotonic())
        with self._lock:
            self._clients[client.client_id] = state

        @client.camera.on_update
        def _(_camera) -> None:
            with self._lock:
                state.version += 1
                state.moved_at = time.monotonic()
            self._wake.set()

        self._wake.set()

    def _disconnect(self, client) -> None:
        with self._lock:
            self._clients.pop(client.client_id, None)

    # ------------------------------------------------------------------ rendering
    def due(self) -> list[tuple[ClientState, str, int]]:
        """(client, level, camera version) of each frame owed now: a preview where the camera moved since the last
        one, a refined frame where it has stood still for ``settle_seconds`` since."""
        now, owed = time.monotonic(), []
        with self._lock:
            for state in self._clients.values():
                if state.version > state.preview_version and state.version > state.refined_version:
                    owed.append((state, "preview", state.version))
                elif state.version > state.refined_version and now - state.moved_at >= self.settle_seconds:
                    owed.append((state, "refined", state.version))
        return owed

    def render_due(self) -> float:
        """Render and send every frame :meth:`due` owes, in the calling thread (the one that may use the model).
        Returns the seconds it took."""
        start = time.perf_counter()
        for state, level, version in self.due():
            camera = state.client.camera
            if camera.image_width <= 0 or camera.image_height <= 0:  # no camera message from the page yet
                continue
            size = self.preview_size if level == "preview" else self.refined_size
            image, seconds = self.render_frame(camera.wxyz, camera.position, camera.fov, camera.aspect, size)
            state.client.scene.set_background_image(image, format="jpeg", jpeg_quality=90)
            self.frame_seconds[level].append(seconds)
            self.frames_sent += 1
            self.last_image = image
            with self._lock:
                if level == "preview":
                    state.preview_version = version
                else:
                    state.refined_version = version
            self.status.content = (f"{self.output} · {image.shape[1]}×{image.shape[0]} in {1000 * seconds:.0f} ms "
                                   f"({level})")
        return time.perf_counter() - start

    @torch.no_grad()
    def render_frame(self, wxyz, position, fov: float, aspect: float, longest_side: int) -> tuple[np.ndarray, float]:
        """The picture (H, W, 3) uint8 of the current output from a viser camera, and the seconds it took."""
        start = time.perf_counter()
        height, width, intrinsics = frame_camera(float(fov), float(aspect), longest_side)
        origins, directions = rays_from_pose(pose_from_viewer(wxyz, position), height, width, intrinsics)
        out = self._render(origins, directions)
        if self.depth_range is None:
            self.depth_range = self.first_view_depth_range()
        image = picture(out, self.output, self.depth_range)
        return image, time.perf_counter() - start

    @torch.no_grad()
    def first_view_depth_range(self) -> tuple[float, float]:
        """The rendered depth's extent where opaque, from the first training camera at preview size."""
        wxyz, position = viewer_from_pose(self.poses[0])
        height, width, intrinsics = frame_camera(vertical_fov(self.intrinsics[0], self.height),
                                                 self.width / self.height, self.preview_size)
        out = self._render(*rays_from_pose(pose_from_viewer(wxyz, position), height, width, intrinsics))
        hits = out["depth"].float()[out["opacity"].float() > 0.5]
        if hits.numel() == 0:
            return self.fallback_range
        lo, hi = float(hits.min()), float(hits.max())
        return (lo, hi if hi > lo else lo + 1e-3)

    def start_rendering(self) -> None:
        """Render in a thread of the viewer's own until :meth:`close` (for a model nothing else uses)."""

        def loop() -> None:
            while not self._stop.is_set():
                self._wake.wait(timeout=max(self.settle_seconds / 2, 0.02))
                self._wake.clear()
                try:
                    self.render_due()
                except Exception:  # noqa: BLE001 - a failed frame is logged; the page goes on
                    log.exception("the viewer failed to render a frame")

        self._thread = threading.Thread(target=loop, name="nerf_lab-viewer", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
        self.server.stop()


class LiveViewer(pl.Callback):
    """``callbacks.viewer=true``: a :class:`LiveView` of the weights being trained, served from the start of fit.

    Frames are rendered in the training loop after a step (no race with the optimiser), and only while the
    viewer's rendering has taken less than ``max_share`` of the time since fit started: a page watching the run
    slows training by at most about that share (a frame's time rounds it up once); with no page open it costs
    nothing but a check per step. Rank 0 alone serves under DDP."""

    def __init__(self, host: str = "127.0.0.1", port: int = 8080, preview_size: int = 64, refined_size: int = 200,
                 settle_seconds: float = 0.5, max_share: float = 0.03) -> None:
        if not 0.0 < max_share <= 1.0:
            raise UserInputError(f"callbacks.viewer.max_share must be in (0, 1], got {max_share}")
        require_viser()
        self.options = {"host": host, "port": port, "preview_size": preview_size, "refined_size": refined_size,
                        "settle_seconds": settle_seconds}
        self.max_share = float(max_share)
        self.view: LiveView | None = None
        self.render_seconds = 0.0
        self.frame_seconds: dict[str, list[float]] = {}  # the frames of the last fit, by level (kept after it)
        self._fit_start = 0.0

    def on_fit_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if not trainer.is_global_zero or self.view is not None:
            return
        views = trainer.datamodule.train_views
        from nerf_lab.engine.cameras import as_intrinsics

        intrinsics = as_intrinsics(views.cameras, views.height, views.width)
        model = pl_module.model

        def render(origins: Tensor, directions: Tensor) -> dict[str, Tensor]:
            with trainer.precision_plugin.forward_context():
                return model.render_views(origins.to(pl_module.device), directions.to(pl_module.device))

        self.view = LiveView(render, views.poses, intrinsics, views.height, views.width,
                             fallback_range=(model.sampling.near, model.sampling.far), **self.options)
        self._fit_start = time.perf_counter()
        log.info("live viewer of the training run at %s", self.view.address)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if self.view is None:
            return
        elapsed = time.perf_counter() - self._fit_start
        if self.render_seconds > self.max_share * elapsed or not self.view.due():
            return
        was_training = pl_module.model.training
        pl_module.model.eval()
        try:
            self.render_seconds += self.view.render_due()
        finally:
            pl_module.model.train(was_training)

    def teardown(self, trainer, pl_module, stage: str) -> None:
        if self.view is not None and stage == "fit":
            self.frame_seconds = self.view.frame_seconds
            self.view.close()
            self.view = None
