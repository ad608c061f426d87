import math

import torch

from nerf_lab.rendering import composite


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
