"""Four short runs pinned: a default run, a distillation, a contrast run and a hash grid, in fp32 at test scale.

A restructuring that keeps behaviour keeps these numbers. The values were measured before the engine's
model and its LightningModule were split (``python tests/test_pinned_runs.py`` prints them to 1e-9 dB; run
it before and after a change on one machine to compare to 1e-6 dB). Across CPUs float32's rounding differs
in the last bits, which a few Adam steps carry into the PSNR well below ``TOLERANCE_DB``; a change in what is
computed moves it by far more.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from conftest import TINY, run_with_recipe  # noqa: E402

# no override here names a key of the system's own blocks, so the script runs on either side of a change
COMMON = [*TINY, "data.resolution=32", "data.test_views=1", "system.turntable_frames=0",
          "callbacks.collapse_guard=null", "trainer.precision=32-true", "trainer.max_steps=40"]
HASHGRID = ["model=hashgrid", "model.field.compile=false", "model.field.log2_table_size=12",
            "model.field.max_resolution=64", "model.n_coarse=24"]

#: test PSNR (dB) of each run, measured on an Intel Xeon (AMX), 2 threads, before the split
PINNED_DB = {"default": 7.514535904, "distillation": 8.532916069, "contrast": 6.856616974, "hashgrid": 9.597042084}
TOLERANCE_DB = 0.01


def pinned_runs(root: Path, scene_cache: Path) -> dict[str, float]:
    """Each pinned run's test PSNR (dB), its run dir under ``root``."""
    psnr = lambda run: run["metrics"]["quality"]["test"]["psnr"]  # noqa: E731
    teacher = root / "default"
    results = {"default": psnr(run_with_recipe(COMMON, teacher, scene_cache))}
    results["distillation"] = psnr(run_with_recipe(
        [*COMMON, "distill=teacher", f"distill.teacher={teacher}", "distill.novel_views=2"],
        root / "distillation", scene_cache))
    results["contrast"] = psnr(run_with_recipe(
        [*COMMON, "preprocess=contrast", "preprocess.gain=1.2", "preprocess.bias=0.05"], root / "contrast", scene_cache))
    results["hashgrid"] = psnr(run_with_recipe([*COMMON, *HASHGRID], root / "hashgrid", scene_cache))
    return results


@pytest.mark.filterwarnings("ignore")
def test_four_short_runs_keep_their_pinned_psnr(tmp_path, scene_cache):
    measured = pinned_runs(tmp_path, scene_cache)
    for name, value in measured.items():
        assert value == pytest.approx(PINNED_DB[name], abs=TOLERANCE_DB), (name, value, PINNED_DB[name])
    # the four runs differ from one another: each pins a different path through the engine
    assert len({round(v, 4) for v in measured.values()}) == 4, measured


if __name__ == "__main__":
    import os
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        cache = Path(tmp) / "cache"
        cache.mkdir()
        os.environ["NERF_LAB_CACHE"] = str(cache)
        for name, value in pinned_runs(Path(tmp), cache).items():
            print(f"{name:14s} {value:.9f}")
