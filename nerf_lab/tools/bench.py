"""Benchmark: how close training and rendering come to this machine's matmul limit.

    python -m nerf_lab.tools.bench [--out bench] [--steps 5] [--cases paper,paper64,small,fast] [--full] [--compile]
                             [--no-allocator] [--no-fuse]

In one command it measures, each case in a fresh process (so each peak RSS is its own):

* the float32 and bfloat16 matmul throughput at the MLP's shapes;
* field evaluations per ray (``samples/ray``): fewer than the samples drawn in the occupancy cases
  (``fast_occupancy``, ``hashgrid``), whose grid keeps a fixed ball about the origin that the rays aim through;
* the training step (forward + backward + Adam, micro-batched exactly as ``NeRFSystem`` trains) in rays/s,
  and as a fraction of the matmul-bound limit: (matmul GFLOP/s) / (matmul FLOPs per ray, counted by
  ``torch.utils.flop_counter`` on the case's model), in float32 and bf16 autocast;
* render throughput (rays/s, seconds per 100×100 image, and per 800×800 image — rendered for real with
  ``--full``, otherwise extrapolated from the 100×100 rate);
* peak memory of training and of rendering apart (RSS on the CPU, allocated CUDA memory on a GPU);
* field evaluations per second in training (``samples/s``), and on the CPU where a step's time goes by phase
  (encoding forward and backward, MLPs forward and backward, sampling/packing, rendering, optimiser:
  :mod:`nerf_lab.tools.bench_phases`);
* on the CPU, the share of a step's time spent in GEMM kernels (``torch.profiler``) and the GFLOP/s those
  GEMMs reach inside the step: a gap to the bound is then time outside the matmuls, or matmuls at shapes
  (backward's transposes, thin heads) slower than the bound's.

``--device cuda`` runs the same cases on a GPU (bf16 autocast on CUDA) and reports the same ratios.

Each case runs as training runs: with ``nerf_lab.training.allocator.keep_freed_memory`` applied (``--no-allocator``
measures glibc's default malloc instead), eager fields and the fused linear + ReLU kernel (``--no-fuse``:
``nn.Linear`` then ReLU); ``--compile`` measures ``torch.compile``d fields
instead (the compile time is in ``warmup_s``, not the median).

Prints a markdown table and writes ``<out>/bench.json`` and ``<out>/bench.md``. A benchmark, not a test:
timing here is noisy, so every figure is a median over repeats and the bound is measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import statistics
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch

from nerf_lab.training.callbacks import peak_rss_bytes, reset_peak_rss
from nerf_lab.engine.fused import fused_kernel_available


@dataclass(frozen=True)
class Case:
    name: str
    depth: int
    width: int
    skips: tuple[int, ...]
    pos_freqs: int
    dir_freqs: int
    use_viewdirs: bool
    n_coarse: int
    n_fine: int
    batch: int = 1024
    micro_batch: int = 128
    render_chunk: int | str = "auto"  # rays per render chunk; auto: as the model picks (engine.device.render_chunk_for)
    field: str = "mlp"  # mlp (NeRFField, coarse + fine) or hashgrid (HashGridField, one field)
    occupancy: bool = False  # skip empty space with a grid occupied only within occupied_radius of the origin
    occupied_radius: float = 0.5
    encoding_compile: bool | str = "auto"  # the hash grid's model.field.compile


#: The bench's occupancy cases keep the samples within ``Case.occupied_radius`` of the origin (the rays aim through
#: it): a fixed sparsity standing for a trained grid's. At 0.5, 2.2 of 64 samples per ray; at 0.75, ~6 of 64 (what
#: the hash grid kept training on mic at 100×100 with 64 samples, 5.5-6.1); at 0.65, ~8.4 of the hash grid's 128
#: (on mic, 8.39).
HASHGRID_RADIUS = 0.65

CASES = {
    "paper": Case("paper 8x256, 64+128", 8, 256, (4,), 10, 4, True, 64, 128),
    "paper64": Case("paper 8x256, 64+64", 8, 256, (4,), 10, 4, True, 64, 64),
    "small": Case("small 2x128, 32+32", 2, 128, (), 10, 4, True, 32, 32, micro_batch=256),
    "fast": Case("3x128, 32+32 (the fast preset's fine field)", 3, 128, (), 8, 4, False, 32, 32, micro_batch=256),
    "fast_occupancy": Case("fast + occupancy grid", 3, 128, (), 8, 4, False, 32, 32, micro_batch=256, occupancy=True),
    "hashgrid": Case("hash grid (model=hashgrid), 128 + occupancy", 1, 64, (), 0, 0, True, 128, 0, micro_batch=1024,
                     field="hashgrid", occupancy=True, occupied_radius=HASHGRID_RADIUS),
    "hashgrid_eager": Case("hash grid, eager encoding (model.field.compile=false)", 1, 64, (), 0, 0, True, 128, 0,
                           micro_batch=1024, field="hashgrid", occupancy=True, encoding_compile=False,
                           occupied_radius=HASHGRID_RADIUS),
}


def _synchronize(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize(device)


def _median_time(fn, repeats: int, warmup: int = 1, device: str = "cpu") -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        _synchronize(device)
        start = time.perf_counter()
        fn()
        _synchronize(device)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def matmul_gflops(m: int, k: int, n: int, dtype: torch.dtype, repeats: int = 7, device: str = "cpu") -> float:
    a, b = torch.randn(m, k, dtype=dtype, device=device), torch.randn(k, n, dtype=dtype, device=device)
    seconds = _median_time(lambda: a @ b, repeats, warmup=2, device=device)
    return 2.0 * m * k * n / seconds / 1e9


def linear_relu_ms(m: int, k: int, n: int, dtype: torch.dtype, fused: bool, repeats: int = 7,
                   device: str = "cpu") -> float:
    """Milliseconds of one forward linear + bias + ReLU layer, (m, k) -> (m, n): fused kernel or nn.Linear + ReLU."""
    from nerf_lab.engine.fused import linear_relu

    x, layer = torch.randn(m, k, dtype=dtype, device=device), torch.nn.Linear(k, n, dtype=dtype, device=device)
    with torch.no_grad():
        return 1e3 * _median_time(lambda: linear_relu(x, layer, fused=fused), repeats, warmup=2, device=device)


def _fields(case: Case, device: str = "cpu", fused: bool = True):
    """(coarse, fine or None) as the case trains them; the hash grid as conf/model/hashgrid.yaml builds it."""
    from nerf_lab.engine.fields import HashGridField, NeRFField

    if case.field == "hashgrid":
        return HashGridField(aabb=(-2, -2, -2, 2, 2, 2), n_levels=8, n_features=4, log2_table_size=16,
                             max_resolution=256, fuse_linear_relu=fused,
                             compile=case.encoding_compile).to(device), None
    make = lambda: NeRFField(case.depth, case.width, case.skips, case.pos_freqs, case.dir_freqs, case.use_viewdirs,  # noqa: E731
                             fuse_linear_relu=fused)
    return make().to(device), make().to(device)


def _occupancy(case: Case, device: str = "cpu"):
    """The case's occupancy grid: cells within ``case.occupied_radius`` of the origin occupied, skipping on; or None."""
    if not case.occupancy:
        return None
    from nerf_lab.engine.occupancy import OccupancyGrid

    grid = OccupancyGrid(aabb=(-2, -2, -2, 2, 2, 2), resolution=64, step_size=4.0 / case.n_coarse).to(device)
    r = grid.resolution
    axis = (torch.arange(r, device=device) + 0.5) / r * 4 - 2
    centres = torch.stack(torch.meshgrid(axis, axis, axis, indexing="ij"), dim=-1).reshape(-1, 3)
    grid.occupied.copy_(centres.norm(dim=-1) < case.occupied_radius)
    grid.skipping.fill_(True)
    return grid


