"""Tests for :mod:`scr_mj.orca`: parity with RVO2 (via ``pyrvo``), batching, input validation.

How parity is judged
--------------------
``precision="float32"`` performs RVO2's float32 operations one by one, so there every agent
must match RVO2 to ``TOL = 1e-4`` m/s with no exception at all, and the maximum difference over
all agents of a test must stay below ``EXACT_TOL = 1e-6`` (it is 0.0: bit-identical with the
installed x86-64 SSE, non-FMA, RVO2 build). Every parity test below checks both modes on the
same RVO2 simulations (see ``_Exact32``).

The default ``precision="float64"`` computes in float64. Every agent must match RVO2 to
``TOL = 1e-4`` m/s, with one documented exception that the tests *prove* case by case:

In ``linearProgram3`` (the infeasible case) the "projected lines" pass through intersection
points of pairs of ORCA lines. When two lines are far from perpendicular, that point lies far
outside the max-speed disc (|p| of tens to thousands of m/s). ``linearProgram1`` then computes
``discriminant = (p.d)^2 + r^2 - |p|^2``, a difference of two large numbers: in float32 its
absolute error is ~6e-8 * |p|^2, and the square root amplifies it when the optimum is near a
tangent point (|p| = 50 m/s already gives errors ~1e-2 m/s; RVO2 even returns speeds far above
max_speed in the worst cases). Our float64 evaluation shrinks that error by 2**29.

So an agent may exceed TOL only if (a) it went through ``linearProgram3``, (b) a line-by-line
Python transcription of RVO2's algorithm evaluated in float32 reproduces RVO2's value (so the
gap is float32 rounding, not different logic), and (c) the same transcription evaluated in
extended precision (``np.longdouble``) agrees with our value to ``1e-5``. The number of such
agents is also bounded (observed: ~0.5% of agents in the random-scene test, all in crowded
infeasible scenes; none outside linearProgram3).

Exact ties between neighbour distances: RVO2's k-d tree visits agents in index order when a
scene has at most 10 agents (one leaf), which is the order we use, so ties are reproduced
exactly there (tested); with more agents the tree order differs, so random scenes (no ties) are
used for N > 10.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numba
import numpy as np
import pytest

try:
    import scr_mj  # noqa: F401
except ImportError:  # pragma: no cover - running from a checkout without installing
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from scr_mj.orca import (
    _NO_MASK,
    RVO_EPSILON,
    _lp1,
    _lp2,
    _lp3,
    _orca_kernel,
    _orca_velocities_debug,
    orca_velocities,
)

TOL = 1e-4  # m/s, parity tolerance per velocity component
EXACT_TOL = 1e-6  # m/s, bound on the max difference over all agents in float32 mode (0 seen)
N_RANDOM_SCENES = 3000


# ---------------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------------


def _f32(a):
    """Round to float32-representable values (RVO2 casts every input to float32)."""
    return np.asarray(a, dtype=np.float32).astype(np.float64)


def _rvo_sim(pyrvo, scene, agents=None, own_index=None, own_radius=None):
    """Build a fresh RVO2 simulator with ``agents`` (indices into the scene, default all) and
    run ``doStep``. ``own_index`` / ``own_radius`` override the radius of one scene agent."""
    pos, vel, rad, pref, vmax = (scene[k] for k in ("pos", "vel", "rad", "pref", "vmax"))
    nd, mn, th = scene["nd"], scene["mn"], scene["th"]
    if agents is None:
        agents = range(len(pos))
    sim = pyrvo.RVOSimulator()
    sim.set_time_step(scene["dt"])
    # Defaults are irrelevant (every agent is added with explicit parameters) but set anyway.
    sim.set_agent_defaults(nd, mn, th, 1.0, 0.3, 1.0)
    for k, j in enumerate(agents):
        r = own_radius if j == own_index else float(rad[j])
        sim.add_agent(tuple(pos[j]), nd, mn, th, 1.0, r, float(vmax[j]), tuple(vel[j]))
        sim.set_agent_pref_velocity(k, tuple(pref[j]))
    sim.do_step()
    return sim


def _rvo_velocity(sim, k):
    v = sim.get_agent_velocity(k)
    return np.array([v.x, v.y])


def _rvo_neighbours(sim, k, agents=None):
    """RVO2's neighbour list of simulator agent ``k``, as scene indices."""
    nbrs = [sim.get_agent_agent_neighbor(k, m) for m in range(sim.get_agent_num_agent_neighbors(k))]
    return nbrs if agents is None else [list(agents)[m] for m in nbrs]


