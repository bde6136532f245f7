"""Wall time of the 500-scene evaluation on the batched simulator against the single runner.

    python benchmarks/eval_batch_speed.py [--policy sarl] [--episodes 500]
        [--dynamics dynamic] [--workers 2] [--batches 16 64 128] [--batch-workers 1 2]
        [--torch-threads 1]

One run times today's runner (one env per worker process, `--workers` processes, one torch
thread each), then the batched runner (``run_episodes(..., batch=N)``) for every N of
`--batches` and every process count of `--batch-workers`, then today's runner again, all on
the same cases with the human-time continuation. Speed-ups are against the faster of the two
single-runner times (the machines are shared: the load moves during a run; the load average
is printed with every timing). Every per-episode record of each batched run is compared with
the single runner's (every field, bit for bit). The machine (lscpu model, AVX2 / AVX-512
flags) is printed too.

Target (issue 23): with a shipped value policy acting on 64 scenes at once, the 500-scene
SARL evaluation at least 2x faster than the single runner, with identical records.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import subprocess
import time

import numpy as np
import torch

from scr_mj.evaluation import run_episodes
from scr_mj.policies import make_policy
from scr_mj.tasks import load

TARGET_SPEEDUP = 2.0


def machine() -> str:
    """The CPU model and its vector extensions, as lscpu reports them."""
    try:
        info = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return "lscpu not available"
    fields = dict(line.split(":", 1) for line in info.splitlines() if ":" in line)
    flags = fields.get("Flags", "").split()
    vector = [f for f in ("avx2", "avx512f", "avx512_bf16", "amx_tile") if f in flags]
    return (f"{fields.get('Model name', '?').strip()}, {os.cpu_count()} CPUs, "
            f"flags: {' '.join(vector) or 'no avx2'}")


def load_average() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def differences(expected, got) -> list[int]:
    """Indices of the episodes whose records differ in any field."""
    bad = []
    for i, (a, b) in enumerate(zip(expected, got, strict=True)):
        for field in dataclasses.fields(a):
            x, y = getattr(a, field.name), getattr(b, field.name)
            if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
                same = (isinstance(x, np.ndarray) and isinstance(y, np.ndarray)
                        and x.dtype == y.dtype and np.array_equal(x, y, equal_nan=True))
            else:
                same = type(x) is type(y) and x == y
            if not same:
                bad.append(i)
                break
    return bad


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="sarl", help="a registered policy (learned ones "
                        "use their shipped weights)")
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--dynamics", default="dynamic", choices=("kinematic", "dynamic"))
    parser.add_argument("--workers", type=int, default=2,
                        help="processes of the single runner")
    parser.add_argument("--batches", type=int, nargs="+", default=[16, 64, 128],
                        help="scenes at once (per process) of the batched runs")
    parser.add_argument("--batch-workers", type=int, nargs="+", default=[1, 2],
                        help="processes of the batched runs")
    parser.add_argument("--torch-threads", type=int, default=1,
                        help="torch threads of this process (worker processes use 1)")
    args = parser.parse_args()
    torch.set_num_threads(args.torch_threads)
    print(f"machine: {machine()}; torch {torch.__version__}, {args.torch_threads} torch "
          f"thread(s) in this process")
    print(f"load average before: {load_average()}")
    policy = make_policy(args.policy)
    kwargs = {"phase": "test", "dynamics": args.dynamics}
    cases = range(args.episodes)
    load("circle_crossing", task_kwargs=kwargs).reset()  # numba caches outside the timing
    run_episodes("circle_crossing", policy, range(2), task_kwargs=kwargs, batch=2)

    def single_run():
        start = time.perf_counter()
        records = run_episodes("circle_crossing", policy, cases, task_kwargs=kwargs,
                               workers=args.workers)
        elapsed = time.perf_counter() - start
        print(f"  single runner, {args.workers} workers: {elapsed:6.1f} s "
              f"(load {load_average()})")
        return records, elapsed

    print(f"{args.policy}, {args.dynamics}, {args.episodes} test episodes, human-time "
          "continuation included")
    single, first = single_run()
    batched = []
    for workers in args.batch_workers:
        for n in args.batches:
            start = time.perf_counter()
            records = run_episodes("circle_crossing", policy, cases, task_kwargs=kwargs,
                                   workers=workers, batch=n)
            elapsed = time.perf_counter() - start
            bad = differences(single, records)
            batched.append((n, workers, elapsed))
            print(f"  batch {n:>3}, {workers} worker(s): {elapsed:6.1f} s (load "
                  f"{load_average()}); records identical to the single runner's: "
                  f"{len(records) - len(bad)}/{len(single)}"
                  + (f" (differ: {bad[:10]})" if bad else ""))
    again, second = single_run()
    base = min(first, second)
    print(f"robot steps: {sum(r.num_steps for r in single)}; the two single runs' records "
          f"identical: {not differences(single, again)}")
    print(f"speed-up against the faster single run ({base:.1f} s):")
    for n, workers, elapsed in batched:
        speedup = base / elapsed
        verdict = "ok" if speedup >= TARGET_SPEEDUP else "MISSED"
        print(f"  batch {n:>3}, {workers} worker(s): {speedup:.2f}x (target >= "
              f"{TARGET_SPEEDUP:g}x: {verdict})")


if __name__ == "__main__":
    main()
