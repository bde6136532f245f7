"""Control steps per second of `circle_crossing` (5 humans), one process, both dynamics modes.

The robot drives straight at its goal at v_pref; episodes reset when they end (reset time is
included). Also prints the raw physics floor (MuJoCo's mj_step for the same model and number
of substeps, nothing else) and how much of a control step it is.

    python benchmarks/env_throughput.py [--steps 20000]
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from scr_mj.tasks import load


def go_to_goal(observation) -> np.ndarray:
    robot = observation["robot"]
    to_goal = robot[5:7] - robot[0:2]
    return to_goal / max(float(np.hypot(*to_goal)), 1e-9)


def env_steps_per_second(dynamics: str, steps: int) -> tuple[float, int]:
    env = load("circle_crossing", task_kwargs={"dynamics": dynamics, "random": 0})
    timestep = env.reset()
    for _ in range(200):  # warm-up (numba caches, allocator)
        timestep = env.reset() if timestep.last() else env.step(go_to_goal(timestep.observation))
    start = time.perf_counter()
    for _ in range(steps):
        timestep = env.reset() if timestep.last() else env.step(go_to_goal(timestep.observation))
    return steps / (time.perf_counter() - start), env._n_sub_steps


def physics_floor_per_second(dynamics: str, substeps: int, steps: int) -> float:
    """Control steps per second if a control step were only `substeps` raw mj_step calls."""
    env = load("circle_crossing", task_kwargs={"dynamics": dynamics, "random": 0})
    env.reset()
    model, data = env.physics.model.ptr, env.physics.data.ptr
    start = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(model, data, substeps)
    return steps / (time.perf_counter() - start)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000, help="control steps per mode")
    args = parser.parse_args()
    targets = {"kinematic": 6000, "dynamic": 4000}
    print(f"{'mode':<10} {'substeps':>8} {'env steps/s':>12} {'physics floor/s':>16} "
          f"{'physics share':>14} {'target':>8}")
    for dynamics in ("kinematic", "dynamic"):
        rate, substeps = env_steps_per_second(dynamics, args.steps)
        floor = physics_floor_per_second(dynamics, substeps, args.steps)
        verdict = "ok" if rate >= targets[dynamics] else "MISSED"
        print(f"{dynamics:<10} {substeps:>8} {rate:>12.0f} {floor:>16.0f} {rate / floor:>13.0%} "
              f"{targets[dynamics]:>6} {verdict}")


if __name__ == "__main__":
    main()