def _make_transcription(ftype):
    """Line-by-line Python transcription of RVO2's ``Agent::computeNewVelocity`` (agents only),
    evaluated in the floating-point type ``ftype`` with the same expression order as the C++.

    Used only as a test oracle, to show that a float32/float64 gap comes from rounding: in
    ``np.float32`` it reproduces RVO2 bit for bit, in ``np.longdouble`` it gives a
    higher-precision evaluation of the same algorithm. Returns ``f(scene, i, neighbours,
    own_radius) -> (vx, vy)`` where ``neighbours`` is the ordered neighbour list.
    """
    F = ftype
    eps, zero, half, one = F(RVO_EPSILON), F(0.0), F(0.5), F(1.0)

    def sqrt(x):
        return F(np.sqrt(x))

    def det(ax, ay, bx, by):
        return ax * by - ay * bx

    def lp1(lines, no, radius, ox, oy, direction_opt):
        dx, dy, px, py = lines[no]
        dot = px * dx + py * dy
        disc = dot * dot + radius * radius - (px * px + py * py)
        if disc < zero:
            return None
        sd = sqrt(disc)
        t_left, t_right = -dot - sd, -dot + sd
        for i in range(no):
            idx, idy, ipx, ipy = lines[i]
            den = det(dx, dy, idx, idy)
            num = det(idx, idy, px - ipx, py - ipy)
            if abs(den) <= eps:
                if num < zero:
                    return None
                continue
            t = num / den
            if den >= zero:
                t_right = t if t < t_right else t_right
            else:
                t_left = t if t_left < t else t_left
            if t_left > t_right:
                return None
        if direction_opt:
            t = t_right if ox * dx + oy * dy > zero else t_left
        else:
            t = dx * (ox - px) + dy * (oy - py)
            t = t_left if t < t_left else (t_right if t > t_right else t)
        return px + t * dx, py + t * dy

    def lp2(lines, radius, ox, oy, direction_opt):
        if direction_opt:
            r = (ox * radius, oy * radius)
        elif ox * ox + oy * oy > radius * radius:
            inv = one / sqrt(ox * ox + oy * oy)
            r = ((ox * inv) * radius, (oy * inv) * radius)
        else:
            r = (ox, oy)
        for i, (dx, dy, px, py) in enumerate(lines):
            if det(dx, dy, px - r[0], py - r[1]) > zero:
                new = lp1(lines, i, radius, ox, oy, direction_opt)
                if new is None:
                    return i, r
                r = new
        return len(lines), r

    def lp3(lines, begin, radius, r):
        distance = zero
        for i in range(begin, len(lines)):
            dx, dy, px, py = lines[i]
            if det(dx, dy, px - r[0], py - r[1]) > distance:
                proj = []
                for j in range(i):
                    jdx, jdy, jpx, jpy = lines[j]
                    determinant = det(dx, dy, jdx, jdy)
                    if abs(determinant) <= eps:
                        if dx * jdx + dy * jdy > zero:
                            continue
                        q = (half * (px + jpx), half * (py + jpy))
                    else:
                        s = det(jdx, jdy, px - jpx, py - jpy) / determinant
                        q = (px + s * dx, py + s * dy)
                    ux, uy = jdx - dx, jdy - dy
                    inv = one / sqrt(ux * ux + uy * uy)
                    proj.append((ux * inv, uy * inv, q[0], q[1]))
                fail, new = lp2(proj, radius, -dy, dx, True)
                if fail >= len(proj):
                    r = new
                distance = det(dx, dy, px - r[0], py - r[1])
        return r

    def agent_velocity(scene, i, neighbours, own_radius):
        pos, vel, rad, pref, vmax = (scene[k] for k in ("pos", "vel", "rad", "pref", "vmax"))
        inv_th, inv_ts = one / F(scene["th"]), one / F(scene["dt"])
        lines = []
        for j in neighbours:
            rpx, rpy = F(pos[j, 0]) - F(pos[i, 0]), F(pos[j, 1]) - F(pos[i, 1])
            rvx, rvy = F(vel[i, 0]) - F(vel[j, 0]), F(vel[i, 1]) - F(vel[j, 1])
            dist_sq = rpx * rpx + rpy * rpy
            cr = F(own_radius) + F(rad[j])
            cr_sq = cr * cr
            if dist_sq > cr_sq:
                wx, wy = rvx - inv_th * rpx, rvy - inv_th * rpy
                w_len_sq = wx * wx + wy * wy
                dot = wx * rpx + wy * rpy
                if dot < zero and dot * dot > cr_sq * w_len_sq:
                    w_len = sqrt(w_len_sq)
                    inv = one / w_len
                    uwx, uwy = wx * inv, wy * inv
                    dx, dy = uwy, -uwx
                    sc = cr * inv_th - w_len
                    ux, uy = sc * uwx, sc * uwy
                else:
                    leg = sqrt(dist_sq - cr_sq)
                    inv = one / dist_sq
                    if det(rpx, rpy, wx, wy) > zero:
                        dx, dy = (rpx * leg - rpy * cr) * inv, (rpx * cr + rpy * leg) * inv
                    else:
                        dx, dy = -((rpx * leg + rpy * cr) * inv), -((-rpx * cr + rpy * leg) * inv)
                    p = rvx * dx + rvy * dy
                    ux, uy = p * dx - rvx, p * dy - rvy
            else:
                wx, wy = rvx - inv_ts * rpx, rvy - inv_ts * rpy
                w_len = sqrt(wx * wx + wy * wy)
                inv = one / w_len
                uwx, uwy = wx * inv, wy * inv
                dx, dy = uwy, -uwx
                sc = cr * inv_ts - w_len
                ux, uy = sc * uwx, sc * uwy
            lines.append((dx, dy, F(vel[i, 0]) + half * ux, F(vel[i, 1]) + half * uy))
        radius = F(vmax[i])
        fail, r = lp2(lines, radius, F(pref[i, 0]), F(pref[i, 1]), False)
        if fail < len(lines):
            r = lp3(lines, fail, radius, r)
        return np.array([float(r[0]), float(r[1])])

    return agent_velocity


_REF_F32 = _make_transcription(np.float32)
_REF_EXT = _make_transcription(np.longdouble)


class _Parity:
    """Accumulates per-agent parity statistics and enforces the rule in the module docstring."""

    def __init__(self):
        self.n_agents = 0
        self.max_diff = 0.0  # over all agents
        self.max_diff_within_tol = 0.0
        self.max_diff_feasible = 0.0  # over agents whose LP was feasible (no linearProgram3)
        self.explained = []  # (diff, our error vs extended precision)

    def check(self, scene, i, ours, lp3, ref, neighbours, own_radius):
        self.n_agents += 1
        diff = float(np.abs(ours - ref).max())
        self.max_diff = max(self.max_diff, diff)
        if not lp3:
            self.max_diff_feasible = max(self.max_diff_feasible, diff)
        if diff <= TOL:
            self.max_diff_within_tol = max(self.max_diff_within_tol, diff)
            return
        where = f"agent {i} of scene {scene.get('name', '?')}: ours {ours}, RVO2 {ref}"
        assert lp3, f"difference {diff:.3g} > {TOL} outside linearProgram3, {where}"
        f32 = _REF_F32(scene, i, neighbours, own_radius)
        assert np.abs(f32 - ref).max() <= 1e-6, f"float32 transcription {f32} != RVO2, {where}"
        ext = _REF_EXT(scene, i, neighbours, own_radius)
        err = float(np.abs(ext - ours).max())
        assert err <= 1e-5, f"extended precision {ext} disagrees with ours, {where}"
        self.explained.append((diff, err))

    def summary(self):
        worst = max((e for _, e in self.explained), default=0.0)
        return (
            f"{self.n_agents} agents: max |ours - RVO2| = {self.max_diff:.3g} overall, "
            f"{self.max_diff_within_tol:.3g} over agents within tolerance, "
            f"{self.max_diff_feasible:.3g} over agents not using linearProgram3; "
            f"{len(self.explained)} agents beyond {TOL} explained as float32 round-off in "
            f"linearProgram3 (our max error vs extended precision there: {worst:.2g})"
        )


