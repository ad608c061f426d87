"""Multi-process data-parallel training (``trainer=ddp``), tested with 2 CPU processes (gloo): the global batch
is split among the ranks and the update is the one-process update, only rank 0 writes the run dir, the test
pass is shared out and gathered, a non-finite step on one rank is skipped by all, and a multirun of DDP jobs
makes its job dirs and nothing else."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import lightning.pytorch as pl
import pytest
import torch
from conftest import ROOT, TINY

#: A few steps with 2 processes; micro_batch 64 gives each rank 2 micro-batches of its 128 rays (one
#: process: 4 of 256), 3 test views share out unevenly (2 + 1), and validation runs at steps 2 and 4.
#: Adam's epsilon is raised from 1e-8 to 1e-3 so that its update stays linear in the gradient: with 1e-8 a
#: weight whose gradient is ~1e-9 (a unit that barely fired) moves by ~lr/10 in a direction that float
#: rounding decides, and the two processes' allreduced sum rounds differently from one process's sum
#: (an AVX2 CPU moved 134 of 8064 first-layer weights by up to 4e-4 so).
STEPS = 4
ONE_PROCESS = [*TINY, "model.micro_batch=64", f"trainer.max_steps={STEPS}", "trainer.val_check_interval=2",
               "trainer.accelerator=cpu", "trainer.precision=32-true", "system.model.lpips_nets=[]",
               "system.turntable_frames=0", "data.test_views=3", "optimizer.eps=1.0e-3"]
DDP = [*ONE_PROCESS, "trainer=ddp", "trainer.devices=2"]


def run_cli(args: list[str], cache: Path, cwd: Path = ROOT, timeout: float = 300) -> subprocess.CompletedProcess:
    """``python train.py args`` (tests/ importable, for the callbacks below), one torch thread per process."""
    env = {**os.environ, "NERF_LAB_CACHE": str(cache), "OMP_NUM_THREADS": "1",
           "PYTHONPATH": os.pathsep.join([str(ROOT / "tests"), os.environ.get("PYTHONPATH", "")])}
    for key in ("LOCAL_RANK", "RANK", "NODE_RANK", "WORLD_SIZE", "MASTER_ADDR", "MASTER_PORT"):
        env.pop(key, None)
    return subprocess.run([sys.executable, str(ROOT / "train.py"), *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


@pytest.fixture(scope="module")
def ddp_run(tmp_path_factory, scene_cache) -> Path:
    """The run dir of a 2-process DDP run of :data:`DDP`."""
    run = tmp_path_factory.mktemp("ddp") / "run"
    done = run_cli([*DDP, f"hydra.run.dir={run}"], scene_cache)
    assert done.returncode == 0, done.stderr[-4000:]
    return run


def test_a_ddp_run_writes_one_metrics_json_with_the_whole_jobs_cost(ddp_run):
    assert [p.relative_to(ddp_run) for p in ddp_run.parent.rglob("metrics.json")] == [Path("metrics.json")]
    metrics = json.loads((ddp_run / "metrics.json").read_text())
    assert metrics["status"] == "ok"
    cost = metrics["cost"]
    assert cost["world_size"] == 2 and cost["steps"] == STEPS
    assert cost["rays_trained"] == STEPS * 256  # the global batch, summed over the ranks
    assert [(r["rank"], r["rays"]) for r in cost["ranks"]] == [(0, STEPS * 128), (1, STEPS * 128)]
    assert cost["peak_rss_mb"] == pytest.approx(sum(r["peak_rss_mb"] for r in cost["ranks"]), abs=0.2)
    assert cost["rays_per_s"] == pytest.approx(cost["rays_trained"] / cost["train_step_s"], rel=0.01)
    # the test views were shared out (rank 0: views 0 and 2, rank 1: view 1) and gathered in view order
    assert [r["view"] for r in metrics["quality"]["per_view"]] == [0, 1, 2]
    renders = sorted(p.name for p in (ddp_run / "renders" / "test").iterdir())
    assert renders == sorted(f"r_{v}_{kind}.png" for v in range(3) for kind in ("rgb", "depth", "opacity", "gt"))
    assert sorted(p.name for p in (ddp_run / "renders" / "val").iterdir()) == ["step000002.png", "step000004.png"]
    assert not (ddp_run / "turntable.gif").exists()
    # rank 1 ran in this run dir (its log is here) without a .hydra/ of its own or a second run dir
    assert (ddp_run / "train_ddp_process_1.log").is_file()
    assert sorted(p.name for p in ddp_run.parent.iterdir()) == ["run"]


def test_the_test_metrics_of_a_ddp_run_are_those_of_a_one_process_test_of_its_weights(ddp_run):
    import hydra

    from nerf_lab.training.saved_runs import load_system

    metrics = json.loads((ddp_run / "metrics.json").read_text())
    system, cfg, _ = load_system(ddp_run)  # checkpoints/last.ckpt, no renders written
    datamodule = hydra.utils.instantiate(cfg.data)
    trainer = pl.Trainer(accelerator="cpu", devices=1, precision=cfg.trainer.precision, logger=False,
                         enable_progress_bar=False, enable_checkpointing=False, enable_model_summary=False)
    trainer.test(system, datamodule=datamodule, verbose=False)
    one, ddp = system.test_records, metrics["quality"]["per_view"]
    assert [r["view"] for r in one] == [r["view"] for r in ddp] == [0, 1, 2]
    for a, b in zip(one, ddp):
        assert abs(a["psnr"] - b["psnr"]) < 1e-4 and abs(a["ssim"] - b["ssim"]) < 1e-6, (a, b)
        assert a["depth_pixels"] == b["depth_pixels"]
    assert list(metrics["depth_png_range"]) == pytest.approx(list(system.depth_range), abs=1e-6)


def test_two_processes_train_the_one_process_weights(ddp_run, tmp_path, scene_cache):
    """batch_size is the global batch, each rank takes its share and gets the jitter one process draws for
    those rays, DDP averages: the same update as one process, without touching the learning rate."""
    done = run_cli([*ONE_PROCESS, f"hydra.run.dir={tmp_path / 'one'}"], scene_cache)
    assert done.returncode == 0, done.stderr[-4000:]
    load = lambda run: torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)  # noqa: E731
    one, ddp = load(tmp_path / "one"), load(ddp_run)
    assert one["global_step"] == ddp["global_step"] == STEPS
    assert one["state_dict"].keys() == ddp["state_dict"].keys()
    for key, value in one["state_dict"].items():
        torch.testing.assert_close(ddp["state_dict"][key], value, rtol=1e-5, atol=1e-6, msg=key)
    a = json.loads((tmp_path / "one" / "metrics.json").read_text())
    b = json.loads((ddp_run / "metrics.json").read_text())
    assert b["quality"]["train_mse"] == pytest.approx(a["quality"]["train_mse"], rel=1e-5)  # the job's, all ranks
    assert b["quality"]["test"]["psnr"] == pytest.approx(a["quality"]["test"]["psnr"], abs=1e-4)
    assert a["cost"]["rays_trained"] == b["cost"]["rays_trained"] and a["cost"]["world_size"] == 1


@pytest.mark.slow  # two DDP jobs of two processes each (35 s on an AVX2-only CPU)
def test_a_ddp_multirun_makes_its_job_dirs_and_nothing_else(tmp_path, scene_cache):
    cwd, sweep = tmp_path / "cwd", tmp_path / "sweep"
    cwd.mkdir()
    done = run_cli(["-m", *DDP, "seed=0,1", f"hydra.sweep.dir={sweep}"], scene_cache, cwd=cwd, timeout=500)
    assert done.returncode == 0, done.stderr[-4000:]
    assert list(cwd.iterdir()) == []  # no runs/<stamp> or multiruns/<stamp> of a DDP process
    assert sorted(p.name for p in sweep.iterdir()) == ["0", "1", "multirun.yaml"]
    assert sorted(str(p.relative_to(sweep)) for p in sweep.rglob("metrics.json")) == ["0/metrics.json", "1/metrics.json"]
    psnr = []
    for job in (0, 1):
        metrics = json.loads((sweep / str(job) / "metrics.json").read_text())
        assert metrics["status"] == "ok" and metrics["config"]["seed"] == job
        assert metrics["cost"]["world_size"] == 2 and metrics["cost"]["rays_trained"] == STEPS * 256
        assert (sweep / str(job) / "train_ddp_process_1.log").is_file()  # its rank 1 ran in the job's dir
        assert not (sweep / str(job) / "0").exists() and not (sweep / str(job) / "multirun.yaml").exists()
        psnr.append(metrics["quality"]["test"]["psnr"])
    assert psnr[0] != psnr[1]  # each job trained its own seed


class RankPoison(pl.Callback):
    """On rank ``rank`` only: batch ``loss_batch`` gets a NaN fine-field output, batch ``grad_batch`` a NaN
    gradient (batches counted as ``global_step + skipped_steps``). At the end of fit every rank saves its
    weights to ``<out>/rank<r>.pt``."""

    def __init__(self, rank: int, loss_batch: int, grad_batch: int, out: str) -> None:
        self.rank, self.loss_batch, self.grad_batch, self.out = rank, loss_batch, grad_batch, Path(out)
        self._handle = None

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        index = trainer.global_step + pl_module.skipped_steps
        if trainer.global_rank != self.rank:
            return
        field = pl_module.model.fine_field
        if index == self.loss_batch:
            self._handle = field.register_forward_hook(lambda m, i, out: (out[0] * float("nan"), out[1]))
        elif index == self.grad_batch:
            weight = next(p for p in field.parameters() if p.ndim == 2)
            self._handle = weight.register_hook(lambda g: g * float("nan"))

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if self._handle is not None:
            self._handle.remove()
            self._handle = None

    def on_fit_end(self, trainer, pl_module) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        torch.save({k: v.detach().cpu() for k, v in pl_module.state_dict().items()}, self.out / f"rank{trainer.global_rank}.pt")


@pytest.mark.slow  # two more DDP runs (27 s on an AVX2-only CPU)
def test_a_non_finite_loss_or_gradient_on_one_rank_is_skipped_by_every_rank(tmp_path, scene_cache):
    run, out = tmp_path / "run", tmp_path / "weights"
    poison = ["+callbacks.poison._target_=test_ddp.RankPoison", "+callbacks.poison.rank=1",
              "+callbacks.poison.loss_batch=1", "+callbacks.poison.grad_batch=3", f"+callbacks.poison.out={out}"]
    done = run_cli([*DDP, *poison, f"hydra.run.dir={run}"], scene_cache)  # no rank waits for ever in an all-reduce
    assert done.returncode == 0, done.stderr[-4000:]
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["status"] == "ok"
    assert metrics["cost"]["skipped_steps"] == 2 and metrics["cost"]["steps"] == STEPS + 2
    # rank 0 saw finite numbers itself: it skipped for rank 1's loss, and for the gradient DDP averaged in
    rank0 = (run / "train.log").read_text()
    assert "step 1 skipped: non-finite loss on another DDP process" in rank0
    assert "step 2 skipped: non-finite gradient norm nan" in rank0
    assert "step 1 skipped: non-finite loss rgb_coarse=" in (run / "train_ddp_process_1.log").read_text()
    weights = [torch.load(out / f"rank{r}.pt") for r in (0, 1)]
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])  # the ranks did not part
    assert all(torch.isfinite(v).all() for v in weights[0].values())


def test_a_global_batch_that_does_not_split_among_the_processes_is_a_one_line_error(tmp_path, scene_cache):
    run = tmp_path / "run"
    done = run_cli([*DDP, "data.batch_size=255", f"hydra.run.dir={run}"], scene_cache)
    assert done.returncode == 2, done.stderr[-3000:]
    lines = [line for line in done.stderr.splitlines() if line.startswith("error:")]
    assert lines == ["error: data.batch_size=255: expected a multiple of the 2 DDP processes (trainer.devices x "
                     "trainer.num_nodes), as every process trains an equal share of each step's batch; use 254 or 256"]
    assert "Traceback" not in done.stderr
    assert not (run / "train_ddp_process_1.log").exists() and not (run / "metrics.json").exists()  # none started


@pytest.mark.parametrize("world_size", [2, 4])
def test_the_rank_shares_of_a_steps_batch_are_disjoint_and_make_the_one_process_batch(monkeypatch, world_size):
    from nerf_lab.data.datamodule import RayBatchSampler

    monkeypatch.setenv("PL_GLOBAL_SEED", "3")
    precrop = torch.arange(40)  # the first steps draw with replacement from these: a batch may repeat a ray
    one = RayBatchSampler(400, 32, precrop=precrop, precrop_steps=2, step_source=lambda: 5)
    ranks = [RayBatchSampler(400, 32, precrop=precrop, precrop_steps=2, step_source=lambda: 5, rank=r,
                             world_size=world_size) for r in range(world_size)]
    rows = lambda sampler: (batch for batch, _ in sampler)  # noqa: E731 - items are (rows, start-up?)
    for step, (whole, *shares) in enumerate(zip(rows(one), *map(rows, ranks))):
        assert all(len(share) == 32 // world_size for share in shares)
        assert [i for share in shares for i in share] == whole  # in rank order: the one-process batch
        if step >= 2:  # past the precrop (passes of a permutation): no ray in two ranks' shares
            assert len({i for share in shares for i in share}) == 32


def test_the_test_views_are_shared_out_and_a_rank_without_one_gets_padding():
    from nerf_lab.data.datamodule import ViewShare

    views = [{"index": i} for i in range(5)]
    shares = [ViewShare(views, r, 2) for r in range(2)]
    assert [[shares[r][k]["index"] for k in range(len(shares[r]))] for r in range(2)] == [[0, 2, 4], [1, 3]]
    few = [ViewShare(views[:1], r, 3) for r in range(3)]
    assert [len(s) for s in few] == [1, 1, 1]
    assert "padding" not in few[0][0] and few[1][0]["padding"] and few[2][0]["padding"]


def test_a_sampler_refuses_a_batch_that_does_not_split():
    from nerf_lab.data.datamodule import RayBatchSampler
    from nerf_lab.errors import UserInputError

    with pytest.raises(UserInputError, match="data.batch_size=30: expected a multiple of the 4 DDP processes"):
        RayBatchSampler(400, 30, world_size=4)
