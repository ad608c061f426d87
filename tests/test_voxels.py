"""The voxel grid: its interpolation against torch's own trilinear sampling and a direct per-point sum, its
total variation against a full one, and the field built on it (range, box, packed evaluation, training)."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from nerf_lab.errors import UserInputError
from nerf_lab.engine.fields import VoxelGridField
from nerf_lab.engine.voxels import checked_levels, grid_corners, interpolate, level_offsets, total_variation, vertex_count

SHAPES = [(3, 4, 5), (6, 2, 3)]


def test_each_level_is_torchs_trilinear_sampling_of_its_vertices_and_the_levels_sum():
    torch.manual_seed(0)
    table = torch.randn(vertex_count(SHAPES), 2, dtype=torch.float64)
    unit = torch.rand(200, 3, dtype=torch.float64)
    unit[:4] = torch.tensor([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [1.0, 0.0, 0.5], [0.5, 1.0, 0.0]])  # faces, corners
    expected = torch.zeros(200, 2, dtype=torch.float64)
    for (nx, ny, nz), offset in zip(SHAPES, level_offsets(SHAPES)):
        grid = table[offset : offset + nx * ny * nz].T.reshape(1, 2, nz, ny, nx)  # x fastest: (C, D=z, H=y, W=x)
        expected += F.grid_sample(grid, (unit * 2 - 1).view(1, 200, 1, 1, 3), align_corners=True).view(2, 200).T
    torch.testing.assert_close(interpolate(unit, table, SHAPES), expected)


def test_a_vertex_reads_its_own_value_and_weights_sum_to_one():
    torch.manual_seed(1)
    table = torch.randn(vertex_count(SHAPES), 1, dtype=torch.float64)
    nx, ny, nz = SHAPES[0]
    i, j, k = 2, 1, 3
    point = torch.tensor([[i / (nx - 1), j / (ny - 1), k / (nz - 1)]], dtype=torch.float64)
    first = table[: nx * ny * nz]
    assert float(interpolate(point, first, SHAPES[:1])) == pytest.approx(float(first[i + nx * (j + ny * k), 0]))
    rows, weights = grid_corners(torch.rand(50, 3, dtype=torch.float64), SHAPES)
    torch.testing.assert_close(weights.sum(-1), torch.ones(2, 50, dtype=torch.float64))
    assert rows.min() >= 0 and rows.max() < vertex_count(SHAPES)
    assert (rows[1] >= level_offsets(SHAPES)[1]).all()  # the second level's corners are in its own part


def test_the_gradient_is_the_trilinear_weights_scattered_into_the_table():
    torch.manual_seed(2)
    table = torch.randn(vertex_count(SHAPES), 3, dtype=torch.float64, requires_grad=True)
    unit = torch.rand(7, 3, dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda t: interpolate(unit, t, SHAPES), (table,))


def test_total_variation_of_every_vertex_is_the_mean_squared_neighbour_difference():
    torch.manual_seed(3)
    shapes = [(4, 3, 2)]
    table = torch.randn(vertex_count(shapes), 2, dtype=torch.float64)
    grid = table.reshape(2, 3, 4, 2)  # (z, y, x, C)
    # every vertex once (a draw of many covers them all, evenly in expectation): compare with the full sum
    sampled = total_variation(table, shapes, 200_000, torch.Generator().manual_seed(0))
    full = 0.0
    for axis in (2, 1, 0):  # x, y, z
        diffs = grid.diff(dim=axis)
        last = grid.narrow(axis, grid.shape[axis] - 1, 1) - grid.narrow(axis, grid.shape[axis] - 2, 1)
        full += float(torch.cat([diffs, last], dim=axis).pow(2).mean())
    assert float(sampled) == pytest.approx(full, rel=0.02)
    assert float(total_variation(torch.ones_like(table), shapes, 100)) == 0.0


def test_bad_levels_are_refused_in_one_line():
    for levels in ([], [[1, 4, 4]], [[4, 4]]):
        with pytest.raises(UserInputError, match="vertex counts"):
            checked_levels(levels)
    with pytest.raises(UserInputError, match="sh_degree"):
        VoxelGridField(sh_degree=5)


@pytest.mark.parametrize("sh_degree", [0, 2])
def test_voxel_field_shapes_range_box_and_packed_evaluation(sh_degree):
    torch.manual_seed(4)
    field = VoxelGridField(levels=[[5, 4, 3], [9, 7, 5]], sh_degree=sh_degree)
    with torch.no_grad():
        field.table.normal_()
    positions = torch.rand(5, 7, 3) * 4 - 2
    directions = F.normalize(torch.randn(5, 3), dim=-1)
    rgb, sigma = field(positions, directions)
    assert rgb.shape == (5, 7, 3) and sigma.shape == (5, 7)
    assert ((rgb >= 0) & (rgb <= 1)).all() and (sigma >= 0).all()
    outside = (positions.abs() > 1).any(dim=-1)
    assert outside.any() and (~outside).any() and (sigma[outside] == 0).all() and (sigma[~outside] > 0).all()
    torch.testing.assert_close(field.density(positions), sigma)
    keep = torch.rand(5, 7) > 0.4
    rays, samples = keep.nonzero(as_tuple=True)
    rgb_p, sigma_p = field.forward_packed(positions[rays, samples], directions, rays)
    torch.testing.assert_close(rgb_p, rgb[rays, samples])
    torch.testing.assert_close(sigma_p, sigma[rays, samples])
    # the colour depends on the view direction exactly when there are harmonics beyond the constant
    turned = field(positions, -directions)[0]
    assert torch.equal(turned, rgb) == (sh_degree == 0)


def test_a_few_voxel_training_steps_lower_the_loss_with_total_variation():
    from nerf_lab.training.optim import adam
    from nerf_lab.engine.volume_rendering import RaySamplingConfig, render_rays

    torch.manual_seed(6)
    field = VoxelGridField(aabb=(-1.5,) * 3 + (1.5,) * 3, levels=[[8, 8, 8], [16, 16, 16]], tv_weight=1e-3,
                           tv_vertices=512)
    optimizer = adam(field.parameters(), lr=0.1, betas=(0.9, 0.99), eps=1e-15)
    sampling = RaySamplingConfig(n_coarse=32, n_fine=0, near=1.0, far=5.0, last_delta=None)
    origins = torch.tensor([[0.0, 0.0, 3.0]]).expand(64, 3)
    directions = F.normalize(torch.randn(64, 3) * 0.2 + torch.tensor([0.0, 0.0, -1.0]), dim=-1)
    target = torch.tensor([0.9, 0.2, 0.1]).expand(64, 3)
    losses = []
    for step in range(20):
        out = render_rays(field, None, origins, directions, sampling, torch.ones(3), perturb=True)
        loss = torch.mean((out["rgb"] - target) ** 2)
        penalty = field.regularization(torch.Generator().manual_seed(step))
        optimizer.zero_grad()
        (loss + penalty).backward()
        optimizer.step()
        losses.append(float(loss.detach()))
    assert all(torch.isfinite(torch.tensor(losses))) and losses[-1] < 0.2 * losses[0]
    assert VoxelGridField(levels=[[2, 2, 2]], tv_weight=0.0).regularization() is None