def _random_scene(rng, n_min=2, n_max=30, round32=True):
    """A random scene with float32-representable values (see module docstring), or with raw
    float64 values if not ``round32`` (RVO2's bindings and our float32 mode then both round
    them to float32, so they must still agree exactly)."""
    r32 = _f32 if round32 else np.asarray
    n = int(rng.integers(n_min, n_max + 1))
    crowded = rng.random() < 0.25  # overlapping agents: colliding branch, often infeasible
    side = np.sqrt(n) * rng.uniform(0.35, 0.7) if crowded else rng.uniform(2.0, 8.0)
    moving = rng.random((n, 1)) > 0.2  # some agents at rest
    wants = rng.random((n, 1)) > 0.1  # some agents with zero preferred velocity
    return {
        "pos": r32(rng.uniform(-side / 2, side / 2, (n, 2))),
        "vel": r32(rng.normal(0.0, 1.0, (n, 2)) * rng.uniform(0.0, 1.5) * moving),
        "pref": r32(rng.normal(0.0, 1.0, (n, 2)) * rng.uniform(0.0, 1.5, (n, 1)) * wants),
        "rad": r32(0.3 + rng.uniform(-0.05, 0.05, n)),
        "vmax": r32(rng.uniform(0.1, 2.0, n)),
        "dt": float(rng.choice([0.05, 0.1, 0.25])),
        "nd": float(r32(rng.choice([0.5, 1.0, 2.0, 5.0, 10.0]))),  # 0.5: few/no neighbours
        "mn": int(rng.choice([1, 2, 3, 10])),
        "th": float(r32(rng.choice([1.5, 2.0, 5.0, 10.0]))),
    }


def _ours(scene, **kwargs):
    return _orca_velocities_debug(
        scene["pos"], scene["vel"], scene["rad"], scene["pref"], scene["vmax"],
        time_step=scene["dt"], neighbor_dist=scene["nd"], max_neighbors=scene["mn"],
        time_horizon=scene["th"], **kwargs,
    )  # fmt: skip


def _ours32(scene, **kwargs):
    return _ours(scene, precision="float32", **kwargs)


class _Exact32:
    """Parity of ``precision="float32"``: every agent within TOL of RVO2, no exceptions; the
    maximum difference is tracked (and bounded by EXACT_TOL in :meth:`finish`)."""

    def __init__(self):
        self.n_agents = 0
        self.n_identical = 0
        self.n_lp3 = 0
        self.max_diff = 0.0

    def check(self, scene, i, ours32, lp3, ref):
        diff = float(np.abs(ours32 - ref).max())
        self.n_agents += 1
        self.n_identical += diff == 0.0
        self.n_lp3 += bool(lp3)
        self.max_diff = max(self.max_diff, diff)
        assert diff <= TOL, (
            f"float32 mode: difference {diff:.3g} > {TOL} (linearProgram3: {bool(lp3)}), "
            f"agent {i} of scene {scene.get('name', '?')}: ours {ours32}, RVO2 {ref}"
        )

    def finish(self, label):
        print(
            f"\n[orca {label}, float32 mode] {self.n_agents} agents ({self.n_lp3} through "
            f"linearProgram3): max |ours - RVO2| = {self.max_diff:.3g}, "
            f"{self.n_identical} bit-identical"
        )
        assert self.max_diff <= EXACT_TOL, self.max_diff


# ---------------------------------------------------------------------------------------------
# Parity with RVO2
# ---------------------------------------------------------------------------------------------


def test_transcription_oracle_matches_rvo2_and_ours():
    """The float32 transcription reproduces RVO2 exactly; the float64 one reproduces ours.

    This validates the oracle used to explain float32 round-off, and shows that our kernel is
    the very same algorithm (same neighbour lists, lines, branches), just in float64."""
    pyrvo = pytest.importorskip("pyrvo")
    rng = np.random.default_rng(1234)
    ref64 = _make_transcription(np.float64)
    worst32 = worst64 = 0.0
    for s in range(150):
        scene = _random_scene(rng)
        sim = _rvo_sim(pyrvo, scene)
        ours, _ = _ours(scene)
        d = ((scene["pos"] - scene["pos"][:, None]) ** 2).sum(-1)
        for i in range(len(scene["pos"])):
            nbrs = _rvo_neighbours(sim, i)
            # Same neighbour selection (no ties in random scenes): sorted nearest within range.
            di = d[i].copy()
            di[i] = np.inf
            expected = [j for j in np.argsort(di)[: scene["mn"]] if di[j] < scene["nd"] ** 2]
            assert nbrs == expected, f"scene {s} agent {i}"
            v32 = _REF_F32(scene, i, nbrs, scene["rad"][i])
            worst32 = max(worst32, float(np.abs(v32 - _rvo_velocity(sim, i)).max()))
            v64 = ref64(scene, i, nbrs, scene["rad"][i])
            worst64 = max(worst64, float(np.abs(v64 - ours[i]).max()))
    assert worst32 <= 1e-6, worst32  # 0.0 with the installed (non-FMA) RVO2 build
    assert worst64 <= 1e-12, worst64  # 0.0: numba does not reorder or fuse float operations


