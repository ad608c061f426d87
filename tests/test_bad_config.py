"""Bad config values, bad checkpoints and unwritable output: one line naming the key (or file), its value
and what was expected, before anything trains."""

from __future__ import annotations

import errno
import json
import os
import random
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from conftest import CONF_DIR, ROOT, TINY, compose_train
from omegaconf import OmegaConf

from nerf_lab.tools.user_errors import exit_on_user_error
from nerf_lab.training.config_checks import check_config, check_data, check_output_dir, check_values, source_key
from nerf_lab.errors import UserInputError
from nerf_lab.files import write_json
from nerf_lab.training.run import derive_settings, resume_config, train
from nerf_lab.training.saved_runs import load_system, resolve_checkpoint


def random_bytes(n: int, seed: int = 0) -> bytes:
    return random.Random(seed).randbytes(n)


def one_line(err: pytest.ExceptionInfo) -> str:
    message = str(err.value)
    assert message and "\n" not in message
    return message


def tiny(tmp_path: Path, *overrides: str):
    return derive_settings(compose_train([*TINY, *overrides], tmp_path / "run"))


def cli(args: list[str], cwd: Path, cache: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    env["NERF_LAB_CACHE"] = str(cache)
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


@pytest.fixture
def nothing_built(monkeypatch):
    """Fails the test if anything is instantiated (data module, system, trainer)."""
    import hydra

    def refuse(*args, **kwargs):
        raise AssertionError("something was built before the bad value was reported")

    monkeypatch.setattr(hydra.utils, "instantiate", refuse)


# ------------------------------------------------------------------------------------------ config values

def choices_of(group: str) -> str:
    return ", ".join(sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml")))


UNKNOWN_GROUP_OPTIONS = [
    (["loss=l1"], "loss=l1: expected one of huber, log_cosh, mse, ssim (conf/loss/)"),
    (["experiment=nosuch"], f"experiment=nosuch: expected one of {choices_of('experiment')} (conf/experiment/)"),
    (["model=nosuch", "data.root=a.b"], f"model=nosuch: expected one of {choices_of('model')} (conf/model/)"),
    # a sweep: the bad choice among good ones; every bad group in the one line
    (["-m", "loss=mse,l1", "scheduler=nosuch"], "loss=l1: expected one of huber, log_cosh, mse, ssim (conf/loss/); "
     f"scheduler=nosuch: expected one of {choices_of('scheduler')} (conf/scheduler/)"),
]


@pytest.mark.parametrize(("args", "message"), UNKNOWN_GROUP_OPTIONS, ids=[" ".join(a) for a, _ in UNKNOWN_GROUP_OPTIONS])
def test_an_unknown_group_option_is_one_line_listing_the_choices(args, message, tmp_path, scene_cache):
    done = cli(["train.py", *args, f"hydra.run.dir={tmp_path / 'r'}", f"hydra.sweep.dir={tmp_path / 's'}"],
               ROOT, scene_cache)
    assert done.returncode == 2, done.stderr[-3000:]
    assert done.stderr == f"error: {message}\n"  # one line, no traceback, not Hydra's search path
    assert not (tmp_path / "r").exists() and not (tmp_path / "s").exists()


def test_simulate_with_an_unknown_scene_is_one_line(tmp_path, scene_cache):
    done = cli(["-m", "nerf_lab.tools.simulate", "scene=nosuch", f"out={tmp_path / 'out'}"], ROOT, scene_cache)
    assert done.returncode == 2, done.stderr[-3000:]
    assert done.stderr == f"error: scene=nosuch: expected one of {choices_of('scene')} (conf/scene/)\n"
    assert not (tmp_path / "out").exists()


def test_only_plain_group_choices_are_checked_before_hydra():
    from nerf_lab.tools.user_errors import check_group_choices

    passed = [["loss=huber", "experiment=quick", "contrast_case=gain0.3", "budget_setting=fast,hashgrid"],
              ["+loss=l1"], ["++loss=l1"], ["~loss"], ["~loss=l1"], ["hydra/launcher=nosuch"], ["loss@system.x=l1"],
              ["data.root=/a/b.c", "model.field.width=8", "seed=3"], ["loss=choice(mse,l1)"], ["loss='l1'"],
              ["experiment=null"], ["loss="], ["hydra=nosuch"],
              ["-cn", "loss=l1"], ["--cfg", "job", "model=small"],  # a flag's value is not an override
              ["-cd", "/elsewhere", "loss=l1"], ["--config-dir=/elsewhere", "loss=l1"],
              ["hydra.searchpath=[file:///x]", "loss=l1"]]  # other config dirs: left to Hydra
    for argv in passed:
        check_group_choices(argv, CONF_DIR)
    for argv in (["loss=l1"], ["-m", "loss=l1,mse"], ["--cfg", "job", "loss=l1"], ["-m", "seed=0", "loss=l1"]):
        with pytest.raises(UserInputError, match=r"^loss=l1: expected one of huber, log_cosh, mse, ssim \(conf/loss/\)$"):
            check_group_choices(argv, CONF_DIR)


BAD_VALUES = [
    (["model.n_coarse=0"], "model.n_coarse=0: expected a whole number >= 1"),
    (["model.n_coarse=-4"], "model.n_coarse=-4: expected a whole number >= 1"),
    (["model.n_coarse=8.5"], "model.n_coarse=8.5: expected a whole number >= 1"),
    (["model.n_fine=0"], "model.n_fine=0: expected a whole number >= 1 (0 leaves the fine field untrained"),
    (["model.field.width=0"], "model.field.width=0: expected a whole number >= 1"),
    (["model.field.depth=-1"], "model.field.depth=-1: expected a whole number >= 1"),
    # model=fast has its own coarse field; model=small's coarse field is ${model.field}
    (["model=fast", "model.coarse_field.width=0"], "model.coarse_field.width=0: expected a whole number >= 1"),
    (["model=fast", "model.coarse_field.depth=0"], "model.coarse_field.depth=0: expected a whole number >= 1"),
    (["model.micro_batch=0"], "model.micro_batch=0: expected a whole number >= 1"),
    (["callbacks.freed_memory.every_n_steps=0"], "callbacks.freed_memory.every_n_steps=0: expected a whole number >= 1"),
    (["system.micro_batch_samples=-1"], "system.micro_batch_samples=-1: expected a whole number >= 1"),
    (["system.model.n_coarse=0"], "system.model.n_coarse=0: expected a whole number >= 1"),  # set where it is used
    (["trainer.max_steps=0"], "trainer.max_steps=0: expected a whole number >= 1 (-1, no step limit, only beside"),
    (["trainer.max_steps=-1"], "trainer.max_steps=-1: expected a whole number >= 1 (-1, no step limit, only beside"),
    (["trainer.max_steps=-1", "trainer.max_time=00:00:01:00"],  # the exponential decay needs a step count
     "trainer.max_steps=-1: expected a whole number >= 1 (the lr schedule decays over trainer.max_steps steps"),
    (["data.batch_size=0"], "data.batch_size=0: expected a whole number >= 1"),
    (["data.resolution=-3"], "data.resolution=-3: expected null (the data's own size) or a whole number"),
    (["data.near=5.0", "data.far=3.0"], "data.near=5.0: expected less than data.far=3.0"),
    (["data.near=4.0", "data.far=4.0"], "data.near=4.0: expected less than data.far=4.0"),
    (["data.near=-1.0"], "data.near=-1.0: expected a number >= 0"),
    (["model.lr=0"], "model.lr=0: expected a finite number > 0"),
    (["model.lr=-0.001"], "model.lr=-0.001: expected a finite number > 0"),
    (["model.lr=abc"], "model.lr='abc': expected a finite number > 0"),
    (["model.lr=nan"], "model.lr=nan: expected a finite number"),
    (["data.far=inf"], "data.far=inf: expected a finite number"),
    (["loss=ssim", "data.patch_size=0"], "data.patch_size=0: expected a whole number >= 1"),
    (["data.batch_mode=pixels"], "data.batch_mode='pixels': expected 'rays' or 'patches'"),
    (["model.aabb=[0,0,0,1,1]"], "model.aabb=[0, 0, 0, 1, 1]: expected auto or [x_min, y_min, z_min, x_max"),
    (["model.aabb=[0,0,0,1,0,1]"], "model.aabb=[0, 0, 0, 1, 0, 1]: expected auto or [x_min"),
    (["model.occupancy=true", "system.model.occupancy_grid.resolution=0"],
     "system.model.occupancy_grid.resolution=0: expected a whole number >= 1"),
    (["model.occupancy=true", "system.model.occupancy_grid.decay=1.5"], "system.model.occupancy_grid.decay=1.5: expected in (0, 1]"),
    (["model=hashgrid", "model.field.log2_table_size=40"], "model.field.log2_table_size=40: expected a whole number in 1..30"),
    # what the losses' constructors refuse
    (["loss=huber", "loss.delta=0"], "loss.delta=0: expected a finite number > 0"),
    (["loss=huber", "loss.delta=-0.5"], "loss.delta=-0.5: expected a finite number > 0"),
    (["loss=ssim", "loss.window=4"], "loss.window=4: expected an odd whole number >= 1"),
    (["loss=ssim", "loss.window=0"], "loss.window=0: expected an odd whole number >= 1"),
    (["loss=ssim", "loss.window=21"], "loss.window=21: expected at most data.patch_size=8 (the SSIM window lies inside a patch)"),
    (["loss=ssim", "loss.sigma=0"], "loss.sigma=0: expected a finite number > 0"),
    (["loss=ssim", "loss.mse_weight=1.5"], "loss.mse_weight=1.5: expected a number in [0, 1]"),
    (["loss=ssim", "loss.mse_weight=-0.1"], "loss.mse_weight=-0.1: expected a number in [0, 1]"),
    # what NeRFField refuses (model=small: depth 2)
    (["model.field.skips=[2]"], "model.field.skips=[2]: expected a list of layers in 1..1 (depth 2)"),
    (["model.field.skips=[0]"], "model.field.skips=[0]: expected a list of layers in 1..1 (depth 2)"),
    (["model=fast", "model.coarse_field.skips=[2]"], "model.coarse_field.skips=[2]: expected a list of layers in 1..1"),
    (["model.field.depth=1", "model.field.skips=[1]"], "model.field.skips=[1]: expected [] (a field of depth 1 has no layer"),
    (["model.field.density_activation=tanh"], "model.field.density_activation='tanh': expected 'relu' or 'softplus'"),
    (["model.field.pos_freqs=-1"], "model.field.pos_freqs=-1: expected a whole number >= 0"),
    # what the hash-grid field and its encoding refuse
    (["model=hashgrid", "model.field.n_levels=0"], "model.field.n_levels=0: expected a whole number >= 1"),
    (["model=hashgrid", "model.field.n_features=0"], "model.field.n_features=0: expected a whole number >= 1"),
    (["model=hashgrid", "model.field.base_resolution=0"], "model.field.base_resolution=0: expected a whole number >= 1"),
    (["model=hashgrid", "model.field.max_resolution=8"],
     "model.field.max_resolution=8: expected a whole number >= model.field.base_resolution=16"),
    (["model=hashgrid", "model.field.method=gather"], "model.field.method='gather': expected 'index_select' or 'embedding_bag'"),
    (["model=hashgrid", "model.field.width=0"], "model.field.width=0: expected a whole number >= 1"),
    (["model=hashgrid", "model.field.geo_features=-1"], "model.field.geo_features=-1: expected a whole number >= 0"),
    (["model=hashgrid", "model.field.color_layers=0"], "model.field.color_layers=0: expected a whole number >= 1"),
    (["model=hashgrid", "model.field.color_width=0"], "model.field.color_width=0: expected a whole number >= 1"),
    (["model=hashgrid", "model.field.geo_features=0", "model.field.use_viewdirs=false"],
     "model.field.geo_features=0: expected a whole number >= 1 while use_viewdirs is false (the colour needs"),
    (["model=voxels", "model.field.levels=[[4,4,1]]"],
     "model.field.levels=[[4, 4, 1]]: expected a list of [nx, ny, nz] vertex counts, each a whole number >= 2"),
    (["model=voxels", "model.field.levels=[4,4,4]"], "model.field.levels=[4, 4, 4]: expected a list of [nx, ny, nz]"),
    (["model=voxels", "model.field.sh_degree=4"], "model.field.sh_degree=4: expected 0, 1, 2 or 3"),
    (["model=voxels", "model.field.tv_weight=-1"], "model.field.tv_weight=-1: expected a number >= 0"),
    (["model=voxels", "model.field.tv_vertices=0"], "model.field.tv_vertices=0: expected a whole number >= 1"),
    # the background colour
    (["data.background=[2,0,0]"], "data.background=[2, 0, 0]: expected auto or [r, g, b], 3 numbers in [0, 1]"),
    (["data.background=[1,1]"], "data.background=[1, 1]: expected auto or [r, g, b], 3 numbers in [0, 1]"),
    (["data.background=[0,0,0,1]"], "data.background=[0, 0, 0, 1]: expected auto or [r, g, b], 3 numbers in [0, 1]"),
    (["data.background=white"], "data.background='white': expected auto or [r, g, b], 3 numbers in [0, 1]"),
    (["data.background=null"], "data.background=None: expected auto or [r, g, b], 3 numbers in [0, 1]"),
    (["data=blender", "data.root=/some/scene", "data.background=[1,1,-0.5]"],  # no auto for a Blender dir
     "data.background=[1, 1, -0.5]: expected [r, g, b], 3 numbers in [0, 1]"),
    (["system.model.background=[0,0,1.5]"], "system.model.background=[0, 0, 1.5]: expected null (black) or [r, g, b], 3 numbers"),
]


@pytest.mark.parametrize(("overrides", "message"), BAD_VALUES, ids=[" ".join(o) for o, _ in BAD_VALUES])
def test_a_bad_value_names_the_key_its_value_and_what_was_expected(overrides, message, tmp_path):
    cfg = tiny(tmp_path, *overrides)
    with pytest.raises(UserInputError) as err:
        check_values(cfg)
    assert one_line(err).startswith(message), str(err.value)


def test_every_bad_value_is_in_the_one_line_each_once(tmp_path):
    cfg = tiny(tmp_path, "model.n_coarse=0", "data.batch_size=-1", "model.lr=nan")
    with pytest.raises(UserInputError) as err:
        check_values(cfg)
    message = one_line(err)
    # model.n_coarse reaches system.model.n_coarse and model.lr optimizer.lr: each is reported once, as the user set it
    assert message.count("model.n_coarse=0") == 1 and message.count("model.lr=nan") == 1
    assert "data.batch_size=-1" in message and "system." not in message and "optimizer." not in message


def test_legal_edge_values_pass(tmp_path):
    # no fine field: n_fine is not used, 0 is fine
    check_values(tiny(tmp_path, "system.model.fine_field=null", "model.n_fine=0"))
    # no step limit while a time budget ends the run and the lr schedule does not count steps
    check_values(tiny(tmp_path, "trainer.max_steps=-1", "trainer.max_time=00:00:01:00", "scheduler=constant"))
    check_values(tiny(tmp_path, "data.near=0.0", "model.n_coarse=1", "data.batch_size=1"))
    # the edges of the losses', the fields' and the background's ranges
    check_values(tiny(tmp_path, "loss=huber", "loss.delta=0.001"))
    check_values(tiny(tmp_path, "loss=ssim", "loss.window=1", "loss.mse_weight=1.0", "loss.sigma=0.5"))
    check_values(tiny(tmp_path, "loss=ssim", "loss.window=15", "data.patch_size=15"))
    check_values(tiny(tmp_path, "model.field.skips=[1]", "model.field.pos_freqs=0", "model.field.dir_freqs=0"))
    check_values(tiny(tmp_path, "model.field.depth=1", "model.field.skips=[]"))
    check_values(tiny(tmp_path, "data.background=[0,0.5,1]"))
    check_values(tiny(tmp_path, "system.model.background=null"))  # black
    check_values(tiny(tmp_path, "model=hashgrid", "model.field.geo_features=0", "model.field.use_viewdirs=true",
                      "model.field.max_resolution=16", "model.field.method=embedding_bag"))


def test_the_constructors_refuse_bad_arguments_as_user_errors():
    """A bad argument that reaches a loss or field by another path than the checked config (a library
    call, a run's recipe) is still a UserInputError: one line on the command line, not Hydra's traceback."""
    from nerf_lab.engine.fields import HashGridField, NeRFField
    from nerf_lab.engine.hashgrid import HashEncoding
    from nerf_lab.engine.losses import HuberLoss, SSIMLoss

    small = dict(n_levels=2, log2_table_size=8, base_resolution=2, max_resolution=8)
    for build in (lambda: HuberLoss(delta=0), lambda: SSIMLoss(window=4), lambda: SSIMLoss(window=0),
                  lambda: SSIMLoss(sigma=0), lambda: SSIMLoss(mse_weight=1.5),
                  lambda: NeRFField(depth=0), lambda: NeRFField(width=0), lambda: NeRFField(depth=2, skips=[2]),
                  lambda: NeRFField(depth=2, skips=[], density_activation="tanh"),
                  lambda: HashEncoding(**{**small, "n_levels": 0}), lambda: HashEncoding(**{**small, "n_features": 0}),
                  lambda: HashEncoding(**{**small, "log2_table_size": 31}),
                  lambda: HashEncoding(**{**small, "base_resolution": 0}),
                  lambda: HashEncoding(**{**small, "max_resolution": 1}), lambda: HashEncoding(**small, method="gather"),
                  lambda: HashGridField(**small, width=0), lambda: HashGridField(**small, color_layers=0),
                  lambda: HashGridField(**small, geo_features=-1),
                  lambda: HashGridField(**small, geo_features=0, use_viewdirs=False)):
        with pytest.raises(UserInputError):
            build()


@pytest.mark.parametrize(("overrides", "message"), [
    (["loss=huber", "loss.delta=0"], "loss.delta=0: expected"),
    (["data.background=[2,0,0]"], "data.background=[2, 0, 0]: expected"),
    (["model=hashgrid", "model.field.method=gather"], "model.field.method='gather': expected"),
], ids=["loss.delta=0", "data.background=[2,0,0]", "model.field.method=gather"])
def test_a_bad_argument_stops_train_before_anything_is_built(overrides, message, tmp_path, nothing_built):
    cfg = compose_train([*TINY, *overrides], tmp_path / "run")
    with pytest.raises(UserInputError, match=f"^{re.escape(message)}"):
        train(cfg)


@pytest.mark.parametrize("group", ["experiment", "model", "loss", "scheduler", "data"])
def test_every_shipped_config_passes_the_checks(group, tmp_path, scene_cache, simulated_captures):
    for option in sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml")):
        extra = ["data.root=/some/scene"] if (group, option) == ("data", "blender") else []
        if group == "data" and option in simulated_captures:  # a real capture's reader reads its cameras
            extra = [f"data.root={simulated_captures[option]}"]
        cfg = compose_train([f"{group}={option}", *extra, f"paths.cache_dir={scene_cache}"], tmp_path / option)
        check_values(derive_settings(cfg))


def test_keys_are_named_as_the_user_sets_them(tmp_path):
    small = tiny(tmp_path)  # model=small: coarse_field: ${model.field}
    assert source_key(small, "system.model.coarse_field.width") == "model.field.width"
    assert source_key(small, "system.model.fine_field.depth") == "model.field.depth"
    assert source_key(small, "optimizer.lr") == "model.lr"
    assert source_key(small, "scheduler.total_steps") == "trainer.max_steps"
    assert source_key(small, "data.batch_size") == "data.batch_size"
    fast = tiny(tmp_path, "model=fast")
    assert source_key(fast, "system.model.coarse_field.width") == "model.coarse_field.width"
    assert source_key(fast, "system.model.coarse_field.use_viewdirs") == "model.field.use_viewdirs"


def test_a_bad_value_stops_train_before_anything_is_built(tmp_path, nothing_built):
    cfg = compose_train([*TINY, "model.n_coarse=0"], tmp_path / "run")
    with pytest.raises(UserInputError, match=r"^model.n_coarse=0: expected a whole number >= 1$"):
        train(cfg)
    assert not (tmp_path / "run" / "checkpoints").exists() and not (tmp_path / "run" / "metrics.json").exists()


def test_the_cli_prints_one_line_and_exits_2(tmp_path, scene_cache):
    done = cli(["train.py", *TINY, "model.n_coarse=0", "data.batch_size=-5", f"hydra.run.dir={tmp_path / 'r'}"],
               ROOT, scene_cache)
    assert done.returncode == 2, done.stderr[-3000:]
    lines = [line for line in done.stderr.splitlines() if line.startswith("error:")]
    assert lines == ["error: model.n_coarse=0: expected a whole number >= 1; "
                     "data.batch_size=-5: expected a whole number >= 1"], done.stderr[-3000:]
    assert "Traceback" not in done.stderr
    assert not (tmp_path / "r" / "checkpoints").exists()


@pytest.mark.parametrize(("overrides", "message"), [
    (["loss=huber", "loss.delta=0"], "loss.delta=0: expected a finite number > 0"),
    (["data.background=[2,0,0]"], "data.background=[2, 0, 0]: expected auto or [r, g, b], 3 numbers in [0, 1]"),
], ids=["loss.delta=0", "data.background=[2,0,0]"])
def test_a_bad_constructor_argument_on_the_cli_is_one_line(overrides, message, tmp_path, scene_cache):
    done = cli(["train.py", *TINY, *overrides, f"hydra.run.dir={tmp_path / 'r'}"], ROOT, scene_cache)
    assert done.returncode == 2, done.stderr[-3000:]
    assert [line for line in done.stderr.splitlines() if line.startswith("error:")] == [f"error: {message}"]
    assert "Traceback" not in done.stderr and "Error in call to target" not in done.stderr
    assert not (tmp_path / "r" / "checkpoints").exists() and not (tmp_path / "r" / "metrics.json").exists()


def test_an_unknown_scene_lists_the_library(tmp_path, capsys):
    from nerf_lab.data.scenes import scene_names

    # with auto near/far (the default) the scene spec is read first, in derive_settings
    cfg = compose_train([*TINY, "data.scene=nosuch"], tmp_path / "run")
    with pytest.raises(SystemExit) as stop, exit_on_user_error():
        train(cfg)
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: unknown scene 'nosuch'")
    assert ", ".join(scene_names()) in err
    # with every scene value given, the check names the key
    cfg = tiny(tmp_path, "data.scene=nosuch", "data.near=2.0", "data.far=6.0", "data.background=[1,1,1]",
               "model.field.use_viewdirs=true", "model.aabb=[-1,-1,-1,1,1,1]")
    with pytest.raises(UserInputError) as err:
        check_values(cfg)
    assert one_line(err).startswith(f"data.scene='nosuch': expected one of {', '.join(scene_names())} or a scene")


@pytest.fixture
def blender_scene(tmp_path):
    from blender_layout import write_sphere_scene

    return write_sphere_scene(tmp_path / "scene", size=16, views={"train": 2, "val": 1, "test": 1})


def test_a_batch_larger_than_the_data_is_refused_after_loading_it(tmp_path, blender_scene):
    cfg = compose_train([*TINY, "data=blender", f"data.root={blender_scene}", "data.resolution=8",
                         "data.batch_size=1000"], tmp_path / "run")
    with pytest.raises(UserInputError) as err:
        train(cfg)
    assert one_line(err) == ("data.batch_size=1000: expected at most the 128 training rays (2 views of 8x8 pixels); "
                             "lower it or raise data.resolution")
    assert not (tmp_path / "run" / "checkpoints").exists()


def test_a_patch_larger_than_the_image_is_refused_after_loading_it(tmp_path, blender_scene):
    cfg = compose_train([*TINY, "loss=ssim", "data=blender", f"data.root={blender_scene}", "data.resolution=4"],
                        tmp_path / "run")  # loss=ssim: 8x8 patches
    with pytest.raises(UserInputError) as err:
        train(cfg)
    assert one_line(err) == ("data.patch_size=8: expected at most 4, the training images' smaller side "
                             "(4x4 pixels); lower it or raise data.resolution")
    assert not (tmp_path / "run" / "checkpoints").exists()


def test_data_that_fits_passes(tmp_path, blender_scene):
    import hydra

    for overrides in (["data.batch_size=128"], ["loss=ssim", "data.patch_size=8"]):
        from nerf_lab.training.run import derive_settings

        cfg = derive_settings(compose_train([*TINY, *overrides, "data=blender", f"data.root={blender_scene}",
                                             "data.resolution=8"], tmp_path / "run"))  # as a run resolves it
        datamodule = hydra.utils.instantiate(cfg.data)
        datamodule.setup("fit")
        check_data(cfg, datamodule)


# ------------------------------------------------------------------------------------------ checkpoints

@pytest.fixture
def fake_run(tmp_path, scene_cache) -> Path:
    """A run dir as train.py leaves it: its recipe and a checkpoint of a freshly initialised model."""
    import hydra

    run = tmp_path / "trained"
    cfg = derive_settings(compose_train([*TINY, f"paths.cache_dir={scene_cache}"], run))
    (run / ".hydra").mkdir(parents=True)
    OmegaConf.save(cfg, run / ".hydra" / "config.yaml")
    system = hydra.utils.instantiate(cfg.system, output_dir=None)
    (run / "checkpoints").mkdir()
    torch.save({"state_dict": system.state_dict(), "global_step": 5, "epoch": 0, "optimizer_states": [{}]},
               run / "checkpoints" / "last.ckpt")
    return run


def test_a_checkpoint_that_fits_loads(fake_run):
    system, cfg, ckpt = load_system(fake_run)
    saved = torch.load(ckpt, weights_only=True)["state_dict"]
    assert all(torch.equal(v, saved[k]) for k, v in system.state_dict().items())


def test_a_path_that_does_not_exist(tmp_path):
    with pytest.raises(UserInputError) as err:
        load_system(tmp_path / "nowhere")
    assert one_line(err) == f"{tmp_path / 'nowhere'}: no such run dir or checkpoint (expected a run dir written by train.py or a .ckpt inside one)"
    with pytest.raises(UserInputError) as err:
        load_system(tmp_path / "nowhere.ckpt")
    assert one_line(err) == f"{tmp_path / 'nowhere.ckpt'}: no such checkpoint"


NOT_CHECKPOINTS = {
    "random bytes": (lambda p: p.write_bytes(random_bytes(4096)), "not a checkpoint (expected a .ckpt written by train.py, found a 4096-byte file torch.load cannot read"),
    "a text file": (lambda p: p.write_text("step 5, loss 0.1\n"), "not a checkpoint (expected a .ckpt written by train.py, found a 17-byte file"),
    "an empty file": (lambda p: p.write_bytes(b""), "not a checkpoint (expected a .ckpt written by train.py, found a 0-byte file"),
    "a list": (lambda p: torch.save([1, 2], p), "not a Lightning checkpoint (expected a dict with 'state_dict', found a list)"),
    "a bare state dict": (lambda p: torch.save({"w": torch.zeros(2)}, p), "not a Lightning checkpoint (expected a dict with 'state_dict', found a dict with keys w)"),
}


@pytest.mark.parametrize("kind", list(NOT_CHECKPOINTS))
def test_a_file_that_is_not_a_checkpoint(kind, fake_run):
    write, message = NOT_CHECKPOINTS[kind]
    ckpt = fake_run / "checkpoints" / "last.ckpt"
    write(ckpt)
    with pytest.raises(UserInputError) as err:
        load_system(fake_run)
    assert one_line(err).startswith(f"{ckpt}: {message}"), str(err.value)


def test_a_checkpoint_of_another_model_shape(fake_run):
    recipe = OmegaConf.load(fake_run / ".hydra" / "config.yaml")
    recipe.model.field.width = 64  # the weights are 128 wide; model=small's coarse field is the same field
    OmegaConf.save(recipe, fake_run / ".hydra" / "config.yaml")
    with pytest.raises(UserInputError) as err:
        load_system(fake_run)
    message = one_line(err)
    assert message.startswith(f"{fake_run / 'checkpoints' / 'last.ckpt'} does not fit its run's config: shapes differ: ")
    assert "model.coarse_field.trunk.0.weight: expected (64, 63), found (128, 63)" in message
    assert "in all)" in message  # more than six differ: the count says how many


def test_missing_and_unexpected_keys_are_listed(fake_run):
    ckpt = fake_run / "checkpoints" / "last.ckpt"
    checkpoint = torch.load(ckpt, weights_only=True)
    del checkpoint["state_dict"]["model.fine_field.density_head.bias"]
    checkpoint["state_dict"]["model.fine_field.extra.weight"] = torch.zeros(3)
    torch.save(checkpoint, ckpt)
    with pytest.raises(UserInputError) as err:
        load_system(fake_run)
    assert one_line(err) == (f"{ckpt} does not fit its run's config: missing keys: model.fine_field.density_head.bias | "
                             "unexpected keys: model.fine_field.extra.weight")


def test_a_run_dir_without_a_checkpoint(fake_run):
    (fake_run / "checkpoints" / "last.ckpt").rename(fake_run / "checkpoints" / "step000005.ckpt")
    with pytest.raises(UserInputError) as err:
        resolve_checkpoint(fake_run)
    assert one_line(err) == (f"{fake_run}: no checkpoint at {fake_run / 'checkpoints' / 'last.ckpt'} "
                             "(found step000005.ckpt: pick one with --checkpoint)")
    assert resolve_checkpoint(fake_run, fake_run / "checkpoints" / "step000005.ckpt")[1].name == "step000005.ckpt"
    (fake_run / "checkpoints" / "step000005.ckpt").unlink()
    with pytest.raises(UserInputError) as err:
        load_system(fake_run)
    assert "(found none: did the run reach its first checkpoint?" in one_line(err)


def resumed(fake_run: Path, tmp_path: Path, ckpt: Path | None = None):
    ckpt = ckpt or fake_run / "checkpoints" / "last.ckpt"
    cfg = compose_train([f"ckpt_path={ckpt}"], tmp_path / "resumed")
    return resume_config(cfg, [f"ckpt_path={ckpt}"])


def test_resuming_from_a_path_that_does_not_exist(tmp_path):
    cfg = compose_train([f"ckpt_path={tmp_path / 'gone.ckpt'}"], tmp_path / "resumed")
    with pytest.raises(UserInputError) as err:
        resume_config(cfg, [f"ckpt_path={tmp_path / 'gone.ckpt'}"])
    assert one_line(err) == f"ckpt_path: no checkpoint at {tmp_path / 'gone.ckpt'}"


def test_resuming_from_bad_checkpoints_fails_before_training(fake_run, tmp_path):
    ckpt = fake_run / "checkpoints" / "last.ckpt"
    check_config(resumed(fake_run, tmp_path))  # the good one passes

    good = torch.load(ckpt, weights_only=True)
    ckpt.write_bytes(random_bytes(512))
    with pytest.raises(UserInputError) as err:
        train(resumed(fake_run, tmp_path))
    assert one_line(err).startswith(f"{ckpt}: not a checkpoint (expected a .ckpt written by train.py, found a 512-byte")

    torch.save({"state_dict": good["state_dict"]}, ckpt)  # weights only
    with pytest.raises(UserInputError) as err:
        train(resumed(fake_run, tmp_path))
    assert one_line(err).startswith(f"ckpt_path={ckpt}: holds weights only (no optimizer_states/global_step)")

    good["state_dict"].pop("model.coarse_field.rgb_head.weight")
    torch.save(good, ckpt)
    with pytest.raises(UserInputError) as err:
        train(resumed(fake_run, tmp_path))
    assert one_line(err) == (f"ckpt_path={ckpt} does not fit the resumed run's config: "
                             "missing keys: model.coarse_field.rgb_head.weight")
    assert not (tmp_path / "resumed" / "checkpoints").exists()


def test_render_reports_a_bad_checkpoint_in_one_line(fake_run, tmp_path, capsys):
    from nerf_lab.tools.render import main

    poses = tmp_path / "poses.json"
    poses.write_text(json.dumps({"camera_angle_x": 0.7, "w": 4, "h": 4,
                                 "frames": [{"transform_matrix": torch.eye(4).tolist()}]}))
    ckpt = fake_run / "checkpoints" / "last.ckpt"
    ckpt.write_text("not a checkpoint\n")
    with pytest.raises(SystemExit) as stop:
        main([str(fake_run), str(poses), "--out", str(tmp_path / "out")])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"error: {ckpt}: not a checkpoint (expected a .ckpt")
    with pytest.raises(SystemExit) as stop:
        main([str(fake_run), str(poses), "--checkpoint", str(tmp_path / "none.ckpt")])
    assert stop.value.code == 2
    assert capsys.readouterr().err == f"error: {fake_run}: no checkpoint at {tmp_path / 'none.ckpt'} (found last.ckpt: pick one with --checkpoint)\n"
    assert not (tmp_path / "out").exists()


@pytest.mark.records_by_hand
def test_render_without_a_known_image_size_is_one_line(fake_run, tmp_path, capsys):
    from nerf_lab.tools.render import main

    poses = tmp_path / "poses.json"  # no 'w'/'h'
    poses.write_text(json.dumps({"camera_angle_x": 0.7, "frames": [{"transform_matrix": torch.eye(4).tolist()}]}))
    # an interrupted run: metrics.json without image_size (or none at all, or an unreadable one)
    for metrics in ('{"status": "interrupted", "step": 3}', '{"status": "ok", "image_size": null}', "{trunc", None):
        (fake_run / "metrics.json").unlink(missing_ok=True)
        if metrics is not None:
            (fake_run / "metrics.json").write_text(metrics)
        with pytest.raises(SystemExit) as stop:
            main([str(fake_run), str(poses), "--out", str(tmp_path / "out")])
        assert stop.value.code == 2
        assert capsys.readouterr().err == "error: image size unknown: give --width/--height or 'w'/'h' in the poses json\n"
        assert not (tmp_path / "out").exists()
    # the size given: it renders
    assert main([str(fake_run), str(poses), "--out", str(tmp_path / "out"), "--width", "4", "--height", "3"]) == 0
    assert (tmp_path / "out" / "r_0_rgb.png").is_file()


def test_python_m_render_with_random_bytes_is_one_line(fake_run, tmp_path, scene_cache):
    ckpt = fake_run / "checkpoints" / "last.ckpt"
    ckpt.write_bytes(b"\x80\xc2" + random_bytes(998))  # a pickle protocol torch warns about, then junk
    poses = tmp_path / "poses.json"
    poses.write_text(json.dumps({"camera_angle_x": 0.7, "w": 4, "h": 4,
                                 "frames": [{"transform_matrix": torch.eye(4).tolist()}]}))
    done = cli(["-m", "nerf_lab.tools.render", str(fake_run), str(poses)], ROOT, scene_cache)
    assert done.returncode == 2
    lines = done.stderr.splitlines()
    assert len(lines) == 1, done.stderr  # torch's warning about the protocol is not shown either
    assert re.fullmatch(re.escape(f"error: {ckpt}: not a checkpoint (expected a .ckpt written by train.py, found a "
                                  "1000-byte file torch.load cannot read: ") + r"\w+\)", lines[0]), lines[0]


def test_nothing_loads_weights_leniently(fake_run):
    # every state dict of a run goes through saved_runs.load_state_strictly, or Lightning's strict resume
    lenient = sorted({str(p.relative_to(ROOT)) for p in (ROOT / "nerf_lab").rglob("*.py")
                      if "strict=False" in p.read_text()})
    # the one exception: LPIPS heads beside the (strictly loaded) features, whose missing and unexpected
    # keys lpips._build checks by hand
    assert lenient == ["nerf_lab/engine/lpips.py"]
    system, _, _ = load_system(fake_run)
    assert system.strict_loading is True  # what Lightning's fit(ckpt_path=...) passes as strict


# ------------------------------------------------------------------------------------------ output

def test_a_read_only_output_dir(tmp_path, scene_cache):
    """``python train.py paths.output_dir=<a read-only dir>/run`` is one line. Root writes into a read-only dir,
    and CI runs as root: there the command runs as another uid (nobody, through ``setpriv``), in dirs that
    uid can reach."""
    import shutil
    import tempfile

    as_root = os.geteuid() == 0
    if as_root and shutil.which("setpriv") is None:
        pytest.fail("running as root without setpriv (util-linux): cannot test a read-only dir as another uid")
    base = Path(tempfile.mkdtemp()) if as_root else tmp_path
    base.chmod(0o777)
    out, hydra_dir = base / "ro", base / "hydra"
    out.mkdir()
    out.chmod(0o555)
    try:
        prefix = ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups"] if as_root else []
        env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
        env["NERF_LAB_CACHE"] = str(base / "cache")
        done = subprocess.run([*prefix, sys.executable, "train.py", f"paths.output_dir={out / 'run'}",
                               f"hydra.run.dir={hydra_dir}"], cwd=ROOT, env=env, capture_output=True, text=True,
                              timeout=300)
        assert done.returncode == 2, done.stderr[-3000:]
        last = done.stderr.strip().splitlines()[-1]
        assert last.startswith(f"error: paths.output_dir={out / 'run'}: cannot write there (Permission denied)"), last
        assert "Traceback" not in done.stderr
    finally:
        out.chmod(0o755)
        if as_root:
            shutil.rmtree(base)


def test_an_output_dir_that_cannot_be_made_fails_before_training(tmp_path, nothing_built):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    cfg = compose_train(TINY, blocker / "run")  # works for root too: no dir can be made inside a file
    with pytest.raises(UserInputError) as err:
        train(cfg)
    assert one_line(err) == (f"paths.output_dir={blocker / 'run'}: cannot write there (Not a directory); "
                             "expected a writable directory: give another with hydra.run.dir=... (or fix its permissions)")


def test_two_runs_composed_at_once_get_distinct_dirs():
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        dirs = [compose("train", return_hydra_config=True).hydra.run.dir for _ in range(2)]
    assert dirs[0] != dirs[1] and all(d.startswith("runs/") for d in dirs)
    assert len(Path(dirs[0]).name.split("_")[-1]) == 6  # the microseconds


def test_a_run_dir_another_process_writes_is_refused(tmp_path):
    import fcntl

    out = tmp_path / "shared"
    check_output_dir(out)
    check_output_dir(out)  # this process may claim its own dir again (a notebook, a test)
    other = tmp_path / "other"
    other.mkdir()
    # another process's claim: an flock on its own open file, which conflicts with ours
    held = os.open(other / ".run.lock", os.O_CREAT | os.O_RDWR)
    fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
    try:
        with pytest.raises(UserInputError) as err:
            check_output_dir(other)
        assert one_line(err).startswith(f"paths.output_dir={other}: another running process is writing this run dir")
    finally:
        os.close(held)
    check_output_dir(other)  # free again once that process is gone
    # one claim at a time: claiming `other` let go of `shared` (a sweep's jobs run one after another)
    probe = os.open(out / ".run.lock", os.O_RDWR)
    try:
        fcntl.flock(probe, fcntl.LOCK_EX | fcntl.LOCK_NB)
    finally:
        os.close(probe)


@pytest.mark.records_by_hand
def test_a_disk_full_write_leaves_the_previous_file_intact(tmp_path, monkeypatch, capsys):
    path = tmp_path / "metrics.json"
    write_json(path, {"status": "ok", "psnr": 30.0})
    before = path.read_text()

    def half_then_full(self, text, *args, **kwargs):  # writes part of the file, then the disk is full
        with open(self, "w") as f:
            f.write(text[: len(text) // 2])
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self))

    monkeypatch.setattr(Path, "write_text", half_then_full)
    with pytest.raises(OSError) as err:
        write_json(path, {"status": "ok", "psnr": 31.0, "more": list(range(100))})
    assert err.value.errno == errno.ENOSPC
    # on the command line: one line that names the file, exit status 1
    with pytest.raises(SystemExit) as exited, exit_on_user_error():
        write_json(path, {"status": "ok"})
    assert exited.value.code == 1
    printed = capsys.readouterr().err
    assert printed.count("\n") == 1 and printed.startswith("error: cannot write ")
    assert ".metrics.json.tmp" in printed and "No space left on device" in printed
    monkeypatch.undo()
    assert path.read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json"]  # no temporary file left behind


@pytest.mark.parametrize("key", ["hydra.run.dir", "hydra.sweep.dir"])
def test_a_run_dir_under_a_file_is_one_line_before_hydra_makes_it(tmp_path, scene_cache, key):
    (tmp_path / "a_file").write_text("")
    args = ["train.py", *(["-m", "seed=0"] if "sweep" in key else []), f"{key}={tmp_path / 'a_file' / 'run'}"]
    done = cli(args, ROOT, scene_cache)
    assert done.returncode == 2, done.stderr[-2000:]
    assert done.stderr == (f"error: {key}={tmp_path / 'a_file' / 'run'}: cannot create the run dir there "
                           f"({tmp_path / 'a_file'} is not a directory); give another with {key}=...\n")
