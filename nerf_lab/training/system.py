"""The LightningModule: the step mechanics around a :class:`nerf_lab.engine.model.NeRFModel` (micro-batches, the
non-finite skip, DDP's jitter and all-reduce, the optimiser and schedule, logging), the validation renders and
the test pass that writes renders and per-view metrics."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import lightning.pytorch as pl
import torch
from torch import Tensor

from nerf_lab.engine import metrics
from nerf_lab.engine.device import rank_and_world
from nerf_lab.errors import UserInputError
from nerf_lab.training.lightning_private import attached_trainer, logs_this_step
from nerf_lab.engine.model import NeRFModel
from nerf_lab.seeding import OCCUPANCY_CELLS, REGULARIZED_VERTICES, STEP_JITTER, derived_seed, run_seed
from nerf_lab.visualize import check_video, save_png, save_test_renders, save_turntable

log = logging.getLogger(__name__)


def upgrade_state_dict(state: dict[str, Tensor]) -> dict[str, Tensor]:
    """A checkpoint's weights written before the system held its fields in ``model``, renamed as they are
    now (``fine_field.x`` -> ``model.fine_field.x``); today's are returned as they are."""
    if any(key.startswith("model.") for key in state):
        return state
    return {f"model.{key}": value for key, value in state.items()}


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
    """Trains ``model`` (a :class:`nerf_lab.engine.model.NeRFModel`: its fields, sampling, losses, metrics).

    Each optimiser step takes one batch (``data.batch_size`` rays, or whole patches) and splits it into
    micro-batches of ``micro_batch`` rays whose gradients accumulate before one Adam step: the same
    mathematics as the whole batch, with activations small enough to stay in cache.
    """

    def __init__(
        self,
        model: NeRFModel,
        optimizer: Callable[..., torch.optim.Optimizer],
        scheduler: Callable[..., torch.optim.lr_scheduler.LRScheduler] | None = None,
        micro_batch: int = 256,
        micro_batch_samples: int | None = None,
        compile_fields: bool = False,
        output_dir: str | None = None,
        turntable_frames: int = 40,
        scheduler_interval: str = "step",
        max_skipped_in_row: int = 25,
        video_fps: float = 24,
        video_quality: float = 8,
    ) -> None:
        super().__init__()
        self.automatic_optimization = False
        self.model = model
        self.startup_steps_trained = 0
        self.optimizer_factory, self.scheduler_factory = optimizer, scheduler
        if scheduler_interval not in ("step", "epoch"):
            raise UserInputError(f"system.scheduler_interval must be 'step' or 'epoch', got {scheduler_interval!r}")
        self.scheduler_interval = scheduler_interval  # the lr scheduler steps after every step, or every epoch
        self.micro_batch = int(micro_batch)
        self.compile_fields = bool(compile_fields)
        self.output_dir = Path(output_dir) if output_dir else None
        self.turntable_frames = turntable_frames
        # the turntable's MP4 (turntable.mp4, beside the GIF): frames per second, and imageio's quality 0-10
        self.video_fps, self.video_quality = check_video(video_fps, video_quality, "system.video_fps",
                                                         "system.video_quality")
        self.test_records: list[dict] = []
        self.render_seconds: list[float] = []
        self.recent_train_mse: list[float] = []  # fine-pass MSE against the ground truth, the last 50 steps
        if int(max_skipped_in_row) < 1:
            raise UserInputError(f"system.max_skipped_in_row must be >= 1, got {max_skipped_in_row!r}")
        # a step whose loss or gradient is not finite is skipped (no parameter or Adam state changes);
        # this many in a row stop the run (stop_reason), keeping the last good checkpoint
        self.max_skipped_in_row = int(max_skipped_in_row)
        # at most this many field evaluations a pass, in one process: a micro-batch of fewer rays (a power of two)
        # where the last step's samples per ray (before any, every sample) times micro_batch would go over
        if micro_batch_samples is not None and int(micro_batch_samples) < 1:
            raise UserInputError(f"system.micro_batch_samples must be a whole number >= 1 or null, got "
                                 f"{micro_batch_samples!r}")
        self.micro_batch_samples = None if micro_batch_samples is None else int(micro_batch_samples)
        self.last_samples_per_ray: float | None = None
        self.skipped_steps, self.skipped_in_row = 0, 0
        self.stop_reason: str | None = None
        # field evaluations per ray, in training and in the test renders
        self.train_samples, self.train_sample_rays = 0, 0
        self.step_logs: tuple[StepTally, int] | None = None  # the step just taken, for on_train_batch_end's logs
        self.render_samples_per_ray: list[float] = []

    def configure_model(self) -> None:
        """With ``compile_fields``, ``torch.compile`` each field in place (parameter names and checkpoints
        stay as they are; the first steps pay the compile time)."""
        if self.compile_fields:
            for field in self.model.fields():
                field.compile()

    # ---------------------------------------------------------------- training
    def configure_optimizers(self):
        params = [p for p in self.parameters() if p.requires_grad]
        optimizer = self.optimizer_factory(params)
        if self.scheduler_factory is None:
            return optimizer
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": self.scheduler_factory(optimizer),
                                                         "interval": self.scheduler_interval}}

    def _micro_batch_rays(self, distributed: bool) -> int:
        """Rays a pass: ``micro_batch``, or the largest power of two at most that whose samples (at the last step's
        samples per ray; every sample before the first step) stay within ``micro_batch_samples``. An occupancy
        grid keeps every sample until it has learnt where space is empty: 1024 rays of 256 samples in one pass
        took the hash grid's peak RSS from ~950 to 1,120 MB (docs/performance.md: The hash grid, fourth round).
        Under DDP every rank splits the same (the jitter each rank skips depends on it): ``micro_batch``."""
        if self.micro_batch_samples is None or distributed:
            return self.micro_batch
        per_ray = self.last_samples_per_ray
        if per_ray is None:  # every sample: the coarse pass's, and the fine pass's coarse + fine
            sampling = self.model.sampling
            per_ray = sampling.n_coarse + (sampling.n_coarse + sampling.n_fine if sampling.n_fine else 0)
        fits = int(self.micro_batch_samples / max(float(per_ray), 1e-6))
        if fits >= self.micro_batch:
            return self.micro_batch
        return 1 << max(0, fits.bit_length() - 1)

    def _micro_batch_rows(self, batch: Mapping, distributed: bool = False) -> int:
        rays = self._micro_batch_rays(distributed)
        patch = batch.get("patch_size")
        if patch is None:
            return rays
        per_patch = int(patch) ** 2
        return per_patch * max(1, rays // per_patch)

    def training_step(self, batch: Mapping[str, Tensor], batch_idx: int) -> None:
        """One optimiser step over ``batch``: its micro-batches' forward and backward (:meth:`accumulate`),
        skipped where the loss or the gradient is not finite (:meth:`skip_step`), then the step and its logs."""
        step = self.global_step + self.skipped_steps
        # this step's stratified jitter is a function of (seed, step): a resumed run draws the same
        torch.manual_seed(derived_seed(run_seed(), STEP_JITTER, step))
        optimizer = self.optimizers()
        optimizer.zero_grad(set_to_none=True)
        self.model.update_occupancy(step, self.step_generator(OCCUPANCY_CELLS, step))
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
        rank, world_size = rank_and_world(attached_trainer(self))
        distributed = world_size > 1
        step_rows = self._micro_batch_rows(batch, distributed)
        if distributed:
            self._draw_jitter_before_share(step, rank, n_rays, step_rows)
        starts = list(range(0, n_rays, step_rows))
        tally = StepTally(logged={}, fine_sse=torch.zeros((), device=self.device))
        self._regularize(step, distributed, tally)
        terms: dict[str, Tensor] = {}
        last_pass = None  # under DDP: the last micro-batch, whose backward (the gradient all-reduce) waits for every rank
        for k, start in enumerate(starts):
            rows = slice(start, min(start + step_rows, n_rays))
            share = (rows.stop - rows.start) / n_rays
            out = self.model.get_outputs(batch["origins"][rows], batch["directions"][rows])
            terms = self.model.get_loss_dict(out, batch, rows)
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

    @staticmethod
    def step_generator(stream: int, step: int) -> torch.Generator:
        """A CPU generator seeded by (run seed, ``stream``, ``step``): a resumed run, and every DDP rank, draws
        the same."""
        return torch.Generator().manual_seed(derived_seed(run_seed(), stream, step))

    def _regularize(self, step: int, distributed: bool, tally: StepTally) -> None:
        """The backward of the model's own regularization (a voxel grid's total variation), once a step, where
        it has one: logged as ``train/loss/regularization`` (in one process; under DDP the step's reduced log
        holds the loss terms only). Its vertices are a function of (seed, step), so every DDP rank adds the
        same gradient (kept by the all-reduce's mean)."""
        penalty = self.model.regularization(self.step_generator(REGULARIZED_VERTICES, step))
        if penalty is None:
            return
        if bool(torch.isfinite(penalty)):  # a non-finite one shows in the gradient's norm and skips the step
            tally.logged["regularization"] = penalty.detach()
        with self._local_gradients(distributed):
            self.manual_backward(penalty)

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
        """Count a step taken (its field evaluations, the fine pass's training MSE, kept for metrics.json's
        ``train_mse``) and keep its logs for :meth:`on_train_batch_end`."""
        self.train_samples += tally.samples
        self.train_sample_rays += n_rays
        self.last_samples_per_ray = tally.samples / max(1, n_rays)
        if tally.gt_values:
            self.recent_train_mse = [*self.recent_train_mse[-49:], float(tally.fine_sse) / tally.gt_values]
        self.step_logs = (tally, n_rays)

    def on_train_batch_end(self, outputs, batch, batch_idx: int) -> None:
        """Log the step just taken (its loss terms, the steps skipped so far, field evaluations per ray, the
        grid's occupied fraction, the fine pass's training PSNR) where the loggers write this step: every
        ``trainer.log_every_n_steps``, and the last of a run the clock stops. Each ``self.log`` costs Lightning
        ~0.7 ms, so logging every step cost 12% of the hash grid's step (docs/performance.md: The hash grid,
        fourth round)."""
        pending, self.step_logs = self.step_logs, None
        if pending is None or not logs_this_step(self.trainer):
            return
        tally, n_rays = pending
        for name, value in tally.logged.items():
            self.log(f"train/loss/{name}", value)
        self.log("train/loss", sum(tally.logged.values()), prog_bar=True)
        self.log("train/skipped_steps", float(self.skipped_steps))
        self.log("train/samples_per_ray", tally.samples / max(1, n_rays))
        if self.model.occupancy is not None:
            self.log("train/occupied_fraction", self.model.occupancy.occupied_fraction())
        if tally.gt_values:
            self.log("train/psnr", metrics.psnr_from_mse(tally.fine_sse / tally.gt_values), prog_bar=True)

    def test_summary(self) -> dict:
        """The test pass, for metrics.json (``nerf_lab.training.record.Quality``): each metric's mean over the tested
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
                "metric_sources": dict(self.model.metric_notes)}

    def startup_summary(self) -> dict[str, int | str | None]:
        """The start-up's steps trained and its loss, for metrics.json."""
        loss = self.model.startup_loss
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
        :func:`nerf_lab.engine.volume_rendering.render_rays` draws (coarse ``(rows, n_coarse)``, then fine ``(rows,
        n_fine)``): its rays then get the one-process jitter, and DDP trains the one-process update. A share
        that is not whole micro-batches cannot line up; its rank then draws from a seed of its own (rank 0
        keeps the step's), so that the ranks' jitter does not repeat."""
        if n_rays % step_rows:
            if rank:
                torch.manual_seed(derived_seed(run_seed(), STEP_JITTER, step, rank))
            return
        for _ in range(rank * n_rays // step_rows):
            torch.rand(step_rows, self.model.sampling.n_coarse, device=self.device)
            if self.model.fine_field is not None and self.model.sampling.n_fine > 0:
                torch.rand(step_rows, self.model.sampling.n_fine, device=self.device)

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
        checkpoint["state_dict"] = upgrade_state_dict(checkpoint["state_dict"])
        self.skipped_steps = int(checkpoint.get("nerf_lab", {}).get("skipped_steps", 0))
        self.startup_steps_trained = int(checkpoint.get("nerf_lab", {}).get("startup_steps", 0))

    def on_train_epoch_end(self) -> None:
        scheduler = self.lr_schedulers()
        if scheduler is not None and self.scheduler_interval == "epoch":
            scheduler.step()

    # ---------------------------------------------------------------- rendering
    def validation_step(self, batch: Mapping[str, Tensor], batch_idx: int) -> None:
        out = self.model.render_views(batch["origins"], batch["directions"])
        pred, target = next(iter(self.model.evaluation_spaces(out["rgb"], batch).values()))
        self.log("val/psnr", metrics.psnr(pred, target), prog_bar=True, batch_size=1)
        if batch_idx == 0 and not self.trainer.sanity_checking \
                and self.trainer.is_global_zero:  # under DDP every rank renders the same: one writes it
            from nerf_lab.training.loggers import log_validation_images, takes_images
            from nerf_lab.visualize import depth_to_rgb

            shown = torch.cat([pred, target], dim=1)
            if self.output_dir is not None:
                save_png(self.output_dir / "renders" / "val" / f"step{self.global_step:06d}.png", shown)
            if takes_images(self.trainer.loggers):  # the CSV logger alone: no depth picture to make
                log_validation_images(self.trainer, {"val/render_gt": shown, "val/depth": depth_to_rgb(
                    out["depth"], out["opacity"], self.depth_display_range([out]))}, self.global_step)

    def on_test_epoch_start(self) -> None:
        self.test_records, self.render_seconds, self._test_renders = [], [], []
        self.render_samples_per_ray = []
        self.model.load_metric_nets(self.device)

    def test_step(self, batch: Mapping[str, Tensor], batch_idx: int) -> None:
        if batch.get("padding"):  # a DDP rank with no test view of its own (nerf_lab.data.datamodule.ViewShare)
            return
        start = time.perf_counter()
        out = self.model.render_views(batch["origins"], batch["directions"])
        self.render_seconds.append(time.perf_counter() - start)
        self.render_samples_per_ray.append(float(out["samples_per_ray"]))
        spaces = self.model.evaluation_spaces(out["rgb"], batch)
        self.test_records.append({"view": int(batch["index"]), **self.model.get_metrics_dict(out, batch, spaces)})
        pred, target = next(iter(spaces.values()))
        self._test_renders.append({**{k: v.cpu() for k, v in out.items()}, "rgb": pred.cpu(), "gt": target.cpu()})

    def on_test_epoch_end(self) -> None:
        """Write each tested view's renders (rgb, depth, opacity, gt) and the turntable. Under DDP the ranks
        tested disjoint views: their records (and render times, depth extents) are gathered here onto every
        rank, sorted by view as one process has them, each rank writes the renders of its own views (no two
        write one file) with the depth range of all views, and rank 0 alone the turntable."""
        from nerf_lab.training.callbacks import gather_objects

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
        save_test_renders(self.output_dir / "renders" / "test",
                          [(record["view"], out) for record, out in zip(mine, self._test_renders)], depth_range)
        self._test_renders = []
        datamodule = getattr(self.trainer, "datamodule", None)
        if self.turntable_frames and datamodule is not None and hasattr(datamodule, "turntable_poses") \
                and self.trainer.is_global_zero:
            self.write_turntable(datamodule, self.output_dir / "turntable.gif", depth_range)  # and turntable.mp4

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
            return (self.model.sampling.near, self.model.sampling.far)
        lo, hi = extent
        return (lo, hi if hi > lo else lo + 1e-3)

    def write_turntable(self, datamodule, path: Path, depth_range: tuple[float, float]) -> None:
        """The turntable GIF at ``path`` of ``turntable_frames`` poses (the data module's), at the test views'
        camera, and its MP4 beside it (``path`` with suffix ``.mp4``, at ``video_fps`` and ``video_quality``)."""
        from nerf_lab.engine.cameras import rays_from_pose

        views = datamodule.splits["test"]

        def render_pose(pose: Tensor) -> dict[str, Tensor]:
            origins, directions = rays_from_pose(pose, views.height, views.width, views.camera(0))
            with self.trainer.precision_plugin.forward_context():  # epoch-end hooks run outside it
                return self.model.render_views(origins.to(self.device), directions.to(self.device))

        save_turntable(path, render_pose, datamodule.turntable_poses(self.turntable_frames), depth_range,
                       video=(self.video_fps, self.video_quality))

    def parameter_count(self) -> int:
        return sum(p.numel() for p in self.parameters())
