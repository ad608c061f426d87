"""MP4 video (H.264) beside the GIFs: :func:`nerf_lab.visualize.save_mp4` (decodes to the frames asked for, odd
sizes padded by one edge pixel, colours kept, bad settings refused, written atomically), the test pass's
``turntable.mp4`` and ``python -m nerf_lab.tools.render ... --video``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
import torch
from conftest import TINY, run_with_recipe

from nerf_lab.errors import UserInputError
from nerf_lab.visualize import mp4_crf, save_mp4


def gradients(n: int, height: int, width: int) -> list[torch.Tensor]:
    """``n`` smooth (H, W, 3) frames in [0, 1]: red across, green down, blue over time."""
    y, x = torch.meshgrid(torch.linspace(0.1, 0.9, height), torch.linspace(0.1, 0.9, width), indexing="ij")
    return [torch.stack([x, y, torch.full_like(x, 0.2 + 0.6 * k / max(1, n - 1))], dim=-1) for k in range(n)]


def decoded(path: Path) -> np.ndarray:
    """(N, H, W, 3) uint8 frames of an MP4, through imageio's ffmpeg plugin."""
    return iio.imread(path, plugin="FFMPEG")


def as_uint8(frames: list[torch.Tensor]) -> np.ndarray:
    return (torch.stack(frames).numpy() * 255.0 + 0.5).astype(np.uint8)


def test_an_mp4_decodes_to_the_frames_asked_for(tmp_path):
    frames = gradients(6, 32, 48)
    save_mp4(tmp_path / "v.mp4", frames, fps=12.0, quality=8)
    video = decoded(tmp_path / "v.mp4")
    assert video.shape == (6, 32, 48, 3)
    assert np.abs(video.astype(float) - as_uint8(frames)).mean() < 8  # of 255
    meta = iio.immeta(tmp_path / "v.mp4", plugin="FFMPEG")
    assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p") and meta["fps"] == 12.0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.mp4"]  # written atomically: no temporary file left


def test_an_odd_size_is_padded_by_one_edge_pixel_not_rescaled(tmp_path):
    frames = gradients(3, 17, 25)
    save_mp4(tmp_path / "odd.mp4", frames)
    video = decoded(tmp_path / "odd.mp4").astype(float)
    assert video.shape == (3, 18, 26, 3)  # (H + H % 2, W + W % 2)
    expected = np.pad(as_uint8(frames), ((0, 0), (0, 1), (0, 1), (0, 0)), mode="edge").astype(float)
    assert np.abs(video - expected).mean() < 8
    # the added row and column repeat the edge (a rescaled picture would shift every row and column instead)
    assert np.abs(video[:, -1] - expected[:, -2]).mean() < 8 and np.abs(video[:, :, -1] - expected[:, :, -2]).mean() < 8
    assert np.abs(video[:, :17, :25] - as_uint8(frames)).mean() < 8


def test_the_quality_is_libx264s_rate_factor(tmp_path):
    assert (mp4_crf(8), mp4_crf(5), mp4_crf(0), mp4_crf(10)) == (10, 25, 51, 1)  # 10: not x264's lossless 0
    noisy = [torch.rand(32, 32, 3, generator=torch.Generator().manual_seed(k)) for k in range(4)]
    save_mp4(tmp_path / "low.mp4", noisy, quality=1)
    save_mp4(tmp_path / "high.mp4", noisy, quality=9)
    assert (tmp_path / "low.mp4").stat().st_size < (tmp_path / "high.mp4").stat().st_size


@pytest.mark.parametrize("fps, quality, message", [
    (0, 8, "fps must be a number > 0 (frames per second), got 0"),
    (-24.0, 8, "fps must be a number > 0 (frames per second), got -24.0"),
    (math.nan, 8, "fps must be a number > 0 (frames per second), got nan"),
    (24, 10.5, "quality must be a number from 0 to 10 (video quality, 10 best), got 10.5"),
    (24, -1, "quality must be a number from 0 to 10 (video quality, 10 best), got -1"),
    (24, "8", "quality must be a number from 0 to 10 (video quality, 10 best), got '8'"),
], ids=["fps 0", "fps < 0", "fps nan", "quality > 10", "quality < 0", "quality a string"])
def test_a_bad_fps_or_quality_is_refused_in_one_line(fps, quality, message, tmp_path):
    with pytest.raises(UserInputError) as caught:
        save_mp4(tmp_path / "v.mp4", gradients(2, 8, 8), fps=fps, quality=quality)
    assert str(caught.value) == message
    assert list(tmp_path.iterdir()) == []


def test_a_failed_write_leaves_the_previous_video_and_no_temporary_file(tmp_path, monkeypatch):
    import nerf_lab.visualize

    save_mp4(tmp_path / "v.mp4", gradients(2, 8, 8))
    before = (tmp_path / "v.mp4").read_bytes()

    def half_written(path, *args, **kwargs):
        Path(path).write_bytes(b"\x00\x00\x00\x18ftypisom")
        raise OSError("disk full")

    monkeypatch.setattr(nerf_lab.visualize.iio, "imwrite", half_written)
    with pytest.raises(OSError, match="disk full"):
        save_mp4(tmp_path / "v.mp4", gradients(2, 8, 8))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.mp4"] and (tmp_path / "v.mp4").read_bytes() == before


