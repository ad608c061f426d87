"""The LightningDataModule: posed images → shuffled ray batches (or pixel patches) for training, whole
images for validation and test."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

import lightning.pytorch as pl
import torch
from torch import Tensor
from torch.utils.data import DataLoader, Dataset

from nerf_lab.engine.cameras import pixel_rays, rays_from_pose, spherical_pose
from nerf_lab.data.blender import ViewSet, load_split
from nerf_lab.engine.device import rank_and_world
from nerf_lab.errors import UserInputError
from nerf_lab.seeding import PRECROP_RAYS, RAY_ORDER, batches_trained, derived_seed, run_seed


def view_rays(views: ViewSet) -> tuple[Tensor, Tensor]:
    """Rays of every pixel of every view, all held at once (for a consumer that needs every ray; training
    batches compute theirs from pixel indices, :func:`flat_pixel_rays`). Returns origins, directions:
    (n, H, W, 3)."""
    pairs = [rays_from_pose(pose, views.height, views.width, views.camera(k)) for k, pose in enumerate(views.poses)]
    return torch.stack([o for o, _ in pairs]), torch.stack([d for _, d in pairs])


def flat_pixel_rays(views: ViewSet, index: Tensor) -> tuple[Tensor, Tensor]:
    """The rays of some pixels of ``views``, computed for those pixels only: ``view_rays(views)`` flattened
    to (n * H * W, 3) and indexed by ``index``, to float32 round-off.

    Args:
        index: (k,) int64 flat pixel indices into the (n, H, W) pixels, row-major: ``(view * H + row) * W + col``.

    Returns:
        origins, directions: (k, 3) float32.
    """
    pixels = views.height * views.width
    view, within = index.div(pixels, rounding_mode="floor"), index.remainder(pixels)
    row, col = within.div(views.width, rounding_mode="floor"), within.remainder(views.width)
    return pixel_rays(views.poses, view, row, col, views.height, views.width, views.cameras)


class RayBatches(Dataset):
    """Indexed by a *list* of ray indices (use with a BatchSampler): returns those rays as one batch.

    A ray index is a flat pixel index into the training views' (n, H, W) pixels, row-major. ``views``: the
    training views; their ``images`` (n, H, W, 3) are the ``rgb`` targets, and a batch's ``origins`` and
    ``directions`` are computed from its pixel indices and the views' poses and focal when it is fetched
    (:func:`flat_pixel_rays`; every ray's are not stored).

    ``extras``: more per-ray targets (e.g. a teacher's ``teacher_rgb``), each (n_rays, ...) or image-shaped.
    ``novel``: rays without ground truth (``origins``, ``directions`` and the same extras): a share
    ``novel_fraction`` of each batch is drawn from them (torch's global generator) and put after the
    training rays; the batch's ``n_gt`` says how many rows have ``rgb``."""

    def __init__(self, views: ViewSet, extras: dict[str, Tensor] | None = None,
                 novel: dict[str, Tensor] | None = None, novel_fraction: float = 0.0) -> None:
        self.views, self.rgb = views, views.images.reshape(-1, 3)
        n = self.rgb.shape[0]
        self.extras = {k: v.reshape(n, -1).squeeze(-1) for k, v in (extras or {}).items()}
        self.novel = None
        if novel is not None and novel_fraction > 0:
            m = novel["origins"].reshape(-1, 3).shape[0]
            self.novel = {k: novel[k].reshape(m, -1).squeeze(-1) for k in ("origins", "directions", *self.extras)}
        self.novel_fraction = novel_fraction

    def __len__(self) -> int:
        return self.rgb.shape[0]

    def __getitem__(self, index: list[int] | tuple[list[int], bool]) -> dict[str, Tensor]:
        startup = False
        if isinstance(index, tuple):  # (rows, whether they are a start-up batch): RayBatchSampler's items
            index, startup = index
        return {**self._rays(index), "startup": bool(startup)}

    def _rays(self, index: list[int]) -> dict[str, Tensor]:
        idx = torch.as_tensor(index, dtype=torch.int64)
        if self.novel is None:
            origins, directions = flat_pixel_rays(self.views, idx)
            batch = {"origins": origins, "directions": directions, "rgb": self.rgb[idx]}
            return {**batch, **{k: v[idx] for k, v in self.extras.items()}}
        n_novel = int(round(len(index) * self.novel_fraction))
        idx = idx[: len(index) - n_novel]
        pick = torch.randint(self.novel["origins"].shape[0], (n_novel,))
        origins, directions = flat_pixel_rays(self.views, idx)
        batch = {"origins": torch.cat([origins, self.novel["origins"][pick]]),
                 "directions": torch.cat([directions, self.novel["directions"][pick]]),
                 "rgb": self.rgb[idx], "n_gt": idx.numel()}
        return {**batch, **{k: torch.cat([v[idx], self.novel[k][pick]]) for k, v in self.extras.items()}}


class PatchBatches(Dataset):
    """``n_patches`` random P×P pixel patches from random training views per item, for losses that need
    image structure (SSIM), drawn from torch's global generator (seeded by the run's seed). Returned rays
    are laid out (n_patches * P * P) in row-major patch order.

    ``views``: the training views; their ``images`` (n, H, W, 3) are the ``rgb`` targets, and the patches'
    ``origins`` and ``directions`` are computed from the pixels cut and the views' poses and focal
    (:func:`~nerf_lab.engine.cameras.pixel_rays`). ``extras`` (image-shaped, (n, H, W, ...)) are cut at the same
    pixels. With ``novel`` views (``origins``, ``directions`` and the extras, (m, H, W, ...)), each patch
    comes from a novel view with probability ``novel_fraction``; those patches follow the training ones
    and ``n_gt`` counts the rows with ``rgb``."""

    def __init__(self, views: ViewSet, patch_size: int, n_patches: int, n_batches: int,
                 extras: dict[str, Tensor] | None = None, novel: dict[str, Tensor] | None = None,
                 novel_fraction: float = 0.0, precrop_frac: float = 1.0) -> None:
        n, height, width, _ = views.images.shape
        if patch_size > min(height, width):
            raise ValueError(f"patch_size {patch_size} exceeds the image size {height}x{width}")
        self.views, self.rgb = views, views.images
        # a start-up batch's patches lie inside the central precrop_frac of their views (as far as they fit)
        self.precrop_frac = float(precrop_frac)
        self.patch_size, self.n_patches, self.n_batches = patch_size, n_patches, n_batches
        self.extras = dict(extras or {})
        self.novel = novel if novel is not None and novel_fraction > 0 else None
        self.novel_fraction = novel_fraction

    def __len__(self) -> int:
        return self.n_batches

    def _pixels(self, n_views: int, height: int, width: int, count: int,
                frac: float = 1.0) -> tuple[Tensor, Tensor, Tensor]:
        """``count`` random patches: their pixels' (view, row, col) indices, each (count, P, P) int64. With
        ``frac`` < 1 the patches lie inside the central ``frac`` × ``frac`` of the views (or, where a patch is
        larger than that, are centred on it)."""
        view = torch.randint(n_views, (count,))
        top = torch.randint(*self._span(height, frac), (count,))
        left = torch.randint(*self._span(width, frac), (count,))
        offs = torch.arange(self.patch_size)
        rows = (top[:, None] + offs)[:, :, None].expand(-1, -1, self.patch_size)
        cols = (left[:, None] + offs)[:, None, :].expand(-1, self.patch_size, -1)
        return view[:, None, None].expand_as(rows), rows, cols

    def _span(self, size: int, frac: float) -> tuple[int, int]:
        """[low, high) of a patch's first row (or column) in an image ``size`` long: anywhere, or inside
        the central ``frac`` of it."""
        if frac >= 1.0:
            return 0, size - self.patch_size + 1
        crop = max(self.patch_size, round(size * frac))
        low = (size - crop) // 2
        return low, low + crop - self.patch_size + 1

    @staticmethod
    def _cut(images: dict[str, Tensor], pixels: tuple[Tensor, Tensor, Tensor]) -> dict[str, Tensor]:
        """(n, H, W, ...) images at (count, P, P) pixels → (count * P * P, ...) each."""
        v, rows, cols = pixels
        return {k: x[v, rows, cols].reshape(v.numel(), *x.shape[3:]) for k, x in images.items()}

    def __getitem__(self, k: int | tuple[int, bool]) -> dict[str, Tensor]:
        startup = False
        if isinstance(k, tuple):  # (step, whether it is a start-up batch): StepSampler's items
            k, startup = k
        n_novel = 0
        if self.novel is not None:
            n_novel = int((torch.rand(self.n_patches) < self.novel_fraction).sum())
        views = self.views
        pixels = self._pixels(self.rgb.shape[0], views.height, views.width, self.n_patches - n_novel,
                              self.precrop_frac if startup else 1.0)
        train = self._cut({"rgb": self.rgb, **self.extras}, pixels)
        v, rows, cols = (p.reshape(-1) for p in pixels)
        origins, directions = pixel_rays(views.poses, v, rows, cols, views.height, views.width, views.cameras)
        train = {"origins": origins, "directions": directions, **train}
        batch = {**train, "patch_size": self.patch_size, "startup": bool(startup)}
        if self.novel is None:
            return batch
        keys = ("origins", "directions", *self.extras)
        m, height, width = self.novel["origins"].shape[:3]
        novel = self._cut({key: self.novel[key] for key in keys}, self._pixels(m, height, width, n_novel))
        batch.update({key: torch.cat([train[key], novel[key]]) for key in keys})
        batch["n_gt"] = train["rgb"].shape[0]
        return batch


class ImageViews(Dataset):
    """One whole view per item: rays (H, W, 3), computed when the item is fetched, and, when the split has
    images, rgb/alpha/depth (and ``rgb_enhanced``, the images through a preprocessing transform, when
    given)."""

    def __init__(self, views: ViewSet, enhanced: Tensor | None = None) -> None:
        self.views, self.enhanced = views, enhanced

    def __len__(self) -> int:
        return self.views.poses.shape[0]

    def __getitem__(self, i: int) -> dict[str, Tensor]:
        views = self.views
        origins, directions = rays_from_pose(views.poses[i], views.height, views.width, views.camera(i))
        item = {"origins": origins, "directions": directions, "index": i}
        if self.views.images is not None:
            item["rgb"], item["alpha"] = self.views.images[i], self.views.alphas[i]
        if self.enhanced is not None:
            item["rgb_enhanced"] = self.enhanced[i]
        if self.views.depths is not None:
            item["depth"] = self.views.depths[i]
        return item


def central_ray_indices(n_views: int, height: int, width: int, frac: float) -> Tensor:
    """Flat indices (into n_views × height × width rays, row-major) of the central ``frac`` × ``frac`` of
    every view (NeRF's ``precrop_frac``). Returns (n,) int64."""
    ch, cw = max(1, round(height * frac)), max(1, round(width * frac))
    top, left = (height - ch) // 2, (width - cw) // 2
    rows = torch.arange(top, top + ch)[:, None] * width + torch.arange(left, left + cw)[None, :]
    return (torch.arange(n_views)[:, None] * (height * width) + rows.reshape(1, -1)).reshape(-1)


class StartupPhase:
    """The start-up of a run: its first ``steps`` steps, ended sooner where ``seconds`` of wall clock have
    passed since its first batch was drawn (a time-budgeted run's share of its budget). Its batches are NeRF's
    precrop (the central part of each view) and its loss is ``system.model.startup_loss``.

    Which steps it covers is decided once, as the steps are drawn: the first step drawn after the clock has
    run out ends it (``end``), and it stays ended. Without ``seconds`` it is the first ``steps`` steps, a
    function of the step alone."""

    def __init__(self, steps: int, seconds: float | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        self.steps, self.seconds, self.clock = int(steps), seconds, clock
        self.end: int | None = 0 if self.steps <= 0 else (self.steps if seconds is None else None)
        self._start: float | None = None

    def active(self, step: int) -> bool:
        """Whether step ``step`` (counted from 0) is a start-up step."""
        if self.end is None:
            now = self.clock()
            self._start = now if self._start is None else self._start
            if step >= self.steps or now - self._start >= self.seconds:
                self.end = min(step, self.steps)
        return step < self.end if self.end is not None else True

    @property
    def end_step(self) -> int:
        """The first step after the start-up (``steps`` while it is still on)."""
        return self.steps if self.end is None else self.end


class StepSampler(torch.utils.data.Sampler):
    """``(step, start-up?)`` for each of ``n_batches`` steps of an epoch, counted from the step the trainer
    has reached (``step_source``): what :class:`PatchBatches` draws each batch from."""

    def __init__(self, n_batches: int, startup: StartupPhase | None = None,
                 step_source: Callable[[], int] | None = None) -> None:
        self.n_batches, self.startup, self.step_source, self.step = n_batches, startup, step_source, 0

    def __len__(self) -> int:
        return self.n_batches

    def __iter__(self):
        if self.step_source is not None:
            self.step = int(self.step_source())
        for _ in range(self.n_batches):
            step, self.step = self.step, self.step + 1
            yield step, self.startup is not None and self.startup.active(step)


class RayBatchSampler(torch.utils.data.Sampler):
    """Index lists of ``batch_size`` rays per step, each with whether it is a start-up batch: a permutation
    of all rays per pass over them, except that the start-up's steps (the first ``precrop_steps``, or fewer
    where ``precrop_seconds`` of wall clock pass first: :class:`StartupPhase`) draw from ``precrop`` indices
    only (with replacement), as NeRF's ``precrop_iters``. Items are ``(indices, start-up?)``.

    The batch of step ``s`` is a function of (run seed, ``s``) alone: each ``iter`` starts at the step
    ``step_source()`` says has been reached (the trainer's batches so far; ``start_step`` without one), so a
    run resumed from a checkpoint draws what the uninterrupted run would have, and does not crop again.

    Under DDP (``world_size`` processes) ``batch_size`` is the global batch: each step's batch is drawn as
    in one process and this process (``rank``) yields only its share, rows ``rank * k`` to
    ``(rank + 1) * k`` of it (:func:`rank_share`, ``k = batch_size / world_size``): the shares of a step
    are disjoint and together are the one-process batch."""

    def __init__(self, n_rays: int, batch_size: int, precrop: Tensor | None = None, precrop_steps: int = 0,
                 start_step: int = 0, step_source: Callable[[], int] | None = None, rank: int = 0,
                 world_size: int = 1, precrop_seconds: float | None = None) -> None:
        check_batch_split(batch_size, world_size)
        if not 0 <= rank < world_size:
            raise ValueError(f"rank {rank} is not one of the {world_size} processes")
        self.n_rays, self.batch_size = n_rays, batch_size
        self.precrop, self.precrop_steps, self.step = precrop, precrop_steps, start_step
        self.startup = StartupPhase(precrop_steps if precrop is not None else 0, precrop_seconds)
        self.step_source = step_source
        self.rank, self.world_size = rank, world_size
        self._order: tuple[int, int, Tensor] | None = None  # (seed, pass, permutation)

    def __len__(self) -> int:
        return self.n_rays // self.batch_size

    def order(self, seed: int, pass_index: int) -> Tensor:
        """The ray permutation of one pass over all rays."""
        if self._order is None or self._order[:2] != (seed, pass_index):
            gen = torch.Generator().manual_seed(derived_seed(seed, RAY_ORDER, pass_index))
            self._order = (seed, pass_index, torch.randperm(self.n_rays, generator=gen))
        return self._order[2]

    def batch(self, seed: int, step: int) -> list[int]:
        """The ray indices of step ``step``."""
        if self.startup.active(step):
            gen = torch.Generator().manual_seed(derived_seed(seed, PRECROP_RAYS, step))
            return self.precrop[torch.randint(self.precrop.numel(), (self.batch_size,), generator=gen)].tolist()
        pass_index, b = divmod(step - self.startup.end_step, len(self))
        return self.order(seed, pass_index)[b * self.batch_size:(b + 1) * self.batch_size].tolist()

    def __iter__(self):
        if self.step_source is not None:
            self.step = int(self.step_source())
        seed = run_seed()
        for _ in range(len(self)):
            step, self.step = self.step, self.step + 1  # counted when handed out: an abandoned iter resumes after it
            rows = self.batch(seed, step)
            yield rank_share(rows, self.rank, self.world_size), self.startup.active(step)


def check_batch_split(batch_size: int, world_size: int) -> None:
    """``data.batch_size`` (the global rays per step) must split into ``world_size`` equal shares: DDP
    averages the processes' gradients, which is the one-process gradient only when the shares are equal."""
    if world_size > 1 and batch_size % world_size:
        lower = batch_size // world_size * world_size
        use = f"{lower} or {lower + world_size}" if lower else f"{world_size}"
        raise UserInputError(f"data.batch_size={batch_size}: expected a multiple of the {world_size} DDP processes "
                             f"(trainer.devices x trainer.num_nodes), as every process trains an equal share of each "
                             f"step's batch; use {use}")


def rank_share(batch: list[int], rank: int, world_size: int) -> list[int]:
    """Process ``rank``'s share of a global batch: its ``rank``-th of ``world_size`` equal, contiguous slices."""
    if world_size == 1:
        return batch
    k = len(batch) // world_size
    return batch[rank * k:(rank + 1) * k]


class ViewShare(Dataset):
    """A process's share of a split's views under DDP: views ``rank``, ``rank + W``, ... of ``views``. A
    process with none of its own (fewer views than processes) gets view 0 marked ``padding``, which
    ``NeRFSystem.test_step`` skips: every process then runs the test loop, whose end gathers the records."""

    def __init__(self, views: Dataset, rank: int, world_size: int) -> None:
        self.views = views
        self.indices = list(range(rank, len(views), world_size))
        self.padding = not self.indices
        if self.padding:
            self.indices = [0]

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, k: int) -> dict:
        item = self.views[self.indices[k]]
        return {**item, "padding": True} if self.padding else item


def _unbatched(batch):
    return batch


class NeRFDataModule(pl.LightningDataModule):
    """Serves a Blender-format scene directory (``root``), a real capture (``root`` read by ``reader``:
    ``data=llff``, ``colmap``, ``nerfstudio``; :mod:`nerf_lab.data.captures`) or a simulated scene
    (``scene``, generated once into ``cache_dir``).

    Args:
        batch_size: rays per optimiser step (``batch_mode='rays'``).
        batch_mode: ``rays`` (shuffled over all pixels of all training views) or ``patches``
            (``n_patches`` patches of ``patch_size``² pixels; ``batch_size`` is then ignored).
        resolution: working image width in pixels (aspect kept); None keeps the files' size.
        precrop_steps, precrop_frac: for the first ``precrop_steps`` steps (the start-up), ray batches (and
            patches) come from the central ``precrop_frac`` of each training view (NeRF's
            ``precrop_iters``/``precrop_frac``): on a scene that is mostly background the object then fills
            more of each batch, which keeps early training out of the empty-scene collapse (docs/startup.md: Start-up).
            0 turns it off. ``auto`` in the config is resolved before this is built
            (:func:`nerf_lab.training.run.startup_length`).
        precrop_seconds: the start-up also ends once this much wall clock has passed (a time-budgeted run's
            share of its budget); None: steps alone.
    """

    def __init__(
        self,
        root: str | None = None,
        scene: str | None = None,
        cache_dir: str = ".cache/scenes",
        resolution: int | None = None,
        background: tuple[float, float, float] = (1.0, 1.0, 1.0),
        near: float = 2.0,
        far: float = 6.0,
        batch_size: int = 1024,
        batch_mode: str = "rays",
        patch_size: int = 32,
        n_patches: int = 1,
        val_views: int | None = None,
        test_views: int | None = None,
        precrop_steps: int = 0,
        precrop_frac: float = 0.5,
        precrop_seconds: float | None = None,
        preprocess=None,
        reader: Callable | None = None,
        ndc: dict | None = None,
        scene_type: str | None = None,
        contraction: bool | None = None,
    ) -> None:
        super().__init__()
        if (root is None) == (scene is None):
            raise UserInputError("give exactly one of data.root (a scene dir) or data.scene (a simulated scene)")
        # a real capture's reader (nerf_lab.data.captures: root -> Capture); None: the Blender format.
        # ndc, scene_type, contraction: what nerf_lab.training.run.derive_settings resolved from the capture (kept for
        # the record; the system samples from system.model.ndc and system.model.contract)
        self.reader, self.ndc, self.scene_type, self.contraction = reader, ndc, scene_type, contraction
        self.capture = None
        if batch_mode not in ("rays", "patches"):
            raise UserInputError(f"data.batch_mode must be 'rays' or 'patches', got {batch_mode!r}")
        self.root, self.scene, self.cache_dir = root, scene, cache_dir
        self.resolution, self.background = resolution, tuple(float(c) for c in background)
        self.near, self.far = float(near), float(far)
        self.batch_size, self.batch_mode = batch_size, batch_mode
        self.patch_size, self.n_patches = patch_size, n_patches
        self.val_views, self.test_views = val_views, test_views
        if not isinstance(precrop_steps, int) or precrop_steps < 0 or not 0 < precrop_frac <= 1 or \
                (precrop_seconds is not None and not precrop_seconds > 0):
            raise UserInputError(f"need data.precrop_steps >= 0 (or auto), 0 < data.precrop_frac <= 1 and "
                                 f"data.precrop_seconds > 0 or null, got {precrop_steps}, {precrop_frac}, {precrop_seconds}")
        self.precrop_frac = float(precrop_frac)
        self.use_startup(precrop_steps, precrop_seconds)
        self.splits: dict[str, ViewSet] = {}
        self.fingerprint: dict | None = None
        # a preprocessing transform (nerf_lab.data.contrast): training images go through it; val/test keep
        # their originals beside the transformed ones (self.enhanced)
        self.preprocess = preprocess or None
        self.enhanced: dict[str, Tensor] = {}
        self.clipped_fractions: dict[str, float] = {}
        # a distillation teacher's targets (nerf_lab.training.distill): image-shaped, served beside the ground truth
        self.teacher_targets: dict[str, Tensor] = {}
        self.novel_views: dict[str, Tensor] | None = None
        self.novel_fraction = 0.0

    @property
    def scene_dir(self) -> Path:
        if self.root is not None:
            return Path(self.root)
        from nerf_lab.data.simulator import ensure_scene
        from nerf_lab.data.scenes import load_scene_spec

        return ensure_scene(load_scene_spec(self.scene), self.cache_dir)

    def use_startup(self, precrop_steps: int, precrop_seconds: float | None = None) -> None:
        """The start-up the training batches follow from now on: ``precrop_steps`` steps, or fewer where
        ``precrop_seconds`` pass first (a collapse restart's remedy changes it; the views stay loaded)."""
        self.precrop_steps = int(precrop_steps or 0)
        self.precrop_seconds = None if precrop_seconds is None else float(precrop_seconds)

    def startup_summary(self) -> dict[str, int | float | None]:
        """The start-up as the batches follow it, for metrics.json (``nerf_lab.training.record``)."""
        return {"precrop_steps": self.precrop_steps, "precrop_seconds": self.precrop_seconds}

    def prepare_data(self) -> None:
        self._dir = self.scene_dir  # generates a simulated scene once, before any process reads it

    def setup(self, stage: str | None = None) -> None:
        if self.splits:
            return
        root = getattr(self, "_dir", None) or self.scene_dir
        if self.reader is not None:
            self.capture = self.reader(root)
        for split, limit in (("train", None), ("val", self.val_views), ("test", self.test_views)):
            if self.capture is not None:
                from nerf_lab.data.captures import load_capture_split

                views = load_capture_split(self.capture, split, self.resolution, self.background)
            else:
                views = load_split(root, split, self.resolution, self.background)
            if limit is not None:
                views = _first(views, limit)
            self.splits[split] = views
        train = self.splits["train"]
        from nerf_lab.data.fingerprint import data_fingerprint

        scene_hash = None
        if self.scene is not None:
            from nerf_lab.data.scenes import load_scene_spec
            from nerf_lab.data.simulator import scene_hash as spec_hash

            scene_hash = spec_hash(load_scene_spec(self.scene))
        self.fingerprint = data_fingerprint(train, scene_hash)  # of the data as it is, before any preprocessing
        if self.preprocess is not None:
            self.apply_preprocess()

    def apply_preprocess(self) -> None:
        """Send the training images through ``preprocess`` (after blending onto the background), keep the
        val/test originals and their transformed copies, and count the clipped values per split."""
        import dataclasses
        import logging

        transform = self.preprocess
        for split, views in self.splits.items():
            if views.images is None:
                continue
            clipped = transform.clipped(views.images)
            self.clipped_fractions[split] = int(clipped.sum()) / clipped.numel()  # exact: a count over a count
            if split == "test":  # pixels whose inverse cannot be exact: any channel clipped
                pixels = clipped.any(dim=-1)
                self.clipped_fractions["test_pixels"] = int(pixels.sum()) / pixels.numel()
            if split == "train" and bool(clipped.all()):
                raise UserInputError(f"preprocess.gain={transform.gain}, preprocess.bias={transform.bias} "
                                     f"(bias_scale {transform.bias_scale}) clips every pixel of the training images")
            if split == "train" and self.clipped_fractions[split] > transform.warn_clipped:
                logging.getLogger(__name__).warning(
                    "preprocess clips %.1f%% of the training images' values (above preprocess.warn_clipped=%g): "
                    "clipping destroys what the model could learn", 100 * self.clipped_fractions[split],
                    transform.warn_clipped)
            if split == "train":
                self.splits[split] = dataclasses.replace(views, images=transform.forward(views.images))
            else:
                self.enhanced[split] = transform.forward(views.images)

    def set_teacher_targets(self, train: dict[str, Tensor], novel: dict[str, Tensor] | None = None,
                            novel_fraction: float = 0.0) -> None:
        """Serve a teacher's renders beside the ground truth: ``train`` holds ``rgb`` (n, H, W, 3), ``depth``
        and ``opacity`` (n, H, W) at the training views' pixels; ``novel`` the same plus ``origins`` and
        ``directions`` (m, H, W, 3) of views without ground truth, a share ``novel_fraction`` of each batch.
        Batch keys: ``teacher_rgb``, ``teacher_depth``, ``teacher_opacity`` (and ``n_gt``)."""
        self.teacher_targets = {f"teacher_{k}": v for k, v in train.items() if k in ("rgb", "depth", "opacity")}
        self.novel_views = None
        if novel is not None and novel_fraction > 0:
            self.novel_views = {"origins": novel["origins"], "directions": novel["directions"],
                                **{f"teacher_{k}": novel[k] for k in ("rgb", "depth", "opacity")}}
        self.novel_fraction = float(novel_fraction) if self.novel_views is not None else 0.0

    @property
    def train_views(self) -> ViewSet:
        return self.splits["train"]

    def train_rays(self, index: Tensor) -> tuple[Tensor, Tensor]:
        """Origins and directions (k, 3) of the training rays at flat pixel indices ``index`` (k,) into the
        (n, H, W) training pixels (:func:`flat_pixel_rays`), as the batches serve them."""
        return flat_pixel_rays(self.train_views, index)

    def train_dataloader(self) -> DataLoader:
        views = self.train_views
        images = views.images
        if self.batch_mode == "patches":
            n_rays = images.shape[0] * images.shape[1] * images.shape[2]
            per_batch = self.n_patches * self.patch_size**2
            dataset = PatchBatches(views, self.patch_size, self.n_patches, max(1, n_rays // per_batch),
                                   self.teacher_targets, self.novel_views, self.novel_fraction, self.precrop_frac)
            trainer = getattr(self, "trainer", None)
            sampler = StepSampler(len(dataset), StartupPhase(self.precrop_steps, self.precrop_seconds),
                                  (lambda: batches_trained(trainer)) if trainer is not None else None)
            return DataLoader(dataset, sampler=sampler, batch_size=None, collate_fn=_unbatched)
        dataset = RayBatches(views, self.teacher_targets, self.novel_views, self.novel_fraction)
        n, height, width, _ = images.shape
        precrop = central_ray_indices(n, height, width, self.precrop_frac) if self.precrop_steps else None
        trainer = getattr(self, "trainer", None)
        rank, world_size = rank_and_world(trainer)
        self.check_world_size(world_size)
        sampler = RayBatchSampler(len(dataset), self.batch_size, precrop, self.precrop_steps,
                                  step_source=(lambda: batches_trained(trainer)) if trainer is not None else None,
                                  rank=rank, world_size=world_size, precrop_seconds=self.precrop_seconds)
        return DataLoader(dataset, sampler=sampler, batch_size=None, collate_fn=_unbatched)

    def check_world_size(self, world_size: int, novel_fraction: float | None = None) -> None:
        """What training with ``world_size`` DDP processes needs of the data (one line, a
        :class:`~nerf_lab.errors.UserInputError`): ``data.batch_size`` splits into equal shares, ray batches
        (every process would draw the same patches: their draws are not shared out), no distillation
        novel rays (each process would draw the same ones from its generator; ``novel_fraction``: the
        share a distillation will set, before it has)."""
        if world_size <= 1:
            return
        novel_fraction = self.novel_fraction if novel_fraction is None else novel_fraction

        if self.batch_mode != "rays":
            raise UserInputError(f"data.batch_mode={self.batch_mode} is not supported with {world_size} DDP processes "
                                 "(each would draw the same patches); use data.batch_mode=rays or trainer.devices=1")
        if novel_fraction > 0:
            raise UserInputError(f"distill.novel_fraction={novel_fraction:g} is not supported with {world_size} "
                                 "DDP processes (each would draw the same novel rays); use distill.novel_fraction=0 "
                                 "or trainer.devices=1")
        check_batch_split(self.batch_size, world_size)

    def _image_loader(self, split: str) -> DataLoader:
        return DataLoader(ImageViews(self.splits[split], self.enhanced.get(split)), batch_size=None,
                          collate_fn=_unbatched)

    def val_dataloader(self) -> DataLoader:
        return self._image_loader("val")  # under DDP every process validates every view (the same numbers)

    def test_dataloader(self) -> DataLoader:
        """The test views; under DDP this process's share of them (:class:`ViewShare`): the processes test
        disjoint views and ``NeRFSystem.on_test_epoch_end`` gathers the records."""
        rank, world_size = rank_and_world(getattr(self, "trainer", None))
        views = ImageViews(self.splits["test"], self.enhanced.get("test"))
        if world_size > 1:
            views = ViewShare(views, rank, world_size)
        return DataLoader(views, batch_size=None, collate_fn=_unbatched)

    def turntable_poses(self, n_frames: int) -> Tensor:
        """An orbit at the test cameras' mean distance and elevation around the origin; for a forward-facing
        capture (NDC) LLFF's spiral through its training cameras instead. (n_frames, 4, 4)."""
        if self.capture is not None and self.ndc:
            from nerf_lab.engine.cameras import spiral_path

            return spiral_path(self.splits["train"].poses, self.capture.near, self.capture.far, n_frames)
        centres = self.splits["test"].poses[:, :3, 3].double()
        radius = float(centres.norm(dim=-1).mean())
        elevation = float(torch.asin((centres[:, 2] / centres.norm(dim=-1)).clamp(-1, 1)).mean())
        return torch.stack([spherical_pose(2 * math.pi * k / n_frames, elevation, radius) for k in range(n_frames)])


def _first(views: ViewSet, n: int) -> ViewSet:
    cut = lambda x: None if x is None else x[:n]  # noqa: E731
    return ViewSet(poses=views.poses[:n], height=views.height, width=views.width, focal=views.focal,
                   images=cut(views.images), alphas=cut(views.alphas), depths=cut(views.depths),
                   names=None if views.names is None else views.names[:n], intrinsics=cut(views.intrinsics))
