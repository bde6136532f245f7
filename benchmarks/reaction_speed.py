"""Cost of the humans' reactions to the robot at the human stage of the batched simulator.

Run from the repository root::

    python benchmarks/reaction_speed.py [N]

For N scenes (default 1024) of the robot and 5 humans in random states it prints, in
microseconds per call (best of 7 repeats after warm-up): `scr_mj.reactions.reaction_arrays`
alone for each reaction, and `scr_mj.humans.OrcaCrowd.velocities` without a reaction (today's
human stage) and with each reaction's arrays (the ORCA call of the human stage it adds to).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

try:
    import scr_mj  # noqa: F401
except ImportError:  # running from a checkout without installing
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from scr_mj.humans import OrcaCrowd
from scr_mj.reactions import REACTIONS, ReactionParams, reaction_arrays

HUMANS = 5


def _time_us(fn, number, repeats=7):
    fn()  # warm-up (and JIT compile on first use)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best * 1e6


def main(n: int = 1024) -> None:
    rng = np.random.RandomState(0)
    a = HUMANS + 1
    angles = rng.uniform(0, 2 * np.pi, (n, a))
    positions = 4.0 * np.stack([np.cos(angles), np.sin(angles)], -1)
    positions += rng.normal(0, 0.3, positions.shape)
    velocities = rng.uniform(-1, 1, (n, a, 2))
    crowd = OrcaCrowd(n, HUMANS, True, 0.25)
    crowd.set_scenes(np.arange(n), np.full((n, a), 0.3), np.ones((n, a)), -positions,
                     np.ones((n, HUMANS), bool))
    params = ReactionParams()
    print(f"{n} scenes x {HUMANS} humans, us per call")
    for reaction in REACTIONS:
        us = _time_us(lambda r=reaction: reaction_arrays(r, params, positions, velocities), 50)
        print(f"  reaction_arrays({reaction!r}): {us:9.1f}")
    us = _time_us(lambda: crowd.velocities(positions, velocities), 5)
    print(f"  OrcaCrowd.velocities, no reaction: {us:9.1f}")
    for reaction in REACTIONS:
        arrays = reaction_arrays(reaction, params, positions, velocities)
        us = _time_us(lambda r=arrays: crowd.velocities(positions, velocities, reaction=r), 5)
        print(f"  OrcaCrowd.velocities, {reaction!r} arrays: {us:9.1f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1024)