def test_parity_random_scenes():
    """Thousands of random scenes: every agent's velocity equals RVO2's doStep result."""
    pyrvo = pytest.importorskip("pyrvo")
    rng = np.random.default_rng(20240607)
    parity = _Parity()
    exact = _Exact32()
    n_lp3 = n_alone = 0
    for s in range(N_RANDOM_SCENES):
        scene = _random_scene(rng)
        scene["name"] = s
        sim = _rvo_sim(pyrvo, scene)
        ours, lp3 = _ours(scene)
        ours32, lp3_32 = _ours32(scene)
        n_lp3 += int(lp3.sum())
        for i in range(len(scene["pos"])):
            nbrs = _rvo_neighbours(sim, i)
            n_alone += not nbrs
            ref = _rvo_velocity(sim, i)
            parity.check(scene, i, ours[i], lp3[i], ref, nbrs, scene["rad"][i])
            exact.check(scene, i, ours32[i], lp3_32[i], ref)
    print(f"\n[orca parity] {N_RANDOM_SCENES} scenes, {parity.summary()}")
    print(f"[orca parity] {n_lp3} agents used linearProgram3, {n_alone} had no neighbour")
    exact.finish(f"parity, {N_RANDOM_SCENES} scenes")
    assert n_lp3 > 100 and n_alone > 100  # the scene mix exercises those branches
    assert parity.max_diff_within_tol <= TOL
    assert len(parity.explained) <= 0.01 * parity.n_agents  # observed ~0.5%


def test_float32_mode_parity_unrounded_and_crowded_scenes():
    """float32 mode with inputs that are *not* float32-representable (ours and RVO2's bindings
    must round them identically; also arbitrary time step, horizon and neighbour distance), and
    with crowded, overlapping scenes where most agents go through linearProgram3 (the case in
    which the float64 mode differs from RVO2)."""
    pyrvo = pytest.importorskip("pyrvo")
    rng = np.random.default_rng(424242)
    exact = _Exact32()
    n_lp3_64_beyond_tol = 0  # agents where float64 mode differs by more than TOL (for the record)
    for s in range(800):
        scene = _random_scene(rng, 2, 24, round32=s % 2 == 0)
        scene["name"] = f"unrounded/crowded-{s}"
        if s % 2:
            scene["dt"] = float(rng.uniform(0.01, 0.5))
            scene["nd"] = float(rng.uniform(0.3, 12.0))
            scene["th"] = float(rng.uniform(0.2, 10.0))
        else:  # crowded: overlapping agents, most of them infeasible
            n = len(scene["pos"])
            scene["pos"] = _f32(rng.uniform(-1.0, 1.0, (n, 2)) * np.sqrt(n) * 0.3)
            scene["vmax"] = _f32(rng.uniform(0.05, 1.0, n))
        sim = _rvo_sim(pyrvo, scene)
        ours32, lp3 = _ours32(scene)
        ours64, _ = _ours(scene)
        for i in range(len(scene["pos"])):
            ref = _rvo_velocity(sim, i)
            exact.check(scene, i, ours32[i], lp3[i], ref)
            n_lp3_64_beyond_tol += float(np.abs(ours64[i] - ref).max()) > TOL
    exact.finish("unrounded/crowded scenes")
    print(f"[orca unrounded/crowded] float64 mode: {n_lp3_64_beyond_tol} agents beyond {TOL}")
    assert exact.n_lp3 > 0.3 * exact.n_agents


def test_linear_program3_packed_configurations():
    """Closely packed, overlapping agents make the LP infeasible (linearProgram3 is hit)."""
    pyrvo = pytest.importorskip("pyrvo")
    # Hexagon: a centre agent overlapping six agents that all push towards it.
    ang = np.arange(6) * np.pi / 3
    pos = _f32(np.vstack([[0.0, 0.0], 0.4 * np.c_[np.cos(ang), np.sin(ang)]]))
    pref = -pos.copy()
    pref[0] = [1.0, 0.0]
    hexagon = dict(pos=pos, vel=np.zeros((7, 2)), rad=np.full(7, 0.3), pref=pref,
                   vmax=np.ones(7), dt=0.25, nd=10.0, mn=10, th=5.0)  # fmt: skip
    # Jittered 3x3 grid at spacing 0.45 (radius 0.3), at rest, all heading to the centre.
    rng = np.random.default_rng(1)
    g = np.stack(np.meshgrid(np.arange(3), np.arange(3)), -1).reshape(-1, 2) * 0.45
    pos = _f32(g - g.mean(0) + rng.uniform(-0.01, 0.01, g.shape))
    grid = dict(pos=pos, vel=np.zeros((9, 2)), rad=np.full(9, 0.3), pref=_f32(-pos),
                vmax=np.ones(9), dt=0.25, nd=10.0, mn=10, th=5.0)  # fmt: skip
    for scene, must_use_lp3 in ((hexagon, [0]), (grid, [1, 3, 4, 5, 7])):
        ours, lp3 = _ours(scene)
        assert lp3[must_use_lp3].all(), lp3
        sim = _rvo_sim(pyrvo, scene)
        ref = np.array([_rvo_velocity(sim, i) for i in range(len(scene["pos"]))])
        np.testing.assert_allclose(ours, ref, rtol=0, atol=TOL)
        assert np.array_equal(_ours32(scene)[0], ref)  # float32 mode: bit-identical


