"""Ray and patch batching."""

from __future__ import annotations

import torch

from nerf_lab.data.datamodule import PatchBatches, RayBatches


def test_patches_are_contiguous_image_regions():
    n, h, w, p = 3, 12, 10, 4
    rgb = torch.rand(n, h, w, 3)
    origins, dirs = torch.rand(n, h, w, 3), torch.rand(n, h, w, 3)
    torch.manual_seed(0)
    batch = PatchBatches(origins, dirs, rgb, patch_size=p, n_patches=5, n_batches=2)[0]
    assert batch["rgb"].shape == (5 * p * p, 3) and batch["patch_size"] == p
    for patch in batch["rgb"].reshape(5, p, p, 3):
        # find the patch in the images: exactly one view/offset matches
        hits = [(v, i, j) for v in range(n) for i in range(h - p + 1) for j in range(w - p + 1)
                if torch.equal(rgb[v, i:i + p, j:j + p], patch)]
        assert len(hits) == 1


def test_ray_batches_keep_rays_and_colours_together():
    rgb = torch.rand(2, 4, 4, 3)
    origins = torch.arange(2 * 4 * 4 * 3, dtype=torch.float32).reshape(2, 4, 4, 3)
    batch = RayBatches(origins, origins + 1, rgb)[[3, 17, 30]]
    torch.testing.assert_close(batch["rgb"], rgb.reshape(-1, 3)[[3, 17, 30]])
    torch.testing.assert_close(batch["directions"] - batch["origins"], torch.ones(3, 3))
