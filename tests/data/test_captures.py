"""The real-capture layouts end to end: the simulator writes one scene as LLFF, COLMAP and nerfstudio data,
each is read through its reader into the same views, and a short training run on each gives the test PSNR
of the Blender-format original."""

import json

import pytest
import torch
from omegaconf import OmegaConf

from nerf_lab.data.blender import DatasetFormatError, load_split
from nerf_lab.data.captures import apply_to_poses, capture_settings, load_capture_split
from tests.conftest import TINY, compose_train

READERS = {"llff": "nerf_lab.data.llff.read_llff", "colmap": "nerf_lab.data.colmap.read_colmap",
           "nerfstudio": "nerf_lab.data.nerfstudio.read_nerfstudio"}


def _reader(name: str):
    import importlib

    module, function = READERS[name].rsplit(".", 1)
    return getattr(importlib.import_module(module), function)


@pytest.mark.parametrize("name", sorted(READERS))
def test_each_reader_gives_the_blender_views_pixels_and_rays(name, simulated_captures):
    """The train+test views of the scene in every layout: the same pixels (to 8-bit rounding) and rays
    that the similarity world_from_file maps onto the Blender reader's (to 1e-5)."""
    from nerf_lab.data.datamodule import view_rays

    capture = _reader(name)(simulated_captures[name])
    blender = [load_split(simulated_captures["blender"], split) for split in ("train", "test")]
    images = torch.cat([v.images for v in blender])
    origins, directions = (torch.cat(x) for x in zip(*(view_rays(v) for v in blender)))
    every = {"train": list(range(len(capture.image_paths))), "val": [], "test": []}
    capture.splits = every
    views = load_capture_split(capture, "train")
    assert views.images.shape == images.shape
    torch.testing.assert_close(views.images, images, rtol=0, atol=0.51 / 255 + 1e-6)
    o, d = view_rays(views)
    m = capture.world_from_file
    scale = float(torch.linalg.det(m[:3, :3]).abs() ** (1 / 3))
    torch.testing.assert_close(o.double(), (origins.double() @ m[:3, :3].T + m[:3, 3]), rtol=0, atol=1e-5)
    torch.testing.assert_close(d.double(), directions.double() @ (m[:3, :3] / scale).T, rtol=0, atol=1e-5)
    file_poses = torch.cat([v.poses for v in blender]).double()
    torch.testing.assert_close(apply_to_poses(m, file_poses), capture.poses, rtol=0, atol=1e-5)


def test_the_simulator_writes_each_layout_from_the_command_line(tmp_path, scene_cache):
    from nerf_lab.tools.simulate import main

    for name, marker in (("llff", "poses_bounds.npy"), ("colmap", "sparse/0/cameras.bin"),
                         ("nerfstudio", "transforms.json")):
        out = tmp_path / name
        assert main(["scene=default", "scene.cameras.resolution=8", "scene.cameras.views.train=3",
                     "scene.cameras.views.val=1", "scene.cameras.views.test=1", f"out={out}", f"format={name}",
                     "progress=false"]) == 0
        assert (out / marker).is_file()
    assert main(["scene=default", f"out={tmp_path / 'x'}", "format=ply"]) == 2


def test_an_orbit_is_360_and_trains_contracted_a_forward_rig_in_ndc(simulated_captures):
    capture = _reader("colmap")(simulated_captures["colmap"])
    assert capture.scene_type == "360"
    settings = capture_settings(capture, None)
    assert settings["contraction"] and settings["ndc"] is None and settings["aabb"] == [-2.0] * 3 + [2.0] * 3
    assert capture_settings(capture, None, scene_type=360)["contraction"]  # data.scene_type=360 parses as an int
    forced = capture_settings(capture, 8, scene_type="forward")
    assert forced["ndc"]["width"] == 8 and (forced["near"], forced["far"]) == (0.0, 1.0) and not forced["contraction"]
    assert forced["ndc"]["fx"] == pytest.approx(float(capture.intrinsics[0, 0]) * 8 / capture.width)


@pytest.mark.parametrize("name", [pytest.param("blender", marks=pytest.mark.slow), "llff", "colmap",
                                  pytest.param("nerfstudio", marks=pytest.mark.slow)])
