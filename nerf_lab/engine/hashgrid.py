"""Multiresolution hash encoding (Müller et al. 2022, "Instant Neural Graphics Primitives", §3) and the
degree-4 spherical-harmonics direction encoding its NeRF uses, in pure PyTorch.

A point x in [0, 1]^3 is encoded at each of ``L`` levels with resolutions N_l = floor(N_min · b^l),
b = exp((ln N_max − ln N_min) / (L − 1)): the 8 corners of its cell on the N_l grid index a table of ``T``
learnable ``F``-vectors (directly where the level's (N_l + 1)^3 vertices fit in ``T``, else through the
spatial hash ``(x_0·1 ⊕ x_1·2654435761 ⊕ x_2·805459861) mod T``), and the corner vectors are trilinearly
interpolated. The levels' outputs are concatenated: (N, L·F).

The cost on a CPU is the gather and its backward (a scatter-add into the table). Eagerly, ``method`` picks how:
``index_select`` (a row gather, multiply and sum; its backward is ``index_add_`` into the table) or
``embedding_bag`` (one fused gather + weighted sum per (level, point) bag). ``table[idx]`` (advanced
indexing) is not offered eagerly: its backward, ``index_put_`` with accumulation, was 4× slower than
``index_add_`` here. ``compile=True`` (``auto`` in ``model=hashgrid``: on wherever it compiles) runs
:func:`fused_hash_encode` through ``torch.compile``: one loop per point and level computes the corners, gathers
and weights them, and its backward adds into the table in one more (docs/performance.md: the hash grid's step,
second and third rounds). The two compile apart (:class:`_CompiledHashEncode`): the gather on every intra-op
thread, the scatter into the table on one (Inductor's ``cpp.threads=1``): with two OpenMP threads adding into
shared entries the generated scatter ran 13× slower than with one on a 2-core AMD EPYC, where the gather ran
2.4× faster.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from nerf_lab.errors import UserInputError
from nerf_lab.engine.compiling import COMPILE_VARIABLE, compiled_or_eager, compiler_available  # noqa: F401 (re-exported)

#: Instant-NGP's hashing primes, one per dimension (the first is 1 for memory coherence).
PRIMES = (1, 2654435761, 805459861)
METHODS = ("index_select", "embedding_bag")


def level_resolutions(n_levels: int, base_resolution: int, max_resolution: int) -> list[int]:
    """Grid resolution of each level: floor(N_min · b^l) with the growth factor b that reaches N_max at the
    last level (paper eq. 3). One level has N_min."""
    if n_levels < 1 or base_resolution < 1 or max_resolution < base_resolution:
        raise UserInputError(f"need n_levels >= 1 and 1 <= base_resolution <= max_resolution, got "
                             f"{n_levels}, {base_resolution}, {max_resolution}")
    if n_levels == 1:
        return [base_resolution]
    growth = math.exp((math.log(max_resolution) - math.log(base_resolution)) / (n_levels - 1))
    return [int(math.floor(base_resolution * growth**level + 1e-6)) for level in range(n_levels)]


def level_sizes(resolutions: list[int], table_size: int) -> list[int]:
    """Table entries each level uses: its (N + 1)^3 vertices when they fit in ``table_size`` (a dense,
    collision-free level), else ``table_size`` (a hashed level)."""
    return [min((res + 1) ** 3, table_size) for res in resolutions]


def _dimension_terms(pos: Tensor, res: Tensor) -> tuple[Tensor, Tensor]:
    """Per dimension, a point's two cell corners: their weights (1 - frac, frac) and integer coordinates (low,
    low + 1). ``pos`` (..., 3): the points scaled to their level's resolution ``res`` (broadcast to it). Returns
    (..., 3, 2) each; a point on the far face stays in the last cell."""
    base = pos.detach().floor().clamp_max(res - 1)
    frac = pos - base
    low = base.long()
    return torch.stack([1.0 - frac, frac], dim=-1), torch.stack([low, low + 1], dim=-1)


def _corner_weights(dim_weights: Tensor) -> Tensor:
    """(..., 3, 2) per-dimension weights -> (..., 8) trilinear weights of the 2 × 2 × 2 corners (x outermost)."""
    w = dim_weights
    return (w[..., 0, :, None, None] * w[..., 1, None, :, None] * w[..., 2, None, None, :]).flatten(-3)


def level_corners(x: Tensor, resolutions: list[int], sizes: list[int]) -> tuple[Tensor, Tensor]:
    """The 8 cell corners of every point at every level: their table indices and trilinear weights.

    Level-major (levels outermost), so that a gather walks one level's part of the table at a time (twice
    as fast here as point-major order). Each corner's index and weight come from per-dimension terms
    broadcast over the 2 × 2 × 2 corners: 2 values per dimension instead of 8 × 3.

    Args:
        x: (N, 3) in [0, 1] (clamped), float32 or float64.
        resolutions, sizes: per level (``level_resolutions``, ``level_sizes``).

    Returns:
        indices (L, N, 8) long into the whole table (the level's offset added): row-major
        ``x + (N_l+1)·y + (N_l+1)^2·z`` on a dense level, the spatial hash mod ``size`` on a hashed one;
        weights (L, N, 8) in x's dtype, summing to 1 per point and level, differentiable in x.
    """
    n_points = x.shape[0]
    res = torch.tensor(resolutions, dtype=x.dtype, device=x.device)[:, None, None]  # (L, 1, 1)
    dim_weights, dim_coords = _dimension_terms(x.clamp(0.0, 1.0)[None] * res, res)  # (L, N, 3, 2)
    weights = _corner_weights(dim_weights)  # (L, N, 8)
    dense = [(r + 1) ** 3 <= s for r, s in zip(resolutions, sizes)]
    offsets = torch.tensor([sum(sizes[:level]) for level in range(len(sizes))], device=x.device)
    parts = []
    for is_dense in (True, False):  # dense levels come first (lowest resolutions), then hashed ones
        levels = [level for level, d in enumerate(dense) if d == is_dense]
        if not levels:
            continue
        c = dim_coords[levels[0] : levels[-1] + 1]  # (Lg, N, 3, 2)
        cx, cy, cz = c[:, :, 0, :, None, None], c[:, :, 1, None, :, None], c[:, :, 2, None, None, :]
        if is_dense:
            stride = torch.tensor([resolutions[level] + 1 for level in levels], device=x.device)[:, None, None, None, None]
            idx = cx + stride * cy + stride * stride * cz
        else:
            size = torch.tensor([sizes[level] for level in levels], device=x.device)[:, None, None, None, None]
            idx = _wrap(torch.bitwise_xor(torch.bitwise_xor(cx * PRIMES[0], cy * PRIMES[1]), cz * PRIMES[2]), size,
                        [sizes[level] for level in levels])
        parts.append(idx.reshape(len(levels), n_points, 8) + offsets[levels[0] : levels[-1] + 1, None, None])
    return torch.cat(parts, dim=0), weights


def _wrap(hashed: Tensor, size: Tensor, sizes: list[int]) -> Tensor:
    """``hashed mod size`` for non-negative hashes: a bit mask where every size is a power of two (a table of
    2^k entries, as ``HashEncoding`` makes), the same values without an integer division."""
    if all(s & (s - 1) == 0 for s in sizes):
        return torch.bitwise_and(hashed, size - 1)
    return torch.remainder(hashed, size)


def fused_corners(x: Tensor, resolutions: list[int], sizes: list[int]) -> tuple[Tensor, Tensor]:
    """The 8 cell corners of every point at every level, point-major, for :func:`fused_hash_encode`: every
    level's dense and hashed index computed and one selected, with constant strides only.

    Args:
        x: (N, 3) points in [0, 1]^3 (clamped), in the table's dtype.
        resolutions, sizes: per level.

    Returns:
        indices (N, L, 8) long into the whole table (the level's offset added); weights (N, L, 8) in x's dtype.
    """
    n_points, n_levels = x.shape[0], len(resolutions)
    res = torch.tensor(resolutions, dtype=x.dtype, device=x.device)[:, None]  # (L, 1)
    dim_weights, dim_coords = _dimension_terms(x.clamp(0.0, 1.0)[:, None, :] * res, res)  # (N, L, 3, 2)
    weights = _corner_weights(dim_weights)  # (N, L, 8)
    cx = dim_coords[:, :, 0, :, None, None]
    cy = dim_coords[:, :, 1, None, :, None]
    cz = dim_coords[:, :, 2, None, None, :]
    per_level = dict(device=x.device)
    stride = torch.tensor([r + 1 for r in resolutions], **per_level)[:, None, None, None]
    dense = torch.tensor([(r + 1) ** 3 <= s for r, s in zip(resolutions, sizes)], **per_level)[:, None, None, None]
    size = torch.tensor(sizes, **per_level)[:, None, None, None]
    offsets = torch.tensor([sum(sizes[:level]) for level in range(n_levels)], **per_level)[:, None]
    hashed = _wrap(torch.bitwise_xor(torch.bitwise_xor(cx * PRIMES[0], cy * PRIMES[1]), cz * PRIMES[2]), size,
                   [s for r, s in zip(resolutions, sizes) if (r + 1) ** 3 > s] or [1])
    idx = torch.where(dense, cx + stride * cy + stride * stride * cz, hashed).reshape(n_points, n_levels, 8)
    return idx + offsets, weights


def fused_hash_encode(x: Tensor, table: Tensor, resolutions: list[int], sizes: list[int]) -> Tensor:
    """:func:`hash_encode` written for ``torch.compile``: point-major (point, level, corner) throughout
    (:func:`fused_corners`), the gather as ``table[idx]``. Compiled, it is one loop per point and level with
    nothing but constant strides, and its backward one scatter loop; eagerly it is slower than
    :func:`hash_encode` (it computes both indices and gathers point-major). Same values as :func:`hash_encode`
    (tested); computed in the table's dtype outside any autocast region.

    Args:
        x: (N, 3) points in [0, 1]^3 (clamped).
        table: (sum(sizes), F).
        resolutions, sizes: per level.

    Returns:
        (N, L·F).
    """
    if not torch.is_grad_enabled():  # the corners unrolled: 1.5x faster compiled without grad
        return fused_hash_encode_with_corners(x, table, resolutions, sizes)[0]
    n_points, n_levels = x.shape[0], len(resolutions)
    with torch.autocast(device_type=x.device.type, enabled=False):
        idx, weights = fused_corners(x.to(table.dtype), resolutions, sizes)
        rows = table[idx]  # (N, L, 8, F)
        features = (rows * weights[..., None]).sum(dim=2)  # (N, L, F): a reduction whose backward is one scatter loop
        return features.reshape(n_points, n_levels * table.shape[1])


def fused_hash_encode_backward(idx: Tensor, weights: Tensor, grad_features: Tensor, n_entries: int) -> Tensor:
    """The table's gradient of :func:`fused_hash_encode` from its corners (:func:`fused_corners`: ``idx``,
    ``weights`` (N, L, 8)) and the features' gradient ``grad_features`` (N, L·F): each corner's weight times its
    level's gradient, summed into its entry.

    Returns:
        (n_entries, F) in grad_features' dtype.
    """
    n_points, n_levels = idx.shape[:2]
    n_features = grad_features.shape[1] // n_levels
    grad_rows = grad_features.reshape(n_points, n_levels, 1, n_features) * weights[..., None].to(grad_features)
    return torch.zeros(n_entries, n_features, dtype=grad_features.dtype, device=idx.device).index_put_(
        (idx.reshape(-1),), grad_rows.reshape(-1, n_features), accumulate=True)


def fused_hash_encode_with_corners(x: Tensor, table: Tensor, resolutions: list[int],
                                   sizes: list[int]) -> tuple[Tensor, Tensor, Tensor]:
    """:func:`fused_hash_encode` with the corners unrolled (one loop over (point, level, feature) compiled, for
    calls without a graph), and the corners (``idx``, ``weights`` (N, L, 8)) its backward
    (:func:`fused_hash_encode_backward`) needs."""
    n_points, n_levels = x.shape[0], len(resolutions)
    with torch.autocast(device_type=x.device.type, enabled=False):
        idx, weights = fused_corners(x.to(table.dtype), resolutions, sizes)
        rows = table[idx]  # (N, L, 8, F)
        features = sum(rows[:, :, c] * weights[:, :, c, None] for c in range(8))
        return features.reshape(n_points, n_levels * table.shape[1]), idx, weights


def hash_encode(x: Tensor, table: Tensor, resolutions: list[int], sizes: list[int],
                method: str = "index_select") -> Tensor:
    """Encode points with a multiresolution hash table.

    Computed in the table's dtype (float32, or float64 for a gradcheck), outside any autocast region.

    Args:
        x: (N, 3) points in [0, 1]^3 (clamped).
        table: (sum(sizes), F) every level's entries, level after level.
        resolutions, sizes: per level (``level_resolutions``, ``level_sizes``; dense levels first).
        method: ``index_select`` or ``embedding_bag`` (the same function; see the module docstring).

    Returns:
        (N, L·F): level 0's F features, then level 1's, …
    """
    assert x.ndim == 2 and x.shape[-1] == 3, f"x: expected (N, 3), got {tuple(x.shape)}"
    assert table.ndim == 2 and table.shape[0] == sum(sizes), (
        f"table: expected ({sum(sizes)}, F), got {tuple(table.shape)}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    n_points, n_levels, n_features = x.shape[0], len(resolutions), table.shape[1]
    with torch.autocast(device_type=x.device.type, enabled=False):
        idx, w = level_corners(x.to(table.dtype), resolutions, sizes)  # (L, N, 8) each
        if method == "embedding_bag":
            features = F.embedding_bag(idx.reshape(-1, 8), table, per_sample_weights=w.reshape(-1, 8), mode="sum")
        else:
            corners = torch.index_select(table, 0, idx.reshape(-1)).reshape(n_levels * n_points, 8, n_features)
            features = (corners * w.reshape(-1, 8, 1)).sum(dim=1)
        return features.reshape(n_levels, n_points, n_features).permute(1, 0, 2).reshape(n_points, n_levels * n_features)


class HashEncoding(nn.Module):
    """Module form of :func:`hash_encode`: the table as one parameter, initialised uniform in ±1e-4 (as
    the paper does). ``compile``: true, false, or ``auto`` (true where :func:`compiler_available`). The table parameter carries ``no_weight_decay = True`` (the paper regularises the
    MLP weights, not the table; ``nerf_lab.training.optim.adam`` reads it)."""

    def __init__(self, n_levels: int = 16, n_features: int = 2, log2_table_size: int = 19,
                 base_resolution: int = 16, max_resolution: int = 2048, method: str = "index_select",
                 compile: bool | str = False) -> None:
        super().__init__()
        if compile not in (True, False, "auto"):
            raise UserInputError(f"compile must be true, false or auto, got {compile!r}")
        if n_features < 1 or not 1 <= log2_table_size <= 30:
            raise UserInputError(f"need n_features >= 1 and 1 <= log2_table_size <= 30, got {n_features}, {log2_table_size}")
        if method not in METHODS:
            raise UserInputError(f"method must be one of {METHODS}, got {method!r}")
        self.resolutions = level_resolutions(n_levels, base_resolution, max_resolution)
        self.sizes = level_sizes(self.resolutions, 2**log2_table_size)
        self.n_features, self.method = n_features, method
        self.compile = compiler_available() if compile == "auto" else bool(compile)
        self.table = nn.Parameter(torch.empty(sum(self.sizes), n_features).uniform_(-1e-4, 1e-4))
        self.table.no_weight_decay = True

    @property
    def out_dim(self) -> int:
        return len(self.resolutions) * self.n_features

    def forward(self, x: Tensor) -> Tensor:
        """(N, 3) in [0, 1] -> (N, L·F) in the table's dtype."""
        if torch.compiler.is_compiling():  # inside a compiled field (system.compile_fields)
            return fused_hash_encode(x, self.table, self.resolutions, self.sizes)
        if self.compile:
            with torch.autocast(device_type=x.device.type, enabled=False):  # one compiled graph in and out of autocast
                return compiled_hash_encode(self.resolutions, self.sizes)(x.to(self.table.dtype), self.table)
        return hash_encode(x, self.table, self.resolutions, self.sizes, self.method)


_COMPILED: dict[tuple, object] = {}


class _CompiledHashEncode(torch.autograd.Function):
    """The compiled encoding as a function of the table: forward the compiled gather (no graph of its own),
    backward the compiled scatter of :func:`fused_hash_encode_backward`. The two are compiled apart because
    they want different threads: the gather runs on every intra-op thread (2.4x faster on two than on one here),
    the scatter on one (two threads adding into shared entries ran it 13x slower than one)."""

    @staticmethod
    def forward(ctx, x: Tensor, table: Tensor, encode_with_corners, encode_backward) -> Tensor:
        with torch.no_grad():
            features, idx, weights = encode_with_corners(x, table)
        ctx.save_for_backward(idx, weights)
        ctx.encode_backward, ctx.n_entries = encode_backward, table.shape[0]
        return features

    @staticmethod
    def backward(ctx, grad_features: Tensor):
        idx, weights = ctx.saved_tensors
        grad_table = ctx.encode_backward(idx, weights, grad_features.contiguous(), ctx.n_entries)
        return None, grad_table, None, None


def compiled_hash_encode(resolutions: list[int], sizes: list[int]):
    """:func:`fused_hash_encode` for one level layout through ``torch.compile`` — a function of ``(x, table)``
    whose number of points is dynamic (one compile for every batch size) and whose layout is constant —
    compiled once per process and layout: the gather on every thread, the table's gradient
    (:class:`_CompiledHashEncode`) on one. Each of its three compiled functions (the gather without grad, with
    grad, the gradient) that fails to compile (e.g. no C++ compiler) warns once and runs eagerly
    (:func:`~nerf_lab.engine.compiling.compiled_or_eager`). Where ``x`` needs a gradient the eager function runs."""
    key = (tuple(resolutions), tuple(sizes))
    if key in _COMPILED:
        return _COMPILED[key]
    layout = (list(resolutions), list(sizes))

    def encode(x: Tensor, table: Tensor) -> Tensor:
        return fused_hash_encode(x, table, *layout)

    def encode_with_corners(x: Tensor, table: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        return fused_hash_encode_with_corners(x, table, *layout)

    def eager(x: Tensor, table: Tensor) -> Tensor:
        return hash_encode(x, table, *layout)

    # each compiled on its first call; where that fails, eagerly from then on, with one warning each (the gather
    # without grad falls back to hash_encode, the faster eager form; the others to their own eager functions)
    compiled_encode = compiled_or_eager(encode, "hash encoding", eager=eager)
    compiled_with_corners = compiled_or_eager(encode_with_corners, "hash encoding (training)")
    backward = compiled_or_eager(fused_hash_encode_backward, "hash encoding (the table's gradient)",
                                 options={"cpp.threads": 1})

    def dynamic_backward(idx: Tensor, weights: Tensor, grad_features: Tensor, n_entries: int) -> Tensor:
        for tensor in (idx, weights, grad_features):
            torch._dynamo.mark_dynamic(tensor, 0)
        return backward(idx, weights, grad_features, n_entries)

    def compiled(x: Tensor, table: Tensor) -> Tensor:
        if x.shape[0] < 2 or x.requires_grad:  # a 0- or 1-point batch would be a shape of its own; x's gradient
            return eager(x, table)            # is the eager function's
        torch._dynamo.mark_dynamic(x, 0)  # the points vary (an occupancy grid's packed samples); the layout not
        if torch.is_grad_enabled() and table.requires_grad:
            return _CompiledHashEncode.apply(x, table, compiled_with_corners, dynamic_backward)
        with torch.no_grad():
            return compiled_encode(x, table)

    _COMPILED[key] = compiled
    return compiled


#: Real spherical-harmonics coefficients of degrees 0–3 (16 functions), as tiny-cuda-nn evaluates them.
_SH_C0 = 0.28209479177387814
_SH_C1 = 0.48860251190291987


def spherical_harmonics(d: Tensor) -> Tensor:
    """The 16 real spherical harmonics of degrees 0–3 at unit directions (Instant-NGP's direction encoding,
    "degree 4"), orthonormal over the sphere: E[Y_i Y_j] = δ_ij / (4π) for uniform directions.

    Args:
        d: (..., 3) unit vectors.

    Returns:
        (..., 16), float32 at least.
    """
    assert d.shape[-1] == 3, f"d: expected (..., 3), got {tuple(d.shape)}"
    with torch.autocast(device_type=d.device.type, enabled=False):
        d = d.to(torch.promote_types(d.dtype, torch.float32))
        x, y, z = d.unbind(-1)
        xx, yy, zz = x * x, y * y, z * z
        return torch.stack([
            torch.full_like(x, _SH_C0),
            -_SH_C1 * y, _SH_C1 * z, -_SH_C1 * x,
            1.0925484305920792 * x * y,
            -1.0925484305920792 * y * z,
            0.94617469575755997 * zz - 0.31539156525251999,
            -1.0925484305920792 * x * z,
            0.54627421529603959 * (xx - yy),
            0.59004358992664352 * y * (-3.0 * xx + yy),
            2.8906114426405538 * x * y * z,
            0.45704579946446572 * y * (1.0 - 5.0 * zz),
            0.3731763325901154 * z * (5.0 * zz - 3.0),
            0.45704579946446572 * x * (1.0 - 5.0 * zz),
            1.4453057213202769 * z * (xx - yy),
            0.59004358992664352 * x * (-xx + 3.0 * yy),
        ], dim=-1)
