"""Tests of the built-in scene simulator (nerf_lab.data.simulator). Fast: the whole file runs in seconds."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
import torch
import yaml

from nerf_lab.engine.cameras import look_at
from nerf_lab.data import simulator as sim
from nerf_lab.data.simulator import (
    SceneSpecError,
    camera_poses,
    ensure_scene,
    render_view,
    resolve_spec,
    scene_settings,
    simulate_scene,
    stage_names,
)

SCENE_DIR = Path(__file__).resolve().parents[2] / "conf" / "scene"
SCENES = sorted(p.stem for p in SCENE_DIR.glob("*.yaml"))


def load(name: str) -> dict:
    return yaml.safe_load((SCENE_DIR / f"{name}.yaml").read_text())


def tiny(spec: dict, res: int = 16, views: int = 2) -> dict:
    spec = copy.deepcopy(spec)
    spec.setdefault("cameras", {})
    spec["cameras"]["resolution"] = res
    spec["cameras"]["views"] = {"train": views, "val": views, "test": views}
    return spec


def one_object_spec(obj: dict, res: int = 65, **top) -> dict:
    spec = {
        "name": "probe",
        "effects": ["lambert"],
        "objects": [obj],
        "lights": [],
        "ambient": 0.0,
        "cameras": {"resolution": res, "views": {"train": 1, "val": 0, "test": 0}},
    }
    spec.update(top)
    return spec


def centre(a: np.ndarray) -> np.ndarray:
    H, W = a.shape[:2]
    assert H % 2 == 1 and W % 2 == 1, "odd resolution: the centre pixel's ray is exactly on the axis"
    return a[H // 2, W // 2]


def pose_on_x(distance: float) -> torch.Tensor:
    return look_at(torch.tensor([distance, 0.0, 0.0]), torch.tensor([0.0, 0.0, 0.0]))


# ------------------------------------------------------------------------------------- exact values
@pytest.mark.parametrize("d, r", [(4.0, 0.5), (3.3, 1.1)])
def test_sphere_depth_at_centre_pixel(d, r):
    spec = one_object_spec({"type": "sphere", "radius": r})
    out = render_view(spec, pose_on_x(d))
    assert abs(float(centre(out["depth"])) - (d - r)) < 1e-5
    assert centre(out["alpha"]) == 1.0
    assert out["depth"][0, 0] == 0.0 and out["alpha"][0, 0] == 0.0  # a corner misses: depth 0, alpha 0


def test_sphere_depth_off_axis_matches_exact_ray():
    d, r, res = 4.0, 0.8, 33
    spec = one_object_spec({"type": "sphere", "radius": r}, res=res)
    c2w = pose_on_x(d)
    out = render_view(spec, c2w)
    from nerf_lab.engine.cameras import focal_from_fov, rays_from_pose

    o, dirs = rays_from_pose(c2w, res, res, focal_from_fov(resolve_spec(spec)["cameras"]["camera_angle_x"], res))
    o, dirs = o.double(), dirs.double()
    dirs = dirs / dirs.norm(dim=-1, keepdim=True)
    b = (o * dirs).sum(-1)
    disc = b * b - ((o * o).sum(-1) - r * r)
    t = torch.where(disc >= 0, -b - disc.clamp_min(0).sqrt(), torch.zeros_like(b)).numpy()
    hit = out["alpha"] > 0
    assert hit.sum() > 50
    np.testing.assert_allclose(out["depth"][hit], t[hit], atol=1e-5)


def test_density_slab_transmittance_closed_form():
    L, sigma = 0.3, 2.5
    spec = one_object_spec(
        {"type": "sphere", "radius": 0.1, "position": [0.0, 40.0, 0.0]},  # out of view
        effects=["lambert", "volume"],
        media=[{"type": "slab", "axis": "x", "center": [0.0, 0.0, 0.0], "thickness": L, "extent": [4.0, 4.0],
                "density": sigma, "color": [0.2, 0.4, 0.6]}],
        background="transparent",
    )
    out = render_view(spec, pose_on_x(3.0))
    alpha = float(centre(out["alpha"]))
    assert abs((1.0 - alpha) - math.exp(-sigma * L)) < 1e-4
    np.testing.assert_allclose(centre(out["rgb"]), [0.2, 0.4, 0.6], atol=1e-9)  # one medium: exact colour
    assert centre(out["depth"]) == 0.0  # media do not count for depth


def test_gaussian_blob_transmittance_closed_form():
    peak, s = 3.0, 0.25
    spec = one_object_spec(
        {"type": "sphere", "radius": 0.1, "position": [0.0, 40.0, 0.0]},
        effects=["volume"],
        media=[{"type": "gaussian", "center": [0.0, 0.0, 0.0], "sigma": s, "density": peak}],
    )
    out = render_view(spec, pose_on_x(3.0))
    expected = math.exp(-peak * s * math.sqrt(2.0 * math.pi))  # full line integral through the centre
    assert abs((1.0 - float(centre(out["alpha"]))) - expected) < 1e-4


def test_volume_composites_with_surfaces():
    """Slab in front of an opaque box: colour = T*box + (1-T)*medium, alpha 1, depth = the box."""
    L, sigma = 0.2, 3.0
    spec = one_object_spec(
        {"type": "box", "size": [1.0, 1.0, 1.0], "material": {"albedo": [1.0, 1.0, 1.0]}},
        effects=["volume"],
        media=[{"type": "slab", "axis": "x", "center": [1.0, 0.0, 0.0], "thickness": L, "density": sigma,
                "color": [1.0, 0.0, 0.0]}],
    )
    out = render_view(spec, pose_on_x(4.0))
    T = math.exp(-sigma * L)
    np.testing.assert_allclose(centre(out["rgb"]), [1.0, T, T], atol=1e-9)
    assert centre(out["alpha"]) == pytest.approx(1.0, abs=1e-12)
    assert abs(float(centre(out["depth"])) - 3.5) < 1e-5


def test_box_face_on_is_albedo_times_lambert():
    albedo, ambient, intensity = [0.5, 0.4, 0.3], 0.25, 0.6
    light_dir = [1.0, 0.5, 0.3]
    spec = one_object_spec(
        {"type": "box", "size": [1.0, 1.0, 1.0], "material": {"albedo": albedo}},
        lights=[{"type": "directional", "direction": light_dir, "intensity": intensity}],
        ambient=ambient,
    )
    out = render_view(spec, pose_on_x(4.0))
    n_dot_l = 1.0 / math.sqrt(sum(c * c for c in light_dir))  # face normal +x
    expected = np.array(albedo) * (n_dot_l * intensity + ambient)
    np.testing.assert_allclose(centre(out["rgb"]), expected, rtol=0, atol=1e-12)
    assert abs(float(centre(out["depth"])) - 3.5) < 1e-5


def test_translucent_surface_gives_fractional_alpha_and_straight_rgb():
    spec = one_object_spec(
        {"type": "sphere", "radius": 0.5, "material": {"albedo": [0.2, 0.9, 0.4], "opacity": 0.4}},
        effects=["translucency"],  # unlit: colour = albedo
        background="transparent",
    )
    out = render_view(spec, pose_on_x(4.0))
    assert centre(out["alpha"]) == pytest.approx(0.4, abs=1e-12)
    np.testing.assert_allclose(centre(out["rgb"]), [0.2, 0.9, 0.4], atol=1e-12)
    assert centre(out["depth"]) == 0.0  # alpha never reaches 0.5


def test_translucent_front_to_back_order():
    front = {"type": "sphere", "radius": 0.3, "position": [1.0, 0.0, 0.0],
             "material": {"albedo": [1.0, 0.0, 0.0], "opacity": 0.5}}
    back = {"type": "box", "size": [0.5, 0.5, 0.5], "material": {"albedo": [0.0, 0.0, 1.0]}}
    spec = one_object_spec(front, effects=["translucency"])
    spec["objects"] = [back, front]  # listed back first: order must come from t, not from the list
    out = render_view(spec, pose_on_x(4.0))
    np.testing.assert_allclose(centre(out["rgb"]), [0.5, 0.0, 0.5], atol=1e-12)
    assert abs(float(centre(out["depth"])) - 2.7) < 1e-5  # the front sphere reaches alpha 0.5


def test_antialiasing_softens_edges():
    base = one_object_spec({"type": "sphere", "radius": 0.7}, res=32)
    aa = dict(base, effects=["antialiasing"], antialiasing={"samples": 16})
    hard = render_view(base, pose_on_x(4.0))["alpha"]
    soft = render_view(aa, pose_on_x(4.0))
    assert set(np.unique(hard)) <= {0.0, 1.0}
    frac = (soft["alpha"] > 0) & (soft["alpha"] < 1)
    assert frac.sum() > 20
    assert abs(soft["alpha"].mean() - hard.mean()) < 0.02
    assert soft["rays"]["primary"] == 32 * 32 * 16 and soft["rays"]["depth"] == 32 * 32


# ----------------------------------------------------------------------------------- stages / counters
def test_no_shadow_rays_without_shadows_and_some_with(tmp_path):
    plain = tiny(load("default"))
    shadowed = tiny(load("shadowed"))
    assert "shadows" not in stage_names(plain) and "shadows" in stage_names(shadowed)
    a = json.loads((simulate_scene(plain, tmp_path / "a") / "scene.json").read_text())
    b = json.loads((simulate_scene(shadowed, tmp_path / "b") / "scene.json").read_text())
    assert a["rays"]["shadow"] == 0 and a["rays"]["primary"] == 6 * 16 * 16
    assert b["rays"]["shadow"] > 0
    assert sim.STATS["last_rays"] == b["rays"]


def test_unlisted_stages_never_run(monkeypatch):
    def boom(v):
        raise AssertionError("an unlisted stage ran")

    for name in ("_stage_shadows", "_stage_specular", "_stage_translucency", "_stage_antialiasing",
                 "_stage_noise", "_stage_volume", "_stage_unlit"):
        monkeypatch.setattr(sim, name, boom)
    spec = tiny(load("default"))
    assert stage_names(spec) == ["rays", "intersect", "lambert", "composite", "resolve"]
    out = render_view(spec, camera_poses(spec)["train"][0])
    assert out["rays"] == {"primary": 256, "depth": 0, "shadow": 0, "volume": 0}


def test_shadow_darkens_the_ground_below_an_object():
    spec = {
        "name": "shadow_probe",
        "effects": ["lambert", "shadows"],
        "ambient": 0.2,
        "objects": [
            {"type": "plane", "size": [4.0, 4.0], "material": {"albedo": [1.0, 1.0, 1.0]}},
            {"type": "sphere", "radius": 0.2, "position": [0.0, 2.0, 1.0]},  # out of view, above the centre
        ],
        "lights": [{"type": "directional", "direction": [0.0, 2.0, 1.0], "intensity": 0.7}],
        "cameras": {"resolution": 9},
    }
    c2w = look_at(torch.tensor([0.0, 0.0, 3.0]), torch.tensor([0.0, 0.0, 0.0]), torch.tensor([0.0, 1.0, 0.0]))
    out = render_view(spec, c2w)
    np.testing.assert_allclose(centre(out["rgb"]), [0.2] * 3, atol=1e-12)  # only ambient in the shadow
    lit = render_view(dict(spec, effects=["lambert"]), c2w)
    assert centre(lit["rgb"])[0] == pytest.approx(0.2 + 0.7 / math.sqrt(5.0), abs=1e-12)


# ------------------------------------------------------------------------------------------ dataset
def test_identical_runs_give_identical_bytes(tmp_path):
    spec = tiny(load("everything"))  # every effect, incl. seeded jitter and noise
    a, b = simulate_scene(spec, tmp_path / "a"), simulate_scene(spec, tmp_path / "b")
    files_a = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert files_a == files_b and len(files_a) == 3 + 1 + 2 * 6
    for rel in files_a:
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel
    other = simulate_scene(dict(spec, seed=spec["seed"] + 1), tmp_path / "c")
    assert (other / "train" / "r_0.png").read_bytes() != (a / "train" / "r_0.png").read_bytes()


def test_blender_layout_and_encoding(tmp_path):
    spec = tiny(load("translucent"), res=16, views=3)
    out = simulate_scene(spec, tmp_path / "t")
    r = resolve_spec(spec)
    for split in ("train", "val", "test"):
        meta = json.loads((out / f"transforms_{split}.json").read_text())
        assert meta["camera_angle_x"] == pytest.approx(r["cameras"]["camera_angle_x"])
        assert len(meta["frames"]) == 3
        for k, frame in enumerate(meta["frames"]):
            assert frame["file_path"] == f"./{split}/r_{k}"
            assert np.asarray(frame["transform_matrix"]).shape == (4, 4)
            png = iio.imread(out / (frame["file_path"] + ".png"))
            assert png.shape == (16, 16, 4) and png.dtype == np.uint8
            depth = np.load(out / f"{split}/r_{k}_depth.npy")
            assert depth.shape == (16, 16) and depth.dtype == np.float32
            assert np.all(depth[png[..., 3] == 0] == 0)
    scene = json.loads((out / "scene.json").read_text())
    assert scene["background"] == "transparent" and scene["settings"]["background"] is None
    assert scene["spec"] == r and scene["generator"] == sim.GENERATOR_VERSION
    assert set(scene["rays"]) == set(sim.RAY_KINDS)


def test_poses_do_not_repeat_across_splits():
    spec = load("default")
    poses = camera_poses(spec)
    assert {k: len(v) for k, v in poses.items()} == {"train": 100, "val": 4, "test": 20}
    eyes = torch.cat([p[:, :3, 3] for p in poses.values()])
    d = torch.cdist(eyes, eyes) + torch.eye(len(eyes), dtype=eyes.dtype) * 1e9
    assert float(d.min()) > 1e-3
    elev = torch.rad2deg(torch.asin(eyes[:, 2] / eyes.norm(dim=-1)))
    assert float(elev.min()) >= 15.0 - 1e-9 and float(elev.max()) <= 60.0 + 1e-9
    assert torch.allclose(eyes.norm(dim=-1), torch.full((len(eyes),), 4.0, dtype=eyes.dtype))


# ----------------------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "mutate, needle",
    [
        (lambda s: s["objects"][0]["material"].update(colour=[1, 0, 0]), "unknown key 'colour' in objects[0].material"),
        (lambda s: s["objects"][2]["material"].update(shininess=-1), "objects[2].material.shininess: must be >= 0"),
        (lambda s: s["objects"][1]["material"].update(opacity=0.5), "objects[1].material.opacity"),
        (lambda s: s["objects"][0]["material"].update(specular=0.5), "objects[0].material.specular"),
        (lambda s: s["objects"][0]["material"].update(albedo=[1.5, 0, 0]), "objects[0].material.albedo[0]"),
        (lambda s: s.update(media=[{"type": "fog", "density": 1.0}]), "media"),
        (lambda s: s.update(colour=1), "unknown key 'colour' in scene spec"),
        (lambda s: s.update(effects=["lambert", "bloom"]), "effects[1]"),
        (lambda s: s["objects"][1].update(radius=1.0), "unknown key 'radius' in objects[1]"),
        (lambda s: s["objects"][0].update(type="torus"), "objects[0].type"),
        (lambda s: s["cameras"].update(resolution=[64, 0]), "cameras.resolution[1]"),
        (lambda s: s["cameras"].update(fov_deg=40), "cameras.fov_deg"),
        (lambda s: s["cameras"].update(elevation_deg=[60, 15]), "cameras.elevation_deg"),
        (lambda s: s["cameras"]["views"].update(train="many"), "cameras.views.train"),
        (lambda s: s.update(noise={"std": 0.1}), "noise"),
        (lambda s: s.update(background="black"), "background"),
        (lambda s: s["lights"][0].update(position=[0, 0, 1]), "unknown key 'position' in lights[0]"),
    ],
)
def test_bad_specs_raise_naming_the_key(mutate, needle):
    spec = load("default")
    mutate(spec)
    with pytest.raises(SceneSpecError) as err:
        resolve_spec(spec)
    assert needle in str(err.value)
    assert isinstance(err.value, ValueError)


def test_effect_blocks_validate():
    spec = dict(load("default"), effects=["lambert", "antialiasing"], antialiasing={"samples": 3})
    with pytest.raises(SceneSpecError, match=r"antialiasing\.samples"):
        resolve_spec(spec)
    spec = dict(load("fog"))
    spec["media"] = [dict(spec["media"][0], sigma=-1.0)]
    with pytest.raises(SceneSpecError, match=r"media\[0\]\.sigma"):
        resolve_spec(spec)


def test_resolve_is_canonical_and_idempotent():
    spec = load("glossy")
    r = resolve_spec(spec)
    assert resolve_spec(r) == r
    shuffled = dict(spec, effects=list(reversed(spec["effects"])))
    assert resolve_spec(shuffled) == r
    fov = copy.deepcopy(spec)
    fov["cameras"]["fov_deg"] = math.degrees(r["cameras"]["camera_angle_x"])
    assert resolve_spec(fov)["cameras"]["camera_angle_x"] == pytest.approx(r["cameras"]["camera_angle_x"])
    from omegaconf import OmegaConf

    assert resolve_spec(OmegaConf.create(spec)) == r


# -------------------------------------------------------------------------------------- the library
def test_default_scene_is_the_documented_one():
    r = resolve_spec(load("default"))
    assert r["effects"] == ["lambert"] and r["background"] == [1.0, 1.0, 1.0]
    assert r["noise"] is None and r["antialiasing"] is None
    cam = r["cameras"]
    assert cam["resolution"] == [64, 64] and cam["radius"] == 4.0 and cam["elevation_deg"] == [15.0, 60.0]
    assert cam["camera_angle_x"] == pytest.approx(0.6911, abs=1e-4) and cam["target"] == [0.0, 0.0, 0.0]
    assert cam["views"] == {"train": 100, "val": 4, "test": 20}
    assert len(r["objects"]) >= 3 and r["ambient"][0] == pytest.approx(0.3)
    assert sim.bounding_radius(r) <= 1.3
    settings = scene_settings(r)
    assert settings["use_viewdirs"] is False and settings["background"] == [1.0, 1.0, 1.0]
    assert 0 < settings["near"] < 4.0 - 1.0 and settings["far"] > 4.0 + 1.0


def test_default_scene_colours_and_coverage():
    r = resolve_spec(load("default"))
    poses = camera_poses(r)
    coverage, seen = [], set()
    cache: dict = {}
    for c2w in poses["train"]:
        out = render_view(r, c2w, _cache=cache)
        coverage.append(out["alpha"].mean())
        rgb = out["rgb"][out["alpha"] > 0.99]
        dominant = rgb.argmax(-1)
        saturated = rgb.max(-1) - rgb.min(-1) > 0.2
        for ch in range(3):
            if (saturated & (dominant == ch)).sum() >= 20:
                seen.add(ch)
    assert seen == {0, 1, 2}  # red, green and blue objects all visible
    assert np.mean(coverage) >= 0.2


def test_default_view_is_fast():
    import time

    r = resolve_spec(load("default"))
    c2w = camera_poses(r)["train"][0]
    cache: dict = {}
    render_view(r, c2w, _cache=cache)
    t0 = time.perf_counter()
    for _ in range(5):
        render_view(r, c2w, _cache=cache)
    assert (time.perf_counter() - t0) / 5 < 0.1


def test_scene_settings():
    assert scene_settings(load("glossy"))["use_viewdirs"] is True
    assert scene_settings(load("translucent"))["background"] is None
    fog = scene_settings(load("fog"))
    no_media = dict(load("fog"), media=[], effects=["lambert"], volume=None)
    assert fog["far"] > scene_settings(no_media)["far"]  # media extend the bounds
    shadowed = resolve_spec(load("shadowed"))
    R = math.sqrt(1.5**2 + 1.5**2 + 0.5**2)  # ground plane corners (plane clipped to its size)
    s = scene_settings(shadowed)
    assert s["far"] == pytest.approx(shadowed["cameras"]["radius"] + R)
    assert s["near"] == pytest.approx(shadowed["cameras"]["radius"] - R)


@pytest.mark.parametrize("name", SCENES)
def test_library_scene_resolves_and_generates(name, tmp_path):
    spec = load(name)
    r = resolve_spec(spec)
    assert r["name"] == name
    train_views = r["cameras"]["views"]["train"]
    assert 50 <= train_views <= 100 and r["cameras"]["resolution"] == [64, 64]
    out = simulate_scene(tiny(spec), tmp_path / name)
    scene = json.loads((out / "scene.json").read_text())
    assert scene["effects"] == r["effects"]
    for split in ("train", "val", "test"):
        png = iio.imread(out / split / "r_1.png")
        assert png.shape == (16, 16, 4)
        assert png[..., 3].max() > 0  # something is visible


def test_library_has_the_required_scenes():
    assert {"default", "diffuse", "glossy", "shadowed", "translucent", "noisy", "fog"} <= set(SCENES)


# --------------------------------------------------------------------------------------------- cache
def test_ensure_scene_caches_and_hash_follows_spec(tmp_path):
    spec = tiny(load("default"))
    n0 = sim.STATS["generated"]
    a = ensure_scene(spec, tmp_path)
    assert sim.STATS["generated"] == n0 + 1
    assert a.parent == tmp_path and a.name.startswith("default-") and len(a.name) == len("default-") + 12
    mtime = (a / "scene.json").stat().st_mtime_ns
    assert ensure_scene(spec, tmp_path) == a
    assert sim.STATS["generated"] == n0 + 1 and (a / "scene.json").stat().st_mtime_ns == mtime
    changed = copy.deepcopy(spec)
    changed["objects"][0]["material"]["albedo"] = [0.8, 0.1, 0.1]
    b = ensure_scene(changed, tmp_path)
    assert b != a and sim.STATS["generated"] == n0 + 2
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([a.name, b.name])  # no temporary left


def test_interrupted_generation_leaves_no_cache_entry(tmp_path, monkeypatch):
    spec = tiny(load("default"))
    calls = {"n": 0}
    real = sim._write_png

    def flaky(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(sim, "_write_png", flaky)
    with pytest.raises(KeyboardInterrupt):
        ensure_scene(spec, tmp_path)
    assert list(tmp_path.iterdir()) == []
    monkeypatch.setattr(sim, "_write_png", real)
    out = ensure_scene(spec, tmp_path)
    assert (out / "scene.json").is_file() and [p.name for p in tmp_path.iterdir()] == [out.name]


def test_cli_writes_a_scene(tmp_path, capsys):
    from nerf_lab.tools.simulate import main

    rc = main(["scene=diffuse", f"out={tmp_path / 'cli'}", "scene.cameras.resolution=8",
               "scene.cameras.views={train: 1, val: 1, test: 1}", "progress=false"])
    assert rc == 0
    assert str(tmp_path / "cli") in capsys.readouterr().out
    assert iio.imread(tmp_path / "cli" / "train" / "r_0.png").shape == (8, 8, 4)


def test_nested_transform_block_is_the_same_object():
    flat = one_object_spec({"type": "box", "position": [0.1, 0.2, 0.3], "rotation": [0, 0, 30], "size": [1, 2, 3]})
    nested = one_object_spec({"type": "box", "transform": {"position": [0.1, 0.2, 0.3], "rotation": [0, 0, 30],
                                                            "size": [1, 2, 3]}})
    assert resolve_spec(nested) == resolve_spec(flat)
    with pytest.raises(SceneSpecError, match=r"objects\[0\]\.transform"):
        resolve_spec(one_object_spec({"type": "box", "transform": {"scale": 2}}))


def test_nerf_compositing_of_true_densities_agrees_with_the_simulator():
    """Feed the NeRF compositing code the true density of a Gaussian blob, densely sampled along each
    pixel's ray: its opacity matches the simulator's closed-form alpha to 1e-3 over the whole image."""
    from nerf_lab.engine.cameras import focal_from_fov, rays_from_pose
    from nerf_lab.engine.volume_rendering import composite

    peak, s, res = 3.0, 0.25, 9
    spec = one_object_spec(
        {"type": "sphere", "radius": 0.1, "position": [0.0, 40.0, 0.0]}, res=res,
        effects=["volume"],
        media=[{"type": "gaussian", "center": [0.1, 0.05, 0.0], "sigma": s, "density": peak}],
    )
    pose = pose_on_x(3.0)
    simulated = render_view(spec, pose)["alpha"]
    resolved = resolve_spec(spec)
    origins, dirs = rays_from_pose(pose, res, res, focal_from_fov(resolved["cameras"]["camera_angle_x"], res))
    origins, dirs = origins.reshape(-1, 3).double(), dirs.reshape(-1, 3).double()
    t = torch.linspace(1.0, 5.0, 4000, dtype=torch.float64).expand(origins.shape[0], -1)
    points = origins[:, None] + dirs[:, None] * t[..., None]
    sigma = peak * torch.exp(-((points - torch.tensor([0.1, 0.05, 0.0], dtype=torch.float64)) ** 2).sum(-1) / (2 * s * s))
    opacity = composite(None, sigma, t, last_delta=0.0)["opacity"].reshape(res, res)
    np.testing.assert_allclose(opacity.numpy(), np.asarray(simulated), atol=1e-3)