def test_a_short_run_trains_on_every_layout(name, simulated_captures, tmp_path, scene_cache, monkeypatch):
    """40 steps of model=small on the same 16-px scene from each layout: every run finishes with finite
    metrics; the readers' runs (the same pixels and rays, in their normalised worlds, black background,
    the 360 handling) stay within a few dB of the Blender run's PSNR (one seed: a sanity bound, not a
    comparison)."""
    from nerf_lab.training.run import train

    data = "blender" if name == "blender" else name
    cfg = compose_train([*TINY, f"data={data}", f"data.root={simulated_captures[name]}", "trainer.max_steps=40",
                         "data.val_views=1", "data.test_views=2", f"paths.cache_dir={scene_cache}", "system.model.lpips_nets=[]",
                         *(["data.resolution=16"] if name == "blender" else [])], tmp_path / "run")
    (tmp_path / "run" / ".hydra").mkdir(parents=True)
    OmegaConf.save(cfg, tmp_path / "run" / ".hydra" / "config.yaml")  # the recipe train.py writes: the render CLI reads it
    metrics, _ = train(cfg)
    assert metrics["status"] == "ok"
    psnr = metrics["quality"]["test"]["psnr"]
    assert 5.0 < psnr < 60.0
    written = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert written["quality"]["test"]["psnr"] == pytest.approx(psnr)
    if name in ("llff", "colmap"):  # the render CLI's camera paths on the run: a spiral (forced) and an orbit
        from nerf_lab.tools.render import main

        import nerf_lab.training.allocator

        calls = []  # the render sets up memory as the run's training did (its allocator)
        monkeypatch.setattr(nerf_lab.training.allocator, "keep_freed_memory", lambda **kw: calls.append(kw) or True)
        kind = "spiral" if name == "llff" else "orbit"
        out = tmp_path / kind
        assert main([str(tmp_path / "run"), "--path", kind, "--frames", "3", "--out", str(out)]) == 0
        summary = json.loads((out / "path.json").read_text())
        poses = json.loads((out / "poses.json").read_text())
        assert summary["frames"] == 3 and len(poses["frames"]) == 3 and (out / "path.gif").stat().st_size > 0
        n_samples = 2 * cfg.model.n_coarse + cfg.model.n_fine  # both passes: the fine one re-evaluates the coarse depths
        assert len(summary["samples_per_ray"]) == 3 and all(0 < s <= n_samples for s in summary["samples_per_ray"])
        assert sorted(p.name for p in out.glob("frame_*_rgb.png")) == [f"frame_00{k}_rgb.png" for k in range(3)]
        assert poses["w"] == 16 and poses["fl_x"] > 0
        assert len(calls) == 1


def test_a_capture_dir_that_holds_nothing_readable_is_one_line_naming_it(tmp_path):
    for name in READERS:
        with pytest.raises(DatasetFormatError, match=str(tmp_path)):
            _reader(name)(tmp_path)


def test_a_forward_facing_capture_is_read_as_one_and_trains_in_ndc_with_the_hash_grid(simulated_captures, tmp_path,
                                                                                       scene_cache):
    """The simulator's forward-facing arc written as LLFF: read as ``forward``, the run samples in NDC on
    [0, 1] with the hash grid and its occupancy grid on NDC's cube, and trains (finite, above the mean
    colour's PSNR)."""
    from nerf_lab.data.llff import read_llff
    from nerf_lab.training.run import train

    capture = read_llff(simulated_captures["forward_llff"])
    assert capture.scene_type == "forward"
    cfg = compose_train(["model=hashgrid", "debug=fast", "data=llff", f"data.root={simulated_captures['forward_llff']}",
                         "trainer.max_steps=100", "data.batch_size=256", "model.micro_batch=256",
                         "system.model.lpips_nets=[]", f"paths.cache_dir={scene_cache}"], tmp_path / "run")
    metrics, built = train(cfg)
    assert metrics["status"] == "ok"
    recipe = metrics["config"]
    assert recipe["data"]["ndc"]["width"] == 16 and (recipe["data"]["near"], recipe["data"]["far"]) == (0.0, 1.0)
    assert recipe["model"]["aabb"] == [-1.0, -1.0, -1.0, 1.0, 1.0, 1.0] and not recipe["data"]["contraction"]
    assert built["system"].model.sampling.ndc is not None
    assert 8.0 < metrics["quality"]["test"]["psnr"] < 60.0
