"""Check a scene dir before training on it: ``python -m nerf_lab.tools.check_data FORMAT ROOT [option=value ...]``.

Reads the dir as ``train.py data=FORMAT data.root=ROOT`` would (the same reader, then every split's pixels),
and prints what it found: the views of each split, the image size, the cameras and, for a real capture, the
scene type, the depth bounds and how training would sample it (NDC for a forward-facing capture, the
contraction for a 360° one). A bad file is the one line ``error: …`` that train.py would print, exit status 2.

    python -m nerf_lab.tools.check_data llff ../shared/data/fern
    python -m nerf_lab.tools.check_data blender ../shared/data/mic resolution=100
    python -m nerf_lab.tools.check_data colmap my_capture images_dir=images_4 llffhold=0

FORMAT: ``blender`` (``transforms_{train,val,test}.json``), ``llff`` (``poses_bounds.npy``), ``colmap``
(``sparse/0``), ``nerfstudio`` (``transforms.json``). Options are the reader's (``conf/data/<format>.yaml``'s
``reader:`` keys: ``factor``, ``llffhold``, ``bd_factor``, ``images_dir``, ``scene_type``, ...) and
``resolution`` (the working width, as ``data.resolution``); ``--cameras-only`` skips reading the pixels.
"""

from __future__ import annotations

import argparse
import inspect
import sys
from pathlib import Path
from typing import Any

FORMATS = ("blender", "llff", "colmap", "nerfstudio")


def _reader(fmt: str):
    if fmt == "llff":
        from nerf_lab.data.llff import read_llff

        return read_llff
    if fmt == "colmap":
        from nerf_lab.data.colmap import read_colmap

        return read_colmap
    from nerf_lab.data.nerfstudio import read_nerfstudio

    return read_nerfstudio


def _options(words: list[str], allowed: list[str], fmt: str) -> dict[str, Any]:
    """``key=value`` words as keyword arguments (values parsed as YAML: ``4``, ``0.75``, ``null``)."""
    import yaml

    from nerf_lab.errors import UserInputError

    options = {}
    for word in words:
        key, eq, value = word.partition("=")
        if not eq or key not in allowed:
            raise UserInputError(f"{word}: expected option=value with option one of {', '.join(allowed)} "
                                 f"(the {fmt} reader's)")
        try:
            options[key] = yaml.safe_load(value)
        except yaml.YAMLError:
            options[key] = value
    return options


def check(fmt: str, root: str | Path, words: list[str], pixels: bool = True) -> list[str]:
    """What the dir holds, as lines to print; a bad file or option raises a user error (one line)."""
    if fmt == "blender":
        from nerf_lab.training.config_checks import _colour
        from nerf_lab.data.blender import load_split
        from nerf_lab.errors import UserInputError

        options = _options(words, ["resolution", "background"], fmt)
        expected = _colour(options.get("background", [1.0, 1.0, 1.0]))  # the rule data.background is checked by
        if expected:
            raise UserInputError(f"background={options['background']!r}: expected {expected}")
        lines = [f"{root}: a Blender-format scene"]
        for split in ("train", "val", "test"):
            views = load_split(root, split, **options)
            lines.append(f"  {split}: {len(views.images)} views, {views.width}x{views.height} px, "
                         f"focal {float(views.focal):.1f} px")
        return lines
    from nerf_lab.data.captures import capture_settings, load_capture_split

    read = _reader(fmt)
    readable = [p for p in inspect.signature(read).parameters if p != "root"]
    options = _options(words, [*readable, "resolution"], fmt)
    resolution = options.pop("resolution", None)
    capture = read(root, **options)
    settings = capture_settings(capture, resolution)
    fx = capture.intrinsics[:, 0]
    lines = [f"{capture.source or root}: {len(capture.poses)} views of {capture.width}x{capture.height} px, "
             f"fx {float(fx.min()):.1f}..{float(fx.max()):.1f} px"
             + (", with lens distortion (undistorted at load)" if capture.distortion is not None else ""),
             f"  scene type {capture.scene_type}: near {capture.near:.3g}, far {capture.far:.3g}; trains "
             + ("in NDC" if settings["ndc"] else "with the 360° contraction" if settings["contraction"]
                else "in a bounded box")]
    for split, indices in capture.splits.items():
        line = f"  {split}: {len(indices)} views"
        if pixels:  # an empty split is the error train.py would give
            views = load_capture_split(capture, split, resolution)
            line += f", {views.width}x{views.height} px at the working size"
        lines.append(line)
    return lines


def main(argv: list[str] | None = None) -> int:
    from nerf_lab.tools.user_errors import exit_on_user_error

    parser = argparse.ArgumentParser(prog="python -m nerf_lab.tools.check_data", description=__doc__.split("\n\n")[0])
    parser.add_argument("format", choices=FORMATS, help="the dir's format (train.py's data=...)")
    parser.add_argument("root", help="the scene dir (train.py's data.root)")
    parser.add_argument("options", nargs="*", help="reader options as option=value (factor=4, llffhold=0, ...)")
    parser.add_argument("--cameras-only", action="store_true", help="read the cameras, not the pixels")
    args = parser.parse_args(argv)
    with exit_on_user_error():
        lines = check(args.format, args.root, args.options, pixels=not args.cameras_only)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
