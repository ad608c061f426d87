"""Distillation: a student learns from a saved teacher run (``distill=teacher distill.teacher=RUN``).

The teacher is the run's own NeRFSystem, rebuilt from its recipe and loaded strictly
(:func:`nerf_lab.training.saved_runs.load_system`), frozen and held outside the student's modules: it is in no optimiser,
in no checkpoint, and the student's ``.train()`` never reaches it. It renders its targets once — rgb, depth
and opacity at every training ray, and at ``novel_views`` views no training camera saw — and they are
cached on disk, keyed by everything that decides them, so a second student of the same teacher renders
nothing. The datamodule then serves them beside the ground truth (novel rays mixed into each batch by
``novel_fraction``), and :class:`DistillObjective` turns them into named loss terms.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import time
from contextlib import nullcontext
from pathlib import Path
from typing import Any, Mapping

import lightning.pytorch as pl
import torch
from torch import Tensor

from nerf_lab.engine.cameras import spherical_pose
from nerf_lab.errors import UserInputError
from nerf_lab.files import write_atomically
from nerf_lab.engine.volume_rendering import render_image

log = logging.getLogger(__name__)

TARGETS = ("rgb", "depth", "opacity")


# ------------------------------------------------------------------ novel poses
def camera_band(poses: Tensor, target: Tensor | None = None) -> dict[str, tuple[float, float]]:
    """The band the cameras lie in around ``target`` (default: the origin): min/max distance and elevation
    (radians). poses: (n, 4, 4) camera-to-world."""
    centre = poses[:, :3, 3].double() - (0 if target is None else target.double())
    radius = centre.norm(dim=-1)
    elevation = torch.asin((centre[:, 2] / radius).clamp(-1, 1))
    return {"radius": (float(radius.min()), float(radius.max())),
            "elevation": (float(elevation.min()), float(elevation.max()))}


def novel_poses(train_poses: Tensor, n: int, seed: int = 0, jitter_share: float = 0.5,
                jitter_deg: float = 5.0) -> Tensor:
    """``n`` camera poses that no training camera has, looking at the origin: ``n - round(jitter_share*n)``
    drawn uniformly in the training cameras' band (azimuth anywhere, distance and elevation within the
    band's range), the rest jittered training poses (a random training camera moved by 0.25-1 × ``jitter_deg``
    in azimuth and elevation, kept inside the band). Returns (n, 4, 4) float32."""
    if n <= 0:
        return torch.zeros(0, 4, 4)
    gen = torch.Generator().manual_seed(seed)
    band = camera_band(train_poses)
    (r0, r1), (e0, e1) = band["radius"], band["elevation"]
    uniform = lambda lo, hi: lo + (hi - lo) * float(torch.rand((), generator=gen, dtype=torch.float64))  # noqa: E731
    n_jitter = int(round(jitter_share * n))
    poses = [spherical_pose(uniform(0, 2 * math.pi), uniform(e0, e1), uniform(r0, r1)) for _ in range(n - n_jitter)]
    centres = train_poses[:, :3, 3].double()
    jitter = math.radians(jitter_deg)
    for _ in range(n_jitter):
        c = centres[int(torch.randint(len(centres), (), generator=gen))]
        radius = float(c.norm())
        azimuth = math.atan2(float(c[1]), float(c[0]))
        elevation = math.asin(max(-1.0, min(1.0, float(c[2]) / radius)))
        sign = lambda: 1.0 if float(torch.rand((), generator=gen)) < 0.5 else -1.0  # noqa: E731
        d_az, d_el = sign() * uniform(0.25, 1.0) * jitter, sign() * uniform(0.25, 1.0) * jitter
        if not e0 <= elevation + d_el <= e1:
            d_el = -d_el if e0 <= elevation - d_el <= e1 else 0.0
        poses.append(spherical_pose(azimuth + d_az, min(max(elevation + d_el, e0), e1), radius))
    return torch.stack(poses).float()


# ------------------------------------------------------------------ the teacher
class Teacher:
    """A saved run's system, frozen: eval mode, no gradients, held as a plain attribute (never a submodule).

    ``path``: a run dir or a ``.ckpt`` inside one. ``rays_rendered`` counts every ray it renders."""

    def __init__(self, path: str | Path) -> None:
        from nerf_lab.training.saved_runs import file_digest, load_system

        self.system, self.cfg, self.checkpoint = load_system(path)
        self.run_dir = Path(self.cfg.paths.output_dir)
        for p in self.system.parameters():
            p.requires_grad_(False)
        self.system.eval()
        self.digest = file_digest(self.checkpoint)
        self.rays_rendered = 0

    def fingerprint(self) -> dict[str, Any]:
        """The teacher's data fingerprint: from its recipe, or (a run from before fingerprints) from its
        training data, loaded again."""
        recorded = self.cfg.get("data_fingerprint")
        if recorded is not None:
            from omegaconf import OmegaConf

            return OmegaConf.to_container(recorded, resolve=True)
        import hydra

        datamodule = hydra.utils.instantiate(self.cfg.data)
        datamodule.setup("fit")
        return datamodule.fingerprint

    def sampling_key(self) -> dict[str, Any]:
        s = self.system.model.sampling
        return {"n_coarse": s.n_coarse, "n_fine": s.n_fine, "near": s.near, "far": s.far,
                "last_delta": s.last_delta, "background": None if self.system.model.background is None
                else [round(float(c), 6) for c in self.system.model.background]}

    @torch.no_grad()
    def render(self, origins: Tensor, directions: Tensor, chunk: int = 4096,
               skip_empty_below: float = 0.0) -> dict[str, Tensor]:
        """Deterministic renders of rays (..., 3) → ``rgb`` (..., 3), ``depth`` (...), ``opacity`` (...).
        ``skip_empty_below`` > 0: rays whose coarse opacity is at most that skip the fine pass
        (:func:`nerf_lab.engine.volume_rendering.render_image`); 0 renders every ray exactly as the teacher's own test pass."""
        self.system.eval()
        out = render_image(self.system.model.coarse_field, self.system.model.fine_field, origins, directions,
                           self.system.model.sampling, self.system.model.background, chunk=chunk,
                           skip_empty_below=skip_empty_below, occupancy=self.system.model.occupancy)
        self.rays_rendered += origins.reshape(-1, 3).shape[0]
        return out


