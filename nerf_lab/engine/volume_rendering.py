"""Volume rendering: compositing samples into colour, depth and opacity, and the coarse→fine ray renderer."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from nerf_lab.engine.cameras import NDCCamera
from nerf_lab.engine.occupancy import PackedSamples, evaluate_field, evaluate_packed, packs
from nerf_lab.engine.sampling import contract, lin_disp_samples, midpoints, pdf_samples, stratified_samples

#: Densities above this are clamped (documented limit): sigma * delta stays finite in float32 for any
#: delta up to LAST_DELTA, and a sample this dense is opaque whatever its interval.
MAX_DENSITY = 1e10
#: The "infinite" length of the last interval (NeRF uses 1e10): whatever density the last sample has
#: absorbs what is left of the ray.
LAST_DELTA = 1e10


def sample_intervals(t: Tensor, last_delta: float | Tensor) -> Tensor:
    """Each sample's interval (n_rays, n_samples), >= 0: to the next sample of its ray, and ``last_delta`` (a float,
    or (n_rays,)) for the last. t: (n_rays, n_samples) sorted depths."""
    last = (last_delta.to(t).reshape(-1, 1).expand(t.shape[0], 1) if isinstance(last_delta, Tensor)
            else torch.full_like(t[:, :1], last_delta))
    return torch.cat([t[:, 1:] - t[:, :-1], last], dim=-1).clamp_min(0.0)


def composite(
    rgb: Tensor,
    sigma: Tensor,
    t: Tensor,
    background: Tensor | None = None,
    last_delta: float | Tensor = LAST_DELTA,
) -> dict[str, Tensor]:
    """Alpha-composite samples along each ray (NeRF eq. 3), in float32 whatever the enclosing autocast
    (float64 when sigma or t is float64, so it can be gradchecked).

    alpha_i = 1 − exp(−σ_i δ_i) computed as ``-expm1(-σδ)``; transmittance T_i = exp(−Σ_{j<i} σ_j δ_j)
    from an exclusive cumulative sum in log space (no product of (1 − alpha), no epsilon). Densities are
    clamped to [0, MAX_DENSITY]; a NaN density raises ``FloatingPointError``.

    Args:
        rgb: (n_rays, n_samples, 3) colours, or None when only weights are wanted.
        sigma: (n_rays, n_samples) densities.
        t: (n_rays, n_samples) sorted sample depths along unit-length rays.
        background: (3,) or (n_rays, 3) colour seen through the unabsorbed remainder; None means black.
        last_delta: length given to the last interval: a float, or (n_rays,) per ray (e.g. ``far - t[:, -1]``).

    Returns:
        dict with ``weights`` (n_rays, n_samples), ``opacity`` (n_rays,), ``depth`` (n_rays,) — the
        expected depth of the absorbed part, normalised by opacity (t[:, -1] where nothing is absorbed, or
        too little to normalise by: opacity <= sqrt of the dtype's smallest normal, ~1e-19 in float32) — and
        ``rgb`` (n_rays, 3) when rgb is given.
    """
    assert sigma.shape == t.shape and sigma.ndim == 2, f"sigma and t must be (R, S), got {tuple(sigma.shape)}, {tuple(t.shape)}"
    with torch.autocast(device_type=sigma.device.type, enabled=False):
        dtype = torch.promote_types(torch.promote_types(sigma.dtype, t.dtype), torch.float32)
        sigma, t = sigma.to(dtype).clamp(0.0, MAX_DENSITY), t.to(dtype)
        optical_depth = sigma * sample_intervals(t, last_delta)
        alpha = -torch.expm1(-optical_depth)
        before = torch.cat([torch.zeros_like(optical_depth[:, :1]), torch.cumsum(optical_depth[:, :-1], dim=-1)], dim=-1)
        weights = alpha * torch.exp(-before)
        opacity = weights.sum(dim=-1)
        if not bool(torch.isfinite(opacity).all()):
            raise FloatingPointError("non-finite density from the field (NaN): cannot composite")
        # too little absorbed to normalise by: opacity² would underflow and the depth gradient overflow
        safe = opacity > torch.finfo(opacity.dtype).tiny ** 0.5
        depth = torch.where(
            safe, (weights * t).sum(dim=-1) / torch.where(safe, opacity, 1.0), t[:, -1]
        )
        depth = torch.minimum(torch.maximum(depth, t[:, 0]), t[:, -1])
        out = {"weights": weights, "opacity": opacity, "depth": depth}
        if rgb is not None:
            assert rgb.shape == (*sigma.shape, 3), f"rgb must be {(*sigma.shape, 3)}, got {tuple(rgb.shape)}"
            color = (weights[..., None] * rgb.to(dtype)).sum(dim=-2)
            if background is not None:
                color = color + (1.0 - opacity)[:, None] * background.to(color)
            out["rgb"] = color
        return out


#: Optical depth at which a ray counts as spent in :func:`composite_packed`'s transmittance: what lies behind
#: it is seen through exp(-100) ~ 4e-44, below float32's smallest normal.
SPENT_OPTICAL_DEPTH = 100.0


def composite_packed(
    rgb: Tensor | None,
    sigma: Tensor,
    t: Tensor,
    delta: Tensor,
    ray_index: Tensor,
    n_rays: int,
    t_first: Tensor,
    t_last: Tensor,
    background: Tensor | None = None,
) -> dict[str, Tensor]:
    """:func:`composite` of the samples an occupancy grid kept, packed: the same colour, depth and opacity as
    compositing every sample with density 0 at the dropped ones, in work proportional to the kept samples.

    Sample k lies on ray ``ray_index[k]`` (non-decreasing: row-major order, as ``nonzero`` gives it) at depth
    ``t[k]``, its interval ``delta[k]`` (to the next sample of the ray, kept or not, or the last interval).
    alpha_k = −expm1(−σ_k δ_k); the transmittance exp(−Σ σδ of the ray's earlier samples) from one cumulative
    sum over all samples in float64, less its value at the ray's first sample; each term capped at
    :data:`SPENT_OPTICAL_DEPTH` (beyond it the ray behind is black in float32 either way), so the sum stays exact
    to ~1e-16 of N × 100. Densities are clamped to [0, MAX_DENSITY]; a NaN density raises ``FloatingPointError``.
    In float32 whatever the enclosing autocast (float64 when sigma or t is).

    Args:
        rgb: (N, 3) colours, or None; sigma, t, delta: (N,); ray_index: (N,) long in [0, n_rays).
        t_first, t_last: (n_rays,) each ray's first and last sample depth (kept or not): its depth where it
            absorbs nothing, and the range its depth is clamped to.
        background: (3,) or (n_rays, 3), or None (black).

    Returns:
        dict with ``weights`` (N,), ``opacity`` (n_rays,), ``depth`` (n_rays,) and ``rgb`` (n_rays, 3) when
        rgb is given.
    """
    assert sigma.shape == t.shape == delta.shape == ray_index.shape and sigma.ndim == 1, (
        f"sigma, t, delta and ray_index must be (N,), got {tuple(sigma.shape)}, {tuple(t.shape)}, "
        f"{tuple(delta.shape)}, {tuple(ray_index.shape)}")
    with torch.autocast(device_type=sigma.device.type, enabled=False):
        dtype = torch.promote_types(torch.promote_types(sigma.dtype, t.dtype), torch.float32)
        sigma, t, delta = sigma.to(dtype).clamp(0.0, MAX_DENSITY), t.to(dtype), delta.to(dtype).clamp_min(0.0)
        optical_depth = sigma * delta
        alpha = -torch.expm1(-optical_depth)
        spent = optical_depth.clamp(max=SPENT_OPTICAL_DEPTH).double()
        through = torch.cumsum(spent, dim=0) - spent  # exclusive, over every ray before and this one's earlier
        counts = torch.bincount(ray_index, minlength=n_rays)
        first = (torch.cumsum(counts, dim=0) - counts)[ray_index]  # the index of each sample's ray's first sample
        # index_select, not through[first]: its backward is an index_add, not a slower accumulating index_put
        before = (through - through.index_select(0, first)).to(dtype)
        weights = alpha * torch.exp(-before)
        zeros = torch.zeros(n_rays, dtype=dtype, device=sigma.device)
        opacity = zeros.index_add(0, ray_index, weights)
        if not bool(torch.isfinite(opacity).all()):
            raise FloatingPointError("non-finite density from the field (NaN): cannot composite")
        t_first, t_last = t_first.to(dtype), t_last.to(dtype)
        safe = opacity > torch.finfo(opacity.dtype).tiny ** 0.5
        depth = torch.where(safe, zeros.index_add(0, ray_index, weights * t) / torch.where(safe, opacity, 1.0), t_last)
        depth = torch.minimum(torch.maximum(depth, t_first), t_last)
        out = {"weights": weights, "opacity": opacity, "depth": depth}
        if rgb is not None:
            assert rgb.shape == (*sigma.shape, 3), f"rgb must be {(*sigma.shape, 3)}, got {tuple(rgb.shape)}"
            color = torch.zeros(n_rays, 3, dtype=dtype, device=sigma.device).index_add(
                0, ray_index, weights[:, None] * rgb.to(dtype))
            if background is not None:
                color = color + (1.0 - opacity)[:, None] * background.to(color)
            out["rgb"] = color
        return out


@dataclass(frozen=True)
class RaySamplingConfig:
    """How many samples each pass takes along [near, far], and how long the last interval is.

    ``last_delta``: the NeRF paper's ``LAST_DELTA`` (1e10) makes the last sample absorb whatever is left
    of the ray, so a ray shows the background only where the field's density there is exactly 0; ``None``
    ends the last interval at ``far`` (the scene is bounded by [near, far] and the background lies
    beyond), so any small density shows it. A softplus density is never exactly 0: with 1e10 it makes
    every ray opaque and a background-heavy scene collapses (docs/startup.md: Start-up).
    """

    n_coarse: int = 64
    n_fine: int = 128
    near: float = 2.0
    far: float = 6.0
    last_delta: float | None = LAST_DELTA
    #: a forward-facing capture's NDC (:class:`~nerf_lab.engine.cameras.NDCCamera`): rays are sampled in NDC between
    #: ``near`` = 0 and ``far`` = 1 and the intervals measured in NDC (NeRF's ``dists * |rays_d|``); the
    #: field sees NDC points and the world view directions. None: world space.
    ndc: NDCCamera | None = None
    #: an unbounded (360°) scene: samples spaced linearly up to the unit cube and in disparity beyond
    #: (:func:`~nerf_lab.engine.sampling.lin_disp_samples`), and the field (and any occupancy grid) fed the contracted
    #: points (:func:`~nerf_lab.engine.sampling.contract`: all of space inside [−2, 2]³, the box they are built on)
    contract: bool = False

    def depths(self, n_rays: int, n_samples: int, perturb: bool, device) -> Tensor:
        """The coarse pass's sorted depths (n_rays, n_samples) on [near, far]."""
        if self.contract:
            return lin_disp_samples(n_rays, n_samples, self.near, self.far, perturb, device)
        return stratified_samples(n_rays, n_samples, self.near, self.far, perturb, device)

    def field_points(self, points: Tensor) -> Tensor:
        """Where the field is evaluated for samples at world (or NDC) ``points`` (..., 3)."""
        return contract(points) if self.contract else points

    def last_interval(self, t: Tensor) -> float | Tensor:
        """The last interval's length for sorted samples ``t`` (n_rays, n_samples): a float or (n_rays,). In
        NDC it reaches t = 1, which is at infinity, whatever ``last_delta`` says: nothing lies beyond, every ray
        ends on the scene (NeRF's LLFF scenes; on fern a 2-minute voxel grid's test PSNR 19.18 -> 19.68 dB,
        docs/captures.md)."""
        if self.ndc is not None:
            return LAST_DELTA
        return self.last_delta if self.last_delta is not None else (self.far - t[:, -1]).clamp_min(0.0)

    def sample_rays(self, origins: Tensor, directions: Tensor) -> tuple[Tensor, Tensor, Tensor | None]:
        """The rays (n, 3) the samples are taken along, and their length per unit of t (n,) to measure
        intervals by: world rays and None, or their NDC rays and ``|d_ndc|``."""
        if self.ndc is None:
            return origins, directions, None
        o, d = self.ndc.rays(origins, directions)
        return o, d, d.norm(dim=-1)

    def composite(self, rgb: Tensor | None, sigma: Tensor, t: Tensor, background: Tensor | None,
                  length: Tensor | None) -> dict[str, Tensor]:
        """:func:`composite` of samples at ``t`` (n_rays, n_samples) along rays whose t-unit has length
        ``length`` (n_rays,) (None: unit rays); depth stays in units of t."""
        if length is None:
            return composite(rgb, sigma, t, background, self.last_interval(t))
        scale = length.to(t)[:, None]
        out = composite(rgb, sigma, t * scale, background, self.last_interval(t) * scale[:, 0])
        out["depth"] = out["depth"] / scale[:, 0].to(out["depth"])
        return out

    def composite_packed(self, packed: PackedSamples, t: Tensor, background: Tensor | None,
                         length: Tensor | None) -> dict[str, Tensor]:
        """:func:`composite_packed` of the kept samples ``packed`` of rays sampled at ``t`` (n_rays, n_samples),
        as :meth:`composite` composites them all (``weights`` packed, (N,))."""
        last = self.last_interval(t)
        scale = None if length is None else length.to(t)[:, None]
        if scale is not None:
            t, last = t * scale, last * scale[:, 0]
        delta = sample_intervals(t, last)
        where = (packed.ray_index, packed.sample_index)
        out = composite_packed(packed.rgb, packed.sigma, t[where], delta[where], packed.ray_index, t.shape[0],
                               t[:, 0], t[:, -1], background)
        if scale is not None:
            out["depth"] = out["depth"] / scale[:, 0].to(out["depth"])
        return out


def _render_pass(field: torch.nn.Module, ray_o: Tensor, ray_d: Tensor, t: Tensor, directions: Tensor,
                 sampling: RaySamplingConfig, background: Tensor | None, length: Tensor | None,
                 occupancy: torch.nn.Module | None, with_rgb: bool = True,
                 dense_weights: bool = False) -> tuple[dict[str, Tensor], Tensor]:
    """One pass: ``field`` at depths ``t`` (R, S) along the sampled rays ``ray_o``, ``ray_d`` (R, 3) (world or
    NDC; ``directions`` (R, 3) the view directions), composited; samples in an occupancy grid's empty cells
    dropped. Where the field runs packed (:func:`~nerf_lab.engine.occupancy.packs`) only the kept samples'
    points are made, and the compositing is packed too (:func:`composite_packed`; ``weights`` is (R, S) only
    when ``dense_weights``). Returns the composite's outputs and the field evaluations () it took."""
    keep = None
    if occupancy is not None and occupancy.active:
        keep = occupancy.kept_along(ray_o, ray_d, t, contracted=sampling.contract)
    if not packs(field, keep):
        points = sampling.field_points(ray_o[:, None, :] + ray_d[:, None, :] * t[..., None])
        rgb, sigma, evaluated = evaluate_field(field, points, directions, keep, with_rgb=with_rgb)
        return sampling.composite(rgb, sigma, t, background, length), evaluated

    def points(rays: Tensor, samples: Tensor) -> Tensor:
        return sampling.field_points(ray_o[rays] + ray_d[rays] * t[rays, samples][:, None])

    packed = evaluate_packed(field, points, directions, keep, with_rgb=with_rgb)
    out = sampling.composite_packed(packed, t, background, length)
    if dense_weights:
        out["weights"] = torch.zeros_like(t, dtype=out["weights"].dtype).index_put(
            (packed.ray_index, packed.sample_index), out["weights"])
    return out, packed.evaluated


def render_rays(
    coarse_field: torch.nn.Module,
    fine_field: torch.nn.Module | None,
    origins: Tensor,
    directions: Tensor,
    sampling: RaySamplingConfig,
    background: Tensor | None,
    perturb: bool,
    coarse_rgb: bool = True,
    occupancy: torch.nn.Module | None = None,
) -> dict[str, Tensor]:
    """Render rays with the coarse field at stratified depths, then the fine field at the union of the
    coarse depths and importance samples drawn from the coarse weights (sorted), as in NeRF §5.2.

    Args:
        origins, directions: (n_rays, 3) world rays; directions unit length (the field's view directions;
            with ``sampling.ndc`` the samples are taken along their NDC rays).
        coarse_rgb: evaluate the coarse colour head (needed for the coarse loss; test-time rendering with a
            fine field skips it).
        occupancy: an :class:`nerf_lab.engine.occupancy.OccupancyGrid`: once it is active, samples in its empty
            cells are not evaluated (density 0), in both passes.

    Returns:
        dict with ``rgb``, ``depth``, ``opacity`` (fine when there is a fine field, else coarse), the same
        keys suffixed ``_coarse`` (``rgb_coarse`` only when computed), and ``samples`` (): the field
        evaluations these rays took, both passes.
    """
    n_rays = origins.shape[0]
    ray_o, ray_d, length = sampling.sample_rays(origins, directions)
    t_coarse = sampling.depths(n_rays, sampling.n_coarse, perturb, origins.device)
    fine_pass = fine_field is not None and sampling.n_fine > 0
    coarse, samples = _render_pass(coarse_field, ray_o, ray_d, t_coarse, directions, sampling, background, length,
                                   occupancy, with_rgb=coarse_rgb or fine_field is None, dense_weights=fine_pass)
    out = {f"{k}_coarse": v for k, v in coarse.items() if k != "weights"}
    if not fine_pass:
        out.update({k: v for k, v in coarse.items() if k != "weights"})
        out["samples"] = samples
        return out
    t_mid = midpoints(t_coarse)
    t_importance = pdf_samples(t_mid, coarse["weights"][:, 1:-1], sampling.n_fine, deterministic=not perturb)
    t_fine = torch.sort(torch.cat([t_coarse, t_importance], dim=-1), dim=-1).values
    fine, fine_samples = _render_pass(fine_field, ray_o, ray_d, t_fine, directions, sampling, background, length,
                                      occupancy)
    out.update({k: v for k, v in fine.items() if k != "weights"})
    out["samples"] = samples + fine_samples
    return out


@torch.no_grad()
def render_image(
    coarse_field: torch.nn.Module,
    fine_field: torch.nn.Module | None,
    origins: Tensor,
    directions: Tensor,
    sampling: RaySamplingConfig,
    background: Tensor | None,
    chunk: int = 1024,
    skip_empty_below: float = 0.0,
    occupancy: torch.nn.Module | None = None,
) -> dict[str, Tensor]:
    """Render many rays (a whole image) in chunks of ``chunk`` rays, in bounded memory, deterministically.

    Args:
        origins, directions: (..., 3), e.g. (H, W, 3).
        skip_empty_below: when > 0 (and there is a fine field), a ray whose coarse opacity is at most this
            skips the fine pass: it shows the background through its coarse opacity, with the coarse depth
            and opacity. Exact where the fine field is empty wherever the coarse one is; the colour is off
            by at most ``skip_empty_below`` otherwise (plus what the fine field alone sees). A lean render
            of the empty rays: their coarse pass costs ``n_coarse`` samples instead of the fine pass's
            ``n_coarse + n_fine``.
        occupancy: an occupancy grid whose empty cells' samples are not evaluated (``render_rays``).

    Returns:
        ``rgb`` (..., 3), ``depth`` (...), ``opacity`` (...), and ``samples_per_ray`` (): the field
        evaluations per ray.
    """
    shape = origins.shape[:-1]
    flat_o, flat_d = origins.reshape(-1, 3), directions.reshape(-1, 3)
    parts: dict[str, list[Tensor]] = {"rgb": [], "depth": [], "opacity": []}
    samples = 0
    for start in range(0, flat_o.shape[0], chunk):
        o, d = flat_o[start : start + chunk], flat_d[start : start + chunk]
        if skip_empty_below > 0 and fine_field is not None and sampling.n_fine > 0:
            res = _render_skipping_empty(coarse_field, fine_field, o, d, sampling, background, skip_empty_below,
                                         occupancy)
        else:
            res = render_rays(coarse_field, fine_field, o, d, sampling, background, perturb=False, coarse_rgb=False,
                              occupancy=occupancy)
        for key in parts:
            parts[key].append(res[key].float())
        samples += int(res["samples"])
    return {
        "rgb": torch.cat(parts["rgb"]).reshape(*shape, 3),
        "depth": torch.cat(parts["depth"]).reshape(shape),
        "opacity": torch.cat(parts["opacity"]).reshape(shape),
        "samples_per_ray": torch.tensor(samples / max(1, flat_o.shape[0])),
    }


def _render_skipping_empty(coarse_field, fine_field, origins: Tensor, directions: Tensor, sampling: RaySamplingConfig,
                           background: Tensor | None, threshold: float, occupancy=None) -> dict[str, Tensor]:
    """``render_rays`` for the rays whose coarse opacity exceeds ``threshold``; the rest keep their coarse
    opacity and depth and show the background through it. (n, 3) rays → ``rgb`` (n, 3), ``depth``, ``opacity`` (n,),
    ``samples`` ()."""
    ray_o, ray_d, length = sampling.sample_rays(origins, directions)
    t = sampling.depths(origins.shape[0], sampling.n_coarse, False, origins.device)
    coarse, samples = _render_pass(coarse_field, ray_o, ray_d, t, directions, sampling, None, length, occupancy,
                                   with_rgb=False)
    opacity, depth = coarse["opacity"].float(), coarse["depth"].float()
    bg = torch.zeros(3, device=origins.device) if background is None else background.to(origins.device).float()
    rgb = (1.0 - opacity)[:, None] * bg
    busy = (opacity > threshold).nonzero().squeeze(-1)
    if busy.numel():
        full = render_rays(coarse_field, fine_field, origins[busy], directions[busy], sampling, background,
                           perturb=False, coarse_rgb=False, occupancy=occupancy)
        rgb, depth, opacity = rgb.clone(), depth.clone(), opacity.clone()
        rgb[busy], depth[busy], opacity[busy] = full["rgb"].float(), full["depth"].float(), full["opacity"].float()
        samples = samples + full["samples"]
    return {"rgb": rgb, "depth": depth, "opacity": opacity, "samples": samples}
