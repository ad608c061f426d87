"""Sample depths along rays: stratified on [near, far], and inverse-CDF importance samples from weights."""

from __future__ import annotations

import torch
from torch import Tensor


def stratified_samples(
    n_rays: int,
    n_samples: int,
    near: float | Tensor,
    far: float | Tensor,
    perturb: bool,
    device: torch.device | str = "cpu",
    generator: torch.Generator | None = None,
) -> Tensor:
    """One depth per each of ``n_samples`` equal bins of [near, far]: jittered uniformly inside its bin when
    ``perturb``, else at the bin centre.

    Args:
        near, far: floats, or (n_rays, 1) tensors.

    Returns:
        t: (n_rays, n_samples), float32, sorted, with t[:, i] in bin i.
    """
    if n_samples < 1:
        raise ValueError(f"n_samples must be >= 1, got {n_samples}")
    edges = torch.arange(n_samples, device=device, dtype=torch.float32).expand(n_rays, n_samples)
    if perturb:
        offset = torch.rand(n_rays, n_samples, device=device, generator=generator)
    else:
        offset = torch.full((n_rays, n_samples), 0.5, device=device)
    u = (edges + offset) / n_samples
    return near + (far - near) * u


def pdf_samples(
    bins: Tensor,
    weights: Tensor,
    n_samples: int,
    deterministic: bool = False,
    generator: torch.Generator | None = None,
) -> Tensor:
    """Inverse-CDF samples from the piecewise-constant density ``weights`` over the intervals ``bins``.

    Weights are detached, clamped at 0, and normalised; a ray whose weights sum to (nearly) nothing — all
    zero, or too small to normalise — falls back to a uniform density over its bins. Never NaN; the samples
    lie inside [bins[:, 0], bins[:, -1]] and are sorted.

    Args:
        bins: (n_rays, n_bins + 1) sorted interval edges.
        weights: (n_rays, n_bins) non-negative.
        deterministic: evenly spaced u (test time) instead of uniform random u.

    Returns:
        t: (n_rays, n_samples), sorted.
    """
    assert bins.ndim == 2 and weights.shape == (bins.shape[0], bins.shape[1] - 1), (
        f"bins (R, B+1) and weights (R, B) expected, got {tuple(bins.shape)} and {tuple(weights.shape)}"
    )
    weights = weights.detach().float().nan_to_num(0.0, 0.0, 0.0).clamp_min(0.0)
    bins = bins.detach().float()
    n_rays, n_bins = weights.shape
    total = weights.sum(dim=-1, keepdim=True)
    usable = total > torch.finfo(torch.float32).tiny * n_bins
    pdf = torch.where(usable, weights / torch.where(usable, total, 1.0), 1.0 / n_bins)
    cdf = torch.cumsum(pdf, dim=-1)
    cdf = torch.cat([torch.zeros_like(cdf[:, :1]), cdf[:, :-1], torch.ones_like(cdf[:, :1])], dim=-1)  # (R, B+1)
    if deterministic:
        u = torch.linspace(0.0, 1.0, n_samples + 2, device=bins.device)[1:-1].expand(n_rays, n_samples)
    else:
        u = torch.sort(torch.rand(n_rays, n_samples, device=bins.device, generator=generator), dim=-1).values
    u = u.contiguous()
    above = torch.searchsorted(cdf, u, right=True).clamp(1, n_bins)  # cdf[above-1] <= u < cdf[above]
    below = above - 1
    cdf_lo, cdf_hi = cdf.gather(1, below), cdf.gather(1, above)
    bin_lo, bin_hi = bins.gather(1, below), bins.gather(1, above)
    span = cdf_hi - cdf_lo
    frac = torch.where(span > 0, (u - cdf_lo) / torch.where(span > 0, span, 1.0), 0.0).clamp(0.0, 1.0)
    t = bin_lo + frac * (bin_hi - bin_lo)
    return torch.sort(t, dim=-1).values


def midpoints(t: Tensor) -> Tensor:
    """Midpoints of consecutive depths. t: (n_rays, n) -> (n_rays, n - 1)."""
    return 0.5 * (t[:, 1:] + t[:, :-1])


def contract(points: Tensor) -> Tensor:
    """mip-NeRF 360's scene contraction (Barron et al. 2022, eq. 10) with the L∞ norm (as Instant-NGP's and
    nerfstudio's grids take it, so that the contracted space is the whole cube [−2, 2]³ a grid covers):
    points with ‖x‖∞ ≤ 1 stay, the others map to ``(2 − 1/‖x‖∞) · x/‖x‖∞``, so that all of space lies in
    ‖x‖∞ < 2, continuous (and continuously differentiable) at ‖x‖∞ = 1. (..., 3) -> (..., 3)."""
    norm = points.abs().amax(dim=-1, keepdim=True)
    outside = norm > 1
    safe = torch.where(outside, norm, torch.ones_like(norm))
    return torch.where(outside, (2 - 1 / safe) * points / safe, points)


def lin_disp_samples(
    n_rays: int,
    n_samples: int,
    near: float,
    far: float,
    perturb: bool,
    device: torch.device | str = "cpu",
    generator: torch.Generator | None = None,
    boundary: float = 1.0,
) -> Tensor:
    """Depths for an unbounded scene (nerfstudio's ``UniformLinDispPiecewiseSampler``): half of the
    ``n_samples`` bins evenly spaced in depth on [near, boundary], the other half evenly spaced in disparity
    (1/t) on [boundary, far], so that the far background takes as many samples as the foreground and they
    thin out as its contraction squeezes it. Bins are jittered when ``perturb``, else at their centres.

    Returns:
        t: (n_rays, n_samples), float32, sorted, in [near, far].
    """
    if not 0 <= near < boundary < far:
        raise ValueError(f"lin_disp_samples needs 0 <= near < boundary < far, got {near}, {boundary}, {far}")
    s = stratified_samples(n_rays, n_samples, 0.0, 1.0, perturb, device, generator)
    linear = near + (boundary - near) * (2 * s)
    disparity = 1 / (1 / boundary - (2 * s - 1) * (1 / boundary - 1 / far))
    return torch.where(s < 0.5, linear, disparity)
