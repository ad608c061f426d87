"""Photometric losses by name: each a small module ``loss(pred, target) -> scalar`` built from config
(``conf/loss/<name>.yaml`` with a ``_target_`` here). Adding a loss means one class and one yaml."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn


class MSELoss(nn.Module):
    """Mean squared error, the NeRF paper's loss. Works on ray or patch batches."""

    needs_patches = False

    def forward(self, pred: Tensor, target: Tensor, patch_size: int | None = None) -> Tensor:
        return torch.mean((pred.float() - target.float()) ** 2)
