"""Benchmark of the scene simulator (prints figures; not a test).

    python -m nerf_lab.tools.bench_simulator [--scene everything] [--repeats 3] [--views 60 4 10] [--resolution 64]

Simulates one scene (default ``conf/scene/everything.yaml``) with its effects switched on one by one
(lambert, +specular, +shadows, +translucency, +antialiasing, +noise, +volume; a material property or
block whose effect is not on yet is dropped) and prints, as a markdown table, the median of ``repeats``
runs of the whole dataset generation (render + PNG/npy/JSON writing) and of rendering alone per view,
with the ray counts. Finally it times the default scene's generation.
"""

from __future__ import annotations

import argparse
import copy
import json
import shutil
import statistics
import tempfile
import time
from pathlib import Path


from nerf_lab.data.scenes import load_scene_spec
from nerf_lab.data.simulator import EFFECTS, camera_poses, render_view, resolve_spec, simulate_scene

ORDER = ("lambert", "specular", "shadows", "translucency", "antialiasing", "noise", "volume")


def load(name: str) -> dict:
    return load_scene_spec(name)


def with_effects(spec: dict, effects: list[str]) -> dict:
    """``spec`` restricted to ``effects``: drops what needs an effect that is not on."""
    s = copy.deepcopy(spec)
    s["effects"] = list(effects)
    for obj in s["objects"]:
        mat = obj.setdefault("material", {})
        if "specular" not in effects:
            mat.pop("specular", None)
        if "translucency" not in effects:
            mat.pop("opacity", None)
    for block in ("noise", "antialiasing", "volume"):
        if block not in effects:
            s.pop(block, None)
    if "volume" not in effects:
        s.pop("media", None)
    return s


def time_generation(spec: dict, repeats: int) -> tuple[float, dict]:
    times, rays = [], {}
    for _ in range(repeats):
        out = Path(tempfile.mkdtemp(prefix="bench-sim-"))
        try:
            t0 = time.perf_counter()
            simulate_scene(spec, out)
            times.append(time.perf_counter() - t0)
            rays = json.loads((out / "scene.json").read_text())["rays"]
        finally:
            shutil.rmtree(out, ignore_errors=True)
    return statistics.median(times), rays


def time_render(spec: dict, repeats: int, n: int = 10) -> float:
    r = resolve_spec(spec)
    poses = camera_poses(r)["train"][:n]
    cache: dict = {}
    render_view(r, poses[0], _cache=cache)  # warm-up
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for k, c2w in enumerate(poses):
            render_view(r, c2w, key=("train", k), _cache=cache)
        runs.append((time.perf_counter() - t0) / len(poses))
    return statistics.median(runs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="everything")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--views", type=int, nargs=3, default=None, metavar=("TRAIN", "VAL", "TEST"))
    ap.add_argument("--resolution", type=int, default=None)
    args = ap.parse_args()

    base = load(args.scene)
    if args.views:
        base["cameras"]["views"] = dict(zip(("train", "val", "test"), args.views))
    if args.resolution:
        base["cameras"]["resolution"] = args.resolution
    r = resolve_spec(base)
    wanted = [e for e in ORDER if e in r["effects"]]
    assert set(ORDER) == set(EFFECTS)
    H, W = r["cameras"]["resolution"]
    n_views = sum(r["cameras"]["views"].values())
    print(f"scene '{args.scene}', {H}x{W}, {n_views} views, median of {args.repeats}\n")
    print("| effects | generation (s) | render / view (ms) | primary rays | shadow rays | volume rays |")
    print("|---|---:|---:|---:|---:|---:|")
    for k in range(1, len(wanted) + 1):
        fx = wanted[:k]
        spec = with_effects(base, fx)
        gen, rays = time_generation(spec, args.repeats)
        per_view = time_render(spec, args.repeats)
        label = fx[0] if k == 1 else "+ " + fx[-1]
        print(f"| {label} | {gen:.2f} | {per_view * 1e3:.1f} | {rays['primary']:,} | {rays['shadow']:,} "
              f"| {rays['volume']:,} |")

    default = load("default")
    gen, _ = time_generation(default, args.repeats)
    per_view = time_render(default, args.repeats)
    d = resolve_spec(default)
    print(f"\ndefault scene ({sum(d['cameras']['views'].values())} views, "
          f"{'x'.join(map(str, d['cameras']['resolution']))}): generation {gen:.2f} s, render {per_view * 1e3:.1f} ms/view")


if __name__ == "__main__":
    main()
