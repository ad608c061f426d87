"""Dense voxel grids: trilinear interpolation of values stored at a grid's vertices, on one or more levels.

A radiance field can be a grid of raw values with no network behind it (DVGO, Sun et al. 2022; Plenoxels,
Fridovich-Keil et al. 2022): each point's density and colour are read from the 8 vertices of its cell, so
one sample costs one gather of 8 short rows where the hash grid gathers 8 per level and runs two MLPs.
Levels of different resolutions are summed (a coarse level learns the scene's broad shape from many rays
per vertex while a fine one learns its detail); each level has its own resolution along x, y and z, so a
forward-facing scene in NDC can have the image's resolution across and fewer vertices in depth.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from nerf_lab.errors import UserInputError


def checked_levels(levels: Sequence[Sequence[int]]) -> list[tuple[int, int, int]]:
    """Levels as (nx, ny, nz) vertex counts, each at least 2; UserInputError otherwise."""
    shapes = [tuple(int(n) for n in level) for level in levels]
    if not shapes or any(len(s) != 3 or min(s) < 2 for s in shapes):
        raise UserInputError(f"voxel grid levels must be [nx, ny, nz] vertex counts, each >= 2, got {list(levels)}")
    return shapes


def level_offsets(shapes: Sequence[tuple[int, int, int]]) -> list[int]:
    """Where each level's vertices start in the stacked table (level after level, x fastest)."""
    offsets, total = [], 0
    for nx, ny, nz in shapes:
        offsets.append(total)
        total += nx * ny * nz
    return offsets


def vertex_count(shapes: Sequence[tuple[int, int, int]]) -> int:
    """Rows of the stacked table: every level's vertices."""
    return sum(nx * ny * nz for nx, ny, nz in shapes)


def grid_corners(unit: Tensor, shapes: Sequence[tuple[int, int, int]]) -> tuple[Tensor, Tensor]:
    """The 8 corners of each point's cell on every level: their rows in the stacked table and their
    trilinear weights.

    Level l has ``shapes[l] = (nx, ny, nz)`` vertices, vertex (i, j, k) at (i/(nx−1), j/(ny−1), k/(nz−1)) of
    the unit cube and at row ``offset_l + i + nx·(j + ny·k)``.

    Args:
        unit: (N, 3) points in [0, 1]³ (clamped).

    Returns:
        rows (L, N, 8) long; weights (L, N, 8) in ``unit``'s dtype, summing to 1 per point and level.
    """
    assert unit.ndim == 2 and unit.shape[-1] == 3, f"unit: expected (N, 3), got {tuple(unit.shape)}"
    device = unit.device
    cells = torch.tensor([[nx - 1, ny - 1, nz - 1] for nx, ny, nz in shapes], dtype=unit.dtype, device=device)[:, None]
    strides = torch.tensor([[1, nx, nx * ny] for nx, ny, _ in shapes], device=device)  # (L, 3)
    pos = unit.clamp(0.0, 1.0)[None] * cells  # (L, N, 3)
    low = pos.detach().floor().clamp_max(cells - 1)
    frac = pos - low
    base = (low.long() * strides[:, None, :]).sum(-1)  # (L, N)
    base = base + torch.tensor(level_offsets(shapes), device=device)[:, None]
    bits = torch.tensor([[(c >> d) & 1 for d in range(3)] for c in range(8)], device=device)  # (8, 3): x, y, z bits
    corner_steps = (bits[None] * strides[:, None, :]).sum(-1)  # (L, 8)
    rows = base[..., None] + corner_steps[:, None, :]
    dim_weights = torch.stack([1.0 - frac, frac], dim=-1)  # (L, N, 3, 2)
    weights = (dim_weights[..., 0, bits[:, 0]] * dim_weights[..., 1, bits[:, 1]] * dim_weights[..., 2, bits[:, 2]])
    return rows, weights


def interpolate(unit: Tensor, table: Tensor, shapes: Sequence[tuple[int, int, int]]) -> Tensor:
    """The levels' trilinear interpolations at ``unit`` points, summed over the levels.

    Args:
        unit: (N, 3) points in [0, 1]³ (clamped).
        table: (vertex_count(shapes), C) every level's vertex values, level after level.

    Returns:
        (N, C) in the table's dtype; differentiable in the table (its gradient a scatter-add into it).
    """
    assert table.ndim == 2 and table.shape[0] == vertex_count(shapes), (
        f"table: expected ({vertex_count(shapes)}, C), got {tuple(table.shape)}")
    with torch.autocast(device_type=unit.device.type, enabled=False):
        rows, weights = grid_corners(unit.to(table.dtype), shapes)
        n_levels, n_points = rows.shape[:2]
        corners = torch.index_select(table, 0, rows.reshape(-1)).reshape(n_levels, n_points, 8, table.shape[1])
        return (corners * weights[..., None]).sum(dim=(0, 2))


def total_variation(table: Tensor, shapes: Sequence[tuple[int, int, int]], n_vertices: int,
                    generator: torch.Generator | None = None) -> Tensor:
    """Plenoxels' total variation on a random subset of vertices: the mean over ``n_vertices`` vertices
    drawn uniformly from every level (the last vertex along an axis takes its neighbour before it) of the
    squared differences to their +x, +y and +z neighbours, summed over the three axes and averaged over
    the channels.

    Args:
        table: (vertex_count(shapes), C).

    Returns:
        () in the table's dtype, >= 0; 0 for a constant grid.
    """
    device = table.device
    sizes = torch.tensor([nx * ny * nz for nx, ny, nz in shapes])
    level = torch.multinomial(sizes.double(), n_vertices, replacement=True, generator=generator)
    within = (torch.rand(n_vertices, generator=generator, dtype=torch.float64) * sizes[level]).long()
    shape = torch.tensor(shapes)[level]  # (K, 3)
    i, j, k = within % shape[:, 0], (within // shape[:, 0]) % shape[:, 1], within // (shape[:, 0] * shape[:, 1])
    offsets = torch.tensor(level_offsets(shapes))[level]
    total = torch.zeros((), dtype=table.dtype, device=device)
    here = table[(offsets + within).to(device)]
    for axis, (coord, stride) in enumerate(((i, 1), (j, shape[:, 0]), (k, shape[:, 0] * shape[:, 1]))):
        step = torch.where(coord < shape[:, axis] - 1, stride, -stride)  # the neighbour after, or before at the end
        there = table[(offsets + within + step).to(device)]
        total = total + ((there - here) ** 2).mean()
    return total
