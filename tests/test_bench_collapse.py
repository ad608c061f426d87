"""The collapse matrix's job runner: a finished job is read back, an interrupted one is set aside and rerun."""

from __future__ import annotations

import json

from conftest import made_up_ok_record

from nerf_lab.tools import bench_collapse


def finished_run(cmd, env, stdout, stderr):
    """Stands in for ``python train.py ...``: writes an ok metrics.json into the job's run dir."""
    run_dir = next(a.split("=", 1)[1] for a in cmd if a.startswith("hydra.run.dir="))
    metrics = made_up_ok_record(psnr=25.0)
    with open(f"{run_dir}/metrics.json", "w") as f:
        json.dump(metrics, f)
    return 0


def test_an_interrupted_attempt_is_set_aside_and_the_job_runs_afresh(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(bench_collapse.subprocess, "call", lambda *a, **k: calls.append(a) or finished_run(*a, **k))
    job = tmp_path / "fast_thin_s1"
    job.mkdir()
    (job / "metrics.json").write_text(json.dumps({"status": "interrupted", "signal": "SIGTERM", "step": 3,
                                                 "checkpoint": "last.ckpt", "resume": "python train.py ckpt_path=..."}))
    record = bench_collapse.run_job("fast_thin_s1", ["data.scene=thin"], tmp_path, 1, 10)
    assert len(calls) == 1 and record["status"] == "ok" and record["psnr"] == 25.0
    assert (tmp_path / "fast_thin_s1.interrupted-1" / "metrics.json").is_file()  # the old attempt is kept aside
    # a finished job is read back, not trained again
    assert bench_collapse.run_job("fast_thin_s1", ["data.scene=thin"], tmp_path, 1, 10)["psnr"] == 25.0
    assert len(calls) == 1


def test_a_finished_run_without_test_metrics_is_recorded_not_a_crash(tmp_path):
    job = tmp_path / "small_fog_s2"
    job.mkdir()
    untested = made_up_ok_record()
    untested["quality"].update(test={}, per_view=[], test_views=0)
    (job / "metrics.json").write_text(json.dumps(untested))
    record = bench_collapse.run_job("small_fog_s2", [], tmp_path, 1, 10)
    assert record["status"] == "ok" and record["psnr"] is None
