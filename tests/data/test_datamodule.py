"""Ray and patch batching: batches carry the rays of their pixels, computed from the pixel indices."""

from __future__ import annotations

import pytest
import torch
from blender_layout import write_sphere_scene

from nerf_lab.engine.cameras import orbit_poses
from nerf_lab.data.blender import ViewSet
from nerf_lab.data.datamodule import (NeRFDataModule, PatchBatches, RayBatches, flat_pixel_rays, rank_share,
                                      view_rays)
from nerf_lab.seeding import run_seed

EPS = torch.finfo(torch.float32).eps


def _views(n: int = 3, height: int = 12, width: int = 10, focal: float = 13.7, seed: int = 0) -> ViewSet:
    """``n`` posed views of random colours, H != W so that a row/column mix-up shows."""
    images = torch.rand(n, height, width, 3, generator=torch.Generator().manual_seed(seed))
    return ViewSet(poses=orbit_poses(n, 4.0, elevation_deg=25.0, start_azimuth_deg=11.0).float(), height=height,
                   width=width, focal=focal, images=images)


def _assert_rays_equal(origins, directions, ref_origins, ref_directions):
    """Equal to float32 round-off."""
    torch.testing.assert_close(origins, ref_origins, rtol=4 * EPS, atol=4 * EPS)
    torch.testing.assert_close(directions, ref_directions, rtol=4 * EPS, atol=4 * EPS)


def test_rays_from_pixel_indices_are_the_stored_rays():
    views = _views(n=5, height=23, width=17, focal=19.3)
    ref_o, ref_d = (x.reshape(-1, 3) for x in view_rays(views))
    index = torch.randint(ref_o.shape[0], (4000,), generator=torch.Generator().manual_seed(1))
    index[:4] = torch.tensor([0, 16, 17 * 23 - 1, ref_o.shape[0] - 1])  # first / last pixel of rows and views
    origins, directions = flat_pixel_rays(views, index)
    assert origins.shape == directions.shape == (4000, 3) and directions.dtype == torch.float32
    _assert_rays_equal(origins, directions, ref_o[index], ref_d[index])


def test_ray_batches_keep_rays_and_colours_together():
    views = _views()
    ref_o, ref_d = (x.reshape(-1, 3) for x in view_rays(views))
    dataset = RayBatches(views)
    assert len(dataset) == 3 * 12 * 10
    index = torch.randint(len(dataset), (300,), generator=torch.Generator().manual_seed(2)).tolist()
    batch = dataset[index]
    assert set(batch) == {"origins", "directions", "rgb", "startup"} and batch["startup"] is False
    assert torch.equal(batch["rgb"], views.images.reshape(-1, 3)[index])
    startup = dataset[(index, True)]  # a sampler's item: (rows, whether they are the start-up's)
    assert startup["startup"] is True and torch.equal(startup["rgb"], batch["rgb"])
    _assert_rays_equal(batch["origins"], batch["directions"], ref_o[index], ref_d[index])


def test_ray_batches_with_extras_and_novel_rays():
    views = _views()
    n, h, w = 3, 12, 10
    ref_o, ref_d = (x.reshape(-1, 3) for x in view_rays(views))
    extras = {"teacher_rgb": torch.rand(n, h, w, 3), "teacher_depth": torch.rand(n, h, w)}
    novel = {"origins": torch.rand(2, h, w, 3), "directions": torch.rand(2, h, w, 3),
             "teacher_rgb": torch.rand(2, h, w, 3), "teacher_depth": torch.rand(2, h, w)}
    dataset = RayBatches(views, extras, novel, novel_fraction=0.25)
    index = list(range(5, 5 + 64))
    torch.manual_seed(0)
    batch = dataset[index]
    torch.manual_seed(0)
    pick = torch.randint(2 * h * w, (16,))
    gt = index[:48]
    assert batch["n_gt"] == 48 and batch["origins"].shape == (64, 3) and batch["rgb"].shape == (48, 3)
    _assert_rays_equal(batch["origins"][:48], batch["directions"][:48], ref_o[gt], ref_d[gt])
    assert torch.equal(batch["origins"][48:], novel["origins"].reshape(-1, 3)[pick])
    assert torch.equal(batch["directions"][48:], novel["directions"].reshape(-1, 3)[pick])
    assert torch.equal(batch["teacher_depth"], torch.cat([extras["teacher_depth"].reshape(-1)[gt],
                                                          novel["teacher_depth"].reshape(-1)[pick]]))


