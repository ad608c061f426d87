"""The benchmark's accounting: FLOPs per ray match the MLP's shapes, and a case measures what it says."""

from __future__ import annotations

import json

import pytest
import torch

from nerf_lab.tools import bench
from nerf_lab.engine.fused import linear_relu


def tiny_case(**changes) -> bench.Case:
    values = dict(name="tiny 2x16", depth=2, width=16, skips=(), pos_freqs=2, dir_freqs=2, use_viewdirs=False,
                  n_coarse=4, n_fine=4, batch=16, micro_batch=8)
    return bench.Case(**{**values, **changes})


def test_matmul_flops_per_ray_is_the_mlp_count():
    # per sample forward: 2 * (15x16 + 16x16 + 16x1 + 16x3) multiply-adds; backward twice that, less the first
    # layer's input gradient (positions need none). A training ray evaluates 4 coarse + (4 + 4) fine samples.
    forward = 2 * (15 * 16 + 16 * 16 + 16 * 1 + 16 * 3)
    per_sample = 3 * forward - 2 * 15 * 16
    assert bench.matmul_flops_per_ray(tiny_case()) == 12 * per_sample


def test_measure_case_reports_throughput_render_and_memory():
    result = bench.measure_case(tiny_case(), "bf16", steps=1, full=False)
    assert result["train_rays_per_s"] > 0 and result["render_rays_per_s"] > 0
    assert result["render_800_s"] == result["render_100_s"] * 64 and result["render_800_measured"] is False
    assert result["train_peak_mb"] > 0 and result["render_peak_mb"] > 0 and result["memory"] == "RSS"
    assert 0 < result["matmul_share"] < 1


def test_matmul_share_counts_gemm_time_only():
    a, b = torch.randn(512, 512), torch.randn(512, 512)
    assert bench.matmul_share_of_step(lambda: a @ b) > 0.5
    assert bench.matmul_share_of_step(lambda: (a.exp() + b).sum()) == 0.0
    layer = torch.nn.Linear(512, 512)
    assert bench.matmul_share_of_step(lambda: linear_relu(a, layer, fused=True)) > 0.3  # the fused kernel counts


@pytest.mark.slow  # a bench run in both precisions (15 s on a 2-core AMD EPYC)
def test_markdown_lists_every_row(tmp_path, monkeypatch):
    monkeypatch.setitem(bench.CASES, "tiny", tiny_case())
    report = bench.run(["tiny"], steps=1, full=False, out=tmp_path, precisions=["fp32", "bf16"])
    rows = json.loads((tmp_path / "bench.json").read_text())["rows"]
    assert [(r["precision"], r["compiled"]) for r in rows] == [("fp32", False), ("bf16", False)]
    assert all(0 < r["fraction_of_bound"] for r in rows)
    assert all(r["matmul_gflops_in_step"] > 0 for r in rows)
    table = (tmp_path / "bench.md").read_text()
    # the main table, where a step's time goes by phase, what is not GEMM
    assert table == bench.markdown(report) and table.count("| tiny 2x16 |") == 6
    for row in rows:  # the other ops, largest first, no GEMM among them, shares that add up to at most the rest
        shares = [o["share"] for o in row["other_ops"]]
        assert shares == sorted(shares, reverse=True) and 0 < sum(shares) <= 1 - row["matmul_share"] + 1e-6
        assert not {o["op"] for o in row["other_ops"]} & bench.MATMUL_OPS


def test_default_precisions_leave_bf16_out_on_a_cpu_without_bf16_kernels(monkeypatch):
    from nerf_lab.engine import device

    monkeypatch.setattr(device, "cpu_has_bf16", lambda: False)
    assert bench.default_precisions("cpu") == ["fp32"]
    assert bench.default_precisions("cuda") == ["fp32", "bf16"]
    monkeypatch.setattr(device, "cpu_has_bf16", lambda: True)
    assert bench.default_precisions("cpu") == ["fp32", "bf16"]


