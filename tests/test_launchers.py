"""Scale-out: sweeps run by Hydra's launcher and sweeper plugins (joblib, submitit, Optuna), each job with
its share of the cores, and the report reading their sweep dirs."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from conftest import ROOT, TINY

from nerf_lab.errors import UserInputError
from nerf_lab.training.launchers import job_threads, joblib_workers, share_threads, usable_cores

#: A debug-fast run that writes little: no LPIPS networks, no turntable.
SMALL = [*TINY, "system.model.lpips_nets=[]", "system.turntable_frames=0"]
JOBLIB = "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher"
SUBMITIT_SLURM = "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
BASIC = "hydra._internal.core_plugins.basic_launcher.BasicLauncher"


def run_cli(args: list[str], cache: Path, **env: str | None) -> subprocess.CompletedProcess:
    full_env = {**os.environ, "NERF_LAB_CACHE": str(cache)}
    for key, value in env.items():
        if value is None:
            full_env.pop(key, None)
        else:
            full_env[key] = value
    return subprocess.run([sys.executable, *args], cwd=ROOT, env=full_env, capture_output=True, text=True,
                          timeout=600)


def metrics(run_dir: Path) -> dict:
    return json.loads((run_dir / "metrics.json").read_text())


@pytest.mark.parametrize(("launcher", "cores", "expected"), [
    ({"_target_": JOBLIB, "n_jobs": 2}, 8, 4),
    ({"_target_": JOBLIB, "n_jobs": 3}, 8, 2),
    ({"_target_": JOBLIB, "n_jobs": 4}, 2, 1),     # more jobs than cores: one thread each, never 0
    ({"_target_": JOBLIB, "n_jobs": -1}, 8, 1),    # -1: a job per core
    ({"_target_": JOBLIB, "n_jobs": -2}, 8, 1),    # -2: 7 jobs on 8 cores
    ({"_target_": JOBLIB, "n_jobs": -7}, 8, 4),    # -7: 2 jobs
    ({"_target_": SUBMITIT_SLURM, "cpus_per_task": 6}, 16, 6),
    ({"_target_": SUBMITIT_SLURM, "cpus_per_task": 32}, 16, 16),  # never more than this process may use
    ({"_target_": SUBMITIT_SLURM, "cpus_per_task": None}, 16, None),
    ({"_target_": BASIC}, 8, None),                 # one job at a time: all cores
])
def test_auto_threads_are_the_jobs_share_of_the_cores(launcher, cores, expected):
    assert job_threads("auto", launcher, in_multirun=True, cores=cores) == expected
    assert job_threads("auto", launcher, in_multirun=False, cores=cores) is None  # a single run keeps them all
    assert job_threads(3, launcher, in_multirun=True, cores=cores) == 3  # a number wins everywhere


def test_bad_thread_settings_are_user_errors():
    for bad in (0, -2, "many", 1.5):
        with pytest.raises(UserInputError, match="threads="):
            job_threads(bad, None, in_multirun=False, cores=4)
    with pytest.raises(UserInputError, match="n_jobs=0"):
        joblib_workers(0, 4)
    assert joblib_workers(None, 4) == 1 and joblib_workers(-1, 4) == 4 and joblib_workers(-5, 4) == 1


def test_a_number_of_threads_is_set_for_torch_and_children(monkeypatch):
    before = torch.get_num_threads()
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        monkeypatch.delenv(var, raising=False)
    try:
        assert share_threads({"threads": 1}) == 1  # no Hydra app running: a plain run
        assert torch.get_num_threads() == 1
        assert os.environ["OMP_NUM_THREADS"] == "1" and os.environ["MKL_NUM_THREADS"] == "1"
        torch.set_num_threads(before)
        assert share_threads({"threads": "auto"}) is None and torch.get_num_threads() == before
    finally:
        torch.set_num_threads(before)


def test_the_slurm_preset_is_what_sbatch_gets(tmp_path, monkeypatch):
    """hydra/launcher=slurm as the plugin hands it to submitit (its key mapping, submitit_launcher.py), for a
    DDP job on 4 GPUs: one task per GPU, as Lightning's SLURM environment requires."""
    import submitit
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra_plugins.hydra_submitit_launcher.config import BaseQueueConf
    from omegaconf import OmegaConf

    (tmp_path / "bin").mkdir()
    (tmp_path / "bin" / "srun").write_text("#!/bin/sh\n")  # submitit's SLURM executor looks for srun
    (tmp_path / "bin" / "srun").chmod(0o755)
    monkeypatch.setenv("PATH", f"{tmp_path / 'bin'}{os.pathsep}{os.environ['PATH']}")
    GlobalHydra.instance().clear()
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("train", overrides=["hydra/launcher=slurm", "hydra.launcher.partition=gpu",
                                          "hydra.launcher.gpus_per_node=4", "hydra.launcher.tasks_per_node=4",
                                          f"hydra.sweep.dir={tmp_path / 'sweep'}"], return_hydra_config=True)
    params = OmegaConf.to_container(cfg.hydra.launcher, resolve=True)
    assert params.pop("_target_").endswith("SlurmLauncher")
    executor = submitit.AutoExecutor(cluster="slurm", folder=params.pop("submitit_folder"),
                                     slurm_max_num_timeout=params.pop("max_num_timeout"))
    base = set(OmegaConf.structured(BaseQueueConf).keys())
    executor.update_parameters(**{k if k in base else f"slurm_{k}": v for k, v in params.items()})
    sbatch = executor._executor._make_submission_file_text("python train.py", "uid")
    for line in ("--cpus-per-task=8", "--gpus-per-node=4", "--ntasks-per-node=4", "--mem=16GB", "--time=60",
                 "--partition=gpu", "--nodes=1"):
        assert f"#SBATCH {line}\n" in sbatch, line
    assert f"--output={tmp_path / 'sweep'}/.submitit/" in sbatch
    assert job_threads("auto", cfg.hydra.launcher, in_multirun=True, cores=64) == 8  # each task's threads


