"""Kinematic integration of the Social Force Model over one control step.

The papers integrate ``dv/dt = f`` (force per unit mass) and ``dp/dt = v`` with a fixed small
step and cap the speed at ``v_max`` (Helbing & Molnar 1995; PySocialForce and
Social-Navigation-PyEnvs do the same with explicit Euler). :func:`sfm_step` splits a control
step of ``duration`` into ``n = ceil(duration / dt)`` equal sub-steps of ``h = duration / n``
(0.25 s / 0.0125 s: twenty of 0.0125 s) and in each

1. evaluates every force term at the current state (the robot, if any, at its position at the
   start of the sub-step, moving at its constant velocity),
2. ``v += h f``, then scales ``v`` down to ``max_speed_factor * v0`` if it is faster,
3. ``p += h v`` (semi-implicit Euler: the position moves with the new velocity).

Before integrating, the sub-step is checked against the stability rule of
:mod:`scr_mj.social_force.stability`; an unstable combination raises ``ValueError`` instead of
integrating into NaN. Inactive agents keep their position and velocity.
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np

from scr_mj.social_force.forces import (
    _DEFAULT_GROUP_PARAMS,
    _P_VMAX_FACTOR,
    N_TERMS,
    Obstacles,
    Robot,
    SceneArrays,
    _check_params,
    _force_terms,
    _group_vector,
    _prepare,
)
from scr_mj.social_force.params import GroupParams, SocialForceParams
from scr_mj.social_force.stability import _number, check_stability

__all__ = ["DEFAULT_TIME_STEP", "sfm_step", "substeps"]

#: Default sub-step of both models (s), 20 per 0.25 s control step, two per physics step of
#: the dynamic arena: the stability rule holds there with the default parameters, groups and
#: the body compression included, for preferred speeds up to 1.5 m/s (the compression alone
#: allows at most 0.025 s, 0.022 s with groups in the headed model).
DEFAULT_TIME_STEP = 0.0125


def substeps(duration: float, dt: float) -> tuple[int, float]:
    """``(n, h)``: the number of equal sub-steps of at most ``dt`` covering ``duration``, and
    their length.

    Raises:
        ValueError: if ``duration`` or ``dt`` is not a positive finite number.
    """
    duration = _number("duration", duration, positive=True)
    dt = _number("dt", dt, positive=True)
    n = max(1, math.ceil(duration / dt - 1e-9))
    return n, duration / n


@functools.lru_cache(maxsize=256)
def _check_cached(params, h, max_v_pref, min_contact_distance, group_params) -> None:
    check_stability(params, h, max_v_pref=max_v_pref, min_contact_distance=min_contact_distance,
                    group_params=group_params)


@numba.njit(cache=True)
def _extremes(vpref, radius, active, rrad, has_robot):
    """(largest active v_pref, smallest contact distance between interacting discs)."""
    v0 = 0.0
    r1 = math.inf  # the smallest active radius
    r2 = math.inf  # the second smallest
    count = 0
    for s in range(active.shape[0]):
        for i in range(active.shape[1]):
            if not active[s, i]:
                continue
            count += 1
            v0 = max(v0, vpref[s, i])
            r = radius[s, i]
            if r < r1:
                r2 = r1
                r1 = r
            elif r < r2:
                r2 = r
    d_min = r1 + r2 if count > 1 else math.inf
    if has_robot and count > 0:
        for s in range(rrad.shape[0]):
            d_min = min(d_min, r1 + rrad[s])
    return v0, d_min


def _check_scene_stability(params, scene: SceneArrays, h: float, group_params) -> None:
    """:func:`check_stability` for the agents of a prepared scene (cached)."""
    v0, d_min = _extremes(scene.vpref, scene.radius, scene.active, scene.rrad, scene.has_robot)
    _check_cached(params, h, v0, d_min, group_params if scene.use_groups else None)


@numba.njit(cache=True, error_model="numpy")
def _cap_speed(vx, vy, vmax):
    """(vx, vy) scaled down to norm ``vmax`` if it is faster."""
    speed = math.hypot(vx, vy)
    if speed > vmax:
        if vmax > 0.0:
            return vx * (vmax / speed), vy * (vmax / speed)
        return 0.0, 0.0
    return vx, vy


@numba.njit(cache=True, error_model="numpy")
def _sfm_integrate(pos, vel, goal, radius, vpref, active, rpos, rvel, rrad, rseen, rspace,
                   has_robot, discs, disc_mask, segs, seg_mask, labels, use_groups, prm, gprm,
                   n_sub, h, terms):
    """Advances ``pos`` and ``vel`` (N, A, 2) in place by ``n_sub`` sub-steps of ``h``;
    arguments as in ``forces._force_terms`` (``terms``: (N, A, N_TERMS, 2) scratch)."""
    factor = prm[_P_VMAX_FACTOR]
    robot = rpos.copy()
    n_scenes, n_agents = active.shape
    for _ in range(n_sub):
        _force_terms(pos, vel, goal, radius, vpref, active, robot, rvel, rrad, rseen,
                     rspace, has_robot, discs, disc_mask, segs, seg_mask, labels, use_groups,
                     prm, gprm, terms)
        for s in range(n_scenes):
            for i in range(n_agents):
                if not active[s, i]:
                    continue
                fx = 0.0
                fy = 0.0
                for t in range(N_TERMS):
                    fx += terms[s, i, t, 0]
                    fy += terms[s, i, t, 1]
                vx, vy = _cap_speed(vel[s, i, 0] + h * fx, vel[s, i, 1] + h * fy,
                                    factor * vpref[s, i])
                vel[s, i, 0] = vx
                vel[s, i, 1] = vy
                pos[s, i, 0] += h * vx
                pos[s, i, 1] += h * vy
            robot[s, 0] += h * rvel[s, 0]
            robot[s, 1] += h * rvel[s, 1]


def sfm_step(
    positions,
    velocities,
    goals,
    radii,
    v_pref,
    params: SocialForceParams | None = None,
    *,
    active=None,
    robot: Robot | None = None,
    obstacles: Obstacles | None = None,
    groups=None,
    group_params: GroupParams | None = None,
    duration: float = 0.25,
    dt: float = DEFAULT_TIME_STEP,
) -> tuple[np.ndarray, np.ndarray]:
    """Moves every agent of N scenes by the Social Force Model for ``duration`` seconds.

    Args:
        positions, velocities, goals, radii, v_pref, params, active, robot, obstacles, groups,
            group_params: as in :func:`scr_mj.social_force.social_forces`.
        duration: the time to advance (s), e.g. the 0.25 s control step.
        dt: the largest sub-step (s); see :func:`substeps`.

    Returns:
        ``(positions, velocities)``, new (N, A, 2) float64 arrays (the inputs are not changed).

    Raises:
        ValueError: on bad inputs (see :func:`scr_mj.social_force.social_forces`), a bad
            ``duration`` or ``dt``, or a sub-step the stability rule refuses
            (:func:`scr_mj.social_force.check_stability`).
    """
    params = _check_params(params)
    scene = _prepare(positions, velocities, goals, radii, v_pref, active, robot, obstacles,
                     groups)
    gprm = _group_vector(group_params)
    n_sub, h = substeps(duration, dt)
    _check_scene_stability(params, scene, h, group_params or _DEFAULT_GROUP_PARAMS)
    pos = scene.pos.copy()
    vel = scene.vel.copy()
    n, a = scene.active.shape
    terms = np.empty((n, a, N_TERMS, 2))
    _sfm_integrate(pos, vel, *scene[2:], params._vector, gprm, n_sub, h, terms)
    return pos, vel