def test_occupancy_and_hash_grid_cases_count_the_samples_they_evaluate():
    dense = bench.measure_case(tiny_case(), "fp32", steps=1, full=False)
    assert dense["samples_per_ray"] == 4 + 8  # every sample: 4 coarse, then 4 + 4 fine
    skipping = bench.measure_case(tiny_case(occupancy=True), "fp32", steps=1, full=False)
    assert 0 < skipping["samples_per_ray"] < dense["samples_per_ray"]  # only the ball about the origin
    hashgrid = bench.measure_case(tiny_case(field="hashgrid", n_fine=0, width=64, occupancy=True, n_coarse=16),
                                  "bf16", steps=1, full=False)
    assert 0 < hashgrid["samples_per_ray"] < 16 and hashgrid["train_rays_per_s"] > 0


@pytest.mark.parametrize(("args", "message"), [
    (["--steps", "0"], "--steps 0: expected a whole number >= 1 (timed steps per case)"),
    (["--cases", "nosuch"], "unknown cases ['nosuch']; choose from"),
    (["--precisions", "fp8"], "--precisions fp8: choose from fp32,bf16"),
])
def test_a_bad_bench_argument_is_one_line_and_exit_status_2(args, message, capsys):
    with pytest.raises(SystemExit) as stop:
        bench.main(args)
    err = capsys.readouterr().err
    assert stop.value.code == 2 and "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith(f"python -m nerf_lab.tools.bench: error: {message}"), err


def test_a_hash_grid_step_splits_into_its_phases_and_the_engine_is_given_back():
    """Every phase of a hash-grid step gets time: the encoding's forward and its backward (the scatter into the
    table, linked to the gather that made it), the MLPs both ways, the sampling/packing, the compositing, the
    optimiser; the shares sum to 1, and the engine's functions are themselves again afterwards."""
    from nerf_lab.engine import hashgrid, volume_rendering
    from nerf_lab.tools.bench_phases import PHASES, labelled_phases, phase_shares

    originals = (hashgrid.HashEncoding.forward, volume_rendering.render_rays, volume_rendering.evaluate_field)
    step, _ = bench._train_step_fn(tiny_case(field="hashgrid", n_fine=0, width=64, occupancy=True, n_coarse=16,
                                             batch=256, micro_batch=256), "fp32")
    step()
    shares = phase_shares(step)
    assert list(shares) == list(PHASES) and sum(shares.values()) == pytest.approx(1.0)
    for phase in PHASES[:-1]:
        assert shares[phase] > 0, (phase, shares)
    assert shares["other"] < 0.5, shares  # the labels cover most of the step
    assert (hashgrid.HashEncoding.forward, volume_rendering.render_rays, volume_rendering.evaluate_field) == originals
    with labelled_phases():
        assert hashgrid.HashEncoding.forward is not originals[0]


def test_the_compiled_hash_grid_step_is_set_against_the_eager_one_per_precision():
    rows = [{"case": bench.CASES["hashgrid"].name, "precision": "fp32", "train_rays_per_s": 300.0},
            {"case": bench.CASES["hashgrid_eager"].name, "precision": "fp32", "train_rays_per_s": 100.0},
            {"case": bench.CASES["hashgrid"].name, "precision": "bf16", "train_rays_per_s": 90.0},
            {"case": bench.CASES["hashgrid_eager"].name, "precision": "bf16", "train_rays_per_s": 100.0},
            {"case": bench.CASES["fast"].name, "precision": "fp32", "train_rays_per_s": 5.0}]
    lines = bench.compiled_against_eager(rows)
    assert len(lines) == 2
    assert "(fp32): 3.00x the train rays/s (as fast or faster)" in lines[0]
    assert "(bf16): 0.90x the train rays/s (SLOWER)" in lines[1]
    assert bench.compiled_against_eager(rows[:1] + rows[4:]) == []