# --------------------------------------------------------------------------------- a run and its renders

TURNTABLE_FRAMES = 5


@pytest.fixture(scope="module")
def video_run(tmp_path_factory, scene_cache) -> Path:
    """A tiny trained run whose test pass writes a turntable of 5 frames, its video at 12 fps."""
    out = tmp_path_factory.mktemp("video") / "run"
    run_with_recipe([*TINY, "trainer.max_steps=2", "system.model.lpips_nets=[]",
                     f"system.turntable_frames={TURNTABLE_FRAMES}", "system.video_fps=12"], out, scene_cache)
    return out


def test_the_test_pass_writes_turntable_mp4_of_the_gifs_frames(video_run):
    from nerf_lab.training.console import summary_lines

    gif = iio.imread(video_run / "turntable.gif", index=None)[..., :3]
    video = decoded(video_run / "turntable.mp4")
    assert gif.shape[0] == video.shape[0] == TURNTABLE_FRAMES
    assert video.shape == gif.shape  # (frames, H, 2W, 3): rgb | depth, the test views' even size
    assert np.abs(video.astype(float) - gif).mean() < 20  # the GIF's palette and H.264 each lose a little
    assert iio.immeta(video_run / "turntable.mp4", plugin="FFMPEG")["fps"] == 12.0
    metrics = json.loads((video_run / "metrics.json").read_text())
    assert summary_lines(metrics, video_run)[2].endswith(
        f"turntable {video_run / 'turntable.gif'} and {video_run / 'turntable.mp4'}")


def test_a_run_without_a_turntable_writes_neither(tiny_cfg):
    from nerf_lab.training.run import train

    tiny_cfg.trainer.fast_dev_run = True
    tiny_cfg.system.turntable_frames = 0
    train(tiny_cfg)
    out = Path(tiny_cfg.paths.output_dir)
    assert (out / "metrics.json").is_file()
    assert not (out / "turntable.gif").exists() and not (out / "turntable.mp4").exists()


def test_render_video_writes_path_mp4_of_the_paths_frames(video_run, tmp_path, capsys):
    from nerf_lab.tools.render import main

    out = tmp_path / "orbit"
    assert main([str(video_run), "--path", "orbit", "--frames", "5", "--video", "--out", str(out)]) == 0
    video = decoded(out / "path.mp4")
    assert video.shape[0] == 5 and video.shape == iio.imread(out / "path.gif", index=None)[..., :3].shape
    summary = json.loads((out / "path.json").read_text())
    assert (summary["video"], summary["mp4"], summary["fps"], summary["mp4_quality"]) == ("path.gif", "path.mp4", 30.0, 8.0)
    assert iio.immeta(out / "path.mp4", plugin="FFMPEG")["fps"] == 30.0
    assert capsys.readouterr().out.strip().endswith(f"and path.gif and path.mp4 (30 fps) to {out}")
    # without --video: the GIF alone, as before
    assert main([str(video_run), "--path", "orbit", "--frames", "2", "--out", str(tmp_path / "plain")]) == 0
    assert not (tmp_path / "plain" / "path.mp4").exists()
    assert json.loads((tmp_path / "plain" / "path.json").read_text())["mp4"] is None


def test_render_video_of_a_poses_json_keeps_the_files_order(video_run, scene_cache, tmp_path):
    from nerf_lab.tools.render import main

    test_meta = json.loads(next(scene_cache.glob("scenes/default-*/transforms_test.json")).read_text())
    poses = {"camera_angle_x": test_meta["camera_angle_x"], "w": 20, "h": 15,  # an odd height: padded to 16
             "frames": [{"file_path": f"v{k}", "transform_matrix": f["transform_matrix"]}
                        for k, f in enumerate(test_meta["frames"][:3])]}
    (tmp_path / "views.json").write_text(json.dumps(poses))
    out = tmp_path / "nv"
    assert main([str(video_run), str(tmp_path / "views.json"), "--video", "--quality", "9", "--out", str(out)]) == 0
    video = decoded(out / "views.mp4").astype(float)
    assert video.shape == (3, 16, 40, 3)  # (15, 2 x 20) rgb | depth, padded to an even height
    info = json.loads((out / "depth.json").read_text())
    assert (info["mp4"], info["fps"], info["mp4_quality"]) == ("views.mp4", 12.0, 9.0)  # the run's video_fps
    pngs = [iio.imread(out / f"v{k}_rgb.png").astype(float) for k in range(3)]
    errors = np.array([[np.abs(video[k, :15, :20] - png).mean() for png in pngs] for k in range(3)])
    assert (errors.argmin(axis=1) == [0, 1, 2]).all() and errors.diagonal().max() < 8, errors
