"""The live viewer (nerf_lab/training/viewer.py, python -m nerf_lab.tools.view): its camera conventions, when it
renders what, its cost cap during training, its errors, and the page itself in a real headless Chromium."""

from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from conftest import ROOT, TINY, compose_train, run_with_recipe

pytest.importorskip("viser", reason="the viewer extra is not installed: pip install -e '.[viewer]'")

from nerf_lab.engine.cameras import look_at, rays_from_pose  # noqa: E402
from nerf_lab.errors import UserInputError  # noqa: E402
from nerf_lab.training.viewer import (ClientState, LiveView, LiveViewer, frame_camera,  # noqa: E402
                                      pose_from_viewer, vertical_fov, viewer_from_pose)

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
#: Chromium headless as root on a machine with no network and no GPU (software WebGL through SwiftShader).
CHROMIUM_ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--use-gl=angle", "--use-angle=swiftshader",
                 "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory) -> Path:
    """A tiny run with its recipe and checkpoint (seconds)."""
    root = tmp_path_factory.mktemp("viewer")
    cache = Path(os.environ.get("NERF_LAB_CACHE") or root / "cache")
    os.environ["NERF_LAB_CACHE"] = str(cache)
    run_with_recipe([*TINY, "system.turntable_frames=0", "trainer.max_steps=40"], root / "run", cache)
    return root / "run"


def gradient_render(origins: torch.Tensor, directions: torch.Tensor) -> dict[str, torch.Tensor]:
    """A stand-in field: colour = the ray direction mapped to [0, 1], depth 1, opaque."""
    shape = directions.shape[:-1]
    return {"rgb": (directions + 1) / 2, "depth": torch.ones(shape), "opacity": torch.ones(shape)}


def orbit_cameras(n: int = 4) -> torch.Tensor:
    eyes = [torch.tensor([4 * math.cos(a), 4 * math.sin(a), 1.0]) for a in torch.linspace(0, 2 * math.pi, n + 1)[:-1]]
    return torch.stack([look_at(eye, torch.zeros(3)) for eye in eyes])


# ---------------------------------------------------------------------------- cameras
def test_a_viewer_camera_and_a_pose_convert_both_ways():
    for pose in orbit_cameras(6):
        wxyz, position = viewer_from_pose(pose)
        assert np.isclose(np.linalg.norm(wxyz), 1.0)
        back = pose_from_viewer(wxyz, position)
        torch.testing.assert_close(back, pose.to(torch.float64), atol=1e-9, rtol=0)


