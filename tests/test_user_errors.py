"""User errors through the command line, one case each: ``python train.py ...`` (and the other commands) with
one mistake is one line ``error: <message>`` on stderr, exit status 2, no traceback, nothing trained. The
cases run in this process (:func:`conftest.run_command_line`: ``sys.argv`` to the same one-line handler as a
shell's process, without seconds of imports each); together with the other tests' cases they reach every user
error of the package (``tests/test_user_error_walk.py``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pytest
from conftest import reader_error, run_command_line


@dataclass
class Case:
    """``command`` and the expected message, ``{tmp}`` standing for the test's tmp dir."""

    name: str
    command: list[str]
    message: str
    files: dict[str, str] = field(default_factory=dict)  # {relative path: text} written before the command

    def prepared(self, tmp: Path) -> tuple[list[str], str]:
        for relative, text in self.files.items():
            path = tmp / relative
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
        fill = lambda s: s.replace("{tmp}", str(tmp))  # noqa: E731
        return [fill(a) for a in self.command], fill(self.message)


#: A run dir as far as resuming reads it before loading: its recipe and a checkpoint file.
FAKE_RUN = {"run/.hydra/config.yaml": "seed: 0\n", "run/checkpoints/last.ckpt": "not read before the check\n"}
#: A poses file of one view (what nerf_lab.tools.render reads before the run).
POSES = '{"camera_angle_x": 0.7, "w": 8, "h": 8, "frames": [{"transform_matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 4], [0, 0, 0, 1]]}]}'
#: A finished run's metrics.json that says it failed (what the resolvers read).
FAILED_RUN = {"failed/metrics.json": '{"status": "failed", "error": "out of memory", "config": {}}\n'}