def _rays(n: int, seed: int = 0, device: str = "cpu") -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    origins = torch.tensor([0.0, -4.0, 0.0]) + 0.1 * torch.randn(n, 3, generator=gen)
    dirs = torch.nn.functional.normalize(torch.tensor([0.0, 1.0, 0.0]) + 0.2 * torch.randn(n, 3, generator=gen), dim=-1)
    return origins.to(device), dirs.to(device), torch.rand(n, 3, generator=gen).to(device)


def _autocast(device: str, precision: str):
    return torch.autocast(torch.device(device).type, dtype=torch.bfloat16, enabled=precision == "bf16")


def _train_step_fn(case: Case, precision: str, compiled: bool = False, device: str = "cpu", fused: bool = True):
    from nerf_lab.engine.losses import MSELoss
    from nerf_lab.training.optim import adam
    from nerf_lab.engine import volume_rendering
    from nerf_lab.engine.volume_rendering import RaySamplingConfig

    torch.manual_seed(0)
    coarse, fine = _fields(case, device, fused)
    fields = [f for f in (coarse, fine) if f is not None]
    if compiled:
        for f in fields:
            f.compile()
    optimizer = adam([p for f in fields for p in f.parameters()], lr=1e-4)  # as training builds it
    sampling = RaySamplingConfig(case.n_coarse, case.n_fine, 2.0, 6.0)
    occupancy = _occupancy(case, device)
    origins, dirs, target = _rays(case.batch, device=device)
    loss_fn, background = MSELoss(), torch.ones(3, device=device)
    counted = {"samples": 0, "rays": 0}

    def step(n_rays: int = case.batch) -> None:
        optimizer.zero_grad(set_to_none=True)
        for start in range(0, n_rays, case.micro_batch):
            rows = slice(start, min(start + case.micro_batch, n_rays))
            with _autocast(device, precision):
                out = volume_rendering.render_rays(coarse, fine, origins[rows], dirs[rows], sampling, background,
                                                   perturb=True, occupancy=occupancy)  # looked up: bench_phases labels it
                loss = loss_fn(out["rgb"], target[rows]) + loss_fn(out["rgb_coarse"], target[rows])
            (loss * (rows.stop - rows.start) / n_rays).backward()
            counted["samples"] += int(out["samples"])
            counted["rays"] += rows.stop - rows.start
        optimizer.step()

    step.counted = counted
    return step, (coarse, fine, sampling, occupancy)


