"""Real captures (LLFF, COLMAP, nerfstudio's ``transforms.json``): the structure every reader returns, the
normalisation of their cameras, and the loading of their images into the :class:`~nerf_lab.data.blender.ViewSet`
the rest of nerf_lab trains on.

A reader (``nerf_lab.data.llff.read_llff``, ``nerf_lab.data.colmap.read_colmap``,
``nerf_lab.data.nerfstudio.read_nerfstudio``) parses a capture's camera files only and returns a
:class:`Capture`: the poses already converted to OpenGL camera-to-world (the Blender convention: the camera
looks down −z, +y up) and normalised into nerf_lab's world by a similarity ``world_from_file``; intrinsics
(fx, fy, cx, cy) at the files' resolution; OpenCV distortion coefficients where the cameras have any; the
image paths; the split; the depth bounds. :func:`load_capture_split` then reads one split's images,
undistorts them, resizes them to the working width (the intrinsics scaled alike) and returns a ViewSet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from nerf_lab.data.blender import DatasetFormatError, ViewSet
from nerf_lab.errors import UserInputError

#: The kinds of scene a capture can be (``data.scene_type``): ``forward`` (LLFF's forward-facing captures:
#: the cameras face one way, the scene is rendered in NDC), ``360`` (the cameras go around the scene, whose
#: background is the whole world), ``object`` (an object inside a known box on a known background: the
#: Blender scenes).
SCENE_TYPES = ("forward", "360", "object")
#: :func:`classify_scene`: a capture is ``360`` when some camera looks more than this far (degrees) from the
#: cameras' mean viewing direction: its rays would point backwards in the recentred frame, where NDC needs
#: every ray to go towards −z.
MAX_FORWARD_ANGLE_DEG = 90.0
#: ... or when the mean resultant length of the cameras' unit viewing directions (1: all parallel, 0: they
#: cancel) is below this, cos 45°: the cameras look in directions spread around the scene (an orbit at
#: elevations of 15-60° gives about 0.6, LLFF's forward captures above 0.95).
MIN_FORWARD_RESULTANT = math.cos(math.radians(45.0))
#: The depth range of a 360° capture normalised to cameras at radius 1 (:func:`normalise_orbit`): from just
#: in front of the lens to far enough that the contracted background is all of it (nerfstudio's 0.05 / 1000).
UNBOUNDED_NEAR, UNBOUNDED_FAR = 0.05, 1000.0


@dataclass
class Capture:
    """A real capture's cameras, read from its files and normalised; its pixels are read by
    :func:`load_capture_split`.

    Attributes:
        poses: (n, 4, 4) float64 camera-to-world, OpenGL convention, in nerf_lab's world
            (``world_from_file`` applied; rotation blocks orthonormal).
        intrinsics: (n, 4) float64 (fx, fy, cx, cy) in pixels of the image files as they are on disk
            (``height`` × ``width``), principal point from the top-left corner (a centred camera has
            cx = W/2).
        height, width: the image files' size (all views one size).
        image_paths: n paths, in the order of ``poses``.
        splits: ``train``, ``val``, ``test`` -> indices into the n views.
        near, far: depth bounds of the scene along the camera's −z axis, in nerf_lab's world units (for a
            forward scene: the NDC near plane is at ``near``).
        scene_type: one of :data:`SCENE_TYPES`, what the reader found (``forward`` / ``360``).
        world_from_file: (4, 4) float64 similarity ``s·R | t`` that maps a point of the files' world to
            nerf_lab's world (``x = world_from_file @ x_file``); a pose maps as
            ``world_from_file @ c2w_file`` with its rotation block divided by ``s``.
        distortion: (n, 5) float64 OpenCV coefficients (k1, k2, p1, p2, k3) per view, or None when every
            camera is a pinhole; images are undistorted at load.
        source: the file the cameras came from (for messages).
    """

    poses: Tensor
    intrinsics: Tensor
    height: int
    width: int
    image_paths: list[Path]
    splits: dict[str, list[int]]
    near: float
    far: float
    scene_type: str
    world_from_file: Tensor = field(default_factory=lambda: torch.eye(4, dtype=torch.float64))
    distortion: Tensor | None = None
    source: Path | None = None


def whole_number(key: str, value, low: int, allow_none: bool = False) -> int | None:
    """``value`` as an int >= ``low`` (None passes when ``allow_none``), else a :class:`UserInputError` naming
    ``key``: a reader option from the command line may be any YAML value (``abc``, ``1.5``, ``true``)."""
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or \
            int(value) != value or value < low:
        raise UserInputError(f"{key} must be a whole number >= {low}{' or null' if allow_none else ''}, got {value!r}")
    return int(value)


def dir_name(key: str, value) -> str | None:
    """A dir option (``images_dir=images_4``; ``sparse_dir=0`` arrives from YAML as the integer 0) as a string."""
    if value is None or isinstance(value, (str, int)) and not isinstance(value, bool):
        return None if value is None else str(value)
    raise UserInputError(f"{key} must be a dir name, got {value!r}")


def holdout_split(n: int, every: int = 8) -> dict[str, list[int]]:
    """LLFF's split (``data.llffhold``): every ``every``-th view (0, every, 2·every, …) held out for testing
    and validation, the others trained on; ``every`` = 0 trains and tests on all views."""
    every = whole_number("data.llffhold", every, 0)
    test = list(range(0, n, every)) if every > 0 else list(range(n))
    train = [k for k in range(n) if k not in set(test)] if every > 0 else list(range(n))
    return {"train": train, "val": list(test), "test": list(test)}


def similarity(scale: float, rotation: Tensor, translation: Tensor) -> Tensor:
    """The (4, 4) float64 matrix ``x -> scale · rotation @ x + translation``."""
    m = torch.eye(4, dtype=torch.float64)
    m[:3, :3] = float(scale) * rotation.to(torch.float64)
    m[:3, 3] = translation.to(torch.float64)
    return m


def similarity_scale(world_from_file: Tensor) -> float:
    """The scale ``s`` of a similarity ``s·R | t``."""
    return float(torch.linalg.det(world_from_file[:3, :3].to(torch.float64)).abs() ** (1.0 / 3.0))


def apply_to_poses(world_from_file: Tensor, poses: Tensor) -> Tensor:
    """Camera-to-world poses (n, 4, 4) of the files' world mapped into nerf_lab's world by the similarity
    ``world_from_file``: centres mapped as points, rotation blocks rotated (the scale divided out)."""
    m = world_from_file.to(torch.float64)
    out = m @ poses.to(torch.float64)
    out[:, :3, :3] /= similarity_scale(m)
    return out


def normalise_orbit(poses: Tensor, radius: float = 1.0) -> Tensor:
    """The similarity (4, 4) that normalises a 360° capture whose cameras look inwards (nerfstudio's
    ``auto_orient_and_center_poses`` with ``up``, then scaled): "up" (+z) is the mean of the cameras' up
    vectors (their +y axes), the centre the point nearest to every camera's optical axis, and the scale puts
    the cameras at mean distance ``radius`` from it.

    Args:
        poses: (n, 4, 4) float64 camera-to-world, OpenGL convention, in the files' world.
    """
    poses = poses.to(torch.float64)
    centres, forward = poses[:, :3, 3], -poses[:, :3, 2]
    up = poses[:, :3, 1].mean(0)
    up = up / up.norm().clamp_min(1e-12)
    rotation = _rotation_taking(up, torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64))
    # the point nearest to all optical axes: sum_i (I - d_i d_i^T) (x - c_i) = 0
    projectors = torch.eye(3, dtype=torch.float64) - forward[:, :, None] * forward[:, None, :]
    lhs, rhs = projectors.sum(0), (projectors @ centres[:, :, None]).sum(0)[:, 0]
    centre = torch.linalg.lstsq(lhs, rhs).solution if torch.linalg.matrix_rank(lhs) == 3 else centres.mean(0)
    distance = (centres - centre).norm(dim=-1).mean()
    scale = float(radius / distance.clamp_min(1e-12))
    return similarity(scale, rotation, -scale * (rotation @ centre))


def _rotation_taking(a: Tensor, b: Tensor) -> Tensor:
    """The rotation (3, 3) that takes unit vector ``a`` to unit vector ``b`` (Rodrigues)."""
    v, c = torch.linalg.cross(a, b), float(a @ b)
    if c < -1 + 1e-12:  # opposite: a half-turn about any axis perpendicular to a
        axis = torch.linalg.cross(a, torch.tensor([1.0, 0.0, 0.0], dtype=a.dtype))
        if axis.norm() < 1e-6:
            axis = torch.linalg.cross(a, torch.tensor([0.0, 1.0, 0.0], dtype=a.dtype))
        axis = axis / axis.norm()
        return 2 * axis[:, None] * axis[None, :] - torch.eye(3, dtype=a.dtype)
    vx = torch.tensor([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]], dtype=a.dtype)
    return torch.eye(3, dtype=a.dtype) + vx + vx @ vx / (1 + c)


def classify_scene(poses: Tensor) -> str:
    """``forward`` or ``360``, from the cameras' viewing directions ``d_i`` (their −z axes, unit) alone.

    ``360`` when the cameras do not all face one way: some ``d_i`` is more than
    :data:`MAX_FORWARD_ANGLE_DEG` (90°) from their mean direction (NDC impossible: that camera looks
    backwards in the recentred frame), or the mean resultant length ``|mean(d_i)|`` is below
    :data:`MIN_FORWARD_RESULTANT` (cos 45°: the directions spread around the scene, as an orbit's do even when
    every camera looks down at it from above and no single one is 90° off); else ``forward``.

    Args:
        poses: (n, 4, 4) or (n, 3, 4) camera-to-world, OpenGL columns.
    """
    forward = -poses[:, :3, 2].to(torch.float64)
    forward = forward / forward.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    mean = forward.mean(0)
    resultant = float(mean.norm())
    if resultant < MIN_FORWARD_RESULTANT:
        return "360"
    cosines = forward @ (mean / resultant)
    if float(cosines.min()) < math.cos(math.radians(MAX_FORWARD_ANGLE_DEG)):
        return "360"
    return "forward"


def check_finite(values: np.ndarray | Tensor, where: str, what: str) -> None:
    """A :class:`DatasetFormatError` naming ``where`` when ``values`` holds a nan or an infinity."""
    array = values.numpy() if isinstance(values, Tensor) else np.asarray(values)
    bad = ~np.isfinite(array)
    if bad.any():
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        raise DatasetFormatError(f"{where}: {what} holds a non-finite value ({array[first]} at index {first}), "
                                 f"expected finite numbers")


def load_capture_split(capture: Capture, split: str, resolution: int | None = None,
                       background: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> ViewSet:
    """One split of a capture as a :class:`ViewSet`: its images read (RGB, or RGBA blended onto
    ``background``), undistorted to the pinhole of their intrinsics where the capture has distortion
    (:func:`nerf_lab.data.distortion.undistort_images`), resized so that the width is ``resolution`` (None:
    the files' size), the intrinsics scaled alike; one full-size image in memory at a time.

    Returns a ViewSet with ``images`` (n, H, W, 3), ``alphas`` (n, H, W) (1 where the file has no alpha),
    ``poses`` (n, 4, 4) float32, ``intrinsics`` (n, 4) float64 at the working size, ``focal`` the first
    view's fx."""
    from nerf_lab.data.blender import blend_and_resize, read_image, target_size

    if split not in capture.splits:
        raise DatasetFormatError(f"{capture.source}: the capture has no '{split}' split (it has "
                                 f"{sorted(capture.splits)})")
    index = capture.splits[split]
    if not index:
        raise DatasetFormatError(f"{capture.source}: the '{split}' split is empty: with data.llffhold=k every k-th "
                                 f"view is held out; {len(capture.image_paths)} views in all")
    out_h, out_w = target_size(capture.height, capture.width, resolution)
    images = torch.empty(len(index), out_h, out_w, 3)
    alphas = torch.empty(len(index), out_h, out_w)
    bg = np.asarray(background, dtype=np.float32)
    intrinsics = capture.intrinsics[index].clone()
    for row, k in enumerate(index):
        path = capture.image_paths[k]
        where = f"{capture.source}: view {k}"
        if not path.is_file():
            raise DatasetFormatError(f"{where}: image {path} not found")
        rgba = read_image(path, where)
        if rgba.shape[:2] != (capture.height, capture.width):
            raise DatasetFormatError(f"{where}: image {path} is {rgba.shape[1]}x{rgba.shape[0]} pixels, expected "
                                     f"{capture.width}x{capture.height} like the capture's other images")
        if capture.distortion is not None and bool(capture.distortion[k].abs().max() > 0):
            from nerf_lab.data.distortion import undistort_images

            undistorted, _ = undistort_images(torch.from_numpy(rgba)[None], capture.intrinsics[k][None],
                                              capture.distortion[k][None])
            rgba = undistorted[0].numpy()
        blend_and_resize(rgba, bg, images[row], alphas[row])
    from nerf_lab.engine.cameras import scale_intrinsics

    intrinsics = scale_intrinsics(intrinsics, out_w / capture.width, out_h / capture.height)
    return ViewSet(poses=capture.poses[index].float(), height=out_h, width=out_w, focal=float(intrinsics[0, 0]),
                   images=images, alphas=alphas, names=[capture.image_paths[k].stem for k in index],
                   intrinsics=intrinsics)


def capture_settings(capture: Capture, resolution: int | None, ndc: bool | str = "auto",
                     scene_type: str = "auto") -> dict:
    """What a run takes from a capture for its ``auto`` settings: ``near``, ``far`` (in NDC 0 and 1),
    ``ndc`` (the :class:`~nerf_lab.engine.cameras.NDCCamera` fields at the working resolution, or None; ``auto``:
    on for a forward scene), ``scene_type``, ``aabb`` (the box the samples lie in: NDC's cube, or ±far about
    the origin) and ``background`` (black: a photo has no known background). ``scene_type``: ``auto`` takes
    the reader's finding, else one of :data:`SCENE_TYPES`."""
    from nerf_lab.engine.cameras import scale_intrinsics
    from nerf_lab.data.blender import target_size

    scene_type = str(scene_type)  # data.scene_type=360 on the command line arrives as the integer 360
    if scene_type != "auto" and scene_type not in SCENE_TYPES:
        raise UserInputError(f"data.scene_type must be auto or one of {', '.join(SCENE_TYPES)}, got {scene_type!r}")
    kind = capture.scene_type if scene_type == "auto" else scene_type
    use_ndc = kind == "forward" if ndc == "auto" else bool(ndc)
    out_h, out_w = target_size(capture.height, capture.width, resolution)
    settings = {"scene_type": kind, "background": [0.0, 0.0, 0.0], "use_viewdirs": True}
    if use_ndc:
        k = scale_intrinsics(capture.intrinsics[0], out_w / capture.width, out_h / capture.height)
        settings.update(near=0.0, far=1.0, aabb=[-1.0, -1.0, -1.0, 1.0, 1.0, 1.0], contraction=False,
                        ndc={"fx": float(k[0]), "fy": float(k[1]), "width": int(out_w), "height": int(out_h),
                             "near_plane": 1.0})
    elif kind == "360":  # unbounded: everything beyond the cameras' unit cube contracted into [-2, 2]^3
        settings.update(near=UNBOUNDED_NEAR, far=UNBOUNDED_FAR, aabb=[-2.0, -2.0, -2.0, 2.0, 2.0, 2.0],
                        contraction=True, ndc=None)
    else:
        half = float(capture.far)
        settings.update(near=float(capture.near), far=float(capture.far), aabb=[-half] * 3 + [half] * 3,
                        contraction=False, ndc=None)
    return settings