CASES = [
    # resuming
    Case("resume: no checkpoint", ["train.py", "ckpt_path={tmp}/gone.ckpt"], "ckpt_path: no checkpoint at {tmp}/gone.ckpt"),
    Case("resume: a checkpoint outside a run dir", ["train.py", "ckpt_path={tmp}/saved/lone.ckpt"],
         "ckpt_path: {tmp}/saved/lone.ckpt is not inside a run dir (no {tmp}/.hydra/config.yaml)", {"saved/lone.ckpt": "x"}),
    Case("resume: a group override", ["train.py", "ckpt_path={tmp}/run/checkpoints/last.ckpt", "loss=huber"],
         "ckpt_path: a resumed run keeps its config; group overrides ['loss=huber'] are not allowed", FAKE_RUN),
    # the sweep's own values, resolved before any job starts
    Case("seeds=0", ["train.py", "-m", "experiment=loss_zoo", "seeds=0"], "seeds must be a whole number >= 1, got 0"),
    Case("seeds=two", ["train.py", "-m", "experiment=loss_zoo", "seeds=two"], "seeds must be a whole number >= 1, got 'two'"),
    # the trainer, the schedule, the system
    Case("max_time", ["train.py", "trainer.max_time=abc"], "trainer.max_time must be DD:HH:MM:SS, got 'abc'"),
    Case("last_interval", ["train.py", "model.last_interval=foo"], "model.last_interval must be 'infinite' or 'far', got 'foo'"),
    Case("scheduler_interval", ["train.py", "system.scheduler_interval=foo"],
         "system.scheduler_interval must be 'step' or 'epoch', got 'foo'"),
    Case("max_skipped_in_row", ["train.py", "system.max_skipped_in_row=0"], "system.max_skipped_in_row must be >= 1, got 0"),
    Case("onednn_cache", ["train.py", "onednn_cache=-1"], "onednn_cache=-1: expected a whole number >= 0 or null"),
    Case("occupancy_compile", ["train.py", "model=hashgrid", "system.model.occupancy_grid.compile=sometimes"],
         "system.model.occupancy_grid.compile='sometimes': expected true, false or auto"),
    Case("video_fps", ["train.py", "system.video_fps=0"], "system.video_fps must be a number > 0 (frames per second), got 0"),
    Case("video_quality", ["train.py", "system.video_quality=11"],
         "system.video_quality must be a number from 0 to 10 (video quality, 10 best), got 11"),
    Case("warmup", ["train.py", "scheduler.warmup_steps=-1"],
         "scheduler: need warmup_steps >= 0 and 0 < warmup_start_ratio <= 1, got -1, 0.01"),
    Case("occupancy without its grid", ["train.py", "model.occupancy=true", "system.model.occupancy_grid=null"],
         "model.occupancy=true needs system.model.occupancy_grid (conf/system/default.yaml)"),
    Case("threads", ["train.py", "threads=0"], "threads=0: expected auto or a whole number >= 1"),
    Case("collapse guard remedies", ["train.py", "callbacks.collapse_guard.remedies=[foo]"],
         "callbacks.collapse_guard.remedies: unknown ['foo']; the remedies are ['mse_startup', 'longer_startup', "
         "'lower_lr', 'next_seed']"),
    Case("collapse guard patience", ["train.py", "callbacks.collapse_guard.patience=0"],
         "callbacks.collapse_guard: check_every, probe_rays and patience must be >= 1, max_restarts >= 0"),
    # DDP
    Case("DDP with patches", ["train.py", "trainer=ddp", "trainer.devices=2", "loss=ssim", "data.batch_mode=patches"],
         "data.batch_mode=patches is not supported with 2 DDP processes (each would draw the same patches); use "
         "data.batch_mode=rays or trainer.devices=1"),
    # distillation
    Case("distill without a teacher", ["train.py", "distill=teacher"],
         "distill=teacher needs distill.teacher=<a teacher run dir or its .ckpt>"),
    Case("distill novel_views", ["train.py", "distill=teacher", "distill.teacher={tmp}/run", "distill.novel_views=-1"],
         "distill.novel_views must be an integer >= 0, got -1"),
    Case("distill skip_empty_below", ["train.py", "distill=teacher", "distill.teacher={tmp}/run",
                                      "distill.skip_empty_below=2"], "distill.skip_empty_below must be in [0, 1), got 2"),
    Case("distill all weights 0", ["train.py", "distill=teacher", "distill.teacher={tmp}/run", "distill.objective.gt_weight=0",
                                   "distill.objective.teacher_rgb=0", "distill.objective.teacher_novel_rgb=0"],
         "distill: every loss weight is 0 (gt_weight, teacher_rgb, ...): nothing to train on"),
    Case("distill weight", ["train.py", "distill=teacher", "distill.teacher={tmp}/run", "distill.objective.teacher_rgb=-1"],
         "distill.teacher_rgb must be a finite number >= 0, got -1"),
    Case("distill novel_fraction", ["train.py", "distill=teacher", "distill.teacher={tmp}/run", "distill.novel_fraction=1"],
         "distill.novel_fraction must be in [0, 1), got 1"),
    # preprocessing, data
    Case("contrast bias_scale", ["train.py", "preprocess=contrast", "preprocess.bias_scale=0"],
         "preprocess.bias_scale must be > 0, got 0"),
    Case("a capture without its dir", ["train.py", "data=llff"],
         "a real capture's reader (data=llff, colmap, nerfstudio) needs data.root, the capture's dir"),
    Case("data.root and data.scene", ["train.py", "data.root={tmp}"],
         "give exactly one of data.root (a scene dir) or data.scene (a simulated scene)"),
    Case("contrast gain", ["train.py", "preprocess=contrast", "preprocess.gain=0"], "preprocess.gain must be > 0, got 0"),
    Case("contrast gain nan", ["train.py", "preprocess=contrast", "preprocess.gain=.nan"],
         "preprocess.gain must be a finite number, got '.nan'"),
    Case("contrast evaluate_in", ["train.py", "preprocess=contrast", "preprocess.evaluate_in=foo"],
         "preprocess.evaluate_in must be one of original, enhanced, got 'foo'"),
    Case("contrast that clips every pixel", ["train.py", "preprocess=contrast", "preprocess.gain=100", "preprocess.bias=5"],
         "preprocess.gain=100.0, preprocess.bias=5.0 (bias_scale 1.0) clips every pixel of the training images"),
    Case("a batch larger than the scene", ["train.py", "data.batch_size=100000000"],
         "data.batch_size=100000000: expected at most the 409600 training rays (100 views of 64x64 pixels); lower it "
         "or raise data.resolution"),
    Case("a patch larger than the images", ["train.py", "loss=ssim", "data.batch_mode=patches", "data.patch_size=1000"],
         "data.patch_size=1000: expected at most 64, the training images' smaller side (64x64 pixels); lower it or "
         "raise data.resolution"),
    Case("threads=abc", ["train.py", "threads=abc"], "threads=abc: expected auto or a whole number >= 1"),
    Case("joblib n_jobs=0", ["train.py", "-m", "hydra/launcher=joblib", "hydra.launcher.n_jobs=0", "seed=0,1"],
         "hydra.launcher.n_jobs=0: expected a number of parallel jobs >= 1, or -1 (all cores), -2 (all but one), ..."),
    Case("auto near for a scene dir", ["train.py", "data=blender", "data.root={tmp}", "data.near=auto"],
         "data.near=auto needs a simulated scene (data.scene); set it for data.root"),
    Case("the wall time of a run that is not there", ["train.py", "trainer.max_time=${nerf_lab.train_wall_time:{tmp}/nowhere}"],
         "{tmp}/nowhere: no metrics.json (has that run finished?)"),
    Case("the wall time of a failed run", ["train.py", "trainer.max_time=${nerf_lab.train_wall_time:{tmp}/failed}"],
         "{tmp}/failed/metrics.json: that run failed (out of memory)", FAILED_RUN),
    Case("a report over a broken metrics.json", ["-m", "nerf_lab.tools.report", "{tmp}/broken", "--table"],
         "{tmp}/broken/metrics.json: not valid JSON (Expecting value: line 1 column 12 (char 11))",
         {"broken/metrics.json": '{"status": '}),
    Case("a report over a record that does not fit the schema", ["-m", "nerf_lab.tools.report", "{tmp}/odd", "--table"],
         "{tmp}/odd/metrics.json: not a nerf_lab run record (status: expected one of ok, stopped, interrupted, "
         "failed, found 'done')", {"odd/metrics.json": '{"status": "done"}'}),
    Case("curves of a run without validation rows", ["-m", "nerf_lab.tools.report.curves", "{tmp}/run"],
         "{tmp}/run/logs/metrics.csv: no validation rows with val/psnr and time/train_step_s",
         {"run/logs/metrics.csv": "step,train/loss\n1,0.5\n"}),
    Case("a data check option the reader lacks", ["-m", "nerf_lab.tools.check_data", "llff", "{tmp}", "foo=1"],
         "foo=1: expected option=value with option one of factor, llffhold, bd_factor, recentre, resolution (the llff "
         "reader's)"),
    Case("a data check background", ["-m", "nerf_lab.tools.check_data", "blender", "{tmp}", "background=[2,0,0]"],
         "background=[2, 0, 0]: expected [r, g, b], 3 numbers in [0, 1]"),
    Case("a data check dir option that is no name", ["-m", "nerf_lab.tools.check_data", "colmap", "{tmp}", "images_dir=[1]"],
         "data.reader.images_dir must be a dir name, got [1]"),
    Case("a data check whole-number option", ["-m", "nerf_lab.tools.check_data", "colmap", "{tmp}", "llffhold=1.5"],
         "data.llffhold must be a whole number >= 0, got 1.5"),
    # the simulator
    Case("simulate: an unknown spec key", ["-m", "nerf_lab.tools.simulate", "out={tmp}/sim", "+scene.colour=1"],
         "invalid scene spec: unknown key 'colour' in scene spec (allowed: name, description, seed, effects, ambient, "
         "background, objects, lights, cameras, media, noise, antialiasing, volume)"),
    Case("simulate: a bad value", ["-m", "nerf_lab.tools.simulate", "out={tmp}/sim", "scene.cameras.views.train=-1"],
         "invalid scene spec: cameras.views.train: must be >= 0, got -1"),
    # rendering a saved run
    Case("render: a checkpoint that is not there", ["-m", "nerf_lab.tools.render", "{tmp}/x.ckpt", "{tmp}/poses.json"],
         "{tmp}/x.ckpt: no such checkpoint", {"poses.json": POSES}),
    Case("render: a dir that is not a run", ["-m", "nerf_lab.tools.render", "{tmp}/empty", "{tmp}/poses.json"],
         "{tmp}/empty is not a run dir: no .hydra/config.yaml",
         {"poses.json": POSES, "empty/notes.txt": "x"}),
    Case("render: --fps 0", ["-m", "nerf_lab.tools.render", "{tmp}/run", "--path", "orbit", "--video", "--fps", "0"],
         "--fps must be a number > 0 (frames per second), got 0.0"),
    Case("render: --quality 11", ["-m", "nerf_lab.tools.render", "{tmp}/run", "{tmp}/poses.json", "--video", "--quality",
                                  "11"], "--quality must be a number from 0 to 10 (video quality, 10 best), got 11.0",
         {"poses.json": POSES}),
    # the viewer
    Case("view: a preview too small", ["-m", "nerf_lab.tools.view", "{tmp}/run", "--preview-size", "4"],
         "the viewer's preview size must be a whole number of pixels >= 8, got 4"),
    Case("view: an address not of this machine", ["-m", "nerf_lab.tools.view", "{tmp}/run", "--host", "203.0.113.9"],
         "the viewer cannot listen on 203.0.113.9: Cannot assign requested address"),
    Case("precrop_frac", ["train.py", "data.precrop_frac=0"],
         "need data.precrop_steps >= 0 (or auto), 0 < data.precrop_frac <= 1 and data.precrop_seconds > 0 or null, "
         "got 500, 0, None"),
]


