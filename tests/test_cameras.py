import math

import torch

from nerf_lab.cameras import focal_from_fov, look_at, orbit_poses, rays_from_pose


def test_rays_of_a_known_camera_hit_known_points():
    # camera at (0, -4, 0) looking at the origin, z up: the image centre looks along +y, right is +x, up is +z.
    c2w = look_at(torch.tensor([0.0, -4.0, 0.0]), torch.zeros(3))
    height = width = 5  # odd: the centre pixel's ray is the optical axis
    focal = focal_from_fov(math.radians(90.0), width)  # 90 degrees: the image edge is at 45 degrees
    origins, dirs = rays_from_pose(c2w, height, width, focal)
    torch.testing.assert_close(origins[2, 2], torch.tensor([0.0, -4.0, 0.0]))
    torch.testing.assert_close(dirs[2, 2], torch.tensor([0.0, 1.0, 0.0]))
    # the ray through pixel (row 2, col 4) reaches the plane y = 0 at x = 4 * (4.5 - 2.5) / focal
    hit = origins[2, 4] + dirs[2, 4] * (4.0 / dirs[2, 4, 1])
    torch.testing.assert_close(hit, torch.tensor([4.0 * 2.0 / focal, 0.0, 0.0]), atol=1e-5, rtol=0)
    # row 0 is the top of the image: +z
    assert dirs[0, 2, 2] > 0 and dirs[4, 2, 2] < 0
    torch.testing.assert_close(dirs.norm(dim=-1), torch.ones(height, width))


def test_orbit_looks_at_target():
    poses = orbit_poses(8, radius=3.0, elevation_deg=30.0)
    for pose in poses:
        eye = pose[:3, 3]
        assert math.isclose(float(eye.norm()), 3.0, rel_tol=1e-9)
        forward = -pose[:3, 2]  # cameras look down -z
        torch.testing.assert_close(forward, -eye / eye.norm())
        assert math.isclose(math.degrees(math.asin(float(eye[2] / eye.norm()))), 30.0, rel_tol=1e-9)
