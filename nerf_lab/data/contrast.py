"""Contrast preprocessing: ``enhanced = original × gain + bias``, on [0, 1] intensities
(``preprocess=contrast``, docs/contrast.md: Contrast)."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from nerf_lab.errors import UserInputError

EVALUATION_SPACES = ("original", "enhanced")


class ContrastTransform:
    """``forward(x) = clip(x × gain + bias / bias_scale)`` and its inverse, on [0, 1] intensities.

    Args:
        gain: the multiplier, > 0.
        bias: the offset, in units of ``1 / bias_scale`` (``bias_scale=255`` reads it on the 8-bit scale,
            as ``cv2.convertScaleAbs(img, alpha=gain, beta=bias)`` does on uint8 images).
        clip: clip the result to [0, 1].
        evaluate_in: ``original`` (renders go back through :meth:`inverse` and meet the untouched test
            images) or ``enhanced`` (renders meet the transformed test images).
        warn_clipped: warn when more than this fraction of the training images' values clip.
    """

    def __init__(self, gain: float = 1.0, bias: float = 0.0, bias_scale: float = 1.0, clip: bool = True,
                 evaluate_in: str = "original", warn_clipped: float = 0.01) -> None:
        for key, value in (("gain", gain), ("bias", bias), ("bias_scale", bias_scale)):
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise UserInputError(f"preprocess.{key} must be a finite number, got {value!r}")
        if gain <= 0:
            raise UserInputError(f"preprocess.gain must be > 0, got {gain!r}")
        if bias_scale <= 0:
            raise UserInputError(f"preprocess.bias_scale must be > 0, got {bias_scale!r}")
        if evaluate_in not in EVALUATION_SPACES:
            raise UserInputError(f"preprocess.evaluate_in must be one of {', '.join(EVALUATION_SPACES)}, got {evaluate_in!r}")
        self.gain, self.bias, self.bias_scale = float(gain), float(bias), float(bias_scale)
        self.offset = self.bias / self.bias_scale
        self.clip, self.evaluate_in, self.warn_clipped = bool(clip), evaluate_in, float(warn_clipped)

    def forward(self, x: Tensor) -> Tensor:
        """(..., C) intensities → the enhanced (..., C), clipped to [0, 1] with ``clip``."""
        y = x * self.gain + self.offset
        return y.clamp(0.0, 1.0) if self.clip else y

    def inverse(self, y: Tensor) -> Tensor:
        """(..., C) enhanced → original intensities; exact wherever :meth:`forward` did not clip."""
        return (y - self.offset) / self.gain

    def clipped(self, x: Tensor) -> Tensor:
        """Which values of ``x`` (..., C) :meth:`forward` clips (all False without ``clip``). Bool (..., C)."""
        if not self.clip:
            return torch.zeros_like(x, dtype=torch.bool)
        y = x * self.gain + self.offset
        return (y < 0.0) | (y > 1.0)

    def summary(self) -> dict:
        return {"gain": self.gain, "bias": self.bias, "bias_scale": self.bias_scale, "offset": self.offset,
                "clip": self.clip, "evaluate_in": self.evaluate_in}