@pytest.mark.parametrize("case", [pytest.param(c, marks=pytest.mark.records_by_hand)  # records made to be refused
                                  if any(f.endswith("metrics.json") for f in c.files) else c for c in CASES],
                         ids=[c.name for c in CASES])
def test_a_user_error_is_one_line_and_exit_status_2(case, tmp_path, capsys, scene_cache):
    command, message = case.prepared(tmp_path)
    if command[0] == "train.py":
        command += [f"hydra.run.dir={tmp_path}/out", f"hydra.sweep.dir={tmp_path}/sweep"]
    status, err = run_command_line(command, capsys)
    assert status == 2, err[-3000:]
    assert "Traceback" not in err, err[-3000:]
    assert err.splitlines()[-1] == f"error: {message}"
    assert not (tmp_path / "out" / "metrics.json").exists() and not (tmp_path / "sweep").exists()


# ------------------------------------------------------------------------------ errors about a saved run

@pytest.fixture(scope="module")
def saved_run(tmp_path_factory, scene_cache) -> Path:
    """A tiny trained run of the default scene (recipe, checkpoints/last.ckpt): what nerf_lab.tools.render, a
    resumed run and a distillation read."""
    from conftest import TINY, run_with_recipe

    out = tmp_path_factory.mktemp("saved") / "run"
    run_with_recipe([*TINY, "trainer.max_steps=2", "system.model.lpips_nets=[]", "system.turntable_frames=0"], out,
                    scene_cache)
    return out


