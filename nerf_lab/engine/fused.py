"""A linear layer, its bias and its ReLU as one oneDNN matmul on the CPU.

``torch.nn.Linear`` + ReLU on the CPU is three passes over the (samples, width) activation: ``addmm``
first copies the bias into every row of the output, the GEMM then accumulates into it, and the ReLU reads
and writes it once more. oneDNN (PyTorch's ``mkldnn`` backend) applies the bias and the ReLU inside the GEMM
as post-ops, on the tile still in cache. PyTorch exposes that kernel as ``torch.ops.mkldnn._linear_pointwise``
(what ``torch.compile`` emits for linear + ReLU on the CPU) but gives it no autograd formula, so this module
pairs it with the backward of ``relu(x @ W.T + b)``. ``python -m nerf_lab.tools.bench`` times one such layer
both ways at the MLP's shapes (docs/performance.md: Performance).

Where the kernel does not apply (not the CPU, float64, no oneDNN, bf16 on a CPU without oneDNN's bf16
kernels) ``linear_relu`` is ``relu(linear(x))``.
"""

from __future__ import annotations

import functools

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from nerf_lab.engine.device import cpu_has_bf16


@functools.cache
def fused_kernel_available() -> bool:
    """Whether this PyTorch build has the oneDNN linear + pointwise kernel (asked once, not per layer call)."""
    return torch.backends.mkldnn.is_available() and hasattr(torch.ops.mkldnn, "_linear_pointwise")


def fusable_dtype(dtype: torch.dtype) -> bool:
    """Whether oneDNN's fused kernel runs in ``dtype`` here: float32 always, bf16 where the CPU has bf16
    kernels (an AVX2-only CPU has none: the kernel raises "could not create a primitive descriptor")."""
    return dtype == torch.float32 or (dtype == torch.bfloat16 and cpu_has_bf16())


class _LinearReLU(torch.autograd.Function):
    """relu(x @ weight.T + bias) with oneDNN's fused kernel forward and the same function's gradient backward."""

    @staticmethod
    def forward(ctx, x: Tensor, weight: Tensor, bias: Tensor) -> Tensor:
        out = torch.ops.mkldnn._linear_pointwise(x, weight, bias, "relu", [], "")
        ctx.save_for_backward(x, weight, out)
        return out

    @staticmethod
    def backward(ctx, grad_out: Tensor) -> tuple[Tensor | None, Tensor | None, Tensor | None]:
        x, weight, out = ctx.saved_tensors
        grad_pre = torch.ops.aten.threshold_backward(grad_out, out, 0)  # ReLU's gradient, from its output
        grad_x = grad_pre @ weight if ctx.needs_input_grad[0] else None
        grad_weight = grad_pre.t() @ x if ctx.needs_input_grad[1] else None
        grad_bias = grad_pre.sum(0) if ctx.needs_input_grad[2] else None
        return grad_x, grad_weight, grad_bias


def _compute_dtype(x: Tensor) -> torch.dtype:
    """The dtype ``nn.Linear`` would compute in here: the autocast dtype inside an autocast region."""
    device = x.device.type
    if torch.is_autocast_enabled(device):
        return torch.get_autocast_dtype(device)
    return x.dtype


def linear_relu(x: Tensor, layer: nn.Linear, fused: bool = True) -> Tensor:
    """``relu(layer(x))`` for a 2-D input, in one oneDNN kernel where it applies.

    Under autocast the input, weight and bias are cast to the autocast dtype first, as autocast casts them
    for ``nn.Linear`` (inside the graph, so the parameters' gradients come back in their own dtype).

    Args:
        x: (N, in_features).
        layer: a linear layer with a bias.
        fused: False always takes the unfused ``relu(linear(x))`` (for comparison).

    Returns:
        (N, out_features), >= 0, in the dtype ``layer(x)`` would have.
    """
    dtype = _compute_dtype(x)
    use_kernel = (fused and x.device.type == "cpu" and x.ndim == 2 and layer.bias is not None
                  and fusable_dtype(dtype) and fusable_dtype(layer.weight.dtype) and fused_kernel_available()
                  and not torch.compiler.is_compiling())
    if not use_kernel:
        return F.relu(layer(x), inplace=True)
    weight, bias = layer.weight.to(dtype), layer.bias.to(dtype)
    with torch.autocast(x.device.type, enabled=False):
        return _LinearReLU.apply(x.to(dtype).contiguous(), weight, bias)
