"""Callbacks: the cost meter that records what a run's accuracy cost in time, memory and throughput, the
collapse guard that notices when training has fallen into an empty (background-only) scene, the
interrupt checkpoint that saves a run stopped by Ctrl-C or SIGTERM, and the return of the heap's free pages."""

from __future__ import annotations

import logging
import resource
import signal
import sys
import threading
import time
from pathlib import Path

import lightning.pytorch as pl
import torch

from nerf_lab.files import write_json
from nerf_lab.training import allocator
from nerf_lab.training.lightning_private import dump_checkpoint
from nerf_lab.engine.losses import HuberLoss, SSIMLoss
from nerf_lab.engine.metrics import psnr
from nerf_lab.training.record import interrupted_record

log = logging.getLogger(__name__)


def peak_rss_bytes() -> int:
    """Peak resident set size of this process (bytes): since the last :func:`reset_peak_rss` where Linux
    allows it (``VmHWM``), else since the process started."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(peak if sys.platform == "darwin" else peak * 1024)


_peak_rss_reset = False


def reset_peak_rss() -> bool:
    """Start the peak-RSS count afresh (Linux: ``5`` to ``/proc/self/clear_refs``), so that each run of a
    multirun sweep, which shares one process, reports its own peak. Returns whether it could."""
    global _peak_rss_reset
    try:
        Path("/proc/self/clear_refs").write_text("5")
        _peak_rss_reset = True
    except OSError:
        _peak_rss_reset = False
    return _peak_rss_reset


def peak_rss_since() -> str:
    """What :func:`peak_rss_bytes` counts from: ``"run start"`` after a reset that worked, else
    ``"process start"`` (recorded beside each run's ``peak_rss_mb``)."""
    return "run start" if _peak_rss_reset else "process start"


def gather_objects(trainer, obj) -> list:
    """``obj`` of every DDP process, in rank order, on every process (``all_gather_object``: a collective,
    every rank must call it); ``[obj]`` in a single process."""
    if int(getattr(trainer, "world_size", 1)) <= 1 or not (torch.distributed.is_available()
                                                          and torch.distributed.is_initialized()):
        return [obj]
    gathered: list = [None] * torch.distributed.get_world_size()
    torch.distributed.all_gather_object(gathered, obj)
    return gathered


class CostMeter(pl.Callback):
    """Measures train wall time (whole ``fit``, validation included), time inside training steps, steps,
    rays per second of step time, peak RSS, peak CUDA memory on a GPU, and render seconds per test image.
    ``summary()`` returns them for ``metrics.json``.

    Under DDP (W processes) each process measures itself, and at the end of fit (and again at the end of
    the test pass, for the memory peaks) the processes' numbers are gathered onto every process: the summary
    is the job's: ``rays_trained`` summed over the ranks, ``train_step_s`` / ``train_wall_s`` of the
    slowest rank, ``rays_per_s`` the job's rays over that time, ``peak_rss_mb`` summed over the ranks (and
    per rank in ``ranks``), ``peak_cuda_mb`` the largest GPU's; ``steps`` are optimiser steps, as in one
    process. ``world_size`` says how many processes trained."""

    def __init__(self) -> None:
        self.fit_seconds = 0.0
        self.step_seconds = 0.0
        self.steps = 0
        self.rays = 0  # the job's rays (all ranks), checkpointed: a resumed run's count goes on from it
        self._rays_before = 0  # ... up to this fit (from a checkpoint)
        self.rank_rays = 0  # this process's own rays in this fit
        self.world_size = 1
        self.ranks: list[dict] = []  # per rank, gathered under DDP

    def on_fit_start(self, trainer, pl_module) -> None:
        self._fit_start = time.perf_counter()
        self.world_size = int(getattr(trainer, "world_size", 1) or 1)
        self._rays_before, self.rank_rays = self.rays, 0
        if torch.cuda.is_available():
            torch.cuda.reset_peak_memory_stats()

    def on_fit_end(self, trainer, pl_module) -> None:
        self.fit_seconds += time.perf_counter() - self._fit_start
        self._fit_start = None
        self._gather(trainer)

    def on_test_end(self, trainer, pl_module) -> None:
        self._gather(trainer)  # the memory peaks again, the test pass included

    def _gather(self, trainer) -> None:
        if self.world_size <= 1:
            return
        mine = {"rank": int(trainer.global_rank), "rays": self.rank_rays, "steps": self.steps,
                "train_step_s": round(self.step_seconds, 3), "train_wall_s": round(self.fit_seconds, 3),
                "peak_rss_mb": round(peak_rss_bytes() / 2**20, 1),
                "peak_cuda_mb": round(torch.cuda.max_memory_allocated() / 2**20, 1) if torch.cuda.is_available() else None}
        self.ranks = gather_objects(trainer, mine)
        self.rays = self._rays_before + sum(r["rays"] for r in self.ranks)

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if pl_module.device.type == "cuda":
            torch.cuda.synchronize()
        self._step_start = time.perf_counter()

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if pl_module.device.type == "cuda":
            torch.cuda.synchronize()
        self.step_seconds += time.perf_counter() - self._step_start
        self.steps += 1
        self.rank_rays += int(batch["origins"].shape[0])
        # every rank trains an equal share (nerf_lab.data.datamodule.rank_share); summed exactly at fit end
        self.rays = self._rays_before + self.rank_rays * self.world_size

    def on_validation_epoch_start(self, trainer, pl_module) -> None:
        if trainer.state.fn != "fit":
            return
        # the time the model being validated had cost: logged beside val/psnr for PSNR-against-time curves
        self._at_validation = {"time/train_step_s": self.step_seconds,
                               "time/train_wall_s": self.fit_seconds + time.perf_counter() - self._fit_start}

    def on_validation_epoch_end(self, trainer, pl_module) -> None:
        if not trainer.sanity_checking and trainer.state.fn == "fit":
            pl_module.log_dict({k: float(v) for k, v in self._at_validation.items()})

    def state_dict(self) -> dict:
        # a checkpoint saved during fit carries the time spent so far, so a resumed run's time adds up
        running = time.perf_counter() - self._fit_start if getattr(self, "_fit_start", None) is not None else 0.0
        return {"fit_seconds": self.fit_seconds + running, "step_seconds": self.step_seconds, "steps": self.steps,
                "rays": self.rays}

    def load_state_dict(self, state_dict: dict) -> None:
        self.fit_seconds = state_dict["fit_seconds"]
        self.step_seconds = state_dict["step_seconds"]
        self.steps = state_dict["steps"]
        self.rays = self._rays_before = state_dict["rays"]

    def summary(self, pl_module: pl.LightningModule | None = None) -> dict:
        render = list(getattr(pl_module, "render_seconds", []) or [])
        wall_s, step_s = self.fit_seconds, self.step_seconds
        peak_rss = round(peak_rss_bytes() / 2**20, 1)
        peak_cuda = round(torch.cuda.max_memory_allocated() / 2**20, 1) if torch.cuda.is_available() else None
        if self.ranks:  # DDP: the job's
            wall_s = max(r["train_wall_s"] for r in self.ranks)
            step_s = max(r["train_step_s"] for r in self.ranks)
            peak_rss = round(sum(r["peak_rss_mb"] for r in self.ranks), 1)
            cuda = [r["peak_cuda_mb"] for r in self.ranks if r["peak_cuda_mb"] is not None]
            peak_cuda = max(cuda) if cuda else None
        out = {
            "train_wall_s": round(wall_s, 3),
            "train_step_s": round(step_s, 3),
            "steps": self.steps,
            "rays_trained": self.rays,
            "rays_per_s": round(self.rays / step_s, 1) if step_s > 0 else None,
            "skipped_steps": int(getattr(pl_module, "skipped_steps", 0) or 0),
            "peak_rss_mb": peak_rss,
            "peak_rss_since": peak_rss_since(),
            "peak_cuda_mb": peak_cuda,
            "render_s_per_image": round(sorted(render)[len(render) // 2], 4) if render else None,
            "world_size": self.world_size,
        }
        if self.ranks:
            out["ranks"] = self.ranks
        if pl_module is not None and hasattr(pl_module, "parameter_count"):
            out["parameters"] = pl_module.parameter_count()
        if pl_module is not None and hasattr(pl_module, "samples_per_ray"):
            out["samples_per_ray"] = pl_module.samples_per_ray()  # field evaluations per ray, both passes
        from nerf_lab.training.machine import machine_info

        out["machine"] = machine_info(pl_module.device if pl_module is not None else None)
        return out


def foreground_mask(images: torch.Tensor, alphas: torch.Tensor | None, background: torch.Tensor | None,
                    colour_tol: float = 0.1) -> torch.Tensor:
    """Pixels that show the scene rather than the background: alpha > 0.5 (where the views have alpha)
    and a colour more than ``colour_tol`` (in any channel) away from the background.

    Args:
        images: (..., 3) in [0, 1], blended onto ``background``; alphas: (...) or None; background: (3,) or None (black).

    Returns:
        (...) bool.
    """
    bg = torch.zeros(3) if background is None else background.to(images)
    mask = (images - bg).abs().amax(dim=-1) > colour_tol
    if alphas is not None:
        mask &= alphas > 0.5
    return mask


class CollapseGuard(pl.Callback):
    """Detects the empty-scene collapse: on training rays whose target is foreground, the rendering has
    become the background (opacity ~0, or opaque in the background's colour) and has stopped improving.

    Every ``check_every`` steps it renders ``probe_rays`` fixed foreground training rays (deterministic,
    no gradient) and logs ``guard/fg_opacity``, ``guard/fg_psnr`` and ``guard/fg_background_share``: the
    share of those rays rendered within ``colour_tol`` of the background colour. A check counts as
    collapsed when more than ``background_share`` of them look like background; ``patience`` collapsed
    checks in a row, after ``min_step``, with fg PSNR not improving by ``min_improvement_db``, is a
    collapse. Then it warns once with what to try, records the step, and with ``restart`` asks the run
    (``nerf_lab.training.run``) to start again from a fresh initialisation with the next remedy of ``remedies`` (the
    ladder of :mod:`nerf_lab.training.remedies`: each restart changes what is thought to cause the collapse), at most
    ``max_restarts`` times. The run says which remedy comes next (``next_remedy``; None: none is left, and
    the guard does not restart).

    Under DDP (more than one process) it never restarts: it warns and records the collapse, and training
    goes on. A restart moves the run dir's ``checkpoints/``, ``logs/`` and ``renders/`` aside and builds a
    new trainer, which every process would do at once in the shared dir. (Every rank checks, on the same
    weights, and comes to the same verdict.)
    """

    #: the default remedy ladder (nerf_lab.training.remedies)
    DEFAULT_REMEDIES = ("mse_startup", "longer_startup", "lower_lr", "next_seed")

    def __init__(self, check_every: int = 50, probe_rays: int = 512, min_step: int = 200, patience: int = 4,
                 background_share: float = 0.9, colour_tol: float = 0.1, min_improvement_db: float = 0.5,
                 restart: bool = True, max_restarts: int = 2,
                 remedies: tuple[str, ...] = DEFAULT_REMEDIES,
                 restarts_done: int = 0, next_remedy: str | None = None) -> None:
        from nerf_lab.errors import UserInputError
        from nerf_lab.training.remedies import check_ladder

        if check_every < 1 or probe_rays < 1 or patience < 1 or max_restarts < 0:
            raise UserInputError("callbacks.collapse_guard: check_every, probe_rays and patience must be >= 1, "
                             "max_restarts >= 0")
        self.remedies = check_ladder(remedies)
        #: the restarts this run has had before this attempt, and what the next restart would change (the run
        #: works it out from the ladder; None: no restart left)
        self.restarts_done, self.next_remedy = int(restarts_done), next_remedy
        self.check_every, self.probe_rays, self.min_step, self.patience = check_every, probe_rays, min_step, patience
        self.background_share, self.colour_tol = background_share, colour_tol
        self.min_improvement_db = min_improvement_db
        self.restart, self.max_restarts = restart, max_restarts
        self.history: list[dict] = []
        self.collapse_step: int | None = None
        self.restart_requested = False
        self.final_check: dict | None = None  # the final weights' measure (on_train_end)
        self._probe: dict[str, torch.Tensor] | None = None

    def on_fit_start(self, trainer, pl_module) -> None:
        data = getattr(trainer, "datamodule", None)
        views = getattr(data, "train_views", None) if data is not None else None
        self._probe = None
        if views is None or views.images is None:
            return
        background = getattr(pl_module, "background", None)
        mask = foreground_mask(views.images, views.alphas, None if background is None else background.cpu(),
                               self.colour_tol).reshape(-1)
        index = mask.nonzero().squeeze(-1)
        if index.numel() < 16:
            log.info("collapse guard off: the training views have %d foreground pixels", index.numel())
            return
        pick = torch.randperm(index.numel(), generator=torch.Generator().manual_seed(0))[: self.probe_rays]
        rows = index[pick]
        origins, directions = data.train_rays(rows)
        self._probe = {"origins": origins, "directions": directions, "rgb": views.images.reshape(-1, 3)[rows]}

    @torch.no_grad()
    def measure(self, pl_module) -> dict[str, float]:
        """fg opacity, fg PSNR and the share of fg rays rendered as background, on the probe rays."""
        probe = {k: v.to(pl_module.device) for k, v in self._probe.items()}
        with pl_module.trainer.precision_plugin.forward_context():
            out = pl_module.model.render_views(probe["origins"], probe["directions"])
        rgb = out["rgb"].float()
        bg = torch.zeros(3, device=rgb.device) if pl_module.model.background is None else pl_module.model.background.to(rgb)
        looks_empty = (rgb - bg).abs().amax(dim=-1) <= self.colour_tol
        return {"fg_opacity": float(out["opacity"].mean()), "fg_psnr": float(psnr(rgb, probe["rgb"])),
                "fg_background_share": float(looks_empty.float().mean())}

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        step = trainer.global_step
        if self._probe is None or step % self.check_every or self.collapse_step is not None:
            return
        if self.history and self.history[-1]["step"] == step:  # a skipped (non-finite) step did not move on
            return
        was_training = pl_module.training
        pl_module.eval()
        stats = self.measure(pl_module)
        pl_module.train(was_training)
        self.history.append({"step": step, **stats})
        pl_module.log_dict({f"guard/{k}": v for k, v in stats.items()})
        if self.collapsed(step):
            self.on_collapse(trainer, step)

    def collapsed(self, step: int) -> bool:
        """``patience`` checks in a row look like background, past ``min_step``, without fg PSNR improving."""
        recent = self.history[-self.patience:]
        if step < self.min_step or len(recent) < self.patience:
            return False
        if any(h["fg_background_share"] <= self.background_share for h in recent):
            return False
        return recent[-1]["fg_psnr"] - recent[0]["fg_psnr"] < self.min_improvement_db

    def on_collapse(self, trainer, step: int) -> None:
        self.collapse_step = step
        distributed = int(getattr(trainer, "world_size", 1) or 1) > 1
        will_restart = (self.restart and self.restarts_done < self.max_restarts
                        and self.next_remedy is not None and not distributed)
        log.warning(
            "collapse detected at step %d: the foreground training rays render as the background "
            "(%.0f%% of them; fg opacity %.3f, fg PSNR %.2f dB, not improving). %s Things to try: %s"
            "data.precrop_steps (train on the image centre first), a lower model.lr, "
            "model.last_interval=far, another seed.", step, 100 * self.history[-1]["fg_background_share"],
            self.history[-1]["fg_opacity"], self.history[-1]["fg_psnr"],
            f"Restarting from a fresh initialisation with the next remedy: {self.next_remedy}." if will_restart else
            "Training goes on (no restart under DDP)." if self.restart and distributed else "Training goes on.",
            loss_hint(getattr(getattr(trainer, "lightning_module", None), "loss", None)))
        if will_restart:
            self.restart_requested = True
            trainer.should_stop = True

    def on_train_end(self, trainer, pl_module) -> None:
        """Measure the final weights once more: a run may come back after a collapse (training goes on
        without a restart), or collapse after the last check."""
        if self._probe is None or self.restart_requested:
            return
        was_training = pl_module.training
        pl_module.eval()
        self.final_check = {"step": trainer.global_step, **self.measure(pl_module)}
        pl_module.train(was_training)

    def summary(self) -> dict:
        """What the guard saw; ``final_looks_empty``: the final weights render more than ``background_share`` of
        the probe rays as background (None: no final check, e.g. the guard was off)."""
        final = self.final_check
        return {"collapse_detected": self.collapse_step is not None, "collapse_step": self.collapse_step,
                "checks": len(self.history), "last_check": self.history[-1] if self.history else None,
                "final_check": final,
                "final_looks_empty": None if final is None else final["fg_background_share"] > self.background_share}


def loss_hint(loss) -> str:
    """What to try first where the loss itself takes away the pull of the foreground's large early residuals
    (docs/startup.md: Why Huber and SSIM collapsed; SSIM's collapse: too few patches per batch); "" for other
    losses."""
    if isinstance(loss, HuberLoss):
        return (f"loss=mse or loss=log_cosh (Huber caps each residual's gradient at loss.delta={loss.delta:g}, "
                "which weakens the pull of the foreground's large early residuals), ")
    if isinstance(loss, SSIMLoss) and loss.mse_weight < 1:
        return ("more, smaller SSIM patches (data.n_patches up, data.patch_size down: with few patches many batches "
                "hold only background, docs/startup.md: SSIM's collapse), loss=mse or loss=log_cosh, ")
    return ""


class ReturnFreedMemory(pl.Callback):
    """Hand the heap's free pages back to the OS (``allocator.return_freed_memory``) every ``every_n_steps``
    training steps (None: never during training) and before the test pass's first view (its LPIPS networks
    loaded: loading VGG's raised RSS by 67 MB, 1 MB after a return).

    ``allocator: keep_freed_memory`` keeps freed blocks in the heap for the next step's reuse. With an occupancy
    grid the kept samples change in number at every step, blocks of ever new sizes land between live ones, and
    the heap's free pages stayed resident: the hash grid's RSS rose from 774 to 1,000 MB over 10 minutes on mic,
    621 MB of it heap; one return took it from 1,014 to 760 MB and training touched it all again within 40 s
    (docs/performance.md: The hash grid, fourth round). Returned every 100 steps, training held 780-840 MB for
    6.4 k page faults a second, and ran as fast as without (a 3-minute A/B)."""

    def __init__(self, every_n_steps: int | None = 100) -> None:
        if every_n_steps is not None and int(every_n_steps) < 1:
            raise ValueError(f"every_n_steps must be >= 1 or None, got {every_n_steps!r}")
        self.every_n_steps = None if every_n_steps is None else int(every_n_steps)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if self.every_n_steps is not None and trainer.global_step % self.every_n_steps == 0:
            allocator.return_freed_memory()

    def on_test_batch_start(self, trainer, pl_module, batch, batch_idx, dataloader_idx=0) -> None:
        if batch_idx == 0:  # training's kept pages and the LPIPS weights' loading, before the test renders
            allocator.return_freed_memory()


class InterruptCheckpoint(pl.Callback):
    """On Ctrl-C (SIGINT) or SIGTERM during fit, save ``<checkpoints>/last.ckpt`` at the step reached and
    write ``metrics.json`` with ``status: interrupted``, the step and the command that resumes the run.

    Lightning turns SIGTERM into an exception at the next batch boundary. SIGINT is deferred the same way:
    during fit, the first Ctrl-C only sets a flag and the next batch boundary raises KeyboardInterrupt there
    (a second Ctrl-C raises at once). Python's own handler raises wherever the interpreter is, and a
    KeyboardInterrupt raised inside a finalizer or a weakref callback is printed as "Exception ignored" and
    lost, so the run would train on. Both exceptions reach ``on_exception``. SIGKILL cannot be caught: a killed
    run keeps its last periodic checkpoint (``callbacks.model_checkpoint.every_n_train_steps``).

    Under DDP only rank 0 saves and writes, without the barrier of ``trainer.save_checkpoint``: the other
    ranks may not reach this hook, or not at the same step (the weights are the same on every rank)."""

    def __init__(self, filename: str = "last.ckpt") -> None:
        self.filename = filename
        self.saved: Path | None = None
        self.sigint_received = False
        self._previous_handler = None

    def _on_sigint(self, signum, frame) -> None:
        if self.sigint_received:  # a second Ctrl-C: stop now
            raise KeyboardInterrupt
        self.sigint_received = True

    def _restore_handler(self) -> None:
        if self._previous_handler is not None:
            signal.signal(signal.SIGINT, self._previous_handler)
            self._previous_handler = None

    def _raise_if_interrupted(self) -> None:
        if self.sigint_received:
            self._restore_handler()
            raise KeyboardInterrupt

    def on_fit_start(self, trainer, pl_module) -> None:
        self.sigint_received = False
        # Python's handler, or none (SIG_DFL: a Ctrl-C would end the process without a checkpoint); an ignored
        # SIGINT (a background job of a shell) or someone else's handler is left as it is
        if threading.current_thread() is threading.main_thread() and \
                signal.getsignal(signal.SIGINT) in (signal.default_int_handler, signal.SIG_DFL):
            self._previous_handler = signal.signal(signal.SIGINT, self._on_sigint)

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        self._raise_if_interrupted()

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        self._raise_if_interrupted()

    def on_validation_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0) -> None:
        self._raise_if_interrupted()

    def on_fit_end(self, trainer, pl_module) -> None:
        self._raise_if_interrupted()  # a Ctrl-C after the last batch still stops the run before its test pass
        self._restore_handler()

    def on_exception(self, trainer, pl_module, exception: BaseException) -> None:
        from lightning.pytorch.utilities.exceptions import SIGTERMException

        self._restore_handler()
        if not isinstance(exception, (KeyboardInterrupt, SIGTERMException)) or trainer.state.fn != "fit":
            return
        which = "SIGTERM" if isinstance(exception, SIGTERMException) else "Ctrl-C (SIGINT)"
        checkpoint = trainer.checkpoint_callback
        directory = Path(checkpoint.dirpath) if checkpoint is not None and checkpoint.dirpath else \
            Path(trainer.default_root_dir) / "checkpoints"
        self.saved = directory / self.filename
        if int(getattr(trainer, "world_size", 1) or 1) > 1:
            if not trainer.is_global_zero:
                return
            trainer.strategy.save_checkpoint(dump_checkpoint(trainer), self.saved)
        else:
            trainer.save_checkpoint(self.saved)
        out = Path(trainer.default_root_dir)
        resume = f"python train.py ckpt_path={self.saved}"

        write_json(out / "metrics.json", interrupted_record(which, trainer.global_step, str(self.saved), resume))
        print(f"interrupted by {which} at step {trainer.global_step}: saved {self.saved}; resume with: {resume}",
              file=sys.stderr, flush=True)