def _checkpoint(path: Path, contents) -> Path:
    import torch

    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(contents, path)
    return path


def _copy_run(run: Path, to: Path) -> Path:
    import shutil

    shutil.copytree(run / ".hydra", to / ".hydra")
    (to / "checkpoints").mkdir()
    return to


@pytest.fixture(scope="module")
def saved_run_cases(saved_run, tmp_path_factory) -> dict[str, tuple[list[str], str]]:
    """{name: (command, message)} for mistakes made with the saved run, their files made once."""
    import torch

    run, tmp = saved_run, tmp_path_factory.mktemp("saved_run_cases")
    state = torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)["state_dict"]
    (tmp / "poses.json").write_text(POSES)
    listed = _copy_run(run, tmp / "listed")
    _checkpoint(listed / "checkpoints" / "last.ckpt", [1, 2, 3])
    mapped = _copy_run(run, tmp / "mapped")
    _checkpoint(mapped / "checkpoints" / "last.ckpt", {"state_dict": [1]})
    other = _copy_run(run, tmp / "other")
    _checkpoint(other / "checkpoints" / "last.ckpt", {"state_dict": {"field.weight": torch.zeros(2)}})
    unreadable = _copy_run(run, tmp / "unreadable")
    (unreadable / "checkpoints" / "last.ckpt").symlink_to("/proc/self/mem")  # a file whose read fails, even as root
    weights_only = _checkpoint(_copy_run(run, tmp / "weights") / "checkpoints" / "w.ckpt", {"state_dict": state})
    mismatched = _checkpoint(_copy_run(run, tmp / "mismatched") / "checkpoints" / "m.ckpt",
                             {"state_dict": {"field.weight": torch.zeros(2)}, "optimizer_states": [{}], "global_step": 2,
                              "loops": {}, "lr_schedulers": []})
    render = ["-m", "nerf_lab.tools.render"]
    cases = [
        ("render: --path spiral of an object scene", [*render, str(run), "--path", "spiral", "--frames", "2"],
         "--path spiral is LLFF's path for a forward-facing capture (data=llff, colmap or nerfstudio); use --path "
         "orbit for this run's scene"),
        ("render: a checkpoint holding a list", [*render, str(listed), str(tmp / "poses.json")],
         f"{listed / 'checkpoints' / 'last.ckpt'}: not a Lightning checkpoint (expected a dict with 'state_dict', "
         "found a list)"),
        ("render: a state_dict that is not a mapping", [*render, str(mapped), str(tmp / "poses.json")],
         f"{mapped / 'checkpoints' / 'last.ckpt'}: not a Lightning checkpoint (expected 'state_dict' to map names to "
         "tensors, found a list)"),
        ("render: weights of another model", [*render, str(other), str(tmp / "poses.json")],
         f"{other / 'checkpoints' / 'last.ckpt'} does not fit its run's config: "),
        ("render: an unreadable checkpoint", [*render, str(unreadable), str(tmp / "poses.json")],
         f"{unreadable / 'checkpoints' / 'last.ckpt'}: cannot read the checkpoint ("),
        ("resume: a weights-only checkpoint", ["train.py", f"ckpt_path={weights_only}"],
         f"ckpt_path={weights_only}: holds weights only (no optimizer_states/global_step)"),
        ("resume: a checkpoint of another model", ["train.py", f"ckpt_path={mismatched}"],
         f"ckpt_path={mismatched} does not fit the resumed run's config: "),
        ("distill: a teacher of another scene", ["train.py", "model=small", "distill=teacher", f"distill.teacher={run}",
                                                 "data.scene=thin"],
         f"teacher {run} trained on another scene than this run: the simulated scenes differ (spec hash "),
        ("bench_unbounded: a run not on a simulated capture", ["-m", "nerf_lab.tools.bench_unbounded", str(run), "--scene",
                                                                str(tmp)],
         f"{run}: its test views ("),
        ("DDP with novel rays", ["train.py", "model=small", "trainer=ddp", "trainer.devices=2", "distill=teacher",
                                 f"distill.teacher={run}"],
         "distill.novel_fraction=0.25 is not supported with 2 DDP processes (each would draw the same novel rays); "
         "use distill.novel_fraction=0 or trainer.devices=1"),
    ]
    assert [name for name, _, _ in cases] == SAVED_RUN_CASES
    return {name: (command, message) for name, command, message in cases}


