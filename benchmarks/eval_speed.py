"""Wall time of a 500-scene evaluation, human-time continuation included.

    python benchmarks/eval_speed.py [--policy orca|sarl|...] [--workers 2]
                                    [--dynamics kinematic|dynamic]

Targets on the project's 2-core machines: ORCA <= 15 s (issue 3), the shipped SARL <= 60 s
(issue 5).
"""

from __future__ import annotations

import argparse
import time

from scr_mj.evaluation import metrics, run_episodes
from scr_mj.policies import make_policy
from scr_mj.tasks import load

TARGETS_S = {"orca": 15.0, "sarl": 60.0}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="orca", help="a registered policy (learned ones "
                        "use their shipped weights)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--dynamics", default=None, choices=("kinematic", "dynamic"),
                        help="one mode only (default: both)")
    args = parser.parse_args()
    target = TARGETS_S.get(args.policy)
    policy = make_policy(args.policy)
    load("circle_crossing").reset()  # compile/load the numba caches outside the timing
    for dynamics in [args.dynamics] if args.dynamics else ["kinematic", "dynamic"]:
        start = time.perf_counter()
        records = run_episodes("circle_crossing", policy, range(args.episodes),
                               task_kwargs={"phase": "test", "dynamics": dynamics},
                               workers=args.workers)
        elapsed = time.perf_counter() - start
        steps = sum(r.num_steps for r in records)
        summary = metrics.summarize(records)
        print(f"{dynamics:<10} {args.episodes} episodes, {args.workers} workers: {elapsed:.1f} s "
              f"({steps} robot steps + human-time continuation); success "
              f"{summary['success_rate']['mean']:.3f}, time {summary['nav_time']['mean']:.2f} s"
              + ("" if target is None else
                 f"; target <= {target:g} s: {'ok' if elapsed <= target else 'MISSED'}"))


if __name__ == "__main__":
    main()
