"""Normalised device coordinates (forward-facing captures): the ray map against its closed form, and
rendering in NDC against the world-space rendering it stands for."""

import math

import torch

from nerf_lab.engine.cameras import NDCCamera, rays_from_pose
from nerf_lab.engine.volume_rendering import RaySamplingConfig, render_rays

NDC = NDCCamera(fx=40.0, fy=36.0, width=32, height=24, near_plane=1.0)


def _forward_rays(n: int = 200, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """World rays of cameras near the origin looking roughly down -z (float64)."""
    g = torch.Generator().manual_seed(seed)
    origins = torch.randn(n, 3, generator=g, dtype=torch.float64) * 0.1
    directions = torch.cat([torch.randn(n, 2, generator=g, dtype=torch.float64) * 0.3,
                            -torch.ones(n, 1, dtype=torch.float64)], dim=-1)
    return origins, directions / directions.norm(dim=-1, keepdim=True)


def test_a_world_ray_maps_onto_its_ndc_ray_by_the_closed_form():
    """Every point o + s d beyond the near plane projects (NDCCamera.point, the closed form of appendix C)
    onto the NDC ray o' + t d' at t = 1 - z_near / z in [0, 1), t growing with depth; the near plane is
    t = 0 and infinity t = 1."""
    origins, directions = _forward_rays()
    o_ndc, d_ndc = NDC.rays(origins, directions)
    z_near = -NDC.near_plane
    s_near = (z_near - origins[:, 2]) / directions[:, 2]  # where each ray crosses the near plane
    previous = torch.full((origins.shape[0],), -1.0, dtype=torch.float64)
    for extra in (0.0, 0.5, 2.0, 10.0, 1e3):
        points = origins + (s_near + extra)[:, None] * directions
        t = 1.0 - points.new_tensor(z_near) / points[:, 2]  # NDC z = 1 + 2n/z is linear in t along the ray
        torch.testing.assert_close(o_ndc + t[:, None] * d_ndc, NDC.point(points), rtol=0, atol=1e-9)
        assert bool((t >= -1e-12).all() and (t < 1).all() and (t > previous).all())
        previous = t
    torch.testing.assert_close(o_ndc[:, 2], torch.full_like(o_ndc[:, 2], -1.0), rtol=0, atol=1e-12)
    far = origins + 1e9 * directions
    torch.testing.assert_close(o_ndc + d_ndc, NDC.point(far), rtol=0, atol=1e-6)


def test_the_image_plane_fills_the_ndc_square():
    """A camera at the origin looking down -z: its image's corner rays map to x, y = ±1 (to half a pixel)."""
    origins, directions = rays_from_pose(torch.eye(4), NDC.height, NDC.width,
                                         torch.tensor([NDC.fx, NDC.fy, NDC.width / 2, NDC.height / 2]))
    o_ndc, _ = NDC.rays(origins.double().reshape(-1, 3), directions.double().reshape(-1, 3))
    xy = o_ndc[:, :2].reshape(NDC.height, NDC.width, 2)
    half_pixel_x, half_pixel_y = 1 / NDC.width, 1 / NDC.height
    assert math.isclose(float(xy[..., 0].max()), 1 - half_pixel_x, abs_tol=1e-6)
    assert math.isclose(float(xy[..., 1].min()), -(1 - half_pixel_y), abs_tol=1e-6)


class _ConstantDensity(torch.nn.Module):
    """Density ``sigma`` and colour ``rgb`` everywhere, or only in front of NDC's ``z_below`` (z = -1 is the
    near plane, z = 1 infinity)."""

    def __init__(self, sigma: float, rgb=(0.2, 0.5, 0.8), z_below: float = math.inf):
        super().__init__()
        self.sigma, self.rgb, self.z_below = sigma, torch.tensor(rgb), z_below

    def forward(self, points, directions):
        return self.rgb.expand(*points.shape[:-1], 3), self.density(points)

    def density(self, points):
        return torch.where(points[..., 2] < self.z_below, self.sigma, 0.0)


def test_rendering_in_ndc_measures_intervals_along_the_ndc_ray():
    """A density over the front half of NDC's [0, 1] (its z < 0: t < 1/2, the first 8 of 16 bin centres)
    absorbs 1 - exp(-sigma |d'| 8/16) of each ray (NeRF's dists * |rays_d|); depth is in units of t, inside
    [0, 1]. A density everywhere absorbs all of every ray: the last interval reaches t = 1, infinity,
    whatever ``last_delta`` says."""
    origins, directions = _forward_rays(64, seed=1)
    origins, directions = origins.float(), directions.float()
    sampling = RaySamplingConfig(n_coarse=16, n_fine=0, near=0.0, far=1.0, last_delta=None, ndc=NDC)
    out = render_rays(_ConstantDensity(0.7, z_below=0.0), None, origins, directions, sampling, background=None,
                      perturb=False)
    _, d_ndc = NDC.rays(origins, directions)
    expected = 1 - torch.exp(-0.7 * d_ndc.norm(dim=-1) * 8 / 16)
    torch.testing.assert_close(out["opacity"], expected, rtol=1e-5, atol=1e-6)
    assert bool((out["depth"] >= 0).all() and (out["depth"] <= 0.5).all())
    torch.testing.assert_close(out["rgb"], expected[:, None] * torch.tensor([0.2, 0.5, 0.8]), rtol=1e-5, atol=1e-6)
    everywhere = render_rays(_ConstantDensity(0.01), None, origins, directions, sampling, torch.ones(3), perturb=False)
    torch.testing.assert_close(everywhere["opacity"], torch.ones(64))
    torch.testing.assert_close(everywhere["rgb"], torch.tensor([0.2, 0.5, 0.8]).expand(64, 3))


def test_world_space_rendering_is_unchanged_without_ndc():
    """sampling.ndc = None renders exactly as before the NDC path existed (t along unit rays)."""
    origins, directions = _forward_rays(32, seed=2)
    origins, directions = origins.float(), directions.float()
    sampling = RaySamplingConfig(n_coarse=8, n_fine=0, near=2.0, far=6.0, last_delta=None)
    out = render_rays(_ConstantDensity(0.3), None, origins, directions, sampling, background=None, perturb=False)
    torch.testing.assert_close(out["opacity"], torch.full((32,), 1 - math.exp(-0.3 * (4.0 - 0.25))), rtol=1e-5, atol=1e-6)


def test_the_contraction_is_continuous_and_maps_all_of_space_into_the_cube_of_side_4():
    from nerf_lab.engine.sampling import contract

    g = torch.Generator().manual_seed(3)
    inside = torch.rand(500, 3, generator=g, dtype=torch.float64) * 2 - 1
    torch.testing.assert_close(contract(inside), inside, rtol=0, atol=0)  # the unit cube stays
    far = torch.randn(500, 3, generator=g, dtype=torch.float64) * torch.logspace(0, 8, 500, dtype=torch.float64)[:, None]
    out = contract(far)
    assert bool((out.abs().amax(-1) < 2).all())  # all of space inside (-2, 2)^3
    # continuous at the unit cube's surface: points just outside map next to where they were
    direction = torch.randn(200, 3, generator=g, dtype=torch.float64)
    surface = direction / direction.abs().amax(-1, keepdim=True)
    for eps in (1e-3, 1e-6):
        torch.testing.assert_close(contract(surface * (1 + eps)), surface, rtol=0, atol=3 * eps)
    # monotone along each ray from the origin: the contracted radius grows with the radius
    radii = torch.logspace(-1, 6, 50, dtype=torch.float64)
    contracted = contract(surface[:1] * radii[:, None]).abs().amax(-1)
    assert bool((contracted[1:] > contracted[:-1]).all())


def test_lin_disp_samples_are_linear_to_the_boundary_and_even_in_disparity_beyond():
    from nerf_lab.engine.sampling import lin_disp_samples

    t = lin_disp_samples(3, 16, 0.05, 1000.0, perturb=False)[0].double()
    near_half, far_half = t[:8], t[8:]
    assert bool((near_half <= 1).all() and (far_half >= 1).all())
    torch.testing.assert_close(near_half.diff(), torch.full((7,), float(near_half.diff()[0]), dtype=torch.float64), rtol=1e-5, atol=1e-6)
    disparity = 1 / far_half
    torch.testing.assert_close(disparity.diff(), torch.full((7,), float(disparity.diff()[0]), dtype=torch.float64), rtol=1e-4, atol=1e-6)
    jittered = lin_disp_samples(64, 16, 0.05, 1000.0, perturb=True, generator=torch.Generator().manual_seed(0))
    assert bool((jittered.diff(dim=-1) >= 0).all() and (jittered >= 0.05).all() and (jittered <= 1000).all())
