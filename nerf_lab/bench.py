"""Benchmark: how close training and rendering come to this machine's matmul limit.

    python -m nerf_lab.bench [--out bench] [--steps 5] [--cases paper,paper64,small,fast] [--full]

In one command it measures, each case in a fresh process (so each peak RSS is its own):

* the float32 and bfloat16 matmul throughput at the MLP's shapes;
* the training step (forward + backward + Adam, micro-batched exactly as ``NeRFSystem`` trains) in rays/s,
  and as a fraction of the matmul-bound limit: (matmul GFLOP/s) / (matmul FLOPs per ray, counted by
  ``torch.utils.flop_counter`` on the case's model), in float32 and bf16 autocast;
* render throughput (rays/s, seconds per 100×100 image, and per 800×800 image — rendered for real with
  ``--full``, otherwise extrapolated from the 100×100 rate);
* peak RSS of each.

Prints a markdown table and writes ``<out>/bench.json`` and ``<out>/bench.md``. A benchmark, not a test:
timing here is noisy, so every figure is a median over repeats and the bound is measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import platform
import statistics
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch

from nerf_lab.callbacks import peak_rss_bytes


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


CASES = {
    "paper": Case("paper 8x256, 64+128", 8, 256, (4,), 10, 4, True, 64, 128),
    "paper64": Case("paper 8x256, 64+64", 8, 256, (4,), 10, 4, True, 64, 64),
    "small": Case("small 2x128, 32+32", 2, 128, (), 10, 4, True, 32, 32, micro_batch=256),
    "fast": Case("3x128, 32+32 (the fast preset's fine field)", 3, 128, (), 8, 4, False, 32, 32, micro_batch=256),
}


def _median_time(fn, repeats: int, warmup: int = 1) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def matmul_gflops(m: int, k: int, n: int, dtype: torch.dtype, repeats: int = 7) -> float:
    a, b = torch.randn(m, k, dtype=dtype), torch.randn(k, n, dtype=dtype)
    seconds = _median_time(lambda: a @ b, repeats, warmup=2)
    return 2.0 * m * k * n / seconds / 1e9


def _fields(case: Case):
    from nerf_lab.fields import NeRFField

    make = lambda: NeRFField(case.depth, case.width, case.skips, case.pos_freqs, case.dir_freqs, case.use_viewdirs)  # noqa: E731
    return make(), make()


def _rays(n: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    origins = torch.tensor([0.0, -4.0, 0.0]) + 0.1 * torch.randn(n, 3, generator=gen)
    dirs = torch.nn.functional.normalize(torch.tensor([0.0, 1.0, 0.0]) + 0.2 * torch.randn(n, 3, generator=gen), dim=-1)
    return origins, dirs, torch.rand(n, 3, generator=gen)


def _train_step_fn(case: Case, precision: str):
    from nerf_lab.losses import MSELoss
    from nerf_lab.rendering import RaySamplingConfig, render_rays

    torch.manual_seed(0)
    coarse, fine = _fields(case)
    optimizer = torch.optim.Adam([*coarse.parameters(), *fine.parameters()], lr=1e-4)
    sampling = RaySamplingConfig(case.n_coarse, case.n_fine, 2.0, 6.0)
    origins, dirs, target = _rays(case.batch)
    loss_fn, background = MSELoss(), torch.ones(3)

    def step(n_rays: int = case.batch) -> None:
        optimizer.zero_grad(set_to_none=True)
        for start in range(0, n_rays, case.micro_batch):
            rows = slice(start, min(start + case.micro_batch, n_rays))
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16"):
                out = render_rays(coarse, fine, origins[rows], dirs[rows], sampling, background, perturb=True)
                loss = loss_fn(out["rgb"], target[rows]) + loss_fn(out["rgb_coarse"], target[rows])
            (loss * (rows.stop - rows.start) / n_rays).backward()
        optimizer.step()

    return step, (coarse, fine, sampling)


def matmul_flops_per_ray(case: Case) -> float:
    """Matmul FLOPs of one training ray (coarse + fine, forward + backward), counted by torch."""
    from torch.utils.flop_counter import FlopCounterMode

    step, _ = _train_step_fn(case, "fp32")
    n = min(case.micro_batch, 64)
    with FlopCounterMode(display=False) as counter:
        step(n)
    return counter.get_total_flops() / n


def measure_case(case: Case, precision: str, steps: int, full: bool) -> dict:
    """Run in a fresh process: train-step and render throughput of one case at one precision."""
    from nerf_lab.rendering import render_image

    torch.manual_seed(0)
    step, (coarse, fine, sampling) = _train_step_fn(case, precision)
    seconds = _median_time(step, steps, warmup=2)
    train_rss = peak_rss_bytes()
    side = 100
    origins, dirs, _ = _rays(side * side)
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16"):
        render = _median_time(lambda: render_image(coarse, fine, origins, dirs, sampling, torch.ones(3)), max(1, steps // 2))
        result = {"train_rays_per_s": case.batch / seconds, "train_step_s": seconds, "train_peak_rss_mb": train_rss / 2**20,
                  "render_rays_per_s": side * side / render, "render_100_s": render,
                  "render_800_s": render * 64, "render_800_measured": False}
        if full:
            big_o, big_d, _ = _rays(800 * 800)
            start = time.perf_counter()
            render_image(coarse, fine, big_o, big_d, sampling, torch.ones(3))
            result.update(render_800_s=time.perf_counter() - start, render_800_measured=True)
    result["peak_rss_mb"] = peak_rss_bytes() / 2**20
    return result


def _worker(args):
    case, precision, steps, full = args
    return measure_case(case, precision, steps, full)


@dataclass
class Report:
    machine: dict
    matmul_gflops: dict
    rows: list[dict] = field(default_factory=list)


def run(cases: list[str], steps: int, full: bool, out: Path) -> Report:
    from tqdm import tqdm

    threads = torch.get_num_threads()
    machine = {"cpu": platform.processor() or platform.machine(), "torch": torch.__version__, "threads": threads}
    shapes = {}
    for key in cases:
        case = CASES[key]
        rows = case.micro_batch * (case.n_coarse + case.n_fine)  # a fine-pass activation matrix
        shapes[f"{rows}x{case.width}x{case.width}"] = (rows, case.width, case.width)
    matmul = {name: {"fp32": matmul_gflops(*shape, torch.float32), "bf16": matmul_gflops(*shape, torch.bfloat16)}
              for name, shape in shapes.items()}
    report = Report(machine=machine, matmul_gflops=matmul)
    ctx = mp.get_context("spawn")
    jobs = [(key, precision) for key in cases for precision in ("fp32", "bf16")]
    for key, precision in tqdm(jobs, desc="bench", unit="case"):
        case = CASES[key]
        with ctx.Pool(1) as pool:
            measured = pool.map(_worker, [(case, precision, steps, full)])[0]
        flops = matmul_flops_per_ray(case)
        shape = f"{case.micro_batch * (case.n_coarse + case.n_fine)}x{case.width}x{case.width}"
        bound = matmul[shape][precision] * 1e9 / flops
        report.rows.append({"case": case.name, "precision": precision, "mflop_per_ray": flops / 1e6,
                            "bound_rays_per_s": bound, "fraction_of_bound": measured["train_rays_per_s"] / bound,
                            **measured, "config": asdict(case)})
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench.json").write_text(json.dumps(asdict(report), indent=2))
    (out / "bench.md").write_text(markdown(report))
    return report


def markdown(report: Report) -> str:
    lines = [f"torch {report.machine['torch']}, {report.machine['threads']} threads, {report.machine['cpu']}", "",
             "| matmul shape (m×k×n) | fp32 GFLOP/s | bf16 GFLOP/s |", "|---|---:|---:|"]
    lines += [f"| {shape} | {v['fp32']:.0f} | {v['bf16']:.0f} |" for shape, v in report.matmul_gflops.items()]
    lines += ["", "| case | precision | MFLOP/ray | train rays/s | bound rays/s | of bound | train RSS MB | "
              "render rays/s | s / 100² image | s / 800² image | peak RSS MB |",
              "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in report.rows:
        big = f"{r['render_800_s']:.1f}" + ("" if r["render_800_measured"] else " (est.)")
        lines.append(f"| {r['case']} | {r['precision']} | {r['mflop_per_ray']:.0f} | {r['train_rays_per_s']:.0f} | "
                     f"{r['bound_rays_per_s']:.0f} | {r['fraction_of_bound']:.0%} | {r['train_peak_rss_mb']:.0f} | "
                     f"{r['render_rays_per_s']:.0f} | {r['render_100_s']:.2f} | {big} | {r['peak_rss_mb']:.0f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m nerf_lab.bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="bench", help="dir for bench.json and bench.md")
    parser.add_argument("--steps", type=int, default=5, help="timed train steps per case (median)")
    parser.add_argument("--cases", default=",".join(CASES), help=f"comma-separated subset of {','.join(CASES)}")
    parser.add_argument("--full", action="store_true", help="render a real 800x800 image per case (slow)")
    args = parser.parse_args(argv)
    unknown = [c for c in args.cases.split(",") if c not in CASES]
    if unknown:
        parser.error(f"unknown cases {unknown}; choose from {list(CASES)}")
    report = run(args.cases.split(","), args.steps, args.full, Path(args.out))
    print(markdown(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
