"""Timing of :func:`scr_mj.orca.orca_velocities` versus RVO2 (``pyrvo``).

Run from the repository root::

    python benchmarks/orca_speed.py

Prints microseconds per call (best of several repeats, after warm-up) for a 6-agent scene
(CrowdNav-sized: robot + 5 humans), a batch of 81 such scenes, the private no-validation
kernel, each in the default float64 mode and in the RVO2-exact ``precision="float32"`` mode
(the kernel on float32 arrays), and pyrvo (building a fresh simulator + doStep, or updating a
persistent one + doStep).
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

from scr_mj.orca import _orca_kernel, _prepare, orca_velocities

N_AGENTS = 6
N_SCENES = 81
PARAMS = dict(time_step=0.25, neighbor_dist=10.0, max_neighbors=10, time_horizon=5.0)


def _scenes(rng, batch, n):
    ang = rng.uniform(0, 2 * np.pi, (batch, n))
    pos = 4.0 * np.stack([np.cos(ang), np.sin(ang)], -1) + rng.normal(0, 0.2, (batch, n, 2))
    goal = -pos
    pref = goal - pos
    pref /= np.linalg.norm(pref, axis=-1, keepdims=True)
    vel = pref * rng.uniform(0, 1, (batch, n, 1))
    return pos, vel, np.full((batch, n), 0.3), pref, np.ones((batch, n))


def _time_us(fn, number, repeats=5):
    fn()  # warm-up (and JIT compile on first use)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best * 1e6


def _pyrvo_fresh(pyrvo, pos, vel, rad, pref, vmax):
    sim = pyrvo.RVOSimulator()
    sim.set_time_step(PARAMS["time_step"])
    nd, mn, th = PARAMS["neighbor_dist"], PARAMS["max_neighbors"], PARAMS["time_horizon"]
    for i in range(len(pos)):
        sim.add_agent(tuple(pos[i]), nd, mn, th, 1.0, float(rad[i]), float(vmax[i]), tuple(vel[i]))
        sim.set_agent_pref_velocity(i, tuple(pref[i]))
    sim.do_step()
    return np.array([sim.get_agent_velocity(i).to_tuple() for i in range(len(pos))])


def _pyrvo_update(sim, pos, vel, pref):
    for i in range(len(pos)):
        sim.set_agent_position(i, tuple(pos[i]))
        sim.set_agent_velocity(i, tuple(vel[i]))
        sim.set_agent_pref_velocity(i, tuple(pref[i]))
    sim.do_step()
    return np.array([sim.get_agent_velocity(i).to_tuple() for i in range(len(pos))])


def main():
    rng = np.random.default_rng(0)
    bpos, bvel, brad, bpref, bvmax = _scenes(rng, N_SCENES, N_AGENTS)
    pos, vel, rad, pref, vmax = bpos[0], bvel[0], brad[0], bpref[0], bvmax[0]

    rows = []
    mask = np.ones((N_AGENTS, N_AGENTS), bool)
    for precision in ("float64", "float32"):
        kw = dict(PARAMS, precision=precision)
        t0 = time.perf_counter()
        orca_velocities(pos, vel, rad, pref, vmax, **kw)
        print(
            f"first call, {precision} (numba compile or cache load): "
            f"{time.perf_counter() - t0:.2f} s"
        )
        rows.append(
            (
                f"orca_velocities {precision}, 1 scene x {N_AGENTS} agents",
                _time_us(lambda kw=kw: orca_velocities(pos, vel, rad, pref, vmax, **kw), 20000),
                1,
            )
        )
        rows.append(
            (
                "  ... with neighbor_mask and safety_space",
                _time_us(
                    lambda kw=kw: orca_velocities(
                        pos, vel, rad, pref, vmax, **kw, neighbor_mask=mask, safety_space=0.1
                    ),
                    20000,
                ),
                1,
            )
        )
        rows.append(
            (
                f"orca_velocities {precision}, {N_SCENES} scenes x {N_AGENTS} agents",
                _time_us(lambda kw=kw: orca_velocities(bpos, bvel, brad, bpref, bvmax, **kw), 2000),
                N_SCENES,
            )
        )
        # The kernel's precision is the dtype of the arrays _prepare returns.
        _, args, obstacles = _prepare(
            pos, vel, rad, pref, vmax, PARAMS["time_step"], PARAMS["neighbor_dist"],
            PARAMS["max_neighbors"], PARAMS["time_horizon"], None, None, precision,
        )  # fmt: skip
        out = np.empty((1, N_AGENTS, 2))
        lp3 = np.empty((1, N_AGENTS), bool)
        rows.append(
            (
                f"_orca_kernel {precision} (no validation), 1 scene x {N_AGENTS}",
                _time_us(lambda args=args, out=out, lp3=lp3, o=obstacles: _orca_kernel(
                    *args, out, lp3, o), 20000),
                1,
            )
        )

    try:
        import pyrvo
    except ImportError:
        pyrvo = None
    if pyrvo is not None:
        rows.append(
            (
                f"pyrvo fresh sim + doStep, 1 scene x {N_AGENTS}",
                _time_us(lambda: _pyrvo_fresh(pyrvo, pos, vel, rad, pref, vmax), 2000),
                1,
            )
        )
        sims = []
        for b in range(N_SCENES):
            sim = pyrvo.RVOSimulator()
            sim.set_time_step(PARAMS["time_step"])
            for i in range(N_AGENTS):
                sim.add_agent(
                    tuple(bpos[b, i]), PARAMS["neighbor_dist"], PARAMS["max_neighbors"],
                    PARAMS["time_horizon"], 1.0, 0.3, 1.0, tuple(bvel[b, i]),
                )  # fmt: skip
            sims.append(sim)
        rows.append(
            (
                f"pyrvo persistent sim: update + doStep, 1 scene x {N_AGENTS}",
                _time_us(lambda: _pyrvo_update(sims[0], pos, vel, pref), 2000),
                1,
            )
        )
        rows.append(
            (
                f"pyrvo fresh sims + doStep, {N_SCENES} scenes x {N_AGENTS}",
                _time_us(
                    lambda: [
                        _pyrvo_fresh(pyrvo, bpos[b], bvel[b], brad[b], bpref[b], bvmax[b])
                        for b in range(N_SCENES)
                    ],
                    20,
                ),
                N_SCENES,
            )
        )
        rows.append(
            (
                f"pyrvo persistent sims: update + doStep, {N_SCENES} scenes x {N_AGENTS}",
                _time_us(
                    lambda: [
                        _pyrvo_update(sims[b], bpos[b], bvel[b], bpref[b]) for b in range(N_SCENES)
                    ],
                    20,
                ),
                N_SCENES,
            )
        )
    else:
        print("pyrvo not installed: skipping the RVO2 comparison")

    width = max(len(r[0]) for r in rows)
    print(f"{'case':<{width}}  {'us/call':>10}  {'us/scene':>9}")
    for name, us, scenes in rows:
        print(f"{name:<{width}}  {us:10.1f}  {us / scenes:9.2f}")


if __name__ == "__main__":
    main()
