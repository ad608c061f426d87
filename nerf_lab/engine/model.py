"""The NeRF model as a plain ``nn.Module``: its fields, how rays are sampled and rendered, its losses and its
test metrics (nerfstudio's model contract: ``get_outputs``, ``get_loss_dict``, ``get_metrics_dict``).

It knows nothing of optimisers, steps, processes or files: :class:`nerf_lab.training.system.NeRFSystem` (the
LightningModule) drives it. Everything it is built with comes through its constructor, from
``conf/system/default.yaml``'s ``model`` block: the fields (``conf/model``), the loss (``conf/loss``), the
scene's bounds, the preprocessing transform and a distillation's objective."""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping

import torch
from torch import Tensor, nn

from nerf_lab.engine import metrics
from nerf_lab.engine.device import render_chunk_for
from nerf_lab.errors import UserInputError
from nerf_lab.engine.volume_rendering import LAST_DELTA, RaySamplingConfig, render_image, render_rays

log = logging.getLogger(__name__)


def last_delta(last_interval: str) -> float | None:
    """``model.last_interval``: ``infinite`` (the paper's 1e10) or ``far`` (the last interval ends at far)."""
    if last_interval == "infinite":
        return LAST_DELTA
    if last_interval == "far":
        return None
    raise UserInputError(f"model.last_interval must be 'infinite' or 'far', got {last_interval!r}")


