"""Empty-space skipping: a binary occupancy grid over the scene's box, kept from the field's density.

As nerfacc's ``OccupancyGrid`` estimator (Li et al. 2023) does: every ``update_every`` training steps the
grid evaluates the field's density at one random point in each of a set of cells — every cell during the
first ``warmup_steps`` steps, afterwards a random quarter of all cells and a random quarter of the
occupied ones — and keeps, per cell, the running maximum of that density's opacity over one sample
interval, decayed by ``decay`` at each visit. A cell is occupied while its value is at least the smaller of
``threshold`` and the grid's mean (so that a field dense nowhere yet still keeps its densest cells).
From its first update on, samples that fall in an unoccupied cell (or outside the box) are dropped before
the field is evaluated (:func:`evaluate_field`), in training and in rendering; they count as density 0.
A dropped cell is still re-measured (every update during the warm-up, a random quarter after), so a cell
the field fills later comes back.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import NamedTuple

import torch
from torch import Tensor, nn

from nerf_lab.engine.device import CPU_RENDER_SAMPLES


def checked_box(aabb: Sequence[float]) -> list[float]:
    """A scene box (x_min, y_min, z_min, x_max, y_max, z_max) as floats; ValueError unless each max > min."""
    aabb = [float(v) for v in aabb]
    if len(aabb) != 6 or any(hi <= lo for lo, hi in zip(aabb[:3], aabb[3:])):
        raise ValueError(f"aabb must be [x_min, y_min, z_min, x_max, y_max, z_max] with max > min, got {aabb}")
    return aabb


def box_coordinates(points: Tensor, aabb: Tensor) -> tuple[Tensor, Tensor]:
    """Points in the box's unit coordinates and whether they lie inside it.

    Args:
        points: (..., 3); aabb: (6,) (x_min, y_min, z_min, x_max, y_max, z_max).

    Returns:
        unit (..., 3) float32, in [0, 1] inside the box; inside (...) bool.
    """
    lo, hi = aabb[:3], aabb[3:]
    unit = (points.float() - lo) / (hi - lo)
    return unit, ((unit >= 0) & (unit <= 1)).all(dim=-1)


def cell_index(unit: Tensor, resolution: int) -> Tensor:
    """Flat index in [0, resolution³) of the cell holding each point of box coordinates ``unit`` (..., 3)
    (clamped for points outside the box): x outermost."""
    cell = (unit * resolution).long().clamp(0, resolution - 1)
    return (cell[..., 0] * resolution + cell[..., 1]) * resolution + cell[..., 2]


def occupied_along(origins: Tensor, directions: Tensor, t: Tensor, occupied: Tensor, aabb: Tensor,
                   resolution: int, contracted: bool) -> Tensor:
    """Whether each sample of rays lies in an occupied cell of a grid over ``aabb``, without keeping the points:
    one pass over the samples when compiled.

    Args:
        origins, directions: (R, 3) the rays; t: (R, S) their sample depths.
        occupied: (resolution³,) bool; aabb: (6,).
        contracted: the grid holds contracted points (:func:`nerf_lab.engine.sampling.contract`).

    Returns:
        (R, S) bool: inside the box and in an occupied cell.
    """
    from nerf_lab.engine.sampling import contract

    points = origins[:, None, :] + directions[:, None, :] * t[..., None]
    if contracted:
        points = contract(points)
    unit, inside = box_coordinates(points, aabb)
    return inside & occupied[cell_index(unit, resolution)]


@functools.cache
def _compiled_occupied_along():
    """:func:`occupied_along` through ``torch.compile`` (every size dynamic, one thread), compiled once per
    process (eager, with a warning, where that fails)."""
    from nerf_lab.engine.compiling import compiled_or_eager

    return compiled_or_eager(occupied_along, "occupancy grid", dynamic=True, options={"cpp.threads": 1})


class OccupancyGrid(nn.Module):
    """A ``resolution``³ grid over the box ``aabb`` = (x_min, y_min, z_min, x_max, y_max, z_max).

    ``step_size`` is the sample interval the opacity is measured over (the system passes its coarse
    spacing, (far − near) / n_coarse). The grid's state (per-cell values, occupancy, whether it skips yet)
    is in buffers, so it is saved in checkpoints and moves with the module. ``chunk``: points per density
    call in an update (16,384: one hash-grid update's peak RSS rose 118 MB where 65,536 took 395 MB).
    ``compile`` (true, false or ``auto``: where a C++ compiler is found) tests the samples of rays
    (:meth:`kept_along`) in one compiled loop: 5 ms -> 1 ms for 1024 rays of 64 samples here.
    """

    def __init__(self, aabb: Sequence[float], resolution: int = 64, update_every: int = 16, warmup_steps: int = 256,
                 decay: float = 0.8, threshold: float = 0.01, step_size: float = 0.1, chunk: int = 16384,
                 compile: bool | str = "auto") -> None:
        super().__init__()
        from nerf_lab.engine.compiling import compiler_available

        aabb = checked_box(aabb)
        if (resolution < 1 or update_every < 1 or warmup_steps < 0 or not 0 < decay <= 1 or threshold <= 0
                or step_size <= 0 or compile not in (True, False, "auto")):
            raise ValueError("occupancy grid: need resolution >= 1, update_every >= 1, warmup_steps >= 0, "
                             f"0 < decay <= 1, threshold > 0, step_size > 0, compile true, false or auto; got "
                             f"{resolution}, {update_every}, {warmup_steps}, {decay}, {threshold}, {step_size}, {compile!r}")
        self.compile = compiler_available() if compile == "auto" else bool(compile)
        self.resolution, self.update_every, self.warmup_steps = int(resolution), int(update_every), int(warmup_steps)
        self.decay, self.threshold, self.step_size, self.chunk = float(decay), float(threshold), float(step_size), int(chunk)
        self.register_buffer("aabb", torch.tensor(aabb, dtype=torch.float32))
        n_cells = self.resolution**3
        self.register_buffer("values", torch.zeros(n_cells))  # running max of each cell's opacity
        self.register_buffer("occupied", torch.ones(n_cells, dtype=torch.bool))
        self.register_buffer("skipping", torch.zeros((), dtype=torch.bool))  # true from the first update on

    @property
    def active(self) -> bool:
        """Whether samples are dropped yet (from the first update on)."""
        return bool(self.skipping)

    def occupied_fraction(self) -> float:
        return float(self.occupied.float().mean())

    def cell_of(self, points: Tensor) -> tuple[Tensor, Tensor]:
        """Flat cell index of each point and whether it lies inside the box.

        Args:
            points: (..., 3).

        Returns:
            index (...) long in [0, resolution³) (clamped for points outside); inside (...) bool.
        """
        unit, inside = box_coordinates(points, self.aabb)
        return cell_index(unit, self.resolution), inside

    def occupied_at(self, points: Tensor) -> Tensor:
        """(..., 3) points -> (...) bool: inside the box and in an occupied cell."""
        index, inside = self.cell_of(points)
        return inside & self.occupied[index]

    def kept_along(self, origins: Tensor, directions: Tensor, t: Tensor, contracted: bool = False) -> Tensor | None:
        """Which samples at depths ``t`` (R, S) along rays (R, 3) the grid keeps, (R, S) bool (:func:`occupied_along`,
        compiled where ``compile``); None (every sample) before the grid's first update."""
        if not self.active:
            return None
        along = _compiled_occupied_along() if self.compile else occupied_along
        return along(origins, directions, t, self.occupied, self.aabb, self.resolution, contracted)

    def cell_points(self, cells: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """One uniformly random point in each of ``cells`` (K,) flat indices -> (K, 3)."""
        r = self.resolution
        ijk = torch.stack([cells // (r * r), (cells // r) % r, cells % r], dim=-1).float()
        jitter = torch.rand(cells.shape[0], 3, generator=generator, device=cells.device if generator is None else "cpu")
        lo, hi = self.aabb[:3], self.aabb[3:]
        return lo + (ijk + jitter.to(cells.device)) / r * (hi - lo)

    @torch.no_grad()
    def update(self, step: int, density: Callable[[Tensor], Tensor], generator: torch.Generator | None = None) -> bool:
        """Re-measure cells at ``step`` when it is an update step; returns whether it was.

        Args:
            density: (K, 3) points -> (K,) densities (the field's density).
            generator: a CPU generator for the cells and points drawn (a function of the step, so that
                every DDP rank and a resumed run draw the same).
        """
        if step % self.update_every:
            return False
        n_cells = self.values.numel()
        device = self.values.device
        if step < self.warmup_steps:
            cells = torch.arange(n_cells, device=device)
        else:
            some = torch.randperm(n_cells, generator=generator)[: n_cells // 4].to(device)
            occupied = self.occupied.nonzero().squeeze(-1)
            pick = torch.randperm(occupied.numel(), generator=generator)[: max(1, n_cells // 4)].to(device)
            cells = torch.cat([some, occupied[pick]])
        points = self.cell_points(cells, generator)
        sigma = torch.cat([density(points[i : i + self.chunk]).float().reshape(-1)
                           for i in range(0, points.shape[0], self.chunk)])
        opacity = -torch.expm1(-sigma.clamp_min(0.0) * self.step_size)
        self.values[cells] = torch.maximum(self.values[cells] * self.decay, opacity.nan_to_num(1.0))
        # at least as opaque as the cut: a field of one density everywhere (a grid that starts constant) keeps
        # every cell, where "above its mean" would keep none and the field could never learn again
        self.occupied.copy_(self.values >= min(float(self.values.mean()), self.threshold))
        self.skipping.fill_(True)
        return True


def bucket_size(n: int, steps_per_octave: int = 8) -> int:
    """The smallest size >= ``n`` on a geometric ladder: multiples of 2^⌊log2 n⌋ / ``steps_per_octave``.

    The samples an occupancy grid keeps differ in number at every step. Run at that many, every step is a
    new shape for the field's matrix products: oneDNN builds (and caches, up to 1,024) a primitive with its
    own scratch memory for each, and the allocator splits its heap into ever new sizes: 100 steps of
    ``model=small model.occupancy=true`` took training's peak RSS from 0.5 to 2.06 GB (docs/performance.md:
    Accuracy per second). Padded to this ladder, at most 1/``steps_per_octave`` more samples run (12.5% at 8),
    and sizes repeat.
    """
    if n <= steps_per_octave:
        return n
    step = 1 << max(0, n.bit_length() - 1 - (steps_per_octave.bit_length() - 1))
    return -(-n // step) * step


#: the most samples a field runs on at once in a packed evaluation without grad (a render's): a CPU render chunk's
#: worth (1024 rays of 64 samples), a chunk's rays however many they keep
PACKED_RENDER_SAMPLES = CPU_RENDER_SAMPLES


class PackedSamples(NamedTuple):
    """A field evaluated at the kept samples of (R, S) rays, packed in row-major order (sorted by ray).

    ``ray_index``, ``sample_index`` (N,) long: where each evaluation lies; ``rgb`` (N, 3) or None; ``sigma`` (N,);
    ``evaluated`` () long: the samples the field ran on (0 when none was kept: the field then ran on one
    sample scaled by 0, which ``ray_index`` and ``sample_index`` hold as (0, 0))."""

    ray_index: Tensor
    sample_index: Tensor
    rgb: Tensor | None
    sigma: Tensor
    evaluated: Tensor


def packs(field: nn.Module, keep: Tensor | None) -> bool:
    """Whether :func:`evaluate_packed` runs ``field`` at the ``keep`` samples only: a grid keeps some and the
    field has ``forward_packed``."""
    return keep is not None and hasattr(field, "forward_packed")


def evaluate_packed(field: nn.Module, points: Tensor | Callable[[Tensor, Tensor], Tensor], directions: Tensor,
                    keep: Tensor, with_rgb: bool = True) -> PackedSamples:
    """Evaluate a field with ``forward_packed(points (N, 3), directions (R, 3), ray_index (N,))`` at the samples
    ``keep`` marks, packed. Differentiable in the field's parameters; when nothing is kept the field still runs
    on one sample, scaled by 0, so that the loss stays connected to the parameters (a backward, and a DDP
    all-reduce, need that).

    Args:
        points: (R, S, 3), or a function of (ray_index, sample_index) (M,) -> the samples' points (M, 3) (the
            points of the kept samples only, never all of them).
        directions: (R, 3); keep: (R, S) bool.
        with_rgb: also the colour (else only the density, and rgb is None).
    """
    ray_index, sample_index = keep.nonzero(as_tuple=True)
    scale = 1.0
    if ray_index.numel() == 0:
        ray_index = sample_index = torch.zeros(1, dtype=torch.long, device=keep.device)
        scale = 0.0
    n_kept = ray_index.numel()
    # without grad (a render) the field runs on at most PACKED_RENDER_SAMPLES at a time: memory stays bounded
    # whatever a chunk's rays keep
    step = n_kept if torch.is_grad_enabled() else PACKED_RENDER_SAMPLES
    parts = [_field_at(field, points, directions, ray_index[start : start + step], sample_index[start : start + step],
                       with_rgb) for start in range(0, n_kept, step)]
    rgb = torch.cat([p[0] for p in parts]) if with_rgb else None
    sigma = torch.cat([p[1] for p in parts])
    if scale == 0.0:
        sigma, rgb = sigma * scale, None if rgb is None else rgb * scale
    return PackedSamples(ray_index, sample_index, rgb, sigma, torch.tensor(0 if scale == 0.0 else n_kept))


def _field_at(field: nn.Module, points: Tensor | Callable[[Tensor, Tensor], Tensor], directions: Tensor,
              ray_index: Tensor, sample_index: Tensor, with_rgb: bool) -> tuple[Tensor | None, Tensor]:
    """The field at the samples (ray_index, sample_index) (M,): rgb (M, 3) or None, sigma (M,); run padded to
    :func:`bucket_size` (a size it has seen before)."""
    n = ray_index.numel()
    padding = bucket_size(n) - n
    run_rays = torch.cat([ray_index, ray_index[:1].expand(padding)]) if padding else ray_index
    run_samples = torch.cat([sample_index, sample_index[:1].expand(padding)]) if padding else sample_index
    at = points(run_rays, run_samples) if callable(points) else points[run_rays, run_samples]  # (M + padding, 3)
    if with_rgb:
        rgb, sigma = field.forward_packed(at, directions, run_rays)
        return rgb[:n], sigma[:n]
    return None, field.density(at)[:n]


def evaluate_field(field: nn.Module, points: Tensor, directions: Tensor, keep: Tensor | None,
                   with_rgb: bool = True) -> tuple[Tensor | None, Tensor, Tensor]:
    """Evaluate a field at the samples ``keep`` marks and give the others density 0 and colour 0.

    A field with ``forward_packed`` (every field of ``nerf_lab.engine.fields``) is evaluated at the kept
    samples only (:func:`evaluate_packed`), its outputs scattered back; another field at every sample, its
    outputs then zeroed where not kept (the same result, without the saving). Differentiable in the
    field's parameters.

    Args:
        points: (R, S, 3); directions: (R, 3); keep: (R, S) bool, or None for every sample.
        with_rgb: also the colour (else only the density, and rgb is None).

    Returns:
        rgb (R, S, 3) or None; sigma (R, S); evaluated: () long, the samples the field ran on.
    """
    n_rays, n_samples = points.shape[:2]
    if not packs(field, keep):
        rgb, sigma = field(points, directions) if with_rgb else (None, field.density(points))
        if keep is not None:
            sigma, rgb = sigma * keep, None if rgb is None else rgb * keep[..., None]
        return rgb, sigma, torch.tensor(n_rays * n_samples)
    packed = evaluate_packed(field, points, directions, keep, with_rgb)
    where = (packed.ray_index, packed.sample_index)
    sigma = torch.zeros(n_rays, n_samples, dtype=packed.sigma.dtype, device=points.device).index_put(where, packed.sigma)
    rgb = None
    if packed.rgb is not None:
        rgb = torch.zeros(n_rays, n_samples, 3, dtype=packed.rgb.dtype, device=points.device).index_put(where, packed.rgb)
    return rgb, sigma, packed.evaluated