def test_exact_distance_ties_small_scene():
    """Four neighbours at exactly the same distance, max_neighbors 1..3: with <= 10 agents RVO2
    visits agents in index order and keeps the first ones on ties; so do we."""
    pyrvo = pytest.importorskip("pyrvo")
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    vel = np.array([[0.0, 0.0], [-1.0, 0.0], [0.0, -1.0], [1.0, 0.0], [0.0, 1.0]])
    pref = 0.8 * np.array([[1.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [1.0, 0.0], [0.0, 1.0]])
    results = []
    for mn in (1, 2, 3):
        scene = dict(pos=pos, vel=vel, rad=np.full(5, 0.3), pref=pref, vmax=np.ones(5),
                     dt=0.25, nd=10.0, mn=mn, th=5.0)  # fmt: skip
        ours, _ = _ours(scene)
        sim = _rvo_sim(pyrvo, scene)
        ref = np.array([_rvo_velocity(sim, i) for i in range(5)])
        np.testing.assert_allclose(ours, ref, rtol=0, atol=TOL)
        assert np.array_equal(_ours32(scene)[0], ref)
        results.append(ours[0])
    assert not np.allclose(results[0], results[1])  # the tie-breaking actually matters


def test_coincident_agents_with_equal_velocities():
    """Two agents at the same position with the same velocity give RVO2 a NaN ORCA line
    (0/0), which its comparisons silently ignore; we reproduce that (finite result)."""
    pyrvo = pytest.importorskip("pyrvo")
    scene = dict(
        pos=np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.2]]),
        vel=np.array([[0.5, 0.0], [0.5, 0.0], [-0.3, 0.1]]),
        rad=np.full(3, 0.3), pref=np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]]),
        vmax=np.ones(3), dt=0.25, nd=10.0, mn=10, th=5.0,
    )  # fmt: skip
    ours, _ = _ours(scene)
    sim = _rvo_sim(pyrvo, scene)
    ref = np.array([_rvo_velocity(sim, i) for i in range(3)])
    assert np.isfinite(ours).all()
    np.testing.assert_allclose(ours, ref, rtol=0, atol=TOL)
    assert np.array_equal(_ours32(scene)[0], ref)


def test_safety_space_matches_per_agent_rvo_sims():
    """safety_space: agent i's own RVO2 sim has radius r_i + s_i, everyone else r_j."""
    pyrvo = pytest.importorskip("pyrvo")
    rng = np.random.default_rng(7)
    parity = _Parity()
    exact = _Exact32()
    for s in range(200):
        scene = _random_scene(rng, 2, 10)
        scene["name"] = f"safety-{s}"
        n = len(scene["pos"])
        if s % 2:
            # RVO2 receives the float32-rounded sum; give ours the same own radius.
            own = _f32(scene["rad"] + rng.uniform(0.0, 0.2, n))
            safety = own - scene["rad"]
        else:
            safety = float(rng.choice([0.0625, 0.125]))  # scalar; the sum is float32-exact
            own = scene["rad"] + safety
        ours, lp3 = _ours(scene, safety_space=safety)
        ours32, lp3_32 = _ours32(scene, safety_space=safety)
        for i in range(n):
            sim = _rvo_sim(pyrvo, scene, own_index=i, own_radius=float(own[i]))
            ref = _rvo_velocity(sim, i)
            parity.check(scene, i, ours[i], lp3[i], ref, _rvo_neighbours(sim, i), own[i])
            exact.check(scene, i, ours32[i], lp3_32[i], ref)
    print(f"\n[orca safety_space] {parity.summary()}")
    exact.finish("safety_space")
    # With a safety space of 0 the result is exactly the plain one.
    scene = _random_scene(rng)
    assert np.array_equal(_ours(scene, safety_space=0.0)[0], _ours(scene)[0])


def test_uniform_inflation_equals_twice_the_own_safety_space():
    """CrowdNav's ORCA policy inflates *every* agent of the deciding agent's simulator by
    delta = 0.01 + safety_space; since only r_i + r_j matters, safety_space = 2 * delta on our
    side gives the same velocities.

    That identity holds in real arithmetic, so in float32 mode it is *not* bit-exact:
    ``f32(r_i + 2 delta) + f32(r_j)`` differs from RVO2's ``f32(r_i + delta) + f32(r_j + delta)``
    by an ulp, which linearProgram3 can amplify beyond TOL (seen: ~5e-4 m/s on 4% of agents).
    To reproduce such a simulation exactly, float32 mode must be given the inflated radii
    themselves (checked here: no exception)."""
    pyrvo = pytest.importorskip("pyrvo")
    rng = np.random.default_rng(13)
    parity = _Parity()
    exact = _Exact32()
    for s in range(300):
        scene = _random_scene(rng, 2, 10)
        delta = 0.01 + float(rng.choice([0.0, 0.1, 0.15]))
        inflated = dict(scene, rad=_f32(scene["rad"] + delta), name=f"inflate-{s}")
        sim = _rvo_sim(pyrvo, inflated)  # the same delta for everyone: one sim serves all
        ours, lp3 = _ours(dict(scene, rad=inflated["rad"] - delta), safety_space=2 * delta)
        ours32, lp3_32 = _ours32(dict(scene, rad=scene["rad"] + delta))  # cast like RVO2's
        for i in range(len(scene["pos"])):
            ref = _rvo_velocity(sim, i)
            parity.check(inflated, i, ours[i], lp3[i], ref, _rvo_neighbours(sim, i),
                         inflated["rad"][i])  # fmt: skip
            exact.check(inflated, i, ours32[i], lp3_32[i], ref)
    print(f"\n[orca uniform inflation] {parity.summary()}")
    exact.finish("uniform inflation (inflated radii)")


def test_neighbor_mask_matches_per_agent_rvo_sims():
    """neighbor_mask: agent i's result equals an RVO2 sim containing i and the agents it sees."""
    pyrvo = pytest.importorskip("pyrvo")
    rng = np.random.default_rng(11)
    parity = _Parity()
    exact = _Exact32()
    for s in range(200):
        scene = _random_scene(rng, 2, 14)
        scene["name"] = f"mask-{s}"
        n = len(scene["pos"])
        mask = rng.random((n, n)) < 0.6
        mask[np.arange(n), np.arange(n)] = rng.random(n) < 0.5  # the diagonal is ignored
        ours, lp3 = _ours(scene, neighbor_mask=mask)
        ours32, lp3_32 = _ours32(scene, neighbor_mask=mask)
        for i in range(n):
            agents = [j for j in range(n) if j == i or mask[i, j]]
            sim = _rvo_sim(pyrvo, scene, agents=agents)
            k = agents.index(i)
            ref = _rvo_velocity(sim, k)
            parity.check(scene, i, ours[i], lp3[i], ref, _rvo_neighbours(sim, k, agents),
                         scene["rad"][i])  # fmt: skip
            exact.check(scene, i, ours32[i], lp3_32[i], ref)
    print(f"\n[orca neighbor_mask] {parity.summary()}")
    exact.finish("neighbor_mask")
    scene = _random_scene(rng)
    n = len(scene["pos"])
    assert np.array_equal(_ours(scene, neighbor_mask=np.ones((n, n), bool))[0], _ours(scene)[0])