# ------------------------------------------------------------------ the objective
class DistillObjective:
    """Weighted named loss terms of a distillation step (each logged as ``train/loss/<name>``):

    - ``rgb_coarse``/``rgb_fine``: the zoo loss against the ground truth, × ``gt_weight``;
    - ``teacher_rgb``: the zoo loss of the student's colour against the teacher's, on training rays;
    - ``teacher_novel_rgb``: the same on novel-view rays, where only the teacher supervises;
    - ``teacher_depth``: squared depth difference in units of (far - near); ``teacher_opacity``: squared
      opacity difference (both off by default).

    Colour terms apply to the coarse pass as to the fine one (``loss_weights``), so a pure distillation
    (``gt_weight=0``) still trains the coarse field that places the fine samples."""

    def __init__(self, gt_weight: float = 1.0, teacher_rgb: float = 1.0, teacher_novel_rgb: float = 1.0,
                 teacher_depth: float = 0.0, teacher_opacity: float = 0.0) -> None:
        weights = {"gt_weight": gt_weight, "teacher_rgb": teacher_rgb, "teacher_novel_rgb": teacher_novel_rgb,
                   "teacher_depth": teacher_depth, "teacher_opacity": teacher_opacity}
        for key, value in weights.items():
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise UserInputError(f"distill.{key} must be a finite number >= 0, got {value!r}")
        if sum(weights.values()) == 0:
            raise UserInputError("distill: every loss weight is 0 (gt_weight, teacher_rgb, ...): nothing to train on")
        self.gt_weight, self.teacher_rgb, self.teacher_novel_rgb = gt_weight, teacher_rgb, teacher_novel_rgb
        self.teacher_depth, self.teacher_opacity = teacher_depth, teacher_opacity

    def terms(self, loss, out: Mapping[str, Tensor], batch: Mapping[str, Tensor], rows: slice,
              loss_weights: Mapping[str, float], depth_scale: float, gt_terms=None) -> dict[str, Tensor]:
        """Loss terms of one micro-batch.

        Args:
            loss: the zoo loss, ``loss(pred (R, 3), target (R, 3), patch_size)``.
            out: the student's render of ``rows``: ``rgb`` (R, 3), ``rgb_coarse`` (R, 3), ``depth`` (R,),
                ``opacity`` (R,).
            batch: the whole batch; rows ``[0, n_gt)`` are training rays (``rgb`` and teacher targets),
                rows from ``n_gt`` on are novel rays (teacher targets only).
            rows: this micro-batch's rows of ``batch``.
            gt_terms: the system's ``loss_terms(out, target, patch_size)`` for the ground-truth terms.
        """
        n_gt = int(batch.get("n_gt", batch["origins"].shape[0]))
        patch = batch.get("patch_size")
        start, stop = rows.start, rows.stop
        gt_rows = slice(0, max(0, min(stop, n_gt) - start))          # within the micro-batch
        novel_rows = slice(gt_rows.stop, stop - start)
        passes = [(w, key) for key, w in (("rgb_coarse", loss_weights.get("coarse", 0.0)),
                                           ("rgb", loss_weights.get("fine", 0.0))) if w and key in out]

        def colour(target: Tensor, part: slice) -> Tensor:
            return sum(w * loss(out[key][part], target, patch) for w, key in passes)

        terms: dict[str, Tensor] = {}
        if gt_rows.stop > 0:
            if self.gt_weight and gt_terms is not None:  # the system's own terms (rgb_coarse, rgb_fine)
                gt_out = {k: out[k][gt_rows] for k in ("rgb", "rgb_coarse") if k in out}
                for name, value in gt_terms(gt_out, batch["rgb"][start:start + gt_rows.stop], patch).items():
                    terms[name] = self.gt_weight * value
            if self.teacher_rgb:
                terms["teacher_rgb"] = self.teacher_rgb * colour(batch["teacher_rgb"][start:start + gt_rows.stop], gt_rows)
        if novel_rows.stop > novel_rows.start and self.teacher_novel_rgb:
            terms["teacher_novel_rgb"] = self.teacher_novel_rgb * colour(batch["teacher_rgb"][rows][novel_rows], novel_rows)
        if self.teacher_depth:
            terms["teacher_depth"] = self.teacher_depth * torch.mean(
                ((out["depth"].float() - batch["teacher_depth"][rows]) / depth_scale) ** 2)
        if self.teacher_opacity:
            terms["teacher_opacity"] = self.teacher_opacity * torch.mean(
                (out["opacity"].float() - batch["teacher_opacity"][rows]) ** 2)
        return terms


