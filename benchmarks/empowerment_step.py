"""Where the time of one empowerment training step goes (SCR's code schedule runs one per batch).

Run from the repository root::

    python benchmarks/empowerment_step.py [--threads 2] [--steps 200] [--preset scr_mj]
                                          [--compile]

For each precision of `scr_mj.empowerment.PRECISIONS` it times `EmpowermentLearner.step` on a
batch of 100 samples x 5 humans (500 grid rows, the training batch) and prints: the median step
time; the matrix FLOPs of one step (forward and backward, counted by torch's FlopCounterMode);
the time the step's matrix products take (``aten::mm`` and ``aten::addmm`` self time under
`torch.profiler`) and the rate they reach, beside the rate of a 2048^2 product of the same
dtype; and the rest of the step, its median less the products (element-wise operations,
casts, gradient norms, optimisers). Inputs are random grids: the arithmetic of a step does not
depend on their values. Run it with nothing else running: the median and the profiled products
come from different steps, so under contention the rest is meaningless. ``--compile`` adds a
row per precision with `EmpowermentLearner.losses` (the step's forward passes) compiled by
`torch.compile`.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch.profiler import ProfilerActivity, profile
from torch.utils.flop_counter import FlopCounterMode

try:
    import scr_mj  # noqa: F401
except ImportError:  # running from a checkout without installing
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from train_speed import matmul_gflops  # this folder is the script's import path

from scr_mj.empowerment import PRECISIONS, PRESETS, EmpowermentConfig, EmpowermentLearner

BATCH, HUMANS = 100, 5
DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16}
MATMULS = ("aten::mm", "aten::addmm")


def measure(preset: str, precision: str, steps: int, threads: int, compiled: bool = False
            ) -> dict:
    torch.manual_seed(0)
    learner = EmpowermentLearner(EmpowermentConfig.preset(preset), precision=precision)
    if compiled:  # the forward passes through inductor (and so their backward)
        torch._dynamo.reset()  # a fresh compilation for each precision
        learner.losses = torch.compile(learner.losses, dynamic=False)
    z = torch.rand(BATCH, HUMANS, 48)
    u = 2 * torch.rand(BATCH, HUMANS, 2) - 1
    z_next = torch.rand(BATCH, HUMANS, 48)
    valid = torch.ones(BATCH, HUMANS, dtype=torch.bool)

    def step():
        learner.step(z, u, z_next, valid)

    start = time.perf_counter()
    step()
    compile_s = time.perf_counter() - start if compiled else None
    for _ in range(20):
        step()
    times = []
    for _ in range(steps):
        start = time.perf_counter()
        step()
        times.append(time.perf_counter() - start)
    with FlopCounterMode(display=False) as counter:
        step()
    profiled = max(steps // 4, 10)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(profiled):
            step()
    matmul_us = sum(e.self_cpu_time_total for e in prof.key_averages() if e.key in MATMULS)
    flops = float(counter.get_total_flops())
    step_ms = 1e3 * float(np.median(times))
    matmul_ms = matmul_us / 1e3 / profiled
    return {"compile_s": compile_s, "step_ms": step_ms, "gflop": flops / 1e9,
            "matmul_ms": matmul_ms, "matmul_gflops": flops / max(matmul_ms * 1e-3, 1e-9) / 1e9,
            "large_gflops": matmul_gflops(threads, dtype=DTYPES[precision])}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--preset", choices=tuple(PRESETS), default="scr_mj")
    parser.add_argument("--compile", action="store_true",
                        help="also time the step with its forward passes compiled by "
                             "torch.compile (needs a C++ compiler)")
    args = parser.parse_args()
    if args.threads < 1 or args.steps < 1:
        parser.error(f"--threads and --steps must be >= 1, got {args.threads}, {args.steps}")
    torch.set_num_threads(args.threads)
    print(f"empowerment step, preset {args.preset}, {BATCH * HUMANS} grid rows, "
          f"{args.threads} threads")
    for precision in PRECISIONS:
        for compiled in (False, True) if args.compile else (False,):
            r = measure(args.preset, precision, args.steps, args.threads, compiled)
            name = precision + (" compiled" if compiled else "")
            done = f" (compiled in {r['compile_s']:.1f} s)" if compiled else ""
            print(f"{name:>18}: step {r['step_ms']:.2f} ms (median){done} | "
                  f"{r['gflop']:.3f} GFLOP | matrix products {r['matmul_ms']:.2f} ms = "
                  f"{r['matmul_gflops']:.0f} GFLOP/s (a 2048^2 product: "
                  f"{r['large_gflops']:.0f}) | rest {r['step_ms'] - r['matmul_ms']:.2f} ms")


if __name__ == "__main__":
    main()
