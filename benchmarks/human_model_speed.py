"""Control steps per second of the task with each human model (ORCA, SFM, HSFM).

Two settings, each for every model in `--models` (default orca, sfm, hsfm):

* ``single``: one `scr_mj.tasks.load` environment, ``env.step`` with a go-to-goal robot, over
  whole episodes (resets included), as `benchmarks/env_throughput.py` measures it;
* ``batch``: `scr_mj.batch.Batch` of `--scenes` scenes (auto-resets included), control steps of
  all scenes per second.

The machine is shared, so the models are measured in pairs: each round times every model once,
in turn, and a model's figure is its best round (the least disturbed); the ratio of each
force model to ORCA is taken from those bests. The load average (before and after) and the CPU
model are printed with the figures.

    python benchmarks/human_model_speed.py                       # dynamic, both settings
    python benchmarks/human_model_speed.py --dynamics kinematic --rounds 3
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import time

import numpy as np

from scr_mj.batch import Batch
from scr_mj.tasks import load


def cpu_model() -> str:
    """The CPU model as lscpu reports it."""
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return platform.processor() or "unknown"
    for line in out.splitlines():
        if line.startswith("Model name:"):
            return line.split(":", 1)[1].strip()
    return "unknown"


def _go_to_goal(robot: np.ndarray) -> np.ndarray:
    """(…, 2) velocities towards the goal at v_pref from (…, 9) robot states."""
    to_goal = robot[..., 5:7] - robot[..., 0:2]
    norm = np.maximum(np.linalg.norm(to_goal, axis=-1, keepdims=True), 1e-9)
    return to_goal / norm * robot[..., 7:8]


def single_rate(model: str, dynamics: str, steps: int) -> float:
    """Control steps per second of one environment."""
    env = load("circle_crossing", dict(human_model=model, dynamics=dynamics, random=0))
    timestep = env.reset()
    for _ in range(20):  # warm-up (compiled kernels, caches)
        timestep = env.reset() if timestep.last() else env.step(
            _go_to_goal(timestep.observation["robot"]))
    start = time.perf_counter()
    for _ in range(steps):
        if timestep.last():
            timestep = env.reset()
        timestep = env.step(_go_to_goal(timestep.observation["robot"]))
    return steps / (time.perf_counter() - start)


def batch_rate(model: str, dynamics: str, scenes: int, steps: int, threads: int) -> float:
    """Scene control steps per second of a batch."""
    sim = Batch("circle_crossing", scenes, task_kwargs=dict(
        human_model=model, dynamics=dynamics, random=0), threads=threads,
        on_physics_error="reset")
    observation = sim.reset()
    for _ in range(3):
        observation = sim.step(_go_to_goal(observation["robot"])).observation
    start = time.perf_counter()
    for _ in range(steps):
        observation = sim.step(_go_to_goal(observation["robot"])).observation
    return scenes * steps / (time.perf_counter() - start)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="+", default=["orca", "sfm", "hsfm"])
    parser.add_argument("--dynamics", default="dynamic", choices=["dynamic", "kinematic"])
    parser.add_argument("--settings", nargs="+", default=["single", "batch"],
                        choices=["single", "batch"])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--single-steps", type=int, default=600)
    parser.add_argument("--scenes", type=int, default=256)
    parser.add_argument("--batch-steps", type=int, default=20)
    parser.add_argument("--threads", type=int, default=0)
    args = parser.parse_args(argv)
    print(f"CPU: {cpu_model()}, {os.cpu_count()} CPUs; load average before: "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"dynamics={args.dynamics}, {args.rounds} rounds, best round per model")
    for setting in args.settings:
        best = {model: 0.0 for model in args.models}
        for _ in range(args.rounds):
            for model in args.models:
                if setting == "single":
                    rate = single_rate(model, args.dynamics, args.single_steps)
                else:
                    rate = batch_rate(model, args.dynamics, args.scenes, args.batch_steps,
                                      args.threads)
                best[model] = max(best[model], rate)
        what = ("one environment" if setting == "single"
                else f"batch of {args.scenes} scenes, threads={args.threads}")
        print(f"\n{setting} ({what}): control steps per second")
        for model in args.models:
            ratio = f"  {best[model] / best['orca']:6.1%} of ORCA" if "orca" in best else ""
            print(f"  {model:5s} {best[model]:10.1f}{ratio}")
    print(f"\nload average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