# ---------------------------------------------------------------------------------------------
# Semantics without RVO2
# ---------------------------------------------------------------------------------------------


def _random_batch(rng, batch_shape, n):
    shape = tuple(batch_shape) + (n,)
    return dict(
        positions=rng.uniform(-2.0, 2.0, shape + (2,)),
        velocities=rng.normal(0.0, 0.7, shape + (2,)),
        radii=0.3 + rng.uniform(-0.05, 0.05, shape),
        pref_velocities=rng.normal(0.0, 1.0, shape + (2,)),
        max_speeds=rng.uniform(0.2, 1.5, shape),
    )


@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize("batch_shape", [(7,), (2, 3)])
def test_batched_equals_per_scene_bit_for_bit(batch_shape, precision):
    rng = np.random.default_rng(3)
    n = 9
    arrays = _random_batch(rng, batch_shape, n)
    mask = rng.random(batch_shape + (n, n)) < 0.7
    safety = rng.uniform(0.0, 0.1, batch_shape + (n,))
    kw = dict(time_step=0.25, neighbor_dist=3.0, max_neighbors=4, time_horizon=4.0,
              precision=precision)  # fmt: skip
    for extra in ({}, {"neighbor_mask": mask, "safety_space": safety}):
        batched = orca_velocities(**arrays, **kw, **extra)
        assert batched.shape == batch_shape + (n, 2) and batched.dtype == np.float64
        for idx in np.ndindex(*batch_shape):
            single_extra = {k: v[idx] for k, v in extra.items()}
            single = orca_velocities(**{k: v[idx] for k, v in arrays.items()}, **kw,
                                     **single_extra)  # fmt: skip
            assert single.shape == (n, 2)
            assert np.array_equal(single, batched[idx])


def test_agents_without_neighbours_get_clipped_pref_velocity():
    pos = np.array([[0.0, 0.0], [0.5, 0.0], [5.0, 5.0]])
    vel = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 0.0]])
    pref = np.array([[3.0, 4.0], [0.3, -0.4], [0.0, 0.0]])
    vmax = np.array([1.0, 1.0, 1.0])
    rad = np.full(3, 0.3)
    expected = np.array([[0.6, 0.8], [0.3, -0.4], [0.0, 0.0]])
    for kw in ({"max_neighbors": 0}, {"neighbor_dist": 0.0}, {"neighbor_dist": 0.5},
               {"neighbor_mask": np.zeros((3, 3), bool)}):  # fmt: skip
        out = orca_velocities(pos, vel, rad, pref, vmax, time_step=0.1, **kw)
        np.testing.assert_allclose(out, expected, rtol=0, atol=1e-12)
    # neighbor_dist is a strict bound; infinite range is allowed.
    out = orca_velocities(pos, vel, rad, pref, vmax, time_step=0.1, neighbor_dist=np.inf)
    assert not np.allclose(out[0], expected[0])
    # One agent alone, and an empty scene.
    one = orca_velocities(pos[:1], vel[:1], rad[:1], pref[:1], vmax[:1], time_step=0.1)
    np.testing.assert_allclose(one, expected[:1], rtol=0, atol=1e-12)
    empty = orca_velocities(np.zeros((3, 0, 2)), np.zeros((3, 0, 2)), np.zeros((3, 0)),
                            np.zeros((3, 0, 2)), np.zeros((3, 0)), time_step=0.1)  # fmt: skip
    assert empty.shape == (3, 0, 2)


def test_inputs_not_modified_and_lists_accepted():
    rng = np.random.default_rng(5)
    arrays = _random_batch(rng, (), 6)
    copies = {k: v.copy() for k, v in arrays.items()}
    out = orca_velocities(**arrays, time_step=0.25)
    for k, v in arrays.items():
        assert np.array_equal(v, copies[k]), k
    as_lists = {k: v.tolist() for k, v in arrays.items()}
    assert np.array_equal(orca_velocities(**as_lists, time_step=0.25), out)
    f32 = {k: v.astype(np.float32) for k, v in arrays.items()}
    assert orca_velocities(**f32, time_step=0.25).dtype == np.float64
    # float32 mode: float64 result holding float32 values, same as from float32 inputs.
    out32 = orca_velocities(**arrays, time_step=0.25, precision="float32")
    assert out32.dtype == np.float64 and np.array_equal(out32.astype(np.float32), out32)
    assert np.array_equal(orca_velocities(**f32, time_step=0.25, precision="float32"), out32)
    for k, v in arrays.items():
        assert np.array_equal(v, copies[k]), k
    # Default is float64; the two modes agree closely on this (feasible) scene.
    assert np.array_equal(orca_velocities(**arrays, time_step=0.25, precision="float64"), out)
    np.testing.assert_allclose(out32, out, rtol=0, atol=1e-5)


# Float arithmetic, comparisons and math intrinsics on doubles in LLVM IR (fptrunc / fpext casts,
# i.e. reading float64 inputs and storing into the float64 `out`, are allowed), and any FMA.
_DOUBLE_MATH = re.compile(
    r"= (?:fadd|fsub|fmul|fdiv|frem|fneg|fcmp)\b[^=]*\bdouble\b|@llvm\.\w+\.f64|fmuladd|llvm\.fma"
)


