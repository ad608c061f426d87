import json, os, sys
import pytest
from conftest import run_command_line
CASES = [
 ["train.py", "preprocess=contrast", "preprocess.gain=0"],
 ["train.py", "preprocess=contrast", "preprocess.gain=.nan"],
 ["train.py", "preprocess=contrast", "preprocess.evaluate_in=foo"],
 ["train.py", "preprocess=contrast", "preprocess.gain=100", "preprocess.bias=5"],
 ["train.py", "data.batch_mode=foo"],
 ["train.py", "data.batch_size=100000000"],
 ["train.py", "loss=ssim", "data.batch_mode=patches", "data.patch_size=1000"],
 ["train.py", "threads=abc"],
 ["train.py", "-m", "hydra/launcher=joblib", "hydra.launcher.n_jobs=0", "seed=0,1"],
 ["train.py", "data=blender", "data.root={tmp}", "data.near=auto"],
 ["train.py", "trainer.max_time=${nerf_lab.train_wall_time:{tmp}/nowhere}"],
 ["train.py", "trainer.max_time=${nerf_lab.train_wall_time:{tmp}/failed}"],
 ["train.py", "data=llff", "data.root={cap}/forward_llff", "data.scene_type=foo"],
 ["train.py", "data=llff", "data.root={cap}/forward_llff", "data.reader.llffhold=-1"],
 ["-m", "nerf_lab.data.check", "llff", "{cap}/forward_llff", "llffhold=100"],
 ["-m", "nerf_lab.simulate", "out={tmp}/sim", "+scene.colour=1"],
 ["-m", "nerf_lab.simulate", "out={tmp}/sim", "scene.cameras.views.train=-1"],
 ["-m", "nerf_lab.simulate", "out={tmp}/sim", "scene=null"],
 ["-m", "nerf_lab.render", "{tmp}/x.ckpt", "p.json"],
 ["-m", "nerf_lab.render", "{tmp}", "p.json"],
 ["-m", "nerf_lab.report", "{tmp}/badjson"],
 ["-m", "nerf_lab.report.curves", "{tmp}/nocsvrows"],
]
@pytest.mark.parametrize("args", CASES, ids=[str(i) for i in range(len(CASES))])
def test_it(args, capsys, tmp_path, scene_cache, simulated_captures):
    (tmp_path / "failed").mkdir(); (tmp_path / "failed/metrics.json").write_text('{"status": "failed", "error": "oom"}')
    (tmp_path / "badjson").mkdir(); (tmp_path / "badjson/metrics.json").write_text('{"status": ')
    (tmp_path / "p.json").write_text('{"camera_angle_x": 0.7, "frames": []}')
    (tmp_path / "nocsvrows/logs").mkdir(parents=True); (tmp_path / "nocsvrows/logs/metrics.csv").write_text("step,train/loss\n1,0.5\n")
    cap = simulated_captures["blender"].parent
    args = [a.replace("{tmp}", str(tmp_path)).replace("{cap}", str(cap)) for a in args]
    log = os.environ["NERF_LAB_REPORTED_ERRORS"]; before = open(log).read().count("\n")
    extra = [f"hydra.run.dir={tmp_path}/r", f"hydra.sweep.dir={tmp_path}/s"] if args[0] == "train.py" else []
    status, err = run_command_line([*args, *extra], capsys)
    sites = [json.loads(l)["site"] for l in open(log).read().splitlines()[before:]]
    print("\n@@", status, args, "->", (err.strip().splitlines() or [""])[-1][:300], sites, "TB" if "Traceback" in err else "", file=sys.__stdout__)
