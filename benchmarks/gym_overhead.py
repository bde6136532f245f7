"""What the Gymnasium vector env costs on top of the batched simulator underneath it.

For N = 16, 64 and 256 scenes of ``circle_crossing`` (5 humans), in both dynamics modes,
control steps per second (all scenes summed, auto-resets included) of

* ``batch``: `scr_mj.batch.Batch.step` alone;
* ``vector``: ``gymnasium.make_vec("scr_mj/CircleCrossing-v1", N,
  vectorization_mode="vector_entry_point")``, `scr_mj.gym.vector.CrowdNavVectorEnv.step`
  (observations, rewards, terminated/truncated, the info dict);
* ``flat+sb3``: the vector env with flat observations through the Stable-Baselines3 adapter
  (`scr_mj.gym.sb3.SB3VecEnv`), what the PPO example steps;

with the same actions (uniform random velocities, one fixed sequence) and the same cases.
Each of the two Gymnasium stacks is measured against the batch in a pass of its own: the two
step in turn, one control step each, so that both see the same load of a shared machine, and
the pass is repeated ``--repeats`` times with the same cases and actions; each step's cost is
its fastest time over the repeats (which drops the interruptions a shared machine adds to
single steps). Printed for each pass: steps per second of both stacks from those costs, and
the overhead, the extra time per step over the batch's in the same pass. The target:
``vector`` at most 10% slower than ``batch``.

    python benchmarks/gym_overhead.py [--scene-steps 30000] [--repeats 5] [--threads 0]
"""

from __future__ import annotations

import argparse
import platform
import subprocess
import time

import gymnasium
import numpy as np

import scr_mj.gym
from scr_mj.batch import Batch
from scr_mj.gym.sb3 import SB3VecEnv

ID = scr_mj.gym.ENV_IDS["circle_crossing"]
SIZES = (16, 64, 256)
#: The target: the vector env costs at most this much more time per step than the batch.
MAX_OVERHEAD = 0.10


def _cpu() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return platform.processor() or "unknown CPU"
    for line in out.splitlines():
        if line.startswith("Model name:"):
            return line.split(":", 1)[1].strip()
    return "unknown CPU"


def rates(n: int, dynamics: str, scene_steps: int, repeats: int, threads: int) -> dict:
    """Control steps per second (all scenes) of each stack and its overhead over the batch,
    for N = `n`, each run ``scene_steps // n`` batched steps (at least 20)."""
    steps = max(20, scene_steps // n)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.0, 1.0, (steps, n, 2))
    kwargs = {"dynamics": dynamics}
    batch = Batch("circle_crossing", n, task_kwargs=kwargs, threads=threads)
    vector = gymnasium.make_vec(ID, num_envs=n, vectorization_mode="vector_entry_point",
                                threads=threads, **kwargs)
    sb3 = SB3VecEnv(scr_mj.gym.FlatVectorObservation(gymnasium.make_vec(
        ID, num_envs=n, vectorization_mode="vector_entry_point", threads=threads, **kwargs)))

    # Each start plays cases 0..N-1 from their beginning and returns the stack's step.
    def start_batch():
        for i in range(n):
            batch.set_next_case(i, i)
        batch.reset()
        return batch.step

    def start_vector():
        vector.reset(seed=0)
        return vector.step

    def start_sb3():
        sb3.seed(0)
        sb3.reset()

        def step(a):
            sb3.step_async(a)
            sb3.step_wait()
        return step

    out = {}
    for name, start in (("vector", start_vector), ("flat+sb3", start_sb3)):
        batch_cost, cost = _paired_costs(start_batch, start, actions, repeats)
        out[f"batch ({name} pass)"] = n * steps / batch_cost
        out[name] = n * steps / cost
        out[f"{name} overhead"] = cost / batch_cost - 1.0
    vector.close()
    sb3.close()
    return out


def _paired_costs(start_a, start_b, actions, repeats: int) -> tuple[float, float]:
    """The seconds two stacks take for `actions`, stepping in turn (the order alternating), so
    that both see the same load of the moment. Every round replays the same cases and actions,
    so step k does the same work in every round: its fastest time over the rounds is its cost
    without the interruptions a shared machine adds to single steps."""
    starts = (start_a, start_b)
    for start in starts:  # warm-up: compiled code, caches, allocator
        step = start()
        for a in actions[:20]:
            step(a)
    seconds = np.zeros((2, repeats, len(actions)))
    clock = time.perf_counter
    for r in range(repeats):
        steppers = [start() for start in starts]
        for k, a in enumerate(actions):
            for j in ((0, 1) if (k + r) % 2 else (1, 0)):
                t = clock()
                steppers[j](a)
                seconds[j, r, k] = clock() - t
    costs = seconds.min(axis=1).sum(axis=1)
    return float(costs[0]), float(costs[1])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene-steps", type=int, default=30000,
                        help="control steps per run, all scenes summed")
    parser.add_argument("--repeats", type=int, default=5,
                        help="runs of each stack (each step's fastest is kept)")
    parser.add_argument("--threads", type=int, default=0,
                        help="mujoco.batch threads (0: one per CPU)")
    parser.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    args = parser.parse_args()
    print(f"CPU: {_cpu()}; gymnasium {gymnasium.__version__}; threads {args.threads}; "
          f"{args.scene_steps} scene steps per run, per-step best of {args.repeats}")
    print(f"{'':<16} {'pass 1: the vector env':^33}   {'pass 2: flat obs + SB3 adapter':^33}")
    print(f"{'mode':<10} {'N':>5} {'batch/s':>10} {'vector/s':>10} {'overhead':>9}   "
          f"{'batch/s':>10} {'sb3/s':>10} {'overhead':>9}   target: vector <= "
          f"+{MAX_OVERHEAD:.0%}")
    for dynamics in ("kinematic", "dynamic"):
        for n in args.sizes:
            r = rates(n, dynamics, args.scene_steps, args.repeats, args.threads)
            vector = r["vector overhead"]
            verdict = "ok" if vector <= MAX_OVERHEAD else "MISSED"
            print(f"{dynamics:<10} {n:>5} {r['batch (vector pass)']:>10.0f} {r['vector']:>10.0f} "
                  f"{vector:>+9.1%}   {r['batch (flat+sb3 pass)']:>10.0f} {r['flat+sb3']:>10.0f} "
                  f"{r['flat+sb3 overhead']:>+9.1%}   {verdict}")


if __name__ == "__main__":
    main()