SAVED_RUN_CASES = ["render: --path spiral of an object scene", "render: a checkpoint holding a list",
                   "render: a state_dict that is not a mapping", "render: weights of another model",
                   "render: an unreadable checkpoint", "resume: a weights-only checkpoint",
                   "resume: a checkpoint of another model", "distill: a teacher of another scene",
                   "bench_unbounded: a run not on a simulated capture", "DDP with novel rays"]


@pytest.mark.parametrize("name", SAVED_RUN_CASES)
def test_a_mistake_with_a_saved_run_is_one_line(name, saved_run_cases, tmp_path, capsys):
    command, message = saved_run_cases[name]
    if command[0] == "train.py":
        command = [*command, f"hydra.run.dir={tmp_path}/out"]
    status, err = run_command_line(command, capsys)
    assert status == 2, err[-3000:]
    assert "Traceback" not in err, err[-3000:]
    assert err.splitlines()[-1].startswith(f"error: {message}"), err.splitlines()[-1]


def test_a_run_dir_another_process_is_writing_is_one_line(tmp_path, capsys, scene_cache):
    """Two runs started in one dir (a sweep whose dir names hold only seconds): the second is one line. The
    first's claim is an flock on ``<run dir>/.run.lock``, held here."""
    import fcntl
    import os

    out = tmp_path / "out"
    out.mkdir()
    lock = os.open(out / ".run.lock", os.O_CREAT | os.O_RDWR, 0o644)
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        status, err = run_command_line(["train.py", f"hydra.run.dir={out}"], capsys)
    finally:
        os.close(lock)
    assert status == 2, err[-3000:]
    assert err.splitlines()[-1] == (f"error: paths.output_dir={out}: another running process is writing this run dir "
                                    "(two runs started at the same moment?); expected a dir of its own: start again, "
                                    "or give hydra.run.dir=...")
    assert not (out / "metrics.json").exists()


