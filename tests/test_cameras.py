import math

import pytest
import torch

from nerf_lab.engine.cameras import focal_from_fov, look_at, orbit_poses, rays_from_pose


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


def _forward_rig(n: int = 9):
    """Cameras on a small grid in the z = 0 plane, all looking down -z (a forward-facing capture)."""
    import itertools

    from nerf_lab.engine.cameras import look_at

    offsets = list(itertools.product((-0.2, 0.0, 0.2), (-0.1, 0.0, 0.1)))[:n]
    return torch.stack([look_at(torch.tensor([x, y, 0.0]), torch.tensor([x, y, -10.0]), torch.tensor([0.0, 1.0, 0.0]))
                        for x, y in offsets])


def test_the_spiral_circles_the_average_camera_looking_at_the_focus_depth():
    from nerf_lab.engine.cameras import average_pose, spiral_path

    rig = _forward_rig()
    path = spiral_path(rig, near=1.0, far=10.0, n_frames=40)
    assert path.shape == (40, 4, 4)
    rotations = path[:, :3, :3]
    torch.testing.assert_close(rotations.transpose(1, 2) @ rotations, torch.eye(3, dtype=torch.float64).expand(40, 3, 3),
                               rtol=0, atol=1e-9)
    focus = 1.0 / (0.25 / 1.0 + 0.75 / 50.0)
    target = torch.tensor([0.0, 0.0, -focus], dtype=torch.float64)  # the average camera is at the origin, facing -z
    torch.testing.assert_close(average_pose(rig)[:3, 3], torch.zeros(3, dtype=torch.float64), rtol=0, atol=1e-12)
    to_target = target - path[:, :3, 3]
    torch.testing.assert_close(-path[:, :3, 2], to_target / to_target.norm(dim=-1, keepdim=True), rtol=0, atol=1e-9)
    # within the 90th-percentile offsets of the rig (0.2 across, 0.1 up, 0 in depth): an ellipse in the plane
    assert float(path[:, 0, 3].abs().max()) == pytest.approx(0.2, abs=1e-6)  # the rig is float32
    assert float(path[:, 1, 3].abs().max()) <= 0.1 + 1e-6 and float(path[:, 2, 3].abs().max()) < 1e-6


def test_the_orbit_keeps_the_cameras_distance_and_elevation():
    from nerf_lab.engine.cameras import orbit_poses, orbit_path

    cameras = orbit_poses(8, 3.0, elevation_deg=20.0, start_azimuth_deg=30.0)
    path = orbit_path(cameras, n_frames=12)
    torch.testing.assert_close(path[:, :3, 3].norm(dim=-1), torch.full((12,), 3.0, dtype=torch.float64), rtol=0, atol=1e-9)
    torch.testing.assert_close(path[:, 2, 3], torch.full((12,), 3.0 * math.sin(math.radians(20.0)), dtype=torch.float64),
                               rtol=0, atol=1e-9)
    torch.testing.assert_close(path[0], cameras[0].double(), rtol=0, atol=1e-9)  # it starts at the first camera