def test_the_viewer_camera_looks_down_its_plus_z_and_the_pose_down_its_minus_z():
    """viser's identity camera looks along world +Z with image-down = world +Y (OpenCV); the centre ray of the
    engine's pose made from it must point the same way, and the top row of pixels must lie towards -Y."""
    pose = pose_from_viewer((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    _, directions = rays_from_pose(pose, 5, 5, 5.0)
    torch.testing.assert_close(directions[2, 2], torch.tensor([0.0, 0.0, 1.0]))
    assert directions[0, 2, 1] < 0 < directions[4, 2, 1]  # row 0 is up in the picture: world -Y
    assert directions[2, 0, 0] < 0 < directions[2, 4, 0]  # column 0 is left: world -X


def test_a_frame_has_the_asked_longest_side_aspect_and_field_of_view():
    height, width, k = frame_camera(math.radians(60), 4 / 3, 96)
    assert (height, width) == (72, 96)
    assert math.isclose(vertical_fov(k, height), math.radians(60), rel_tol=1e-9)
    height, width, _ = frame_camera(math.radians(60), 0.5, 96)
    assert (height, width) == (96, 48)


# ---------------------------------------------------------------------------- what is rendered when
def fake_client(client_id: int, sent: list):
    camera = SimpleNamespace(wxyz=np.array([1.0, 0, 0, 0]), position=np.zeros(3), fov=math.radians(50), aspect=1.5,
                             image_width=300, image_height=200)
    scene = SimpleNamespace(set_background_image=lambda image, **_: sent.append(image))
    return SimpleNamespace(client_id=client_id, camera=camera, scene=scene)


@pytest.fixture
def live_view():
    view = LiveView(gradient_render, orbit_cameras(), torch.tensor([50.0, 50.0, 50.0, 50.0]), 100, 100, port=0,
                    preview_size=24, refined_size=60, settle_seconds=0.2)
    yield view
    view.close()


def test_a_moving_camera_gets_a_preview_and_a_still_one_a_refined_frame(live_view):
    sent: list[np.ndarray] = []
    client = fake_client(1, sent)
    state = live_view._clients[1] = ClientState(client, version=1, moved_at=time.monotonic())
    live_view.render_due()
    assert [image.shape for image in sent] == [(16, 24, 3)]  # the preview, at once
    live_view.render_due()
    assert len(sent) == 1  # not still long enough to refine
    time.sleep(0.25)
    live_view.render_due()
    assert sent[-1].shape == (40, 60, 3)  # refined, same aspect
    live_view.render_due()
    assert len(sent) == 2  # nothing owed
    state.version, state.moved_at = state.version + 1, time.monotonic()  # the camera moves again
    live_view.render_due()
    assert sent[-1].shape == (16, 24, 3)
    # the picture is the render of that camera: its centre pixel is the (+Z) centre ray's colour (0.5, 0.5, 1)
    assert np.abs(sent[-1][8, 12].astype(int) - [128, 128, 255]).max() <= 12


def test_choosing_an_output_re_renders_it_at_once(live_view):
    sent: list[np.ndarray] = []
    state = ClientState(fake_client(1, sent), version=1, moved_at=0.0, preview_version=1, refined_version=1)
    live_view._clients[1] = state
    live_view._set_output("opacity")
    live_view.render_due()
    live_view.render_due()
    assert len(sent) == 2 and (sent[-1] == 255).all()  # opaque everywhere: white, refined without waiting


def test_rendering_during_training_stays_under_its_share_of_the_time():
    """LiveViewer renders between steps only while rendering has cost under max_share of the fit's time: a
    page that asks for a frame after every step of 10 ms, each frame taking 40 ms, gets about one frame in
    twenty-four steps at a share of 0.1 (not one a step, which would make training 5x slower)."""
    class SlowView:
        def __init__(self):
            self.frames = 0

        def due(self):
            return [object()]

        def render_due(self):
            time.sleep(0.04)
            self.frames += 1
            return 0.04

    callback = LiveViewer(max_share=0.1)
    callback.view = SlowView()
    callback._fit_start = time.perf_counter()
    module = SimpleNamespace(model=torch.nn.Linear(1, 1))
    for _ in range(100):
        time.sleep(0.01)  # a training step
        callback.on_train_batch_end(None, module, None, None, 0)
    elapsed = time.perf_counter() - callback._fit_start
    assert callback.render_seconds <= 0.1 * elapsed + 0.04 + 1e-3
    assert callback.view.frames >= 3  # it does render
    assert module.model.training  # the weights' mode is given back


def test_no_page_costs_no_render():
    callback = LiveViewer()
    callback.view = SimpleNamespace(due=lambda: [], render_due=lambda: pytest.fail("rendered with nothing owed"))
    callback._fit_start = time.perf_counter() - 1
    callback.on_train_batch_end(None, SimpleNamespace(model=torch.nn.Linear(1, 1)), None, None, 0)


# ---------------------------------------------------------------------------- config and errors
def test_the_switch_builds_the_viewer_with_the_options_the_config_file_shows(tmp_path):
    from omegaconf import OmegaConf

    from nerf_lab.training.run import build_callbacks, derive_settings

    def callbacks(overrides: list[str], name: str) -> list:
        return build_callbacks(derive_settings(compose_train(overrides, tmp_path / name)), 0, 0)

    built = [c for c in callbacks(["callbacks.viewer=true"], "a") if isinstance(c, LiveViewer)]
    assert len(built) == 1
    listed = OmegaConf.to_container(compose_train([], tmp_path / "b").callbacks.viewer)
    assert listed.pop("enabled") is False
    assert listed.pop("_target_") == "nerf_lab.training.viewer.LiveViewer"
    assert {**built[0].options, "max_share": built[0].max_share} == listed
    assert not any(isinstance(c, LiveViewer) for c in callbacks([], "c"))


@pytest.mark.parametrize("override, message", [
    ("callbacks.cost_meter=true", "callbacks.cost_meter=True: expected a callback's config or null"),
    ("callbacks.viewer.max_share=0", "callbacks.viewer.max_share=0: expected in (0, 1]"),
])
def test_a_bad_viewer_setting_is_one_line(tmp_path, override, message):
    from nerf_lab.training.config_checks import check_config

    extra = ["callbacks.viewer.enabled=true"] if "viewer." in override else []
    with pytest.raises(UserInputError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")
                       .replace("]", r"\]")):
        check_config(compose_train([override, *extra], tmp_path / "run"))


def test_a_missing_viser_is_one_line_naming_the_extra(tmp_path, monkeypatch):
    from nerf_lab.training import viewer
    from nerf_lab.training.config_checks import check_config

    real_find_spec = __import__("importlib.util").util.find_spec
    monkeypatch.setattr("importlib.util.find_spec", lambda name, *a: None if name == "viser" else real_find_spec(name, *a))
    with pytest.raises(UserInputError, match=r"pip install -e '\.\[viewer\]'"):
        check_config(compose_train(["callbacks.viewer=true"], tmp_path / "run"))
    monkeypatch.setitem(sys.modules, "viser", None)
    with pytest.raises(UserInputError, match=r"the live viewer needs the viser package: pip install -e '\.\[viewer\]'"):
        viewer.require_viser()


def test_the_command_without_viser_is_one_line_naming_the_extra(tmp_path, monkeypatch, capsys):
    from conftest import run_command_line

    monkeypatch.setitem(sys.modules, "viser", None)
    status, err = run_command_line(["-m", "nerf_lab.tools.view", str(tmp_path / "run")], capsys)
    assert status == 2 and "Traceback" not in err
    assert err.splitlines()[-1] == "error: the live viewer needs the viser package: pip install -e '.[viewer]'"


# ---------------------------------------------------------------------------- a run's viewer
def test_a_training_run_serves_its_viewer_and_closes_it(tmp_path, scene_cache, caplog):
    caplog.set_level("INFO", logger="nerf_lab.training.viewer")
    result = run_with_recipe([*TINY, "system.turntable_frames=0", "trainer.max_steps=20",
                              "callbacks.viewer.enabled=true", "callbacks.viewer.port=0"], tmp_path / "run", scene_cache)
    assert result["metrics"]["status"] == "ok"
    callback = next(c for c in result["trainer"].callbacks if isinstance(c, LiveViewer))
    assert callback.view is None  # closed at the end of fit
    assert any("live viewer of the training run at http://localhost:" in r.getMessage() for r in caplog.records)


def test_the_command_serves_the_page_and_stops_on_ctrl_c(trained_run):
    proc = subprocess.Popen([sys.executable, "-m", "nerf_lab.tools.view", str(trained_run), "--port", "0"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        address = None
        deadline = time.time() + 120
        while time.time() < deadline and address is None:
            line = proc.stdout.readline()
            if not line:
                break
            if line.startswith("viewer of"):
                address = line.split(" at ")[1].split()[0]
        assert address and address.startswith("http://localhost:"), "no address printed"
        page = urllib.request.urlopen(address, timeout=30).read().decode()
        assert "<html" in page.lower() and "viser" in page.lower()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()


def test_the_command_says_in_one_line_when_the_run_is_not_there(tmp_path):
    done = subprocess.run([sys.executable, "-m", "nerf_lab.tools.view", str(tmp_path / "nowhere")], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode != 0
    assert "Traceback" not in done.stderr
    assert "nowhere" in done.stderr.strip().splitlines()[-1]


@pytest.mark.parametrize("capture", ["object", "forward_llff"])
def test_a_frame_from_a_training_camera_is_the_engines_render_of_that_view(capture, tmp_path, scene_cache,
                                                                           simulated_captures):
    """The viewer's whole chain (viser camera -> pose -> rays -> picture) gives, at a training camera and its
    size, the picture the engine renders there: for the object scene and for a forward-facing capture trained
    in NDC."""
    from nerf_lab.tools.view import open_view
    from nerf_lab.visualize import to_uint8

    data = [] if capture == "object" else ["data=llff", f"data.root={simulated_captures[capture]}", "data.resolution=16"]
    run = tmp_path / "run"
    run_with_recipe([*TINY, *data, "system.turntable_frames=0", "trainer.max_steps=3", "system.model.lpips_nets=[]",
                     "callbacks.collapse_guard=null"], run, scene_cache)
    from nerf_lab.training.saved_runs import load_system

    assert (load_system(run)[0].model.sampling.ndc is not None) == (capture != "object")  # the capture is in NDC
    view = open_view(run, port=0, precision="32")
    try:
        pose, k = view.poses[1], view.intrinsics[1]
        assert torch.allclose(k[2:], torch.tensor([view.width / 2, view.height / 2], dtype=k.dtype))  # centred
        image, _ = view.render_frame(*viewer_from_pose(pose), vertical_fov(k, view.height), view.width / view.height,
                                     max(view.width, view.height))
        with torch.no_grad():
            expected = to_uint8(view._render(*rays_from_pose(pose, view.height, view.width, k))["rgb"].float())
    finally:
        view.close()
    assert image.shape == expected.shape
    assert np.abs(image.astype(int) - expected.astype(int)).max() <= 1


# ---------------------------------------------------------------------------- in a real browser
@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (Debian: apt-get install chromium; .ci/run does)")
def test_the_page_in_a_headless_browser_shows_the_scene_and_follows_the_mouse(trained_run, tmp_path):
    playwright = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (the test extra)")
    import imageio.v3 as iio

    from nerf_lab.tools.view import open_view

    view = open_view(trained_run, port=0, preview_size=32, refined_size=96)
    try:
        with playwright.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 640, "height": 480})  # narrower: the panel becomes a bottom sheet
            page.goto(view.address)
            wait_for(lambda: view.frame_seconds["refined"], 60, "no refined frame")
            time.sleep(1.0)  # the page draws the frame
            first = tmp_path / "first.png"
            page.screenshot(path=str(first))
            camera = next(iter(view._clients.values())).client.camera
            before, sent_before = camera.position.copy(), view.frames_sent
            page.mouse.move(320, 330)
            page.mouse.down()
            page.mouse.move(420, 350, steps=10)
            page.mouse.up()
            # (the page may go on sending camera messages as it adapts its pixel ratio: wait for frames, not for quiet)
            wait_for(lambda: view.frames_sent >= sent_before + 2, 60, "no frame after the move")
            time.sleep(1.0)
            second = tmp_path / "second.png"
            page.screenshot(path=str(second))
            browser.close()
        assert np.linalg.norm(camera.position - before) > 1e-3  # the drag moved the page's camera
        shot = iio.imread(first)[..., :3].astype(float)
        # the lower middle of the page (below the panels) is the background frame: its colour is the render's
        region = shot[int(0.6 * shot.shape[0]):int(0.95 * shot.shape[0]), int(0.2 * shot.shape[1]):int(0.8 * shot.shape[1])]
        sent = view.last_image.astype(float)
        assert np.abs(np.median(region.reshape(-1, 3), 0) - np.median(sent.reshape(-1, 3), 0)).max() < 25
        moved = iio.imread(second)[..., :3].astype(float)
        assert np.abs(moved - shot).mean() > 2.0  # the picture changed with the camera
    finally:
        view.close()


def wait_for(condition, seconds: float, what: str) -> None:
    deadline = time.time() + seconds
    while time.time() < deadline:
        if condition():
            return
        time.sleep(0.1)
    pytest.fail(what)
