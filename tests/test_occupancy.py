"""The occupancy grid on known shapes, and skipping empty space changing the render by (almost) nothing."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from nerf_lab.engine.occupancy import OccupancyGrid, evaluate_field
from nerf_lab.engine.volume_rendering import RaySamplingConfig, composite, render_rays

RADIUS = 0.5


class SphereField(nn.Module):
    """Density 30 inside a ball of radius 0.5 about the origin, 0 outside; colour from the position."""

    def __init__(self) -> None:
        super().__init__()
        self.scale = nn.Parameter(torch.ones(()))
        self.calls = 0

    def density(self, positions: torch.Tensor) -> torch.Tensor:
        self.calls += positions.reshape(-1, 3).shape[0]
        return 30.0 * self.scale * (positions.norm(dim=-1) < RADIUS).float()

    def forward(self, positions, directions):
        return (positions.clamp(-1, 1) + 1) / 2 * self.scale, self.density(positions)

    def forward_packed(self, points, directions, ray_index):
        return (points.clamp(-1, 1) + 1) / 2 * self.scale, self.density(points)


def trained_grid(resolution: int = 32, updates: int = 12) -> OccupancyGrid:
    grid = OccupancyGrid(aabb=(-1, -1, -1, 1, 1, 1), resolution=resolution, update_every=1, warmup_steps=updates,
                         step_size=4.0 / 64)
    field = SphereField()
    generator = torch.Generator().manual_seed(0)
    for step in range(updates):
        assert grid.update(step, field.density, generator)
    return grid


def cell_centres(resolution: int) -> torch.Tensor:
    axis = (torch.arange(resolution) + 0.5) / resolution * 2 - 1
    return torch.stack(torch.meshgrid(axis, axis, axis, indexing="ij"), dim=-1).reshape(-1, 3)


def test_the_grid_marks_the_cells_of_a_sphere_and_no_others():
    resolution = 32
    grid = trained_grid(resolution)
    centres = cell_centres(resolution)
    half_diagonal = math.sqrt(3) / resolution
    distance = centres.norm(dim=-1)
    inside = distance < RADIUS - half_diagonal  # the whole cell is in the ball
    outside = distance > RADIUS + half_diagonal  # no point of the cell is
    index, _ = grid.cell_of(centres)
    occupied = grid.occupied[index]
    assert occupied[inside].all()
    assert not occupied[outside].any()
    assert grid.active
    ball = 4 / 3 * math.pi * RADIUS**3 / 8  # of the [-1, 1]^3 box
    assert 0.8 * ball < grid.occupied_fraction() < 1.6 * ball


@pytest.mark.parametrize("density", [0.0, 0.135])
def test_a_field_of_one_density_everywhere_keeps_every_cell(density):
    # a voxel grid starts constant: a cut "above the mean" kept no cell, every sample was dropped and the
    # field, with no gradient, could never learn again
    grid = OccupancyGrid((-1, -1, -1, 1, 1, 1), resolution=8, update_every=1, warmup_steps=4, step_size=0.03)
    for step in range(6):
        grid.update(step, lambda points: torch.full(points.shape[:1], density))
    assert grid.active and grid.occupied.all()


def test_skipping_empty_cells_changes_the_render_by_little_and_evaluates_fewer_samples():
    """A cell that the ball barely enters can be missed by the grid's one random point per visit: a ray
    grazing it loses that sliver. Stated tolerance: mean colour change < 1e-3, the worst ray's < 0.05."""
    grid = trained_grid(32)
    field = SphereField()
    torch.manual_seed(1)
    origins = torch.tensor([0.0, 0.0, 3.0]).expand(400, 3).contiguous()
    directions = torch.nn.functional.normalize(torch.randn(400, 3) * 0.15 + torch.tensor([0.0, 0.0, -1.0]), dim=-1)
    sampling = RaySamplingConfig(n_coarse=64, n_fine=0, near=1.0, far=5.0, last_delta=None)
    background = torch.ones(3)
    full = render_rays(field, None, origins, directions, sampling, background, perturb=False)
    calls_full = field.calls
    field.calls = 0
    skipped = render_rays(field, None, origins, directions, sampling, background, perturb=False, occupancy=grid)
    hits = full["opacity"] > 0.5
    assert hits.any() and (~hits).any()  # some rays hit the ball, some miss it
    change = (full["rgb"] - skipped["rgb"]).abs()
    assert change.mean() < 1e-3 and change.max() < 0.05
    assert (full["opacity"] - skipped["opacity"]).abs().max() < 0.05
    kept = int(skipped["samples"])  # the field runs on the kept samples, padded by at most an eighth (bucket_size)
    assert kept <= field.calls <= kept * 1.125 and field.calls < 0.25 * calls_full
    assert int(full["samples"]) == 400 * 64