def test_float32_fast_path_kernel():
    """_orca_kernel computes in float32 when positions are float32 (the other arrays may be
    float64 or float32, the scalars Python floats: all are rounded to float32 when read, as
    orca_velocities(precision="float32") relies on), writing into a float64 ``out``; its
    float32 code does no float64 arithmetic at all and no FMA."""
    rng = np.random.default_rng(8)
    a = _random_batch(rng, (5,), 7)
    a["positions"] *= 0.4  # crowded: exercises linearProgram3 too
    kw = dict(time_step=0.1, neighbor_dist=4.0, max_neighbors=5, time_horizon=3.0)
    ref, lp3_ref = _orca_velocities_debug(**a, **kw, precision="float32")
    assert lp3_ref.any()
    names = ("positions", "velocities", "radii", "radii", "pref_velocities", "max_speeds")
    out = np.empty((5, 7, 2))
    lp3 = np.empty((5, 7), bool)
    layouts = {
        "float32 positions": {**a, "positions": a["positions"].astype(np.float32)},
        "all float32": {k: v.astype(np.float32) for k, v in a.items()},
    }
    for label, arrays in layouts.items():
        out[:] = np.nan
        _orca_kernel(*(arrays[k] for k in names), _NO_MASK, False, 0.1, 4.0, 5, 3.0, out, lp3,
                     np.zeros((5, 0, 3)))
        assert np.array_equal(out, ref) and np.array_equal(lp3, lp3_ref), label
    # float64 arrays give the float64 computation.
    _orca_kernel(*(a[k] for k in names), _NO_MASK, False, 0.1, 4.0, 5, 3.0, out, lp3,
                 np.zeros((5, 0, 3)))
    assert np.array_equal(out, orca_velocities(**a, **kw))

    # Generated code of the float32 specialisations (fresh uncached copies: numba does not
    # keep the IR of cached functions): no float64 arithmetic, no FMA contraction.
    f32, f64, i64, b1 = (numba.types.float32, numba.types.float64, numba.types.int64,
                         numba.types.boolean)  # fmt: skip
    v32 = f32[::1]
    sigs = {
        _lp1: (v32, v32, v32, v32, i64, f32, f32, f32, b1),
        _lp2: (v32, v32, v32, v32, i64, f32, f32, f32, b1),
        _lp3: (v32, v32, v32, v32, i64, i64, i64, f32, f32, f32, v32, v32, v32, v32),
        # as called by orca_velocities(precision="float32")
        _orca_kernel: (f32[:, :, ::1], f64[:, :, ::1], f64[:, ::1], f64[:, ::1], f64[:, :, ::1],
                       f64[:, ::1], b1[:, :, ::1], b1, f64, f64, i64, f64, f64[:, :, ::1],
                       b1[:, ::1], f64[:, :, ::1]),
    }  # fmt: skip
    for fn, sig in sigs.items():
        fresh = numba.njit(sig, error_model="numpy")(fn.py_func)
        ir = fresh.inspect_llvm(sig)
        assert "fmul float" in ir  # sanity: this is the float32 code
        bad = sorted({m.group(0) for m in _DOUBLE_MATH.finditer(ir)})
        assert not bad, (fn.__name__, bad)


def _bad_input_cases():
    n = 4
    good = dict(
        positions=np.zeros((n, 2)) + np.arange(n)[:, None], velocities=np.zeros((n, 2)),
        radii=np.full(n, 0.3), pref_velocities=np.ones((n, 2)), max_speeds=np.ones(n),
        time_step=0.25,
    )  # fmt: skip

    def with_value(name, index, value):
        arr = np.array(good[name], dtype=float)
        arr[index] = value
        return {name: arr}

    cases = [
        ({"positions": np.zeros((n, 3))}, "positions"),
        ({"positions": np.zeros(n)}, "positions"),
        ({"positions": "abc"}, "positions"),
        ({"velocities": np.zeros((n + 1, 2))}, "velocities"),
        ({"pref_velocities": np.zeros((1, n, 2))}, "pref_velocities"),
        ({"radii": np.full(n + 1, 0.3)}, "radii"),
        ({"max_speeds": np.ones((n, 1))}, "max_speeds"),
        (with_value("positions", (2, 1), np.nan), "positions"),
        (with_value("velocities", (0, 0), np.inf), "velocities"),
        (with_value("pref_velocities", (3, 1), -np.inf), "pref_velocities"),
        (with_value("radii", 1, -0.1), "radii"),
        (with_value("radii", 1, np.nan), "radii"),
        (with_value("max_speeds", 0, -1.0), "max_speeds"),
        (with_value("max_speeds", 0, np.inf), "max_speeds"),
        ({"time_step": 0.0}, "time_step"),
        ({"time_step": -0.1}, "time_step"),
        ({"time_step": np.nan}, "time_step"),
        ({"time_step": "fast"}, "time_step"),
        ({"time_horizon": 0.0}, "time_horizon"),
        ({"time_horizon": np.inf}, "time_horizon"),
        ({"neighbor_dist": -1.0}, "neighbor_dist"),
        ({"neighbor_dist": np.nan}, "neighbor_dist"),
        ({"max_neighbors": -1}, "max_neighbors"),
        ({"max_neighbors": 2.5}, "max_neighbors"),
        ({"max_neighbors": True}, "max_neighbors"),
        ({"neighbor_mask": np.ones((n, n + 1), bool)}, "neighbor_mask"),
        ({"neighbor_mask": np.ones((n, n))}, "neighbor_mask"),
        ({"safety_space": np.zeros(n + 1)}, "safety_space"),
        ({"safety_space": np.nan}, "safety_space"),
        ({"safety_space": -1.0}, "safety_space"),
        ({"precision": "float16"}, "precision.*float16"),
        ({"precision": "FLOAT32"}, "precision.*FLOAT32"),
        ({"precision": np.float32}, "precision"),
        ({"precision": None}, "precision.*None"),
        # float32 mode: values that overflow float32 (RVO2's bindings would make them inf).
        ({**with_value("positions", (1, 0), 1e39), "precision": "float32"}, "positions"),
        ({**with_value("max_speeds", 2, 4e38), "precision": "float32"}, "max_speeds"),
        ({"safety_space": 1e39, "precision": "float32"}, "safety_space"),
        ({"time_step": 1e-50, "precision": "float32"}, "time_step"),
        ({"time_horizon": 1e39, "precision": "float32"}, "time_horizon"),
        ({"obstacles": np.zeros((2, 2))}, "obstacles"),
        ({"obstacles": np.zeros((3, 2, 3))}, "obstacles"),
        ({"obstacles": [[0.0, np.nan, 0.5]]}, "obstacles"),
        ({"obstacles": [[0.0, 1.0, -0.5]]}, "obstacle radii"),
    ]
    return good, cases


