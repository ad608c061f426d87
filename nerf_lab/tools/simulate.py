"""Command line of the built-in scene simulator.

    python -m nerf_lab.tools.simulate scene=<name> out=<dir> [scene.cameras.resolution=32 ...]
    python -m nerf_lab.tools.simulate scene=<name> out=<dir> format=llff|colmap|nerfstudio
    python -m nerf_lab.tools.simulate contact_sheet=docs/scenes.png

The config is ``conf/simulate.yaml`` (composed with Hydra's compose API, so no run directory is created);
``scene=<name>`` picks ``conf/scene/<name>.yaml`` and any ``scene.*`` key can be overridden.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from nerf_lab.data.scenes import CONF_DIR
from nerf_lab.data.scenes import scene_names as library_scenes


def compose(overrides: Sequence[str] = ()):
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return hydra_compose(config_name="simulate", overrides=list(overrides))


def _label_font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1
        return ImageFont.load_default()


def contact_sheet(path: str | Path, scenes: Sequence[str] | None = None, scale: int = 3, columns: int = 3) -> Path:
    """Render the first test view (train when a scene has none) of every scene into one labelled PNG."""
    from omegaconf import OmegaConf
    from PIL import Image, ImageDraw

    from nerf_lab.data.simulator import camera_poses, render_view, resolve_spec

    scenes = list(scenes) if scenes is not None else library_scenes()
    tiles = []
    for name in scenes:
        spec = resolve_spec(OmegaConf.to_container(compose([f"scene={name}"]).scene, resolve=True))
        poses = camera_poses(spec)
        split = "test" if len(poses["test"]) else "train"
        res = render_view(spec, poses[split][0], key=(split, 0))
        H, W = res["alpha"].shape
        if spec["background"] == "transparent":  # show coverage against a checkerboard
            j, i = np.meshgrid(np.arange(H), np.arange(W), indexing="ij")
            bg = np.where(((i // 4 + j // 4) % 2 == 0)[..., None], 0.85, 0.6) * np.ones(3)
        else:
            bg = np.asarray(spec["background"], dtype=np.float64) * np.ones((H, W, 3))
        a = res["alpha"][..., None]
        img = np.clip(np.rint((res["rgb"] * a + bg * (1 - a)) * 255), 0, 255).astype(np.uint8)
        tile = Image.fromarray(img, mode="RGB").resize((W * scale, H * scale), Image.NEAREST)
        tiles.append((name, spec["effects"], tile))

    pad, label_h = 8, 42
    tw = max(t.width for _, _, t in tiles)
    th = max(t.height for _, _, t in tiles)
    columns = min(columns, len(tiles))
    rows = math.ceil(len(tiles) / columns)
    sheet = Image.new("RGB", (pad + columns * (tw + pad), pad + rows * (th + label_h + pad)), (40, 40, 40))
    draw = ImageDraw.Draw(sheet)
    big, small = _label_font(13), _label_font(10)
    for k, (name, effects, tile) in enumerate(tiles):
        x = pad + (k % columns) * (tw + pad)
        y = pad + (k // columns) * (th + label_h + pad)
        sheet.paste(tile, (x, y))
        draw.text((x + 2, y + th + 2), name, fill=(255, 255, 255), font=big)
        line, lines = "", []
        for word in [e + "," for e in effects[:-1]] + effects[-1:] or ["(no effects)"]:
            trial = f"{line} {word}".strip()
            if line and draw.textlength(trial, font=small) > tw - 4:
                lines.append(line)
                trial = word
            line = trial
        lines.append(line)
        for n, text in enumerate(lines[:2]):
            draw.text((x + 2, y + th + 17 + 11 * n), text, fill=(190, 190, 190), font=small)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(path, format="PNG", compress_level=9, optimize=False)
    return path


def capture_writers() -> dict:
    """``format`` -> the function that writes a Blender-format scene dir in a real capture's layout."""
    from nerf_lab.data.colmap import write_colmap
    from nerf_lab.data.llff import write_llff
    from nerf_lab.data.nerfstudio import write_nerfstudio

    return {"llff": write_llff, "colmap": write_colmap, "nerfstudio": write_nerfstudio}


def main(argv: Sequence[str] | None = None) -> int:
    from omegaconf import OmegaConf

    from nerf_lab.data.simulator import SceneSpecError, scene_settings, simulate_scene

    argv = list(sys.argv[1:] if argv is None else argv)
    if any(a in ("-h", "--help") for a in argv):
        print(__doc__.strip())
        print("\nlibrary scenes:", ", ".join(library_scenes()))
        return 0
    from nerf_lab.tools.user_errors import check_group_choices
    from nerf_lab.errors import UserInputError, note_reported

    try:
        check_group_choices(argv, CONF_DIR)  # scene=nosuch: one line, not Hydra's several
    except UserInputError as err:
        note_reported(err, f"error: {err}")
        print(f"error: {err}", file=sys.stderr)
        return 2
    cfg = compose(argv)
    if cfg.contact_sheet:
        t0 = time.perf_counter()
        path = contact_sheet(cfg.contact_sheet)
        print(f"wrote contact sheet of {len(library_scenes())} scenes to {path} ({time.perf_counter() - t0:.1f}s)")
        if not cfg.out:
            return 0
    if not cfg.out:
        print("error: out=<dir> is required (or contact_sheet=<png>)", file=sys.stderr)
        return 2
    spec = OmegaConf.to_container(cfg.scene, resolve=True)
    writers = capture_writers()
    if cfg.format != "blender" and cfg.format not in writers:
        print(f"error: format={cfg.format}: expected blender, {', '.join(writers)}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        if cfg.format == "blender":
            out = simulate_scene(spec, cfg.out, progress=bool(cfg.progress))
        else:
            import tempfile

            with tempfile.TemporaryDirectory() as blender_dir:
                simulate_scene(spec, blender_dir, progress=bool(cfg.progress))
                out = writers[cfg.format](blender_dir, cfg.out)
    except SceneSpecError as err:
        note_reported(err, f"error: invalid scene spec: {err}")
        print(f"error: invalid scene spec: {err}", file=sys.stderr)
        return 2
    print(f"wrote scene '{spec.get('name')}' to {out} ({time.perf_counter() - t0:.2f}s); settings: {scene_settings(spec)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
