import math

import torch

from nerf_lab.engine.volume_rendering import composite


def test_three_sample_ray_by_hand():
    # t = 1, 2, 3 (deltas 1, 1, 1e10); sigma = 0.5, 1, 2; colours red, green, blue; white background.
    sigma = torch.tensor([[0.5, 1.0, 2.0]])
    t = torch.tensor([[1.0, 2.0, 3.0]])
    rgb = torch.eye(3)[None]
    out = composite(rgb, sigma, t, background=torch.ones(3))
    a0, a1 = 1 - math.exp(-0.5), 1 - math.exp(-1.0)
    w = [a0, math.exp(-0.5) * a1, math.exp(-1.5) * 1.0]  # last interval is "infinite": alpha = 1
    torch.testing.assert_close(out["weights"][0], torch.tensor(w), atol=1e-6, rtol=0)
    torch.testing.assert_close(out["opacity"], torch.tensor([1.0]))
    torch.testing.assert_close(out["rgb"][0], torch.tensor(w), atol=1e-6, rtol=0)  # background fully hidden
    torch.testing.assert_close(out["depth"], torch.tensor([w[0] * 1 + w[1] * 2 + w[2] * 3]), atol=1e-6, rtol=0)


def test_partial_opacity_shows_background_and_finite_last_delta():
    sigma = torch.tensor([[0.0, 1.0]])
    t = torch.tensor([[1.0, 2.0]])
    rgb = torch.zeros(1, 2, 3)
    out = composite(rgb, sigma, t, background=torch.tensor([0.2, 0.4, 0.6]), last_delta=0.5)
    alpha = 1 - math.exp(-0.5)
    torch.testing.assert_close(out["opacity"], torch.tensor([alpha]))
    torch.testing.assert_close(out["rgb"][0], (1 - alpha) * torch.tensor([0.2, 0.4, 0.6]))
    torch.testing.assert_close(out["depth"], torch.tensor([2.0]))


def test_a_last_interval_that_ends_at_far_shows_the_background_through_thin_density():
    """Constant density sigma over [near, far]: with the last interval ending at far, opacity is exactly
    1 - exp(-sigma (far - t_0)) per ray (each ray its own last length); with the paper's 1e10 it is 1."""
    from nerf_lab.engine.volume_rendering import LAST_DELTA, RaySamplingConfig

    t = torch.tensor([[2.0, 3.0, 5.0], [2.5, 4.0, 5.5]])
    sigma = torch.full_like(t, 0.3)
    bounded = RaySamplingConfig(near=2.0, far=6.0, last_delta=None)
    assert torch.equal(bounded.last_interval(t), torch.tensor([1.0, 0.5]))
    out = composite(torch.zeros(2, 3, 3), sigma, t, torch.ones(3), last_delta=bounded.last_interval(t))
    expected = 1 - torch.exp(-0.3 * (6.0 - t[:, 0]))
    torch.testing.assert_close(out["opacity"], expected)
    torch.testing.assert_close(out["rgb"], (1 - expected)[:, None].expand(2, 3))
    assert RaySamplingConfig().last_interval(t) == LAST_DELTA
    paper = composite(None, sigma, t, last_delta=RaySamplingConfig().last_interval(t))
    torch.testing.assert_close(paper["opacity"], torch.ones(2))


def test_render_rays_honours_the_last_interval():
    from nerf_lab.engine.volume_rendering import RaySamplingConfig, render_rays

    class Constant(torch.nn.Module):
        def forward(self, points, directions):
            return torch.zeros(*points.shape[:-1], 3), torch.full(points.shape[:-1], 0.1)

        def density(self, points):
            return torch.full(points.shape[:-1], 0.1)

    origins, directions = torch.zeros(4, 3), torch.tensor([[0.0, 0.0, 1.0]]).expand(4, 3)
    far = render_rays(Constant(), None, origins, directions, RaySamplingConfig(8, 0, 2.0, 6.0, None), torch.ones(3), perturb=False)
    torch.testing.assert_close(far["opacity"], torch.full((4,), 1 - math.exp(-0.1 * 3.75)))  # first sample at 2.25
    paper = render_rays(Constant(), None, origins, directions, RaySamplingConfig(8, 0, 2.0, 6.0), torch.ones(3), perturb=False)
    torch.testing.assert_close(paper["opacity"], torch.ones(4))


class _SphereField(torch.nn.Module):
    """Density 50 inside a unit sphere at the origin, 0 outside; colour from the position."""

    def density(self, positions):
        return 50.0 * (positions.norm(dim=-1) < 1.0).float()

    def forward(self, positions, directions):
        return torch.sigmoid(positions), self.density(positions)


def test_skipping_empty_rays_is_exact_where_the_field_is_empty():
    from nerf_lab.engine.cameras import rays_from_pose, spherical_pose
    from nerf_lab.engine.volume_rendering import RaySamplingConfig, render_image

    origins, directions = rays_from_pose(spherical_pose(0.3, 0.4, 4.0), 24, 24, 30.0)
    sampling = RaySamplingConfig(n_coarse=32, n_fine=32, near=2.0, far=6.0, last_delta=None)
    field, background = _SphereField(), torch.tensor([1.0, 1.0, 1.0])
    full = render_image(field, field, origins, directions, sampling, background, chunk=100)
    lean = render_image(field, field, origins, directions, sampling, background, chunk=100, skip_empty_below=1e-3)
    hit = full["opacity"] > 0.5
    assert 0.1 < float(hit.float().mean()) < 0.9  # both kinds of rays are there
    for key in ("rgb", "depth", "opacity"):
        torch.testing.assert_close(lean[key], full[key])  # busy rays take the full pass; empty ones are empty
    # a coarse field that sees nothing where the fine one sees the sphere: those rays show the background
    class _Blind(_SphereField):
        def density(self, positions):
            return torch.zeros(positions.shape[:-1])

    blind = render_image(_Blind(), field, origins, directions, sampling, background, chunk=100, skip_empty_below=1e-3)
    assert torch.equal(blind["rgb"], torch.ones_like(blind["rgb"])) and torch.equal(blind["opacity"], torch.zeros(24, 24))