# ------------------------------------------------------------------ the callback that wires it
class Distillation(pl.Callback):
    """Loads the teacher, checks it saw the same scene, renders (or reads from the cache) its targets at
    the training rays and at ``novel_views`` novel views, hands them to the datamodule and the objective to
    the system. Built from ``conf/distill/teacher.yaml``."""

    def __init__(self, teacher: str | None, objective: DistillObjective, novel_views: int = 20,
                 novel_fraction: float = 0.25, novel_jitter_share: float = 0.5, novel_jitter_deg: float = 5.0,
                 novel_seed: int = 0, allow_other_scene: bool = False, cache_dir: str = ".cache/teacher_targets",
                 render_chunk: int = 4096, skip_empty_below: float = 0.0, lean_tolerance: float = 0.005,
                 lean_probe_rays: int = 4096) -> None:
        if not teacher:
            raise UserInputError("distill=teacher needs distill.teacher=<a teacher run dir or its .ckpt>")
        if not isinstance(novel_views, int) or novel_views < 0:
            raise UserInputError(f"distill.novel_views must be an integer >= 0, got {novel_views!r}")
        if not 0 <= novel_fraction < 1:
            raise UserInputError(f"distill.novel_fraction must be in [0, 1), got {novel_fraction!r}")
        self.teacher_path, self.objective = str(teacher), objective
        self.novel_views, self.novel_fraction = novel_views, float(novel_fraction)
        self.novel_jitter_share, self.novel_jitter_deg, self.novel_seed = novel_jitter_share, novel_jitter_deg, novel_seed
        self.allow_other_scene, self.cache_dir, self.render_chunk = allow_other_scene, Path(cache_dir), render_chunk
        if not 0 <= skip_empty_below < 1:
            raise UserInputError(f"distill.skip_empty_below must be in [0, 1), got {skip_empty_below!r}")
        self.skip_empty_below = float(skip_empty_below)
        self.lean_tolerance, self.lean_probe_rays = float(lean_tolerance), int(lean_probe_rays)
        self.lean_check: dict[str, Any] | None = None
        self.teacher: Teacher | None = None
        self.render_seconds, self.cache_hit, self.cache_file = 0.0, None, None
        self.target_rays = 0
        self._targets: dict[str, Any] | None = None

    def load_teacher(self, student_fingerprint: Mapping[str, Any] | None) -> Teacher:
        """The teacher, loaded once; a teacher of another scene is an error (a warning with
        ``allow_other_scene``)."""
        if self.teacher is None:
            from nerf_lab.data.fingerprint import fingerprint_difference

            teacher = Teacher(self.teacher_path)
            if student_fingerprint is not None:
                why = fingerprint_difference(teacher.fingerprint(), student_fingerprint)
                if why is not None:
                    message = f"teacher {teacher.run_dir} trained on another scene than this run: {why}"
                    if not self.allow_other_scene:
                        raise UserInputError(message + " (distill.allow_other_scene=true to go on anyway)")
                    log.warning(message)
            self.teacher = teacher
        return self.teacher

    def setup(self, trainer: pl.Trainer, pl_module: pl.LightningModule, stage: str) -> None:
        datamodule = trainer.datamodule
        datamodule.setup(stage)
        self.load_teacher(getattr(datamodule, "fingerprint", None))
        if getattr(getattr(pl_module, "model", None), "distill_objective", None) is not self.objective:
            raise RuntimeError("the model must be built with this distillation's objective "
                               "(NeRFModel(distill_objective=distillation.objective), as nerf_lab.training.run does)")

    def on_fit_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        teacher, datamodule = self.teacher, trainer.datamodule
        teacher.system.to(pl_module.device)
        train = datamodule.train_views
        n_novel = self.novel_views if self.objective.teacher_novel_rgb else 0
        capture = getattr(datamodule, "capture", None)
        if capture is not None and getattr(datamodule, "ndc", None) and n_novel:
            # a forward-facing capture: its novel views lie on LLFF's spiral inside the cameras' own spread (an
            # orbit about the origin would look away from the scene)
            from nerf_lab.engine.cameras import spiral_path

            poses = spiral_path(train.poses, capture.near, capture.far, n_novel).float()
        else:
            poses = novel_poses(train.poses, n_novel, self.novel_seed, self.novel_jitter_share, self.novel_jitter_deg)
        if self._targets is not None:  # a restart of the same run: the targets are in memory already
            datamodule.set_teacher_targets(self._targets["train"], self._targets.get("novel"), self.novel_fraction)
            return
        key = self.cache_key(teacher, datamodule, poses, trainer.precision)
        self.cache_file = self.cache_dir / f"{key}.pt"
        if self.cache_file.is_file():
            targets = torch.load(self.cache_file, map_location="cpu", weights_only=True)
            self.cache_hit = True
            log.info("teacher targets from the cache: %s", self.cache_file)
        else:
            targets = self.render_targets(teacher, datamodule, poses, trainer, pl_module.device)
            self.cache_hit = False
            write_atomically(self.cache_file, lambda tmp: torch.save(targets, tmp))
        self.target_rays = sum(t["opacity"].numel() for t in (targets["train"], targets.get("novel")) if t)
        self._targets = targets
        datamodule.set_teacher_targets(targets["train"], targets.get("novel"), self.novel_fraction)

    def render_targets(self, teacher: Teacher, datamodule, poses: Tensor, trainer, device) -> dict[str, Any]:
        from nerf_lab.engine.cameras import rays_from_pose
        from nerf_lab.data.datamodule import view_rays

        train = datamodule.train_views
        context = getattr(trainer.precision_plugin, "forward_context", nullcontext)
        t0 = time.perf_counter()
        with context():
            # every training ray, computed here only (the data module does not store them) and let go after
            train_origins, train_directions = (x.to(device) for x in view_rays(train))
            skip = self.check_lean_pass(teacher, train_origins.reshape(-1, 3), train_directions.reshape(-1, 3))
            rendered = teacher.render(train_origins, train_directions, self.render_chunk, skip)
            del train_origins, train_directions
            targets: dict[str, Any] = {"train": {k: rendered[k].float().cpu() for k in TARGETS}}
            if len(poses):
                pairs = [rays_from_pose(p, train.height, train.width, train.camera(0)) for p in poses]
                origins = torch.stack([o for o, _ in pairs])
                directions = torch.stack([d for _, d in pairs])
                novel = teacher.render(origins.to(device), directions.to(device), self.render_chunk, skip)
                targets["novel"] = {"poses": poses, "origins": origins, "directions": directions,
                                    **{k: novel[k].float().cpu() for k in TARGETS}}
        self.render_seconds = time.perf_counter() - t0
        log.info("teacher rendered %d rays in %.1f s", teacher.rays_rendered, self.render_seconds)
        return targets

    def check_lean_pass(self, teacher: Teacher, origins: Tensor, directions: Tensor) -> float:
        """The ``skip_empty_below`` to render with: the lean pass is tried on ``lean_probe_rays`` random
        training rays against the exact one, and dropped (with a warning) when their mean |rgb| difference
        exceeds ``lean_tolerance`` — as where the teacher's coarse field is dead and sees nothing the fine
        field sees. origins, directions: (n, 3)."""
        self.lean_check = None
        if self.skip_empty_below <= 0:
            return 0.0
        pick = torch.randperm(origins.shape[0], generator=torch.Generator().manual_seed(0))[: self.lean_probe_rays]
        pick = pick.to(origins.device)
        exact = teacher.render(origins[pick], directions[pick], self.render_chunk, 0.0)
        lean = teacher.render(origins[pick], directions[pick], self.render_chunk, self.skip_empty_below)
        error = float((exact["rgb"].float() - lean["rgb"].float()).abs().mean())
        used = error <= self.lean_tolerance
        self.lean_check = {"probe_rays": int(pick.numel()), "mean_abs_rgb_error": error, "used": used}
        if not used:
            log.warning("the lean teacher pass (distill.skip_empty_below=%g) is off: on %d probe rays its colours "
                        "differ from the exact pass by %.4f on average (> distill.lean_tolerance=%g), as where the "
                        "teacher's coarse field misses what its fine field sees", self.skip_empty_below,
                        pick.numel(), error, self.lean_tolerance)
        return self.skip_empty_below if used else 0.0

    def cache_key(self, teacher: Teacher, datamodule, poses: Tensor, precision) -> str:
        train = datamodule.train_views
        fingerprint = getattr(datamodule, "fingerprint", {}) or {}
        what = {"teacher": teacher.digest, "poses": fingerprint.get("poses"), "size": [train.height, train.width],
                "focal": round(float(train.focal), 6), "novel": hashlib.sha256(poses.numpy().tobytes()).hexdigest(),
                "sampling": teacher.sampling_key(), "precision": str(precision), "skip_empty_below": self.skip_empty_below,
                "version": 1}
        return hashlib.sha256(json.dumps(what, sort_keys=True).encode()).hexdigest()[:24]

    def summary(self) -> dict[str, Any]:
        """For metrics.json."""
        teacher = self.teacher
        return {"teacher": str(teacher.run_dir) if teacher else self.teacher_path,
                "teacher_checkpoint": str(teacher.checkpoint) if teacher else None,
                "teacher_digest": teacher.digest if teacher else None,
                "teacher_model": _model_summary(teacher) if teacher else None,
                "cache_hit": self.cache_hit, "cache_file": str(self.cache_file) if self.cache_file else None,
                "teacher_render_s": round(self.render_seconds, 3),
                "teacher_rays_rendered": teacher.rays_rendered if teacher else 0,
                "target_rays": self.target_rays, "novel_views": self.novel_views,
                "skip_empty_below": self.skip_empty_below, "lean_check": self.lean_check,
                "novel_fraction": self.novel_fraction}


def _model_summary(teacher: Teacher) -> dict[str, Any]:
    field = teacher.cfg.system.model.fine_field or teacher.cfg.system.model.coarse_field  # a coarse-only teacher: its one field
    return {"field": str(field.get("_target_", "")).rsplit(".", 1)[-1],
            "depth": field.get("depth"), "width": field.get("width"), "n_coarse": teacher.system.model.sampling.n_coarse,
            "n_fine": teacher.system.model.sampling.n_fine, "loss": teacher.cfg.system.model.loss.get("_target_")}
