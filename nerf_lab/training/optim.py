"""The optimiser: Adam with weight decay on the parameters that take it.

Instant-NGP trains with Adam (β = 0.9, 0.99, ε = 1e-15) and a weak L2 regularisation (1e-6) of the MLP
weights but not of the hash table entries; a parameter that carries ``no_weight_decay = True`` (the hash
table, ``nerf_lab.engine.hashgrid.HashEncoding``) gets none. With ``weight_decay`` 0 this is ``torch.optim.Adam``, with
its fused kernel where it applies.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import torch
from torch import nn


def adam(params: Iterable[nn.Parameter], lr: float, betas: Sequence[float] = (0.9, 0.999), eps: float = 1e-8,
         weight_decay: float = 0.0) -> torch.optim.Adam:
    """``torch.optim.Adam`` over ``params`` in (up to) two groups: those without ``no_weight_decay`` decay by
    ``weight_decay`` (L2, as Adam's ``weight_decay``), those with it by 0."""
    params = list(params)
    decayed = [p for p in params if not getattr(p, "no_weight_decay", False)]
    exempt = [p for p in params if getattr(p, "no_weight_decay", False)]
    groups = [{"params": group, "weight_decay": wd} for group, wd in ((decayed, weight_decay), (exempt, 0.0)) if group]
    return torch.optim.Adam(groups, lr=lr, betas=tuple(float(b) for b in betas), eps=eps,
                            fused=fusable(params) or None)


def fusable(params: Sequence[nn.Parameter]) -> bool:
    """Whether Adam's fused kernel takes ``params`` (floating point, on the CPU or a CUDA GPU, one device): one
    pass over each parameter instead of ~10 elementwise ops; on the hash grid's 2M-entry table 2.3 ms a step
    against 7.1 ms for the default ``foreach`` Adam (one thread, AMD EPYC; docs/performance.md: Accuracy per second)."""
    devices = {p.device.type for p in params}
    return bool(params) and len(devices) == 1 and devices <= {"cpu", "cuda"} and all(p.is_floating_point() for p in params)
