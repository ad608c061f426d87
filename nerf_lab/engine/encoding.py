"""Frequency (positional) encoding, always computed in at least float32."""

from __future__ import annotations

import torch
from torch import Tensor, nn


def frequency_encode(x: Tensor, n_freqs: int, include_input: bool = True) -> Tensor:
    """Encode ``x`` as ``[x, sin(2^k x), cos(2^k x)]`` for k = 0 … n_freqs − 1 (NeRF, eq. 4, without π).

    Computed in float32 whatever the input dtype (float64 input stays float64, e.g. a ``.double()`` field)
    or an enclosing autocast region, because the highest frequencies of coordinates of size ~1e3 lose all
    precision in bfloat16.

    Args:
        x: (..., D) coordinates.

    Returns:
        (..., D * (include_input + 2 * n_freqs)), float32 (float64 for float64 input).
    """
    with torch.autocast(device_type=x.device.type, enabled=False):
        x = x if x.dtype == torch.float64 else x.float()
        if n_freqs == 0:
            return x if include_input else x[..., :0]
        freqs = 2.0 ** torch.arange(n_freqs, device=x.device, dtype=x.dtype)
        scaled = (x[..., None, :] * freqs[:, None]).flatten(-2)  # (..., n_freqs * D)
        parts = [x, torch.sin(scaled), torch.cos(scaled)] if include_input else [torch.sin(scaled), torch.cos(scaled)]
        return torch.cat(parts, dim=-1)


class FrequencyEncoding(nn.Module):
    """Module form of :func:`frequency_encode` with its output width known up front."""

    def __init__(self, in_dim: int, n_freqs: int, include_input: bool = True) -> None:
        super().__init__()
        self.in_dim, self.n_freqs, self.include_input = in_dim, n_freqs, include_input

    @property
    def out_dim(self) -> int:
        return self.in_dim * (int(self.include_input) + 2 * self.n_freqs)

    def forward(self, x: Tensor) -> Tensor:
        assert x.shape[-1] == self.in_dim, f"expected (..., {self.in_dim}), got {tuple(x.shape)}"
        return frequency_encode(x, self.n_freqs, self.include_input)