@pytest.mark.slow  # a joblib sweep of two jobs and a plain run (28 s on a 2-core AMD EPYC)
def test_joblib_jobs_share_the_cores_and_a_plain_run_keeps_them(tmp_path, scene_cache):
    cores = usable_cores()
    # a shell that exports the core count to OpenMP / MKL (a cluster profile, bench_collapse) would hand
    # every job of a parallel sweep all the cores: joblib passes such values on to its workers unchanged
    exported = {"OMP_NUM_THREADS": str(cores), "MKL_NUM_THREADS": str(cores)}
    sweep = tmp_path / "sweep"
    done = run_cli(["train.py", "-m", *SMALL, "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", "seed=0,1",
                    f"hydra.sweep.dir={sweep}"], scene_cache, **exported)
    assert done.returncode == 0, done.stderr[-3000:]
    for job in ("0", "1"):
        written = metrics(sweep / job)
        assert written["status"] == "ok"
        assert written["cost"]["machine"]["threads"] == max(1, cores // 2), job

    unset = {"OMP_NUM_THREADS": None, "MKL_NUM_THREADS": None}
    default = run_cli(["-c", "import torch; print(torch.get_num_threads())"], scene_cache, **unset)
    done = run_cli(["train.py", *SMALL, f"hydra.run.dir={tmp_path / 'plain'}"], scene_cache, **unset)
    assert done.returncode == 0, done.stderr[-3000:]
    assert metrics(tmp_path / "plain")["cost"]["machine"]["threads"] == int(default.stdout)


@pytest.mark.slow  # a submitit sweep of two jobs (14 s on a 2-core AMD EPYC)
def test_submitit_local_sweep_runs_each_job_and_the_report_reads_it(tmp_path, scene_cache, capsys):
    from nerf_lab.tools.report import collect_runs
    from nerf_lab.tools.report import main as report

    sweep = tmp_path / "sweep"
    done = run_cli(["train.py", "-m", *SMALL, "hydra/launcher=slurm_local", "model.lr=0.001,0.002",
                    f"hydra.sweep.dir={sweep}"], scene_cache)
    assert done.returncode == 0, done.stderr[-3000:]
    for job in ("0", "1"):
        written = metrics(sweep / job)
        assert written["status"] == "ok"
        assert written["cost"]["machine"]["threads"] == 1  # the preset's cpus_per_task
    # submitit's own files: a folder per job (its stdout, stderr and pickled result) beside the run dirs
    logs = [p for p in (sweep / ".submitit").iterdir() if p.name[0].isdigit()]
    assert len(logs) == 2 and all(list(p.glob("*_result.pkl")) for p in logs)

    runs = collect_runs([sweep])
    assert [r.dir.name for r in runs] == ["0", "1"] and all(r.ok for r in runs)
    assert sorted(r.setting for r in runs) == ["0.001", "0.002"]
    assert report([str(sweep), "--table"]) == 0
    table = capsys.readouterr().out
    assert "0.001" in table and "0.002" in table


@pytest.mark.slow  # a search, then its resumption (28 s on an AVX2-only CPU)
def test_optuna_search_stores_its_study_resumes_it_and_records_failed_trials(tmp_path, scene_cache):
    import optuna

    from nerf_lab.tools.report import collect_runs

    storage = f"sqlite:///{tmp_path / 'study' / 'optuna.db'}"  # a dir that does not exist yet
    search = ["train.py", "-m", "hparams_search=optuna", *SMALL, f"hydra.sweeper.storage={storage}"]
    done = run_cli([*search, "hydra.sweeper.n_trials=3", f"hydra.sweep.dir={tmp_path / 'first'}"], scene_cache)
    assert done.returncode == 0, done.stderr[-3000:]
    assert (tmp_path / "study" / "optuna.db").is_file()
    study = optuna.load_study(study_name="nerf_psnr", storage=storage)
    assert [t.state.name for t in study.trials] == ["COMPLETE"] * 3
    for job, trial in enumerate(study.trials):  # each trial's value is its run's test PSNR, its params its own
        written = metrics(tmp_path / "first" / str(job))
        assert trial.value == pytest.approx(written["quality"]["test"]["psnr"])
        assert written["config"]["optimizer"]["lr"] == pytest.approx(trial.params["model.lr"])
        assert 1e-3 <= trial.params["model.lr"] <= 2e-2 and trial.params["model.field.width"] in (64, 128, 256)
        assert written["config"]["trainer"]["max_time"] == "00:00:05:00"  # the search's wall-clock budget

    # the same study again, with a trial that fails: it is marked FAIL and the sweep still ends well
    done = run_cli([*search, "hydra.sweeper.n_trials=1", "data.scene=nonexistent",
                    f"hydra.sweep.dir={tmp_path / 'second'}"], scene_cache)
    assert done.returncode == 0, done.stderr[-3000:]
    study = optuna.load_study(study_name="nerf_psnr", storage=storage)
    assert [t.state.name for t in study.trials] == ["COMPLETE"] * 3 + ["FAIL"]
    assert metrics(tmp_path / "second" / "0")["status"] == "failed"
    assert len(collect_runs([tmp_path / "first", tmp_path / "second"])) == 4