def matmul_flops_per_ray(case: Case) -> float:
    """Matmul FLOPs of one training ray (coarse + fine, forward + backward), counted by torch.

    Counted on the unfused layers (the same function): the flop counter has no formula for oneDNN's fused op.
    """
    from torch.utils.flop_counter import FlopCounterMode

    step, _ = _train_step_fn(case, "fp32", fused=False)
    n = min(case.micro_batch, 64)
    with FlopCounterMode(display=False) as counter:
        step(n)
    return counter.get_total_flops() / n


#: the ops that run the MLP's GEMMs on the CPU (oneDNN's fused linear + bias + ReLU among them)
MATMUL_OPS = frozenset({"aten::mm", "aten::addmm", "aten::bmm", "aten::matmul", "mkldnn::_linear_pointwise"})


def step_profile(step, top: int = 8) -> dict:
    """Where one step's CPU time goes (``torch.profiler`` self times): the share inside GEMM kernels, and the
    ``top`` other ops by their share, largest first (what is not GEMM).

    The GEMM share splits a gap to the matmul bound into time outside the matmuls (1 - share) and matmuls
    running slower than the bound's shape (the rest).

    Returns:
        {"matmul_share": float, "other_ops": [{"op": str, "share": float, "calls": int}, ...]}
    """
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        step()
    events = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in events)
    if not total:
        return {"matmul_share": float("nan"), "other_ops": []}
    others = sorted((e for e in events if e.key not in MATMUL_OPS and e.self_cpu_time_total > 0),
                    key=lambda e: e.self_cpu_time_total, reverse=True)[:top]
    return {"matmul_share": sum(e.self_cpu_time_total for e in events if e.key in MATMUL_OPS) / total,
            "other_ops": [{"op": e.key, "share": e.self_cpu_time_total / total, "calls": e.count} for e in others]}


def matmul_share_of_step(step) -> float:
    """The fraction of one step's CPU time spent inside GEMM kernels (:func:`step_profile`)."""
    return step_profile(step)["matmul_share"]


def _peak_memory_mb(device: str) -> float:
    if device.startswith("cuda"):
        return torch.cuda.max_memory_allocated(device) / 2**20
    return peak_rss_bytes() / 2**20


