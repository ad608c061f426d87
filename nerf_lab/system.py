"""The LightningModule: coarse/fine NeRF training steps, optimiser and schedule, validation renders and
the test pass that writes renders and per-view metrics."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import lightning.pytorch as pl
import torch
from torch import Tensor, nn

from nerf_lab import metrics
from nerf_lab.device import rank_and_world, render_chunk_for
from nerf_lab.lightning_private import attached_trainer
from nerf_lab.volume_rendering import LAST_DELTA, RaySamplingConfig, render_image, render_rays
# old run recipes name the schedule nerf_lab.system.exponential_decay: it is still found here
from nerf_lab.schedules import exponential_decay, max_time_seconds, warmup_factor  # noqa: F401
from nerf_lab.seeding import OCCUPANCY_CELLS, REGULARIZED_VERTICES, STEP_JITTER, derived_seed, run_seed
from nerf_lab.visualize import save_depth_png, save_gif, save_png

log = logging.getLogger(__name__)


def last_delta(last_interval: str) -> float | None:
    """``model.last_interval``: ``infinite`` (the paper's 1e10) or ``far`` (the last interval ends at far)."""
    if last_interval == "infinite":
        return LAST_DELTA
    if last_interval == "far":
        return None
    from nerf_lab.errors import UserInputError

    raise UserInputError(f"model.last_interval must be 'infinite' or 'far', got {last_interval!r}")


@dataclass
class StepTally:
    """What a training step's micro-batches add up to: each loss term (weighted by the micro-batch's share
    of the rays), the fine pass's squared error against the ground truth and how many values it covers, the
    field evaluations, and why the step cannot be taken (None: it can)."""

    logged: dict[str, Tensor]
    fine_sse: Tensor
    gt_values: int = 0
    samples: int = 0
    non_finite: str | None = None


class NeRFSystem(pl.LightningModule):
    """Coarse and fine radiance fields trained with a photometric loss on both passes (NeRF §5.3).

    Each optimiser step takes one batch (``data.batch_size`` rays, or whole patches) and splits it into
    micro-batches of ``micro_batch`` rays whose gradients accumulate before one Adam step: the same
    mathematics as the whole batch, with activations small enough to stay in cache.
    """

    def __init__(
        self,
        coarse_field: nn.Module,
        fine_field: nn.Module | None,
        loss: nn.Module,
        optimizer: Callable[..., torch.optim.Optimizer],
        scheduler: Callable[..., torch.optim.lr_scheduler.LRScheduler] | None = None,
        n_coarse: int = 64,
        n_fine: int = 128,
        near: float = 2.0,
        far: float = 6.0,
        last_interval: str = "infinite",
        background: tuple[float, float, float] | None = (1.0, 1.0, 1.0),
        loss_weights: Mapping[str, float] | None = None,
        micro_batch: int = 256,
        compile_fields: bool = False,
        render_chunk: int | str = "auto",
        output_dir: str | None = None,
        turntable_frames: int = 40,
        lpips_nets: tuple[str, ...] = ("alex", "vgg"),
        lpips_weights: Mapping[str, str | None] | None = None,
        scheduler_interval: str = "step",
        max_skipped_in_row: int = 25,
        occupancy: bool = False,
        occupancy_grid: Callable[..., nn.Module] | None = None,
        startup_loss: nn.Module | None = None,
        ndc: Mapping[str, float] | None = None,
        contract: bool = False,
        preprocess=None,
        distill_objective=None,
    ) -> None:
        super().__init__()
        self.automatic_optimization = False
        self.coarse_field, self.fine_field, self.loss = coarse_field, fine_field, loss
        # the loss of the start-up's batches (the precrop; a batch's "startup" key says), None: ``loss`` always
        self.startup_loss = startup_loss
        self.startup_steps_trained = 0
        self.optimizer_factory, self.scheduler_factory = optimizer, scheduler
        if scheduler_interval not in ("step", "epoch"):
            from nerf_lab.errors import UserInputError

            raise UserInputError(f"system.scheduler_interval must be 'step' or 'epoch', got {scheduler_interval!r}")
        self.scheduler_interval = scheduler_interval  # the lr scheduler steps after every step, or every epoch
        # a forward-facing capture's NDC (data.ndc, resolved by nerf_lab.run.derive_settings): samples in NDC
        from nerf_lab.cameras import NDCCamera

        self.sampling = RaySamplingConfig(n_coarse=n_coarse, n_fine=n_fine if fine_field is not None else 0,
                                          near=float(near), far=float(far), last_delta=last_delta(last_interval),
                                          ndc=NDCCamera(**ndc) if ndc else None, contract=bool(contract))
        self.register_buffer("background", None if background is None else torch.tensor(background, dtype=torch.float32),
                             persistent=False)
        self.loss_weights = dict(loss_weights or {"coarse": 1.0, "fine": 1.0})
        # rays per render chunk: "auto" is 1024 on the CPU and sized to free memory on a GPU (nerf_lab.device)
        self.micro_batch, self.render_chunk = int(micro_batch), render_chunk if render_chunk == "auto" else int(render_chunk)
        self.compile_fields = bool(compile_fields)
        self.output_dir = Path(output_dir) if output_dir else None
        self.turntable_frames = turntable_frames
        self.test_records: list[dict] = []
        self.render_seconds: list[float] = []
        self.lpips_nets, self.lpips_weights = tuple(lpips_nets or ()), dict(lpips_weights or {})
        # metric networks live in a plain dict, never as submodules: their weights stay out of checkpoints
        self._metric_nets: dict[str, nn.Module | None] = {}
        self.metric_notes: dict[str, dict] = {}
        # a distillation's objective (nerf_lab.distill.Distillation.objective): the loss terms then come from it
        # (and the teacher's targets); None: the photometric loss alone
        self.distill_objective = distill_objective
        # the data module's preprocessing (conf/preprocess, e.g. contrast): renders are compared in its
        # evaluate_in space; None: none
        self.preprocess = preprocess
        self.recent_train_mse: list[float] = []  # fine-pass MSE against the ground truth, the last 50 steps
        if int(max_skipped_in_row) < 1:
            from nerf_lab.errors import UserInputError

            raise UserInputError(f"system.max_skipped_in_row must be >= 1, got {max_skipped_in_row!r}")
        # a step whose loss or gradient is not finite is skipped (no parameter or Adam state changes);
        # this many in a row stop the run (stop_reason), keeping the last good checkpoint
        self.max_skipped_in_row = int(max_skipped_in_row)
        self.skipped_steps, self.skipped_in_row = 0, 0
        self.stop_reason: str | None = None
        # model.occupancy=true: an occupancy grid (nerf_lab.occupancy) drops the samples in empty space; its
        # opacity is measured over the coarse sample spacing. Field evaluations per ray are counted either way.
        if occupancy and occupancy_grid is None:
            from nerf_lab.errors import UserInputError

            raise UserInputError("model.occupancy=true needs system.occupancy_grid (conf/system/default.yaml)")
        # (in a contracted scene the grid spans [-2, 2]^3 and the samples its side)
        step_extent = 4.0 if contract else float(far) - float(near)
        self.occupancy = (occupancy_grid(step_size=step_extent / max(1, int(n_coarse))) if occupancy else None)
        self.train_samples, self.train_sample_rays = 0, 0
        self.render_samples_per_ray: list[float] = []

    def configure_model(self) -> None:
        """With ``compile_fields``, ``torch.compile`` each field in place (parameter names and checkpoints
        stay as they are; the first steps pay the compile time)."""
        if self.compile_fields:
            for field in (self.coarse_field, self.fine_field):
                if field is not None:
                    field.compile()

    # ---------------------------------------------------------------- training
    def configure_optimizers(self):
        params = [p for p in self.parameters() if p.requires_grad]
        optimizer = self.optimizer_factory(params)
        if self.scheduler_factory is None:
            return optimizer
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": self.scheduler_factory(optimizer),
                                                         "interval": self.scheduler_interval}}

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

    def _micro_batch_rows(self, batch: Mapping) -> int:
        patch = batch.get("patch_size")
        if patch is None:
            return self.micro_batch
        per_patch = int(patch) ** 2
        return per_patch * max(1, self.micro_batch // per_patch)

    def training_step(self, batch: Mapping[str, Tensor], batch_idx: int) -> None:
        """One optimiser step over ``batch``: its micro-batches' forward and backward (:meth:`accumulate`),
        skipped where the loss or the gradient is not finite (:meth:`skip_step`), then the step and its logs."""
        step = self.global_step + self.skipped_steps
        # this step's stratified jitter is a function of (seed, step): a resumed run draws the same
        torch.manual_seed(derived_seed(run_seed(), STEP_JITTER, step))
        optimizer = self.optimizers()
        optimizer.zero_grad(set_to_none=True)
        self.update_occupancy(step)
        tally = self.accumulate(batch, step)
        non_finite = tally.non_finite or self.non_finite_gradient()
        if non_finite is not None:
            self.skip_step(optimizer, non_finite)
            return
        self.skipped_in_row = 0
        self.startup_steps_trained += int(bool(batch.get("startup")))
        optimizer.step()
        scheduler = self.lr_schedulers()
        if scheduler is not None and self.scheduler_interval == "step":
            scheduler.step()
        self.log_step(tally, batch["origins"].shape[0])

    def accumulate(self, batch: Mapping[str, Tensor], step: int) -> StepTally:
        """Forward and backward over ``batch`` in micro-batches of ``micro_batch`` rays (whole patches), each
        backward scaled by its share of the rays, so that the gradient is the whole batch's; stops at the first
        micro-batch whose loss is not finite. Under DDP the last micro-batch's backward (the one that
        all-reduces the gradients) waits until every rank knows that every loss is finite
        (:meth:`_finish_distributed`)."""
        n_rays = batch["origins"].shape[0]
        step_rows = self._micro_batch_rows(batch)
        rank, world_size = rank_and_world(attached_trainer(self))
        distributed = world_size > 1
        if distributed:
            self._draw_jitter_before_share(step, rank, n_rays, step_rows)
        starts = list(range(0, n_rays, step_rows))
        loss = self.loss_for(batch)
        tally = StepTally(logged={}, fine_sse=torch.zeros((), device=self.device))
        self._regularize(step, distributed, tally)
        terms: dict[str, Tensor] = {}
        last_pass = None  # under DDP: the last micro-batch, whose backward (the gradient all-reduce) waits for every rank
        for k, start in enumerate(starts):
            rows = slice(start, min(start + step_rows, n_rays))
            share = (rows.stop - rows.start) / n_rays
            out, terms = self._micro_batch_terms(batch, rows, loss)
            tally.samples += int(out["samples"])
            total = sum(terms.values())
            if not bool(torch.isfinite(total)):
                tally.non_finite = "loss " + ", ".join(f"{name}={float(v.detach()):.4g}" for name, v in terms.items())
                break
            if distributed and k == len(starts) - 1:
                last_pass = (rows, share, out, terms, total)
                break
            with self._local_gradients(distributed):  # DDP all-reduces once, in the last micro-batch's backward
                self.manual_backward(total * share)
            self._count_pass(batch, rows, share, out, terms, tally)
        if distributed:
            self._finish_distributed(batch, tally, last_pass, list(terms))
        return tally

    def _regularize(self, step: int, distributed: bool, tally: StepTally) -> None:
        """The backward of the rendering field's own regularization (a voxel grid's total variation), once a
        step, where it has one: logged as ``train/loss/regularization`` (in one process; under DDP the step's
        reduced log holds the loss terms only). Its vertices are a function of (seed, step), so every DDP rank
        adds the same gradient (kept by the all-reduce's mean)."""
        field = self.fine_field if self.fine_field is not None else self.coarse_field
        if not hasattr(field, "regularization"):
            return
        generator = torch.Generator().manual_seed(derived_seed(run_seed(), REGULARIZED_VERTICES, step))
        penalty = field.regularization(generator)
        if penalty is None:
            return
        if bool(torch.isfinite(penalty)):  # a non-finite one shows in the gradient's norm and skips the step
            tally.logged["regularization"] = penalty.detach()
        with self._local_gradients(distributed):
            self.manual_backward(penalty)

    def _micro_batch_terms(self, batch: Mapping[str, Tensor], rows: slice,
                           loss: nn.Module) -> tuple[dict[str, Tensor], dict[str, Tensor]]:
        """Render ``batch``'s ``rows`` (jittered samples, the coarse colour kept) and their loss terms: the
        distillation objective's where there is one, else ``loss``'s on both passes."""
        out = render_rays(self.coarse_field, self.fine_field, batch["origins"][rows], batch["directions"][rows],
                          self.sampling, self.background, perturb=True, coarse_rgb=True, occupancy=self.occupancy)
        if self.distill_objective is not None:
            terms = self.distill_objective.terms(
                loss, out, batch, rows, self.loss_weights, self.sampling.far - self.sampling.near,
                lambda o, t, p: self.loss_terms(o, t, p, loss))
        else:
            terms = self.loss_terms(out, batch["rgb"][rows], batch.get("patch_size"), loss)
        return out, terms

    def _finish_distributed(self, batch: Mapping[str, Tensor], tally: StepTally, last_pass, names: list[str]) -> None:
        """Under DDP every rank skips the step, or none does: a rank that skipped the gradient all-reduce (the
        last backward) would leave the others waiting in it, and their weights would part from its own. The
        last micro-batch is counted, the step's numbers all-reduced, and its backward run where all are finite."""
        if tally.non_finite is None and last_pass is not None:
            rows, share, out, last_terms, _ = last_pass
            self._count_pass(batch, rows, share, out, last_terms, tally)
        ok, tally.fine_sse, tally.gt_values, tally.logged = self._reduce_step(
            tally.non_finite is None, tally.fine_sse, tally.gt_values, tally.logged, names)
        if not ok:
            tally.non_finite = tally.non_finite or "loss on another DDP process"
        elif last_pass is not None:
            _, share, _, _, total = last_pass
            self.manual_backward(total * share)

    def non_finite_gradient(self) -> str | None:
        """Why the accumulated gradient cannot be applied (its norm is not finite), or None. Under 16-mixed the
        grad scaler skips a non-finite step itself (and lowers its scale); under DDP the gradients are the
        all-reduced ones, the same on every rank: so is this decision."""
        if getattr(self.trainer.precision_plugin, "scaler", None) is not None:
            return None
        grads = [p.grad for p in self.parameters() if p.grad is not None]
        norm = torch.nn.utils.get_total_norm(grads) if grads else torch.zeros(())
        return None if bool(torch.isfinite(norm)) else f"gradient norm {float(norm):.4g}"

    def log_step(self, tally: StepTally, n_rays: int) -> None:
        """Log a step taken: its loss terms, the steps skipped so far, field evaluations per ray, the grid's
        occupied fraction, and the fine pass's training PSNR (kept for metrics.json's ``train_mse``)."""
        for name, value in tally.logged.items():
            self.log(f"train/loss/{name}", value)
        self.log("train/loss", sum(tally.logged.values()), prog_bar=True)
        self.log("train/skipped_steps", float(self.skipped_steps))
        self.train_samples += tally.samples
        self.train_sample_rays += n_rays
        self.log("train/samples_per_ray", tally.samples / max(1, n_rays))
        if self.occupancy is not None:
            self.log("train/occupied_fraction", self.occupancy.occupied_fraction())
        if tally.gt_values:
            self.recent_train_mse = [*self.recent_train_mse[-49:], float(tally.fine_sse) / tally.gt_values]
            self.log("train/psnr", metrics.psnr_from_mse(tally.fine_sse / tally.gt_values), prog_bar=True)

    def update_occupancy(self, step: int) -> None:
        """Re-measure the occupancy grid from the density of the field that renders (the fine one where there
        is one) when ``step`` is an update step; its random cells and points are a function of (seed, step)."""
        if self.occupancy is None:
            return
        field = self.fine_field if self.fine_field is not None else self.coarse_field
        generator = torch.Generator().manual_seed(derived_seed(run_seed(), OCCUPANCY_CELLS, step))
        self.occupancy.update(step, field.density, generator)

    def test_summary(self) -> dict:
        """The test pass, for metrics.json (``nerf_lab.record.Quality``): each metric's mean over the tested
        views (a view's index is not averaged), each view's record, and the mean fine-pass training MSE of the
        last 50 steps."""
        records = self.test_records
        keys = [k for k, v in (records[0] if records else {}).items() if not isinstance(v, int)]
        means = {}
        for key in keys:
            values = [r[key] for r in records if r.get(key) is not None]
            means[key] = sum(values) / len(values) if values else None
        recent = list(self.recent_train_mse)
        return {"test": means, "per_view": records, "test_views": len(records),
                "train_mse": sum(recent) / len(recent) if recent else None,
                "metric_sources": dict(self.metric_notes)}

    def startup_summary(self) -> dict[str, int | str | None]:
        """The start-up's steps trained and its loss, for metrics.json."""
        loss = self.startup_loss
        return {"steps_trained": int(self.startup_steps_trained),
                "loss": type(loss).__name__ if loss is not None else None}

    def samples_per_ray(self) -> dict[str, float | None]:
        """Field evaluations per ray (both passes) in training and in the test renders, for metrics.json."""
        render = self.render_samples_per_ray
        return {"train": round(self.train_samples / self.train_sample_rays, 2) if self.train_sample_rays else None,
                "render": round(sum(render) / len(render), 2) if render else None}

    @staticmethod
    def _count_pass(batch, rows: slice, share: float, out, terms, tally: StepTally) -> None:
        """Add one micro-batch's loss terms (weighted by its share of the rays) and its fine-pass squared error
        against the ground truth to ``tally``."""
        for name, value in terms.items():
            tally.logged[name] = tally.logged.get(name, 0.0) + value.detach() * share
        gt = batch["rgb"][rows]  # rows past n_gt (a distillation's novel rays) have no ground truth
        tally.fine_sse = tally.fine_sse + torch.sum((out["rgb"][: gt.shape[0]].detach().float() - gt) ** 2)
        tally.gt_values += gt.numel()

    # ---------------------------------------------------------------- DDP
    def _reduce_step(self, ok: bool, fine_sse: Tensor, gt_values: int, logged: dict[str, Tensor], names: list[str]):
        """The step's one all-reduce under DDP (a collective: every rank calls it, with the same ``names``):
        whether every rank's loss is finite, and the job's loss terms and fine-pass squared error, which are
        the one-process numbers (the ranks' shares are equal). Returns (all finite, sse, values, logged)."""
        world_size = self.trainer.world_size
        as_double = lambda x: torch.as_tensor(x, device=self.device).detach().to(torch.float64).reshape(())  # noqa: E731
        values = torch.stack([as_double(1.0 if ok else 0.0), as_double(fine_sse), as_double(float(gt_values)),
                              *[as_double(logged.get(name, 0.0)) for name in names]])
        torch.distributed.all_reduce(values)
        if int(round(float(values[0]))) != world_size:
            return False, fine_sse, gt_values, logged
        logged = {name: (values[3 + i] / world_size).float() for i, name in enumerate(names)}
        return True, values[1].float(), int(round(float(values[2]))), logged

    def _local_gradients(self, distributed: bool):
        """Under DDP, accumulate this backward's gradients locally (``no_sync``); else nothing."""
        import contextlib

        model = self.trainer.strategy.model if distributed else None
        return model.no_sync() if hasattr(model, "no_sync") else contextlib.nullcontext()

    def _draw_jitter_before_share(self, step: int, rank: int, n_rays: int, step_rows: int) -> None:
        """Make this rank's stratified and importance-sample jitter what one process draws for these rays.

        One process draws the jitter of a step's micro-batches one after another from the step's seed;
        rank ``r`` holds rows ``r * n_rays`` on of the global batch. When its share is whole micro-batches
        it draws (and drops) the jitter of the rows before it, micro-batch by micro-batch with the shapes
        :func:`nerf_lab.volume_rendering.render_rays` draws (coarse ``(rows, n_coarse)``, then fine ``(rows,
        n_fine)``): its rays then get the one-process jitter, and DDP trains the one-process update. A share
        that is not whole micro-batches cannot line up; its rank then draws from a seed of its own (rank 0
        keeps the step's), so that the ranks' jitter does not repeat."""
        if n_rays % step_rows:
            if rank:
                torch.manual_seed(derived_seed(run_seed(), STEP_JITTER, step, rank))
            return
        for _ in range(rank * n_rays // step_rows):
            torch.rand(step_rows, self.sampling.n_coarse, device=self.device)
            if self.fine_field is not None and self.sampling.n_fine > 0:
                torch.rand(step_rows, self.sampling.n_fine, device=self.device)

    def skip_step(self, optimizer, why: str) -> None:
        """Leave the parameters and the optimiser's state as they are for this batch; count it, and stop the
        run after ``max_skipped_in_row`` in a row."""
        optimizer.zero_grad(set_to_none=True)
        self.skipped_steps += 1
        self.skipped_in_row += 1
        self.log("train/skipped_steps", float(self.skipped_steps))
        log.warning("step %d skipped: non-finite %s (%d in a row)", self.global_step, why, self.skipped_in_row)
        if self.skipped_in_row >= self.max_skipped_in_row:
            self.stop_reason = (f"{self.skipped_in_row} steps in a row had a non-finite loss or gradient "
                                f"(last: {why}) at step {self.global_step}")
            self.trainer.should_stop = True

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        checkpoint["nerf_lab"] = {"skipped_steps": self.skipped_steps, "startup_steps": self.startup_steps_trained}

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        self.skipped_steps = int(checkpoint.get("nerf_lab", {}).get("skipped_steps", 0))
        self.startup_steps_trained = int(checkpoint.get("nerf_lab", {}).get("startup_steps", 0))

    def on_train_epoch_end(self) -> None:
        scheduler = self.lr_schedulers()
        if scheduler is not None and self.scheduler_interval == "epoch":
            scheduler.step()

    # ---------------------------------------------------------------- rendering
    def render_views(self, origins: Tensor, directions: Tensor) -> dict[str, Tensor]:
        """Render a whole image (..., 3) rays deterministically, in chunks; the coarse colour head is skipped."""
        chunk = render_chunk_for(self.device, self.sampling.n_coarse + self.sampling.n_fine, self.render_chunk)
        return render_image(self.coarse_field, self.fine_field, origins, directions, self.sampling, self.background,
                            chunk=chunk, occupancy=self.occupancy)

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

    def validation_step(self, batch: Mapping[str, Tensor], batch_idx: int) -> None:
        out = self.render_views(batch["origins"], batch["directions"])
        pred, target = next(iter(self.evaluation_spaces(out["rgb"], batch).values()))
        self.log("val/psnr", metrics.psnr(pred, target), prog_bar=True, batch_size=1)
        if batch_idx == 0 and self.output_dir is not None and not self.trainer.sanity_checking \
                and self.trainer.is_global_zero:  # under DDP every rank renders the same: one writes it
            save_png(self.output_dir / "renders" / "val" / f"step{self.global_step:06d}.png",
                     torch.cat([pred, target], dim=1))

    def on_test_epoch_start(self) -> None:
        self.test_records, self.render_seconds, self._test_renders = [], [], []
        self.render_samples_per_ray = []
        self._load_metric_nets()

    def _load_metric_nets(self) -> None:
        from nerf_lab.lpips import load_lpips, weight_source

        for net in self.lpips_nets:
            if net in self._metric_nets:
                continue
            model, reason = load_lpips(net, self.lpips_weights.get(net))
            self._metric_nets[net] = None if model is None else model.to(self.device)
            if model is None:
                log.warning("LPIPS (%s) is null in metrics.json: %s", net, reason)
                self.metric_notes[f"lpips_{net}"] = {"available": False, "reason": reason}
            else:
                self.metric_notes[f"lpips_{net}"] = {"available": True, "weights": weight_source(net, self.lpips_weights.get(net))}

    def test_step(self, batch: Mapping[str, Tensor], batch_idx: int) -> None:
        if batch.get("padding"):  # a DDP rank with no test view of its own (nerf_lab.data.datamodule.ViewShare)
            return
        start = time.perf_counter()
        out = self.render_views(batch["origins"], batch["directions"])
        self.render_seconds.append(time.perf_counter() - start)
        self.render_samples_per_ray.append(float(out["samples_per_ray"]))
        spaces = self.evaluation_spaces(out["rgb"], batch)
        record: dict = {"view": int(batch["index"])}
        for k, (space, (pred, target)) in enumerate(spaces.items()):
            scores = {"psnr": float(metrics.psnr(pred, target)), "ssim": float(metrics.ssim(pred, target)),
                      **self.extra_test_metrics({**out, "rgb": pred}, {**batch, "rgb": target}, depth=k == 0)}
            if k == 0:
                record.update(scores)  # the run's evaluation space
            if len(spaces) > 1:
                record.update({f"{name}_{space}": value for name, value in scores.items()
                               if not name.startswith("depth")})
        self.test_records.append(record)
        pred, target = next(iter(spaces.values()))
        self._test_renders.append({**{k: v.cpu() for k, v in out.items()}, "rgb": pred.cpu(), "gt": target.cpu()})

    def extra_test_metrics(self, out: Mapping[str, Tensor], batch: Mapping[str, Tensor], depth: bool = True) -> dict:
        """LPIPS per backbone (None when its weights are unavailable) and, where the scene ships exact depth,
        depth error over pixels whose true and predicted opacity both exceed 0.5."""
        record: dict = {}
        pred = out["rgb"].float().clamp(0, 1).permute(2, 0, 1)[None]
        target = batch["rgb"].float().permute(2, 0, 1)[None]
        for net in self.lpips_nets:
            model = self._metric_nets.get(net)
            with torch.autocast(device_type=self.device.type, enabled=False):
                record[f"lpips_{net}"] = None if model is None else float(model(pred, target)[0])
        if depth and "depth" in batch:
            record.update(metrics.depth_errors(out["depth"], batch["depth"], out["opacity"], batch["alpha"]))
        return record

    def on_test_epoch_end(self) -> None:
        """Write each tested view's renders (rgb, depth, opacity, gt) and the turntable. Under DDP the ranks
        tested disjoint views: their records (and render times, depth extents) are gathered here onto every
        rank, sorted by view as one process has them, each rank writes the renders of its own views (no two
        write one file) with the depth range of all views, and rank 0 alone the turntable."""
        from nerf_lab.callbacks import gather_objects

        extent = self._depth_extent(self._test_renders)
        mine = list(self.test_records)
        if rank_and_world(attached_trainer(self))[1] > 1:
            shares = gather_objects(self.trainer, {"records": mine, "render_seconds": self.render_seconds,
                                                   "samples": self.render_samples_per_ray, "extent": extent})
            self.test_records = sorted((r for share in shares for r in share["records"]), key=lambda r: r["view"])
            self.render_seconds = [t for share in shares for t in share["render_seconds"]]
            self.render_samples_per_ray = [n for share in shares for n in share["samples"]]
            extents = [share["extent"] for share in shares if share["extent"] is not None]
            extent = (min(lo for lo, _ in extents), max(hi for _, hi in extents)) if extents else None
        depth_range = self._display_range(extent)
        self.depth_range = depth_range
        if self.output_dir is None:
            self._test_renders = []
            return
        renders = self.output_dir / "renders" / "test"
        for record, out in zip(mine, self._test_renders):
            stem = f"r_{record['view']}"
            save_png(renders / f"{stem}_rgb.png", out["rgb"])
            save_depth_png(renders / f"{stem}_depth.png", out["depth"], out["opacity"], depth_range)
            save_png(renders / f"{stem}_opacity.png", out["opacity"])
            save_png(renders / f"{stem}_gt.png", out["gt"])  # the image it was scored against, for reports
        self._test_renders = []
        datamodule = getattr(self.trainer, "datamodule", None)
        if self.turntable_frames and datamodule is not None and hasattr(datamodule, "turntable_poses") \
                and self.trainer.is_global_zero:
            self.write_turntable(datamodule, self.output_dir / "turntable.gif", depth_range)

    def depth_display_range(self, renders: list[Mapping[str, Tensor]]) -> tuple[float, float]:
        """The depth range the colour map spans: min/max of rendered depth where opacity > 0.5 (else near/far)."""
        return self._display_range(self._depth_extent(renders))

    @staticmethod
    def _depth_extent(renders: list[Mapping[str, Tensor]]) -> tuple[float, float] | None:
        """(min, max) of rendered depth where opacity > 0.5 over ``renders``; None where there is none."""
        depths = torch.cat([r["depth"][r["opacity"] > 0.5] for r in renders]) if renders else torch.empty(0)
        if depths.numel() == 0:
            return None
        return float(depths.min()), float(depths.max())

    def _display_range(self, extent: tuple[float, float] | None) -> tuple[float, float]:
        if extent is None:
            return (self.sampling.near, self.sampling.far)
        lo, hi = extent
        return (lo, hi if hi > lo else lo + 1e-3)

    def write_turntable(self, datamodule, path: Path, depth_range: tuple[float, float]) -> None:
        from tqdm import tqdm

        from nerf_lab.cameras import rays_from_pose
        from nerf_lab.visualize import depth_to_rgb

        views = datamodule.splits["test"]
        frames = []
        poses = datamodule.turntable_poses(self.turntable_frames)
        for pose in tqdm(poses, desc="turntable", unit="frame", leave=False):
            origins, directions = rays_from_pose(pose, views.height, views.width, views.camera(0))
            with self.trainer.precision_plugin.forward_context():  # epoch-end hooks run outside it
                out = self.render_views(origins.to(self.device), directions.to(self.device))
            frames.append(torch.cat([out["rgb"].cpu(), depth_to_rgb(out["depth"].cpu(), out["opacity"].cpu(), depth_range)], dim=1))
        save_gif(path, frames)

    def parameter_count(self) -> int:
        return sum(p.numel() for p in self.parameters())
