"""Physical sanity of the force-model humans over many random scenes, batched.

Runs `--scenes` scenes of `circle_crossing_pillars` (the three pillars of
`scr_mj.tasks.PILLARS`) per model, in batches of `--batch` scenes whose crowd size cycles
through 5, 10, 15 and 20 humans (a quarter of the scenes each; circles of radius 4, 4, 5 and
6 m), every other batch with the
group terms (pairs), with a robot standing still at its start, for `--steps` control steps
(60: 15 s). It reports, per model and mode: the scenes that failed in physics, whether every
state stayed finite, the largest speed against the cap (1.3 v0 kinematic; the dynamic arena has
no hard cap: its braking force keeps speeds near it), the largest distance from the centre,
and how far human discs entered a pillar (worst, and the share of scenes with more than 1 cm
and 5 cm).

    python benchmarks/human_model_sanity.py --scenes 10000 --dynamics kinematic
    python benchmarks/human_model_sanity.py --scenes 1000 --dynamics dynamic
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from scr_mj.batch import Batch

#: Crowd sizes and the radius (m) of the circle they start on (20 humans do not always fit
#: on CrowdNav's 4 m circle with the pillars inside it).
CROWDS = ((5, 4.0), (10, 4.0), (15, 5.0), (20, 6.0))


def run(model: str, dynamics: str, scenes: int, batch: int, steps: int, threads: int) -> dict:
    """Sanity figures of `scenes` random scenes of `model` in `dynamics` mode."""
    stats = dict(scenes=0, failed=0, finite=True, speed_ratio=0.0, radius=0.0,
                 pillar_depths=[])
    k = 0
    while stats["scenes"] < scenes:
        n = min(batch, scenes - stats["scenes"])
        human_num, circle = CROWDS[k % len(CROWDS)]
        sim = Batch("circle_crossing_pillars", n, threads=threads, on_physics_error="reset",
                    task_kwargs=dict(human_model=model, dynamics=dynamics, human_num=human_num,
                                     human_groups=2 if (k // len(CROWDS)) % 2 else 0,
                                     random=1000 + k, time_limit=steps * 0.25 + 1.0,
                                     scene_params={"circle_radius": circle}))
        observation = sim.reset()
        pillars = observation["obstacles"]
        v_pref = 1.0  # the task's humans all walk at 1 m/s
        depth = np.zeros(n)
        for _ in range(steps):
            result = sim.step(np.zeros((n, 2)))
            obs = result.final_observation
            humans, mask = obs["humans"], obs["human_mask"]
            stats["failed"] += int(result.failed.sum())
            stats["finite"] &= bool(np.isfinite(humans).all())
            speeds = np.linalg.norm(humans[..., 2:4], axis=-1)[mask]
            stats["speed_ratio"] = max(stats["speed_ratio"], float(speeds.max()) / v_pref)
            stats["radius"] = max(stats["radius"], float(
                np.linalg.norm(humans[..., :2], axis=-1)[mask].max()))
            clearance = (np.linalg.norm(humans[:, :, None, :2] - pillars[:, None, :, :2],
                                        axis=-1) - humans[:, :, None, 4] - pillars[:, None, :, 2])
            clearance = np.where(mask[:, :, None], clearance, np.inf)
            depth = np.maximum(depth, -clearance.min(axis=(1, 2)))
        stats["pillar_depths"].extend(depth.tolist())
        stats["scenes"] += n
        k += 1
    return stats


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="+", default=["sfm", "hsfm"])
    parser.add_argument("--dynamics", default="kinematic", choices=["kinematic", "dynamic"])
    parser.add_argument("--scenes", type=int, default=10000)
    parser.add_argument("--batch", type=int, default=250)
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--threads", type=int, default=0)
    args = parser.parse_args(argv)
    print(f"load average: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for model in args.models:
        start = time.perf_counter()
        s = run(model, args.dynamics, args.scenes, args.batch, args.steps, args.threads)
        depths = np.array(s["pillar_depths"])
        print(f"{model} {args.dynamics}: {s['scenes']} scenes x {args.steps} steps in "
              f"{time.perf_counter() - start:.0f} s; physics failures {s['failed']}; all "
              f"finite {s['finite']}; largest speed {s['speed_ratio']:.4f} v0 (cap 1.3); "
              f"farthest from the centre {s['radius']:.2f} m; deepest into a pillar "
              f"{max(depths.max(), 0.0):.3f} m; scenes > 1 cm into one "
              f"{np.mean(depths > 0.01):.2%}, > 5 cm {np.mean(depths > 0.05):.2%}")


if __name__ == "__main__":
    main()