@pytest.mark.parametrize("case", range(len(_bad_input_cases()[1])))
def test_bad_inputs_raise_value_error_naming_the_argument(case):
    good, cases = _bad_input_cases()
    override, name = cases[case]
    kwargs = {**good, **override}
    with pytest.raises(ValueError, match=name):
        orca_velocities(**kwargs)


def test_error_message_names_the_bad_value():
    pos = np.zeros((2, 3, 2))
    pos[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match=r"positions .*nan.* index \(1, 2, 0\)"):
        orca_velocities(pos, np.zeros((2, 3, 2)), np.full((2, 3), 0.3), np.zeros((2, 3, 2)),
                        np.ones((2, 3)), time_step=0.1)  # fmt: skip
    with pytest.raises(ValueError, match=r"time_step must be > 0, got -1"):
        orca_velocities(np.zeros((1, 2)), np.zeros((1, 2)), [0.3], np.zeros((1, 2)), [1.0],
                        time_step=-1)  # fmt: skip


# -- static disc obstacles -------------------------------------------------------------------


@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_no_obstacle_and_out_of_reach_obstacles_change_nothing(precision):
    rng = np.random.default_rng(11)
    arrays = _random_batch(rng, (6,), 8)
    kw = dict(time_step=0.25, precision=precision)
    plain = orca_velocities(**arrays, **kw)
    assert np.array_equal(orca_velocities(**arrays, **kw, obstacles=np.zeros((0, 3))), plain)
    # Beyond time_horizon * max_speed + the radii (here > 5 * 1.5 + 1.3 m away): no line.
    far = np.array([[40.0, 0.0, 1.0], [0.0, -30.0, 0.5]])
    assert np.array_equal(orca_velocities(**arrays, **kw, obstacles=far), plain)


def test_an_agent_takes_all_the_responsibility_for_a_disc():
    """The new velocity, held for the time horizon, keeps the agent out of the disc (when
    that is possible within its max speed): the ORCA line with u, not u / 2."""
    rng = np.random.default_rng(12)
    horizon, checked = 2.0, 0
    for _ in range(300):
        centre = rng.uniform(-3.0, 3.0, 2)
        r_obs = rng.uniform(0.1, 1.0)
        if np.linalg.norm(centre) < r_obs + 0.3 + 0.3:
            continue  # overlapping or nearly: the colliding branch
        velocity = rng.normal(0.0, 0.8, (1, 2))
        new = orca_velocities(np.zeros((1, 2)), velocity, [0.3], velocity, [2.0],
                              time_step=0.25, time_horizon=horizon,
                              obstacles=[[*centre, r_obs]])[0]
        t = np.linspace(0.0, horizon, 401)[:, None]
        clearance = np.linalg.norm(new * t - centre, axis=1).min() - r_obs - 0.3
        assert clearance > -1e-6, (centre, r_obs, velocity, new)
        checked += 1
    assert checked > 150
    # Half the responsibility (another agent at rest in its place) does not keep it out.
    velocity = np.array([[0.0, 1.0]])
    half = orca_velocities(np.array([[0.0, 0.0], [0.0, 1.5]]), np.array([[0.0, 1.0], [0, 0]]),
                           [0.3, 0.5], np.array([[0.0, 1.0], [0, 0]]), [2.0, 0.0],
                           time_step=0.25, time_horizon=horizon)[0]
    full = orca_velocities(np.zeros((1, 2)), velocity, [0.3], velocity, [2.0], time_step=0.25,
                           time_horizon=horizon, obstacles=[[0.0, 1.5, 0.5]])[0]
    t = np.linspace(0.0, horizon, 401)[:, None]
    gap = lambda v: np.linalg.norm(v * t - [0.0, 1.5], axis=1).min() - 0.8  # noqa: E731
    assert gap(half) < -0.05 < -1e-6 < gap(full)


def test_agents_walk_around_a_pillar_to_their_goals():
    """Four agents crossing through a pillar at the origin reach their goals without ever
    entering it (or each other)."""
    starts = np.array([[-3.0, 0.1], [3.0, -0.1], [0.1, 3.0], [-0.1, -3.0]])
    goals = -starts
    pillar = np.array([[0.0, 0.0, 0.5]])
    p, v = starts.copy(), np.zeros_like(starts)
    radii, vmax = np.full(4, 0.3), np.ones(4)
    worst_pillar, worst_pair = np.inf, np.inf
    for _ in range(120):
        to_goal = goals - p
        dist = np.linalg.norm(to_goal, axis=1, keepdims=True)
        pref = to_goal / np.maximum(dist, 1.0)
        v = orca_velocities(p, v, radii, pref, vmax, time_step=0.25, obstacles=pillar)
        p = p + 0.25 * v
        worst_pillar = min(worst_pillar, (np.linalg.norm(p, axis=1) - 0.8).min())
        pair = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(4) * 9
        worst_pair = min(worst_pair, (pair - 0.6).min())
    assert np.linalg.norm(p - goals, axis=1).max() < 0.05
    assert worst_pillar > -1e-6 and worst_pair > -1e-6