def measure_case(case: Case, precision: str, steps: int, full: bool, compiled: bool = False,
                 allocator: bool = True, device: str = "cpu", fused: bool = True) -> dict:
    """Run in a fresh process: train-step and render throughput of one case at one precision.

    Memory is peak RSS on the CPU and peak allocated CUDA memory on a GPU, for training and rendering apart.
    """
    from nerf_lab.training.allocator import keep_freed_memory
    from nerf_lab.engine.volume_rendering import render_image

    if allocator:
        keep_freed_memory()
    torch.manual_seed(0)
    step, (coarse, fine, sampling, occupancy) = _train_step_fn(case, precision, compiled, device, fused)
    warm_start = time.perf_counter()
    step()
    step()
    _synchronize(device)
    warmup_s = time.perf_counter() - warm_start
    seconds = _median_time(step, steps, warmup=0, device=device)
    train_peak = _peak_memory_mb(device)
    side = 100
    origins, dirs, _ = _rays(side * side, device=device)
    background = torch.ones(3, device=device)
    from nerf_lab.engine.device import render_chunk_for

    try:
        chunk = render_chunk_for(torch.device(device), case.n_coarse + case.n_fine, case.render_chunk,
                                 skipping=occupancy is not None)
    except TypeError:  # an engine before render_chunk_for(skipping=) (a "before" run): its own chunk
        chunk = render_chunk_for(torch.device(device), case.n_coarse + case.n_fine, case.render_chunk)
    render_fn = lambda o, d: render_image(coarse, fine, o, d, sampling, background, chunk=chunk,  # noqa: E731
                                          occupancy=occupancy)
    if device.startswith("cuda"):
        torch.cuda.reset_peak_memory_stats(device)
    separate = device.startswith("cuda") or reset_peak_rss()
    with _autocast(device, precision):
        render = _median_time(lambda: render_fn(origins, dirs), max(1, steps // 2), device=device)
        samples_per_ray = step.counted["samples"] / max(1, step.counted["rays"])
        result = {"train_rays_per_s": case.batch / seconds, "train_step_s": seconds, "warmup_s": warmup_s,
                  "samples_per_ray": samples_per_ray,
                  "train_peak_mb": train_peak,
                  "render_rays_per_s": side * side / render, "render_100_s": render,
                  "render_800_s": render * 64, "render_800_measured": False, "render_chunk": chunk}
        if full:
            big_o, big_d, _ = _rays(800 * 800, device=device)
            _synchronize(device)
            start = time.perf_counter()
            render_fn(big_o, big_d)
            _synchronize(device)
            result.update(render_800_s=time.perf_counter() - start, render_800_measured=True)
    # with no way to reset the mark, the render peak is the whole process's peak (an upper bound)
    result["render_peak_mb"] = _peak_memory_mb(device) if separate else peak_rss_bytes() / 2**20
    result["memory"] = "CUDA allocated" if device.startswith("cuda") else "RSS"
    # profiled last: the profiled step's memory must not count towards the render's peak
    profiled = None if device.startswith("cuda") else step_profile(step)
    result["matmul_share"] = profiled["matmul_share"] if profiled else None
    result["other_ops"] = profiled["other_ops"] if profiled else []
    if not device.startswith("cuda"):
        from nerf_lab.tools.bench_phases import phase_shares

        result["phases"] = phase_shares(step)
    result["train_samples_per_s"] = result["train_rays_per_s"] * samples_per_ray
    return result


def _worker(args):
    return measure_case(*args)


@dataclass
class Report:
    machine: dict
    matmul_gflops: dict
    rows: list[dict] = field(default_factory=list)


def default_precisions(device: str = "cpu") -> list[str]:
    """fp32 and bf16, but fp32 alone on a CPU without oneDNN's bf16 kernels (AVX2 only), where a bf16 step runs
    PyTorch's fallback GEMM some 40x slower than float32 and ``trainer.precision=auto`` trains in float32."""
    from nerf_lab.engine.device import cpu_has_bf16

    return ["fp32", "bf16"] if device != "cpu" or cpu_has_bf16() else ["fp32"]


def run(cases: list[str], steps: int, full: bool, out: Path, compiled: bool = False, allocator: bool = True,
        device: str = "cpu", fused: bool = True, precisions: list[str] | None = None) -> Report:
    from tqdm import tqdm

    threads = torch.get_num_threads()
    from nerf_lab.training.machine import cpu_model

    machine = {"cpu": cpu_model(), "torch": torch.__version__, "threads": threads,
               "allocator": "keep_freed_memory" if allocator else "glibc default", "device": device,
               "linear_relu": "fused (oneDNN)" if fused and fused_kernel_available() and device == "cpu" else "unfused",
               "gpu": torch.cuda.get_device_name(device) if device.startswith("cuda") else None}
    shapes = {}
    for key in cases:
        case = CASES[key]
        shapes[_shape(case)] = (case.micro_batch * (case.n_coarse + case.n_fine), case.width, case.width)
    precisions = precisions or default_precisions(device)
    dtypes = {key: dtype for key, dtype in {"fp32": torch.float32, "bf16": torch.bfloat16}.items() if key in precisions}
    matmul = {name: {key: matmul_gflops(*shape, dtype, device=device) for key, dtype in dtypes.items()}
              for name, shape in shapes.items()}
    for name, shape in shapes.items():  # what fusing the bias and ReLU into the GEMM saves, layer by layer
        for key, dtype in dtypes.items():
            matmul[name][f"{key}_layer_ms"] = linear_relu_ms(*shape, dtype, fused=False, device=device)
            matmul[name][f"{key}_fused_layer_ms"] = linear_relu_ms(*shape, dtype, fused=True, device=device)
    report = Report(machine=machine, matmul_gflops=matmul)
    ctx = mp.get_context("spawn")
    jobs = [(key, precision, compiled) for key in cases for precision in precisions]
    flops_per_ray: dict[str, float] = {}
    for key, precision, comp in tqdm(jobs, desc="bench", unit="case"):
        case = CASES[key]
        with ctx.Pool(1) as pool:
            measured = pool.map(_worker, [(case, precision, steps, full, comp, allocator, device, fused)])[0]
        if key not in flops_per_ray:  # the same for both precisions
            flops_per_ray[key] = matmul_flops_per_ray(case)
        flops = flops_per_ray[key]
        shape = _shape(case)
        bound = matmul[shape][precision] * 1e9 / flops
        share = measured["matmul_share"]
        in_step = flops * case.batch / (share * measured["train_step_s"]) / 1e9 if share else None
        report.rows.append({"case": case.name, "precision": precision, "compiled": comp, "mflop_per_ray": flops / 1e6,
                            "bound_rays_per_s": bound, "fraction_of_bound": measured["train_rays_per_s"] / bound,
                            "matmul_gflops_in_step": in_step, **measured, "config": asdict(case)})
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench.json").write_text(json.dumps(asdict(report), indent=2))
    (out / "bench.md").write_text(markdown(report))
    return report


def _shape(case: Case) -> str:
    """The case's fine-pass activation matrix (m×k×n) that its matmul bound is measured at."""
    return f"{case.micro_batch * (case.n_coarse + case.n_fine)}x{case.width}x{case.width}"


def markdown(report: Report) -> str:
    m = report.machine
    where = m["gpu"] if m.get("gpu") else f"{m['threads']} threads, {m['cpu']}"
    memory = report.rows[0]["memory"] if report.rows else "RSS"
    fused = f", linear+ReLU: {m['linear_relu']}" if "linear_relu" in m else ""
    lines = [f"torch {m['torch']}, {where}, malloc: {m['allocator']}{fused}; memory columns: peak {memory}", "",
             "| matmul shape (m×k×n) | fp32 GFLOP/s | bf16 GFLOP/s | linear+bias+ReLU fp32 ms: nn.Linear / fused | "
             "bf16 ms: nn.Linear / fused |", "|---|---:|---:|---:|---:|"]
    number = lambda v, key: f"{v[key]:.0f}" if key in v else "—"  # noqa: E731
    layer_ms = lambda v, key: (f"{v[key + '_layer_ms']:.2f} / {v[key + '_fused_layer_ms']:.2f}"  # noqa: E731
                               if key in v else "—")
    lines += [f"| {shape} | {number(v, 'fp32')} | {number(v, 'bf16')} | {layer_ms(v, 'fp32')} | {layer_ms(v, 'bf16')} |"
              for shape, v in report.matmul_gflops.items()]
    lines += ["", "| case | precision | samples/ray | MFLOP/ray | train rays/s | bound rays/s | of bound | "
              "matmul share of step | GEMM GFLOP/s in step | train MB | render rays/s | s / 100² image | "
              "s / 800² image | render MB |",
              "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in report.rows:
        big = f"{r['render_800_s']:.1f}" + ("" if r["render_800_measured"] else " (est.)")
        precision = r["precision"] + (" compiled" if r.get("compiled") else "")
        share = "—" if r.get("matmul_share") is None else f"{r['matmul_share']:.0%}"
        in_step = "—" if r.get("matmul_gflops_in_step") is None else f"{r['matmul_gflops_in_step']:.0f}"
        samples = "—" if r.get("samples_per_ray") is None else f"{r['samples_per_ray']:.1f}"
        lines.append(f"| {r['case']} | {precision} | {samples} | {r['mflop_per_ray']:.0f} | {r['train_rays_per_s']:.0f} | "
                     f"{r['bound_rays_per_s']:.0f} | {r['fraction_of_bound']:.0%} | {share} | {in_step} | "
                     f"{r['train_peak_mb']:.0f} | "
                     f"{r['render_rays_per_s']:.0f} | {r['render_100_s']:.2f} | {big} | {r['render_peak_mb']:.0f} |")
    lines += compiled_against_eager(report.rows)
    phased = [r for r in report.rows if r.get("phases")]
    if phased:
        from nerf_lab.tools.bench_phases import PHASES

        lines += ["", "Where a train step's time goes, by phase (share of one profiled step's CPU time; "
                  "nerf_lab/tools/bench_phases.py), and the field evaluations per second", "",
                  "| case | precision | samples/s | " + " | ".join(PHASES) + " |",
                  "|---|---|---:|" + "---:|" * len(PHASES)]
        for r in phased:
            shares = " | ".join(f"{r['phases'][phase]:.0%}" for phase in PHASES)
            lines.append(f"| {r['case']} | {r['precision']} | {r['train_samples_per_s']:,.0f} | {shares} |")
    profiled = [r for r in report.rows if r.get("other_ops")]
    if profiled:
        lines += ["", "What is not GEMM: the largest other ops of one profiled train step (self CPU time, share of "
                  "the step)", "", "| case | precision | ops |", "|---|---|---|"]
        for r in profiled:
            ops = ", ".join(f"{o['op'].removeprefix('aten::')} {o['share']:.0%}" for o in r["other_ops"])
            lines.append(f"| {r['case']} | {r['precision']} | {ops} |")
    return "\n".join(lines) + "\n"


def compiled_against_eager(rows: list[dict]) -> list[str]:
    """A line per precision at which both ``hashgrid`` (the encoding compiled where it compiles) and
    ``hashgrid_eager`` ran: the compiled step's train rays/s over the eager one's (>= 1: compiling pays on this
    machine's threads)."""
    by = {(r["case"], r["precision"]): r for r in rows}
    lines = []
    for precision in dict.fromkeys(r["precision"] for r in rows):
        compiled, eager = by.get((CASES["hashgrid"].name, precision)), by.get((CASES["hashgrid_eager"].name, precision))
        if compiled and eager:
            ratio = compiled["train_rays_per_s"] / eager["train_rays_per_s"]
            lines.append(f"\nThe hash grid's step with its encoding compiled, against eager ({precision}): "
                         f"{ratio:.2f}x the train rays/s ({'as fast or faster' if ratio >= 1 else 'SLOWER'}).")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m nerf_lab.tools.bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="bench", help="dir for bench.json and bench.md")
    parser.add_argument("--steps", type=int, default=5, help="timed train steps per case (median)")
    parser.add_argument("--cases", default=",".join(CASES), help=f"comma-separated subset of {','.join(CASES)}")
    parser.add_argument("--full", action="store_true", help="render a real 800x800 image per case (slow)")
    parser.add_argument("--compile", action="store_true", help="torch.compile the fields (instead of eager)")
    parser.add_argument("--no-allocator", action="store_true", help="glibc's default malloc settings")
    parser.add_argument("--no-fuse", action="store_true", help="unfused linear + ReLU layers (nn.Linear, then ReLU)")
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu",
                        help="cpu or cuda[:N] (default: cuda when available)")
    parser.add_argument("--precisions", default=None,
                        help="comma-separated subset of fp32,bf16 (default: both; fp32 alone on a CPU without bf16 "
                             "kernels)")
    args = parser.parse_args(argv)
    if args.steps < 1:
        parser.error(f"--steps {args.steps}: expected a whole number >= 1 (timed steps per case)")
    precisions = args.precisions.split(",") if args.precisions else None
    if precisions and not set(precisions) <= {"fp32", "bf16"}:
        parser.error(f"--precisions {args.precisions}: choose from fp32,bf16")
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        parser.error(f"--device {args.device}: CUDA is not available here")
    unknown = [c for c in args.cases.split(",") if c not in CASES]
    if unknown:
        parser.error(f"unknown cases {unknown}; choose from {list(CASES)}")
    report = run(args.cases.split(","), args.steps, args.full, Path(args.out), args.compile, not args.no_allocator,
                 args.device, not args.no_fuse, precisions)
    print(markdown(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