# ------------------------------------------------------- constructor guards the config checks reach first

#: A constructor's own argument check (for Python callers) that ``check_values`` reaches first from the
#: command line: the walk counts the command below for it, which must end in check_values' one line
#: (``nerf_lab/training/config_checks.py``), never in the constructor's.
PRE_CHECKED = {
    "nerf_lab/engine/losses.py HuberLoss.__init__ #1": ["loss=huber", "loss.delta=0"],
    "nerf_lab/engine/losses.py SSIMLoss.__init__ #1": ["loss=ssim", "loss.window=4"],
    "nerf_lab/engine/losses.py SSIMLoss.__init__ #2": ["loss=ssim", "loss.sigma=0"],
    "nerf_lab/engine/losses.py SSIMLoss.__init__ #3": ["loss=ssim", "loss.mse_weight=2"],
    "nerf_lab/engine/fields.py NeRFField.__init__ #1": ["model.field.depth=0"],
    "nerf_lab/engine/fields.py NeRFField.__init__ #2": ["model.field.skips=[5]"],
    "nerf_lab/engine/fields.py NeRFField.__init__ #3": ["model.field.density_activation=tanh"],
    "nerf_lab/engine/fields.py HashGridField.__init__ #1": ["model=hashgrid", "model.field.width=0"],
    "nerf_lab/engine/fields.py HashGridField.__init__ #2": ["model=hashgrid", "model.field.geo_features=0",
                                                     "model.field.use_viewdirs=false"],
    "nerf_lab/engine/hashgrid.py level_resolutions #1": ["model=hashgrid", "model.field.n_levels=0"],
    "nerf_lab/engine/hashgrid.py HashEncoding.__init__ #1": ["model=hashgrid", "model.field.compile=yes"],
    "nerf_lab/engine/hashgrid.py HashEncoding.__init__ #2": ["model=hashgrid", "model.field.n_features=0"],
    "nerf_lab/engine/hashgrid.py HashEncoding.__init__ #3": ["model=hashgrid", "model.field.method=foo"],
    "nerf_lab/data/datamodule.py NeRFDataModule.__init__ #2": ["data.batch_mode=foo"],
    "nerf_lab/engine/voxels.py checked_levels #1": ["model=voxels", "model.field.levels=[[4,4,1]]"],
    "nerf_lab/engine/fields.py VoxelGridField.__init__ #1": ["model=voxels", "model.field.sh_degree=4"],
    "nerf_lab/engine/fields.py VoxelGridField.__init__ #2": ["model=voxels", "model.field.tv_vertices=0"],
    "nerf_lab/training/viewer.py check_view_options #2": ["callbacks.viewer.enabled=true",
                                                           "callbacks.viewer.settle_seconds=-1"],
    "nerf_lab/training/viewer.py LiveViewer.__init__ #1": ["callbacks.viewer.enabled=true", "callbacks.viewer.max_share=0"],
    "nerf_lab/training/system.py NeRFSystem.__init__ #3": ["system.micro_batch_samples=0"],
}