def test_patches_are_contiguous_image_regions_with_their_rays():
    n, h, w, p = 3, 12, 10, 4
    views = _views(n, h, w)
    ref_o, ref_d = view_rays(views)
    torch.manual_seed(0)
    batch = PatchBatches(views, patch_size=p, n_patches=5, n_batches=2)[0]
    assert batch["rgb"].shape == (5 * p * p, 3) and batch["patch_size"] == p
    patches = zip(*(batch[k].reshape(5, p, p, 3) for k in ("rgb", "origins", "directions")))
    for patch, origins, directions in patches:
        # find the patch in the images: exactly one view/offset matches, and its rays are the view's there
        hits = [(v, i, j) for v in range(n) for i in range(h - p + 1) for j in range(w - p + 1)
                if torch.equal(views.images[v, i:i + p, j:j + p], patch)]
        assert len(hits) == 1
        v, i, j = hits[0]
        _assert_rays_equal(origins, directions, ref_o[v, i:i + p, j:j + p], ref_d[v, i:i + p, j:j + p])


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return write_sphere_scene(tmp_path_factory.mktemp("scene"), size=32, views={"train": 3, "val": 1, "test": 1})


@pytest.mark.parametrize("batch_mode", ["rays", "patches"])
def test_datamodule_batches_carry_the_rays_of_their_pixels(scene, batch_mode):
    dm = NeRFDataModule(root=str(scene), resolution=24, batch_size=96, batch_mode=batch_mode, patch_size=6,
                        n_patches=2, precrop_steps=2, precrop_frac=0.5)
    dm.setup("fit")
    train = dm.train_views
    ref_o, ref_d = (x.reshape(-1, 3) for x in view_rays(train))
    some = torch.randperm(ref_o.shape[0], generator=torch.Generator().manual_seed(0))[:200]
    origins, directions = dm.train_rays(some)
    torch.testing.assert_close(origins, ref_o[some], rtol=0, atol=0)
    torch.testing.assert_close(directions, ref_d[some], rtol=0, atol=0)
    loader = dm.train_dataloader()
    batches = [batch for batch, _ in zip(loader, range(4))]
    for step, batch in enumerate(batches):
        if batch_mode == "rays":  # the sampler's (seed, step) indices, precrop first
            index = loader.sampler.batch(run_seed(), step)
            assert torch.equal(batch["rgb"], train.images.reshape(-1, 3)[index])
            for rank in range(2):  # a DDP process's share of the indices is its rows of the batch
                share = loader.dataset[rank_share(index, rank, 2)]
                assert all(torch.equal(share[k], batch[k][rank * 48:(rank + 1) * 48]) for k in share if k != "startup")
            assert batch["startup"] is (step < 2)  # the first precrop_steps batches are the start-up's
        else:  # a patch ray's pixel: the stored ray nearest in direction (each pixel's is distinct)
            assert batch["startup"] is (step < 2)
            index = torch.cdist(batch["directions"].double(), ref_d.double()).argmin(dim=-1)
            assert torch.equal(batch["rgb"], train.images.reshape(-1, 3)[index])
        _assert_rays_equal(batch["origins"], batch["directions"], ref_o[index], ref_d[index])
        o, d = dm.train_rays(torch.as_tensor(index))
        _assert_rays_equal(o, d, ref_o[index], ref_d[index])