def test_evaluate_field_packs_the_kept_samples_and_keeps_gradients():
    field = SphereField()
    points = torch.rand(3, 5, 3) - 0.5
    directions = torch.nn.functional.normalize(torch.randn(3, 3), dim=-1)
    keep = torch.rand(3, 5) > 0.5
    rgb, sigma, n = evaluate_field(field, points, directions, keep)
    full_rgb, full_sigma = field(points, directions)
    assert int(n) == int(keep.sum())
    torch.testing.assert_close(sigma, full_sigma * keep)
    torch.testing.assert_close(rgb, full_rgb * keep[..., None])
    (rgb.sum() + sigma.sum()).backward()
    assert field.scale.grad is not None and field.scale.grad != 0


def test_bucket_sizes_pad_by_at_most_an_eighth_and_repeat():
    from nerf_lab.engine.occupancy import bucket_size

    sizes = [bucket_size(n) for n in range(1, 20000)]
    assert all(n <= b <= n + max(1, n // 8) for n, b in zip(range(1, 20000), sizes))
    assert len(set(sizes[1024:2048])) == 8  # eight sizes per doubling: 1024, 1152, ..., 1920 (and 2048 above)


def test_padded_evaluation_gives_the_same_outputs_and_gradients_on_few_shapes():
    from nerf_lab.engine.fields import NeRFField

    torch.manual_seed(0)
    field = NeRFField(depth=2, width=32, skips=[], pos_freqs=4, dir_freqs=2, use_viewdirs=True)
    seen = []
    packed_forward = field.forward_packed

    def recording_forward_packed(points, directions, ray_index):
        seen.append(points.shape[0])
        return packed_forward(points, directions, ray_index)

    field.forward_packed = recording_forward_packed
    points, directions = torch.rand(64, 48, 3) - 0.5, torch.nn.functional.normalize(torch.randn(64, 3), dim=-1)
    for k in range(40):
        keep = torch.rand(64, 48) < 0.05 + 0.02 * k
        rgb, sigma, n = evaluate_field(field, points, directions, keep)
        assert int(n) == int(keep.sum())
        if k % 10 == 0:  # against the field run on every sample, masked: the padding changes nothing
            field.zero_grad()
            (rgb.square().sum() + sigma.sum()).backward()
            packed_grads = [p.grad.clone() for p in field.parameters()]
            field.zero_grad()
            full_rgb, full_sigma = field(points, directions)
            torch.testing.assert_close(sigma, full_sigma * keep, atol=1e-5, rtol=1e-4)
            torch.testing.assert_close(rgb, full_rgb * keep[..., None], atol=1e-5, rtol=1e-4)
            ((full_rgb * keep[..., None]).square().sum() + (full_sigma * keep).sum()).backward()
            for a, p in zip(packed_grads, field.parameters()):
                torch.testing.assert_close(a, p.grad, atol=1e-4, rtol=1e-3)
    assert len(seen) == 40 and len(set(seen)) < 25  # 40 different sample counts ran as a few repeating sizes


def test_nothing_kept_still_connects_the_output_to_the_parameters():
    field = SphereField()
    points = torch.zeros(2, 4, 3)  # dense points, but all dropped
    rgb, sigma, n = evaluate_field(field, points, torch.tensor([[0.0, 0.0, 1.0]] * 2), torch.zeros(2, 4, dtype=torch.bool))
    assert int(n) == 0 and (sigma == 0).all() and (rgb == 0).all()
    out = composite(rgb, sigma, torch.linspace(1, 2, 4).expand(2, 4))
    out["rgb"].sum().backward()  # no "does not require grad" error: a backward (and DDP's all-reduce) can run
    assert field.scale.grad == 0


def test_update_schedule_warm_up_and_checkpoint_state():
    grid = OccupancyGrid(aabb=(-1, -1, -1, 1, 1, 1), resolution=8, update_every=4, warmup_steps=8, step_size=0.1)
    field = SphereField()
    assert not grid.active and grid.occupied.all()  # nothing is dropped before the first update
    assert not grid.update(1, field.density)
    assert grid.update(0, field.density) and grid.active
    field.calls = 0
    grid.update(4, field.density)
    assert field.calls == 8**3  # warm-up: every cell
    field.calls = 0
    grid.update(8, field.density)
    assert field.calls < 0.6 * 8**3  # afterwards: a quarter of all cells and a quarter's worth of occupied ones
    state = grid.state_dict()
    assert {"values", "occupied", "skipping", "aabb"} <= set(state)
    restored = OccupancyGrid(aabb=(-1, -1, -1, 1, 1, 1), resolution=8, step_size=0.1)
    restored.load_state_dict(state)
    assert restored.active and torch.equal(restored.occupied, grid.occupied)


@pytest.mark.parametrize("bad", [dict(aabb=(0, 0, 0, 1, 1)), dict(aabb=(0, 0, 0, 0, 1, 1)), dict(resolution=0),
                                 dict(decay=0.0), dict(step_size=0.0)])
def test_bad_grid_settings_are_refused(bad):
    with pytest.raises(ValueError):
        OccupancyGrid(**{"aabb": (-1, -1, -1, 1, 1, 1), **bad})


def packed_case(n_rays: int = 7, n_samples: int = 9, seed: int = 0, dtype=torch.float64):
    """Random (R, S) samples, some kept (one ray keeps none, one keeps all), as dense and packed inputs."""
    gen = torch.Generator().manual_seed(seed)
    t = torch.sort(2 + 4 * torch.rand(n_rays, n_samples, generator=gen, dtype=dtype), dim=-1).values
    sigma = (5 * torch.rand(n_rays, n_samples, generator=gen, dtype=dtype)).requires_grad_()
    rgb = torch.rand(n_rays, n_samples, 3, generator=gen, dtype=dtype).requires_grad_()
    keep = torch.rand(n_rays, n_samples, generator=gen) < 0.4
    keep[1], keep[2] = False, True
    return t, sigma, rgb, keep


@pytest.mark.parametrize("last", ["far", "infinite", "per-ray"])
def test_packed_compositing_equals_compositing_every_sample_with_the_dropped_ones_empty(last):
    from nerf_lab.engine.volume_rendering import LAST_DELTA, composite_packed

    t, sigma, rgb, keep = packed_case()
    last_delta = {"far": 0.3, "infinite": LAST_DELTA, "per-ray": (6.0 - t[:, -1]).clamp_min(0)}[last]
    background = torch.tensor([0.2, 0.5, 0.9], dtype=t.dtype)
    dense = composite(rgb * keep[..., None], sigma * keep, t, background, last_delta)
    ray, sample = keep.nonzero(as_tuple=True)
    last_column = (last_delta.reshape(-1, 1) if isinstance(last_delta, torch.Tensor)
                   else torch.full_like(t[:, :1], last_delta))
    delta = torch.cat([t[:, 1:] - t[:, :-1], last_column], dim=-1)
    packed = composite_packed(rgb[ray, sample], sigma[ray, sample], t[ray, sample], delta[ray, sample], ray,
                              t.shape[0], t[:, 0], t[:, -1], background)
    for key in ("rgb", "opacity", "depth"):
        torch.testing.assert_close(packed[key], dense[key], rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(packed["weights"], dense["weights"][ray, sample], rtol=1e-12, atol=1e-12)
    assert packed["opacity"][1] == 0 and packed["depth"][1] == t[1, -1]  # a ray that keeps nothing: empty, at its end
    loss = lambda out: (out["rgb"].square().sum() + out["depth"].sum() + out["opacity"].sum())  # noqa: E731
    dense_grads = torch.autograd.grad(loss(dense), (sigma, rgb))
    packed_grads = torch.autograd.grad(loss(packed), (sigma, rgb))
    for a, b in zip(packed_grads, dense_grads):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("value", [1e8, 1e10, 1e30, float("inf")])
def test_packed_compositing_stays_finite_and_exact_at_extreme_densities(value):
    """Opaque samples (their optical depth far past SPENT_OPTICAL_DEPTH, and past float32's range at 1e30) in
    float32: what lies behind is black, every output finite and equal to the dense composite's."""
    from nerf_lab.engine.volume_rendering import composite_packed

    t, sigma, rgb, keep = packed_case(dtype=torch.float32, seed=3)
    sigma = sigma.detach().clone()
    sigma[:, 3] = value
    keep[:, 3] = True
    dense = composite(rgb * keep[..., None], sigma * keep, t, torch.ones(3), 1e10)
    ray, sample = keep.nonzero(as_tuple=True)
    delta = torch.cat([t[:, 1:] - t[:, :-1], torch.full_like(t[:, :1], 1e10)], dim=-1)
    packed = composite_packed(rgb[ray, sample], sigma[ray, sample], t[ray, sample], delta[ray, sample], ray,
                              t.shape[0], t[:, 0], t[:, -1], torch.ones(3))
    for key in ("rgb", "opacity", "depth"):
        assert torch.isfinite(packed[key]).all()
        torch.testing.assert_close(packed[key], dense[key], rtol=1e-5, atol=1e-6)
    packed["rgb"].sum().backward()
    assert torch.isfinite(rgb.grad).all()
    sigma[0, 3] = float("nan")
    with pytest.raises(FloatingPointError, match="NaN"):
        composite_packed(None, sigma[ray, sample], t[ray, sample], delta[ray, sample], ray, t.shape[0], t[:, 0],
                         t[:, -1])


class UnpackedSphere(SphereField):
    """The sphere without ``forward_packed``: evaluated at every sample, the dropped ones masked and composited
    densely (the reference the packed path must equal)."""

    def __getattribute__(self, name):
        if name == "forward_packed":
            raise AttributeError(name)
        return super().__getattribute__(name)


@pytest.mark.parametrize("fine", [False, True])
@pytest.mark.parametrize("ndc", [False, True])
def test_rendering_packed_equals_rendering_every_sample_masked(fine, ndc):
    """render_rays with a grid: a field with forward_packed (packed evaluation and compositing) against the same
    field evaluated at every sample and composited densely; coarse-only and coarse + fine, world and NDC rays."""
    grid = trained_grid(32)
    torch.manual_seed(2)
    origins = torch.tensor([0.0, 0.0, 3.0]).expand(64, 3).contiguous()
    directions = torch.nn.functional.normalize(torch.randn(64, 3) * 0.15 + torch.tensor([0.0, 0.0, -1.0]), dim=-1)
    sampling = RaySamplingConfig(n_coarse=32, n_fine=16 if fine else 0, near=1.0, far=5.0, last_delta=None)
    if ndc:
        from nerf_lab.engine.cameras import NDCCamera

        sampling = RaySamplingConfig(n_coarse=32, n_fine=16 if fine else 0, near=0.0, far=1.0,
                                     ndc=NDCCamera(fx=50.0, fy=50.0, width=64, height=48))
    outs, grads = [], []
    for cls in (SphereField, UnpackedSphere):
        coarse, fine_field = cls(), (cls() if fine else None)
        out = render_rays(coarse, fine_field, origins, directions, sampling, torch.ones(3), perturb=False,
                          occupancy=grid)
        (out["rgb"].sum() + out["depth"].sum() + out["rgb_coarse"].sum()).backward()
        outs.append(out)
        grads.append([f.scale.grad for f in (coarse, fine_field) if f is not None])
    packed, dense = outs
    assert 0 < float(packed["opacity"].detach().mean()) < 1  # some rays hit the ball
    for key in ("rgb", "depth", "opacity", "rgb_coarse", "depth_coarse", "opacity_coarse"):
        torch.testing.assert_close(packed[key], dense[key], rtol=1e-5, atol=1e-5)
    for a, b in zip(*grads):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
    assert int(packed["samples"]) < int(dense["samples"])


@pytest.mark.parametrize("contracted", [False, True])
def test_the_compiled_test_of_rays_samples_equals_the_grid_s_own(contracted):
    """OccupancyGrid.kept_along compiled (one loop over the samples, no points kept) against occupied_at on the
    points themselves, world and contracted."""
    from nerf_lab.engine.sampling import contract

    grid = trained_grid(16)
    eager_grid = trained_grid(16)
    grid.compile, eager_grid.compile = True, False
    torch.manual_seed(6)
    origins = torch.randn(37, 3) * 0.3 + torch.tensor([0.0, 0.0, 2.5])
    directions = torch.nn.functional.normalize(torch.randn(37, 3) * 0.3 + torch.tensor([0.0, 0.0, -1.0]), dim=-1)
    for n_samples in (24, 9):  # a second shape reuses the (dynamic) compiled loop
        t = torch.sort(1.0 + 4.0 * torch.rand(37, n_samples), dim=-1).values
        points = origins[:, None] + directions[:, None] * t[..., None]
        expected = grid.occupied_at(contract(points) if contracted else points)
        assert expected.any() and not expected.all()
        assert torch.equal(grid.kept_along(origins, directions, t, contracted=contracted), expected)
        assert torch.equal(eager_grid.kept_along(origins, directions, t, contracted=contracted), expected)


def test_a_grid_before_its_first_update_keeps_every_sample_and_bad_compile_values_are_refused():
    grid = OccupancyGrid(aabb=(-1, -1, -1, 1, 1, 1), resolution=8)
    assert grid.kept_along(torch.zeros(2, 3), torch.ones(2, 3), torch.rand(2, 4)) is None
    with pytest.raises(ValueError, match="compile true, false or auto; got .*'sometimes'"):
        OccupancyGrid(aabb=(-1, -1, -1, 1, 1, 1), compile="sometimes")


def test_compiled_or_eager_warns_once_and_gives_the_eager_values(monkeypatch, caplog):
    import logging

    from nerf_lab.engine.compiling import compiled_or_eager

    def broken_compile(function, **options):
        def compiled(*args):
            raise RuntimeError("no C++ compiler\nmore")
        return compiled

    monkeypatch.setattr(torch, "compile", broken_compile)
    double = compiled_or_eager(lambda x: 2 * x, "doubling")
    with caplog.at_level(logging.WARNING, logger="nerf_lab.engine.compiling"):
        assert [float(double(torch.tensor(v))) for v in (1.0, 3.0)] == [2.0, 6.0]
    assert [r.getMessage() for r in caplog.records] == ["doubling: torch.compile failed (no C++ compiler); running eagerly"]


def test_a_render_runs_the_field_on_bounded_pieces_with_the_same_result(monkeypatch):
    """Without grad a packed evaluation runs the field on at most PACKED_RENDER_SAMPLES samples at a time (a
    render's memory stays bounded whatever its rays keep): the same outputs as one run."""
    from nerf_lab.engine import occupancy
    from nerf_lab.engine.fields import NeRFField
    from nerf_lab.engine.occupancy import evaluate_packed

    torch.manual_seed(8)
    field = NeRFField(depth=2, width=32, skips=[], pos_freqs=4, dir_freqs=2, use_viewdirs=True)
    points, directions = torch.rand(50, 20, 3) - 0.5, torch.nn.functional.normalize(torch.randn(50, 3), dim=-1)
    keep = torch.rand(50, 20) < 0.6
    with torch.no_grad():
        whole = evaluate_packed(field, points, directions, keep)
        sizes = []
        forward_packed = field.forward_packed
        field.forward_packed = lambda p, d, r: (sizes.append(p.shape[0]), forward_packed(p, d, r))[1]
        monkeypatch.setattr(occupancy, "PACKED_RENDER_SAMPLES", 128)
        pieces = evaluate_packed(field, points, directions, keep)
    n = int(keep.sum())
    assert len(sizes) == -(-n // 128) and max(sizes) == 128  # 128 at a time, the last piece padded to its bucket
    torch.testing.assert_close(pieces.rgb, whole.rgb, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(pieces.sigma, whole.sigma, rtol=1e-5, atol=1e-6)
    assert torch.equal(pieces.ray_index, whole.ray_index) and int(pieces.evaluated) == n