class NeRFModel(nn.Module):
    """Coarse and fine radiance fields, rendered along rays and scored against images (NeRF §4-§5.3).

    Args:
        coarse_field, fine_field: the fields (``fine_field`` None: one field, sampled once).
        loss: the photometric loss, ``loss(pred (R, 3), target (R, 3), patch_size)``; ``startup_loss`` the one
            of the start-up's batches (a batch's ``startup`` key), None: ``loss`` always.
        n_coarse, n_fine, near, far, last_interval, ndc, contract: how rays are sampled
            (:class:`nerf_lab.engine.volume_rendering.RaySamplingConfig`).
        background: the colour behind the scene (None: black, nothing composited).
        loss_weights: ``{"coarse": w, "fine": w}``, each pass's coefficient.
        render_chunk: rays per chunk of a whole-image render (``auto``: :func:`nerf_lab.engine.device.render_chunk_for`).
        lpips_nets, lpips_weights: LPIPS backbones of the test metrics and optional weight files.
        occupancy, occupancy_grid: an occupancy grid (a partial taking ``step_size``) that drops samples in
            empty space, in training and rendering.
        preprocess: the data's preprocessing transform (renders are scored in its ``evaluate_in`` space).
        distill_objective: a distillation's objective (:class:`nerf_lab.training.distill.DistillObjective`); its terms
            replace the photometric ones.
    """

    def __init__(
        self,
        coarse_field: nn.Module,
        fine_field: nn.Module | None,
        loss: nn.Module,
        n_coarse: int = 64,
        n_fine: int = 128,
        near: float = 2.0,
        far: float = 6.0,
        last_interval: str = "infinite",
        background: tuple[float, float, float] | None = (1.0, 1.0, 1.0),
        loss_weights: Mapping[str, float] | None = None,
        render_chunk: int | str = "auto",
        lpips_nets: tuple[str, ...] = ("alex", "vgg"),
        lpips_weights: Mapping[str, str | None] | None = None,
        occupancy: bool = False,
        occupancy_grid: Callable[..., nn.Module] | None = None,
        startup_loss: nn.Module | None = None,
        ndc: Mapping[str, float] | None = None,
        contract: bool = False,
        preprocess=None,
        distill_objective=None,
    ) -> None:
        super().__init__()
        from nerf_lab.engine.cameras import NDCCamera

        self.coarse_field, self.fine_field, self.loss, self.startup_loss = coarse_field, fine_field, loss, startup_loss
        self.sampling = RaySamplingConfig(n_coarse=n_coarse, n_fine=n_fine if fine_field is not None else 0,
                                          near=float(near), far=float(far), last_delta=last_delta(last_interval),
                                          ndc=NDCCamera(**ndc) if ndc else None, contract=bool(contract))
        self.register_buffer("background", None if background is None else torch.tensor(background, dtype=torch.float32),
                             persistent=False)
        self.loss_weights = dict(loss_weights or {"coarse": 1.0, "fine": 1.0})
        self.render_chunk = render_chunk if render_chunk == "auto" else int(render_chunk)
        self.lpips_nets, self.lpips_weights = tuple(lpips_nets or ()), dict(lpips_weights or {})
        # metric networks live in a plain dict, never as submodules: their weights stay out of checkpoints
        self._metric_nets: dict[str, nn.Module | None] = {}
        self.metric_notes: dict[str, dict] = {}
        self.preprocess, self.distill_objective = preprocess, distill_objective
        if occupancy and occupancy_grid is None:
            raise UserInputError("model.occupancy=true needs system.model.occupancy_grid (conf/system/default.yaml)")
        # the grid's opacity is measured over the coarse sample spacing (in a contracted scene the grid spans
        # [-2, 2]^3 and the samples its side)
        step_extent = 4.0 if contract else float(far) - float(near)
        self.occupancy = occupancy_grid(step_size=step_extent / max(1, int(n_coarse))) if occupancy else None

    @property
    def rendering_field(self) -> nn.Module:
        """The field whose colour is the render: the fine one where there is one."""
        return self.fine_field if self.fine_field is not None else self.coarse_field

    def fields(self) -> list[nn.Module]:
        return [f for f in (self.coarse_field, self.fine_field) if f is not None]

    # ---------------------------------------------------------------- outputs
    def get_outputs(self, origins: Tensor, directions: Tensor) -> dict[str, Tensor]:
        """A training render of rays (R, 3): jittered samples, the coarse colour kept (``rgb_coarse``)."""
        return render_rays(self.coarse_field, self.fine_field, origins, directions, self.sampling, self.background,
                           perturb=True, coarse_rgb=True, occupancy=self.occupancy)

    def render_views(self, origins: Tensor, directions: Tensor) -> dict[str, Tensor]:
        """Render a whole image (..., 3) rays deterministically, in chunks; the coarse colour head is skipped."""
        chunk = render_chunk_for(origins.device, self.sampling.n_coarse + self.sampling.n_fine, self.render_chunk,
                                 skipping=self.occupancy is not None and self.occupancy.active)
        return render_image(self.coarse_field, self.fine_field, origins, directions, self.sampling, self.background,
                            chunk=chunk, occupancy=self.occupancy)

    # ---------------------------------------------------------------- losses
    def loss_for(self, batch: Mapping) -> nn.Module:
        """The photometric loss of ``batch``: ``startup_loss`` for a start-up batch (where there is one), else
        the run's ``loss``."""
        return self.startup_loss if batch.get("startup") and self.startup_loss is not None else self.loss

    def loss_terms(self, out: Mapping[str, Tensor], target: Tensor, patch_size: int | None,
                   loss: nn.Module | None = None) -> dict[str, Tensor]:
        """Named loss terms scaled by their coefficients: ``rgb_coarse``, ``rgb_fine``, with ``loss`` (the
        run's loss when None)."""
        loss = self.loss if loss is None else loss
        terms = {}
        if self.loss_weights.get("coarse", 0.0) and "rgb_coarse" in out:
            terms["rgb_coarse"] = self.loss_weights["coarse"] * loss(out["rgb_coarse"], target, patch_size)
        if self.fine_field is not None and self.loss_weights.get("fine", 0.0):
            terms["rgb_fine"] = self.loss_weights["fine"] * loss(out["rgb"], target, patch_size)
        return terms

    def get_loss_dict(self, out: Mapping[str, Tensor], batch: Mapping[str, Tensor], rows: slice) -> dict[str, Tensor]:
        """The loss terms of ``batch``'s ``rows`` rendered as ``out``: the distillation objective's where there is
        one, else the photometric loss's on both passes (the start-up's loss on a start-up batch)."""
        loss = self.loss_for(batch)
        if self.distill_objective is not None:
            return self.distill_objective.terms(
                loss, out, batch, rows, self.loss_weights, self.sampling.far - self.sampling.near,
                lambda o, t, p: self.loss_terms(o, t, p, loss))
        return self.loss_terms(out, batch["rgb"][rows], batch.get("patch_size"), loss)

    def regularization(self, generator: torch.Generator) -> Tensor | None:
        """The rendering field's own regularization (a voxel grid's total variation on vertices ``generator``
        draws), or None where it has none."""
        field = self.rendering_field
        return field.regularization(generator) if hasattr(field, "regularization") else None

    def update_occupancy(self, step: int, generator: torch.Generator) -> None:
        """Re-measure the occupancy grid from the rendering field's density when ``step`` is an update step (its
        random cells and points drawn from ``generator``); nothing without a grid."""
        if self.occupancy is not None:
            self.occupancy.update(step, self.rendering_field.density, generator)

    # ---------------------------------------------------------------- metrics
    def evaluation_spaces(self, rgb: Tensor, batch: Mapping[str, Tensor]) -> dict[str, tuple[Tensor, Tensor]]:
        """(render, target) per evaluation space. Without preprocessing: ``{"original": (rgb, batch rgb)}``;
        with it, also ``enhanced`` (the render as it is against the transformed images), and ``original``
        takes the render back through the inverse transform (clipped to [0, 1]) against the untouched
        images. The first entry is the run's ``preprocess.evaluate_in``."""
        if self.preprocess is None:
            return {"original": (rgb, batch["rgb"])}
        spaces = {"original": (self.preprocess.inverse(rgb.float()).clamp(0.0, 1.0), batch["rgb"]),
                  "enhanced": (rgb, batch["rgb_enhanced"])}
        first = self.preprocess.evaluate_in
        return {first: spaces[first], **{k: v for k, v in spaces.items() if k != first}}

    def load_metric_nets(self, device: torch.device) -> None:
        """Load each LPIPS backbone once (a missing one is null in metrics.json, its reason in ``metric_notes``)."""
        from nerf_lab.engine.lpips import load_lpips, weight_source

        for net in self.lpips_nets:
            if net in self._metric_nets:
                continue
            model, reason = load_lpips(net, self.lpips_weights.get(net))
            self._metric_nets[net] = None if model is None else model.to(device)
            if model is None:
                log.warning("LPIPS (%s) is null in metrics.json: %s", net, reason)
                self.metric_notes[f"lpips_{net}"] = {"available": False, "reason": reason}
            else:
                self.metric_notes[f"lpips_{net}"] = {"available": True, "weights": weight_source(net, self.lpips_weights.get(net))}

    def get_metrics_dict(self, out: Mapping[str, Tensor], batch: Mapping[str, Tensor],
                         spaces: dict[str, tuple[Tensor, Tensor]] | None = None) -> dict:
        """A test view's scores: PSNR, SSIM, LPIPS and (where the scene ships depth) depth errors in the run's
        evaluation space, and with preprocessing each image score in every space too (``psnr_enhanced``, ...).
        ``spaces``: :meth:`evaluation_spaces` of ``out``, where the caller has them."""
        spaces = self.evaluation_spaces(out["rgb"], batch) if spaces is None else spaces
        record: dict = {}
        for k, (space, (pred, target)) in enumerate(spaces.items()):
            scores = {"psnr": float(metrics.psnr(pred, target)), "ssim": float(metrics.ssim(pred, target)),
                      **self.extra_test_metrics({**out, "rgb": pred}, {**batch, "rgb": target}, depth=k == 0)}
            if k == 0:
                record.update(scores)  # the run's evaluation space
            if len(spaces) > 1:
                record.update({f"{name}_{space}": value for name, value in scores.items()
                               if not name.startswith("depth")})
        return record

    def extra_test_metrics(self, out: Mapping[str, Tensor], batch: Mapping[str, Tensor], depth: bool = True) -> dict:
        """LPIPS per backbone (None when its weights are unavailable) and, where the scene ships exact depth,
        depth error over pixels whose true and predicted opacity both exceed 0.5."""
        record: dict = {}
        pred = out["rgb"].float().clamp(0, 1).permute(2, 0, 1)[None]
        target = batch["rgb"].float().permute(2, 0, 1)[None]
        for net in self.lpips_nets:
            model = self._metric_nets.get(net)
            with torch.autocast(device_type=pred.device.type, enabled=False):
                record[f"lpips_{net}"] = None if model is None else float(model(pred, target)[0])
        if depth and "depth" in batch:
            record.update(metrics.depth_errors(out["depth"], batch["depth"], out["opacity"], batch["alpha"]))
        return record
