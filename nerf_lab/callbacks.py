"""Callbacks: the cost meter that records what a run's accuracy cost in time, memory and throughput."""

from __future__ import annotations

import resource
import sys
import time

import lightning.pytorch as pl
import torch


def peak_rss_bytes() -> int:
    """Peak resident set size of this process so far (bytes)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(peak if sys.platform == "darwin" else peak * 1024)


class CostMeter(pl.Callback):
    """Measures train wall time (whole ``fit``, validation included), time inside training steps, steps,
    rays per second of step time, peak RSS, peak CUDA memory on a GPU, and render seconds per test image.
    ``summary()`` returns them for ``metrics.json``."""

    def __init__(self) -> None:
        self.fit_seconds = 0.0
        self.step_seconds = 0.0
        self.steps = 0
        self.rays = 0

    def on_fit_start(self, trainer, pl_module) -> None:
        self._fit_start = time.perf_counter()
        if torch.cuda.is_available():
            torch.cuda.reset_peak_memory_stats()

    def on_fit_end(self, trainer, pl_module) -> None:
        self.fit_seconds += time.perf_counter() - self._fit_start

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if pl_module.device.type == "cuda":
            torch.cuda.synchronize()
        self._step_start = time.perf_counter()

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if pl_module.device.type == "cuda":
            torch.cuda.synchronize()
        self.step_seconds += time.perf_counter() - self._step_start
        self.steps += 1
        self.rays += int(batch["rgb"].shape[0])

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
        return {"fit_seconds": self.fit_seconds, "step_seconds": self.step_seconds, "steps": self.steps, "rays": self.rays}

    def load_state_dict(self, state_dict: dict) -> None:
        self.fit_seconds = state_dict["fit_seconds"]
        self.step_seconds = state_dict["step_seconds"]
        self.steps = state_dict["steps"]
        self.rays = state_dict["rays"]

    def summary(self, pl_module: pl.LightningModule | None = None) -> dict:
        render = list(getattr(pl_module, "render_seconds", []) or [])
        out = {
            "train_wall_s": round(self.fit_seconds, 3),
            "train_step_s": round(self.step_seconds, 3),
            "steps": self.steps,
            "rays_trained": self.rays,
            "rays_per_s": round(self.rays / self.step_seconds, 1) if self.step_seconds > 0 else None,
            "peak_rss_mb": round(peak_rss_bytes() / 2**20, 1),
            "peak_cuda_mb": round(torch.cuda.max_memory_allocated() / 2**20, 1) if torch.cuda.is_available() else None,
            "render_s_per_image": round(sorted(render)[len(render) // 2], 4) if render else None,
        }
        if pl_module is not None and hasattr(pl_module, "parameter_count"):
            out["parameters"] = pl_module.parameter_count()
        return out
