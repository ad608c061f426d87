"""Loading a real-sized Blender scene for low-resolution training holds about one full-size image beside
the working-size stack: images are decoded, blended and resized one at a time, and training rays are
computed per batch from pixel indices rather than stored."""

from __future__ import annotations

import json
import subprocess
import sys

from blender_layout import write_sphere_scene
from conftest import ROOT

MB = 2**20

#: A fresh process: set up the data module as conf/data/blender.yaml does (at resolution 100), fetch one
#: training batch, and report the peak RSS beside the peak after the imports.
PROBE = """
import json, sys
from nerf_lab.training.callbacks import peak_rss_bytes
from nerf_lab.data.datamodule import NeRFDataModule
base = peak_rss_bytes()
dm = NeRFDataModule(root=sys.argv[1], resolution=100, background=(1.0, 1.0, 1.0), near=2.0, far=6.0,
                    batch_size=1024, batch_mode="rays", val_views=4, test_views=25, precrop_steps=500,
                    precrop_frac=0.5)
dm.setup("fit")
batch = next(iter(dm.train_dataloader()))
print(json.dumps({"base": base, "peak": peak_rss_bytes(), "rays": batch["origins"].shape[0],
                  "images": list(dm.train_views.images.shape)}))
"""


def test_loading_24_views_at_800px_for_100px_training_stays_near_one_image(tmp_path):
    # 24 train views of 800x800 RGBA: each float32 copy of them all is 24 * 800 * 800 * 4 * 4 B = 234 MiB;
    # loading them all at once (then blending, then resizing the stack) peaked 500+ MiB above the imports
    root = write_sphere_scene(tmp_path / "scene", size=800, views={"train": 24, "val": 1, "test": 1})
    done = subprocess.run([sys.executable, "-c", PROBE, str(root)], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report["rays"] == 1024 and report["images"] == [24, 100, 100, 3]
    grown = (report["peak"] - report["base"]) / MB
    # one full-size image is 800 * 800 * 4 * 4 B = 10 MiB (a few copies of it while it is decoded and
    # blended); the working-size stack 24 * 100 * 100 * 4 * 4 B = 4 MiB
    assert grown < 150, f"peak RSS grew {grown:.0f} MiB over the imports' {report['base'] / MB:.0f} MiB"
