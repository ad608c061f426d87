"""The start-up matrix: does any preset collapse to an empty scene? (prints figures; not a test)

    python -m nerf_lab.tools.bench_collapse --presets fast small paper-cpu --scenes default thin mic=PATH \\
        --seeds 0 1 2 --steps 1000 --jobs 2 --out runs/collapse_matrix

Trains every preset × scene × seed as its own ``python train.py`` process (``--jobs`` at a time, each on
``--threads`` CPU threads) into ``OUT/<preset>_<scene>_s<seed>/``, then prints a markdown table of the final
test PSNR per seed and whether the collapse guard saw a collapse in any attempt. Each finished job's
figures go into ``--results`` (JSON, one record per job, written after every job); a job already there or
with a finished (``ok``) metrics.json in its dir is not trained again (an interrupted or failed attempt's dir
is set aside as ``<name>.<status>-<k>`` and the job runs afresh), so an interrupted matrix picks up where it stopped and
``--table-only`` prints the table of what is there. A scene is a simulator scene's name or ``name=DIR`` for a Blender-format
dir (``data=blender``, at ``--real-resolution``).

The presets are ``fast`` and ``small`` as they are, and ``paper-cpu``: the paper's 8×256 model
(``model=default``) at CPU scale (32+32 samples, 256-ray batches). The test pass is cut to what the table
needs (``--test-views`` views, no LPIPS, no turntable).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from nerf_lab.training.record import read_record

PRESETS: dict[str, list[str]] = {
    "fast": ["model=fast"],
    "small": ["model=small"],
    "paper-cpu": ["model=default", "model.n_coarse=32", "model.n_fine=32", "data.batch_size=256"],
}
QUICK_TEST = ["system.model.lpips_nets=[]", "system.turntable_frames=0", "data.val_views=2",
              "trainer.val_check_interval=1000000", "callbacks.model_checkpoint=null"]


def scene_overrides(scene: str, real_resolution: int) -> tuple[str, list[str]]:
    """(the scene's label, the data overrides that select it)."""
    if "=" in scene:
        name, root = scene.split("=", 1)
        return name, ["data=blender", f"data.root={root}", f"data.resolution={real_resolution}"]
    return scene, [f"data.scene={scene}"]


def run_job(name: str, overrides: list[str], out: Path, threads: int, steps: int) -> dict:
    run_dir = out / name
    metrics_path = run_dir / "metrics.json"
    previous = read_record(run_dir) if metrics_path.is_file() else None
    if previous is not None and previous.get("status") != "ok":  # an interrupted or failed attempt: set aside
        attempt = 1
        while (aside := out / f"{name}.{previous.get('status')}-{attempt}").exists():
            attempt += 1
        run_dir.rename(aside)
    if not metrics_path.is_file():
        run_dir.mkdir(parents=True, exist_ok=True)
        env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
        cmd = [sys.executable, "train.py", *overrides, f"hydra.run.dir={run_dir}"]
        t0 = time.perf_counter()
        with open(run_dir / "stdout.log", "w") as log:
            code = subprocess.call(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
        print(f"{name}: exit {code} after {time.perf_counter() - t0:.0f} s", flush=True)
        if not metrics_path.is_file():
            return {"name": name, "status": f"failed (exit {code}, see {run_dir / 'stdout.log'})"}
    metrics = read_record(run_dir)
    guard, cost = metrics.get("collapse_guard", {}), metrics.get("cost", {})
    test = (metrics.get("quality") or {}).get("test") or {}  # none for a run that failed or was stopped
    return {"name": name, "status": metrics.get("status"), "max_steps": steps, "psnr": test.get("psnr"),
            "ssim": test.get("ssim"), "collapse_detected": guard.get("collapse_detected"),
            "restarts": guard.get("restarts"), "fg_background_share": (guard.get("last_check") or {}).get(
                "fg_background_share"), "steps": cost.get("steps"), "train_wall_s": cost.get("train_wall_s"),
            "rays_per_s": cost.get("rays_per_s")}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--presets", nargs="+", default=list(PRESETS), choices=list(PRESETS))
    parser.add_argument("--scenes", nargs="+", default=["default", "thin"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--test-views", type=int, default=5)
    parser.add_argument("--real-resolution", type=int, default=100)
    parser.add_argument("--out", type=Path, default=Path("runs/collapse_matrix"))
    parser.add_argument("--results", type=Path, default=Path("docs/collapse_matrix.json"))
    parser.add_argument("--table-only", action="store_true", help="print the table of --results, train nothing")
    parser.add_argument("--extra", nargs="*", default=[], help="more overrides for every job")
    args = parser.parse_args(argv)
    records = json.loads(args.results.read_text()) if args.results.is_file() else {}
    jobs = []
    for seed in args.seeds:  # seed-major: a cut-short matrix still covers every cell once
        for preset in args.presets:
            for scene in args.scenes:
                label, data = scene_overrides(scene, args.real_resolution)
                overrides = [*PRESETS[preset], *data, f"seed={seed}", f"trainer.max_steps={args.steps}",
                             f"data.test_views={args.test_views}", *QUICK_TEST, *args.extra]
                name = f"{preset}_{label}_s{seed}"
                if records.get(name, {}).get("status") != "ok" or records[name].get("max_steps") != args.steps:
                    jobs.append((name, overrides))
    lock = threading.Lock()

    def run_and_record(job: tuple[str, list[str]]) -> None:
        record = run_job(*job, args.out, args.threads, args.steps)
        with lock:  # re-read: another matrix may share the file
            merged = json.loads(args.results.read_text()) if args.results.is_file() else {}
            merged[record["name"]] = record
            args.results.parent.mkdir(parents=True, exist_ok=True)
            args.results.write_text(json.dumps(merged, indent=1, sort_keys=True) + "\n")
            records.update(merged)

    if not args.table_only:
        with ThreadPoolExecutor(args.jobs) as pool:
            list(pool.map(run_and_record, jobs))
    print(table(records, args.presets, [scene_overrides(s, 0)[0] for s in args.scenes], args.seeds))


def table(by_name: dict[str, dict], presets: list[str], scenes: list[str], seeds: list[int]) -> str:
    """Markdown: a row per preset and scene, the test PSNR of each seed (``*``: the guard saw a collapse)."""
    lines = ["| preset | scene | " + " | ".join(f"seed {s}" for s in seeds) + " | collapsed |",
             "|---|---|" + "---:|" * len(seeds) + "---|"]
    for preset in presets:
        for scene in scenes:
            cells, collapsed, done = [], 0, 0
            for seed in seeds:
                r = by_name.get(f"{preset}_{scene}_s{seed}", {})
                if r.get("psnr") is None:
                    cells.append(r.get("status", "—") or "—")
                    continue
                collapsed += bool(r.get("collapse_detected"))
                done += 1
                cells.append(f"{r['psnr']:.2f}" + ("*" if r.get("collapse_detected") else ""))
            lines.append(f"| {preset} | {scene} | " + " | ".join(cells) + f" | {collapsed} of {done} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
