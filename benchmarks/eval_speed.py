"""Wall time of the 500-scene ORCA evaluation, human-time continuation included.

    python benchmarks/eval_speed.py [--workers 2] [--dynamics kinematic|dynamic]

Target (issue 3): <= 15 s on the project's 2-core machines.
"""

from __future__ import annotations

import argparse
import time

from scr_mj.evaluation import metrics, run_episodes
from scr_mj.policies import make_policy
from scr_mj.tasks import load


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--dynamics", default=None, choices=("kinematic", "dynamic"),
                        help="one mode only (default: both)")
    args = parser.parse_args()
    load("circle_crossing").reset()  # compile/load the numba caches outside the timing
    for dynamics in [args.dynamics] if args.dynamics else ["kinematic", "dynamic"]:
        start = time.perf_counter()
        records = run_episodes("circle_crossing", make_policy("orca"), range(args.episodes),
                               task_kwargs={"phase": "test", "dynamics": dynamics},
                               workers=args.workers)
        elapsed = time.perf_counter() - start
        steps = sum(r.num_steps for r in records)
        summary = metrics.summarize(records)
        print(f"{dynamics:<10} {args.episodes} episodes, {args.workers} workers: {elapsed:.1f} s "
              f"({steps} robot steps + human-time continuation); success "
              f"{summary['success_rate']['mean']:.3f}, time {summary['nav_time']['mean']:.2f} s"
              f"; target <= 15 s: {'ok' if elapsed <= 15 else 'MISSED'}")


if __name__ == "__main__":
    main()