@pytest.mark.parametrize("site", sorted(PRE_CHECKED))
def test_a_constructor_guard_is_reached_by_the_config_checks_first(site, tmp_path, capsys):
    import json
    import os

    from nerf_lab.errors import REPORTED_ERRORS_ENV

    log = Path(os.environ[REPORTED_ERRORS_ENV])
    before = len(log.read_text().splitlines())
    status, err = run_command_line(["train.py", *PRE_CHECKED[site], f"hydra.run.dir={tmp_path}/out"], capsys)
    assert status == 2 and err.startswith("error: ") and err.count("\n") == 1, err[-3000:]
    reported = [json.loads(line)["site"] for line in log.read_text().splitlines()[before:]]
    assert reported and all(s.startswith("nerf_lab/training/config_checks.py:") for s in reported), reported


# ---------------------------------------------------------------------- a simulated capture, mistreated

def test_a_capture_whose_train_split_is_empty_is_one_line(simulated_captures, capsys):
    root = simulated_captures["forward_llff"]
    message = reader_error("llff", root, "llffhold=1", capsys=capsys)
    assert message == (f"{root / 'poses_bounds.npy'}: the 'train' split is empty: with data.llffhold=k every k-th "
                       "view is held out; 12 views in all")


def test_an_llff_image_of_another_size_than_the_first_is_one_line(simulated_captures, tmp_path, capsys):
    """LLFF's reader takes the size from one image's header; the others are checked as their pixels load."""
    import shutil

    from PIL import Image

    root = Path(shutil.copytree(simulated_captures["forward_llff"], tmp_path / "llff"))
    images = sorted(next(p for p in root.iterdir() if p.is_dir() and p.name.startswith("images")).iterdir())
    Image.open(images[3]).resize((12, 12)).save(images[3])
    message = reader_error("llff", root, capsys=capsys)
    assert message == (f"{root / 'poses_bounds.npy'}: view 3: image {images[3]} is 12x12 pixels, expected 16x16 like "
                       "the capture's other images")


def test_a_bad_scene_type_for_a_capture_is_one_line(simulated_captures, tmp_path, capsys):
    status, err = run_command_line(["train.py", "data=llff", f"data.root={simulated_captures['forward_llff']}",
                                    "data.scene_type=foo", f"hydra.run.dir={tmp_path}/out"], capsys)
    assert status == 2 and err.splitlines()[-1] == (
        "error: data.scene_type must be auto or one of forward, 360, object, got 'foo'"), err[-3000:]


def test_a_bad_working_width_for_a_scene_dir_is_one_line(simulated_captures, capsys):
    assert reader_error("blender", simulated_captures["blender"], "resolution=0", capsys=capsys) == (
        "data.resolution must be a width in pixels, a whole number >= 1 or null, got 0")


def test_a_scene_spec_that_is_not_a_mapping_is_one_line(tmp_path, capsys):
    spec = tmp_path / "listed.yaml"
    spec.write_text("- a\n- b\n")
    status, err = run_command_line(["train.py", f"data.scene={spec}", f"hydra.run.dir={tmp_path}/out"], capsys)
    assert status == 2, err[-3000:]
    assert err.splitlines()[-1] == "error: scene spec must be a mapping, got list", err[-3000:]
