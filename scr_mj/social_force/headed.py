"""The headed Social Force Model (Farina, Fontanelli, Garulli, Giannitrapani & Prattichizzo
2017, "Walking Ahead: The Headed Social Force Model", PLoS ONE 12(1): e0169734).

Each agent has a heading ``theta``, a body-frame velocity ``v^B = (v_f, v_o)`` (forward along
``r_f = (cos theta, sin theta)``, orthogonal along ``r_o = (-sin theta, cos theta)``) and an
angular velocity ``omega``; its world velocity is ``v = v_f r_f + v_o r_o``. The Social Force
terms of :mod:`scr_mj.social_force.forces`, evaluated at the world velocities, give the
desired force ``a0`` and the interaction force ``ae`` (agents, robot, obstacles, groups,
contacts); all per unit mass, as in the rest of the package. Farina et al.'s inputs divided
by the mass ``m`` (``HeadedSocialForceParams.mass``):

* forward: ``dv_f/dt = (a0 + ae) . r_f``;
* orthogonal: ``dv_o/dt = k_o ae . r_o - (k_d / m) v_o``;
* heading: ``domega/dt = -k_lambda m |a0| (theta - theta_0)
  - (1 + alpha) sqrt(k_lambda m |a0| / alpha) omega`` with the angle difference wrapped to
  [-pi, pi) (the torque is this times the moment of inertia, which therefore cancels) and
  ``theta_0`` the direction of the desired velocity ``v_des = v + tau a0`` (Farina et al.'s
  code: the desired direction ``e``; ``heading_target="desired"``) or, by default
  (``heading_target="total"``), of the effective desired velocity ``v_des + tau ae``, the
  velocity the Social Force Model relaxes to once the interaction force is folded into the
  desired one (``dv/dt = (v_des + tau ae - v) / tau``), so a human turns to walk around
  what it avoids.

Farina et al. use Helbing et al. 2000's circular repulsion for ``ae``; here it is the same
interaction force as in our Social Force Model (Moussaid et al. 2009's anisotropic agent
repulsion, Helbing et al. 2000's obstacle term, optional group terms), as
Social-Navigation-PyEnvs' ``hsfm_moussaid`` does.

Integration (:func:`headed_step`): semi-implicit Euler with sub-steps of at most 0.0125 s
(``DEFAULT_TIME_STEP``; see the stability rule of :mod:`scr_mj.social_force.stability`):
``v^B += h a^B``, ``omega += h domega/dt``, ``|v^B|`` capped at ``max_speed_factor * v0``,
``theta += h omega``, ``p += h R(theta) v^B``.

In world coordinates (a MuJoCo body with x, y slide joints and a yaw hinge), the same
dynamics is the linear acceleration ``R(theta) (a^B + omega J v^B)``, ``J v^B = (-v_o, v_f)``:
the body velocity turns with the heading. :func:`headed_forces` returns it as ``world``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from scr_mj.social_force.forces import (
    _DEFAULT_GROUP_PARAMS,
    _P_TAU,
    _P_VMAX_FACTOR,
    N_TERMS,
    T_DESIRED,
    ForceTerms,
    Obstacles,
    Robot,
    _check_values,
    _float_array,
    _force_terms,
    _group_vector,
    _prepare,
)
from scr_mj.social_force.integration import (
    DEFAULT_TIME_STEP,
    _cap_speed,
    _check_scene_stability,
    substeps,
)
from scr_mj.social_force.params import GroupParams, HeadedSocialForceParams

__all__ = [
    "HeadedAccelerations",
    "body_to_world",
    "headed_forces",
    "headed_step",
]


# Indices into HeadedSocialForceParams._vector.
_H_KO = 0
_H_KD = 1
_H_KLAMBDA = 2
_H_ALPHA = 3
_H_MASS = 4
_H_TOTAL = 5
#: Below this speed (m/s) the heading's target velocity has no direction: no heading error.
_AIM_EPS = 1e-9


class HeadedAccelerations(NamedTuple):
    """What the headed model asks of every agent (zero for inactive agents).

    Attributes:
        body: (N, A, 2) forward and orthogonal accelerations ``(dv_f/dt, dv_o/dt)`` (m/s^2).
        angular: (N, A) angular accelerations ``domega/dt`` (rad/s^2).
        world: (N, A, 2) the world-frame linear acceleration of the same motion (m/s^2).
        terms: the Social Force terms behind them (world frame, per unit mass).
    """

    body: np.ndarray
    angular: np.ndarray
    world: np.ndarray
    terms: ForceTerms


@numba.njit(cache=True, error_model="numpy")
def _wrap_angle(x):
    """``x`` wrapped to [-pi, pi)."""
    return x - 2.0 * math.pi * math.floor((x + math.pi) / (2.0 * math.pi))


@numba.njit(cache=True, error_model="numpy")
def _world_velocities(theta, vb, active, out):
    """Fills ``out`` (N, A, 2) with ``R(theta) v^B`` (zero for inactive agents)."""
    for s in range(theta.shape[0]):
        for i in range(theta.shape[1]):
            if not active[s, i]:
                out[s, i, 0] = 0.0
                out[s, i, 1] = 0.0
                continue
            c = math.cos(theta[s, i])
            sn = math.sin(theta[s, i])
            out[s, i, 0] = c * vb[s, i, 0] - sn * vb[s, i, 1]
            out[s, i, 1] = sn * vb[s, i, 0] + c * vb[s, i, 1]


@numba.njit(cache=True, error_model="numpy")
def _headed_controls(theta, vb, omega, active, terms, prm, hprm, body, angular, world):
    """Fills ``body`` (N, A, 2), ``angular`` (N, A) and ``world`` (N, A, 2) from the force
    ``terms`` (N, A, N_TERMS, 2) (see the module docstring)."""
    tau = prm[_P_TAU]
    k_o = hprm[_H_KO]
    damping = hprm[_H_KD] / hprm[_H_MASS]
    stiffness_per_a0 = hprm[_H_KLAMBDA] * hprm[_H_MASS]
    alpha = hprm[_H_ALPHA]
    total = hprm[_H_TOTAL] != 0.0
    for s in range(theta.shape[0]):
        for i in range(theta.shape[1]):
            if not active[s, i]:
                body[s, i, 0] = 0.0
                body[s, i, 1] = 0.0
                angular[s, i] = 0.0
                world[s, i, 0] = 0.0
                world[s, i, 1] = 0.0
                continue
            a0x = terms[s, i, T_DESIRED, 0]
            a0y = terms[s, i, T_DESIRED, 1]
            aex = 0.0
            aey = 0.0
            for t in range(N_TERMS):
                if t != T_DESIRED:
                    aex += terms[s, i, t, 0]
                    aey += terms[s, i, t, 1]
            c = math.cos(theta[s, i])
            sn = math.sin(theta[s, i])
            forward = (a0x + aex) * c + (a0y + aey) * sn
            orthogonal = k_o * (-aex * sn + aey * c) - damping * vb[s, i, 1]
            # The heading turns towards the desired velocity v + tau a0 (Farina et al.) or the
            # effective desired velocity v + tau (a0 + ae), with Farina's gains set by |f0|.
            hx = c * vb[s, i, 0] - sn * vb[s, i, 1] + tau * (a0x + aex if total else a0x)
            hy = sn * vb[s, i, 0] + c * vb[s, i, 1] + tau * (a0y + aey if total else a0y)
            a0 = math.hypot(a0x, a0y)
            lam = stiffness_per_a0 * a0
            aim = math.hypot(hx, hy) > _AIM_EPS
            error = _wrap_angle(theta[s, i] - math.atan2(hy, hx)) if aim else 0.0
            w = omega[s, i]
            angular[s, i] = -lam * error - (1.0 + alpha) * math.sqrt(lam / alpha) * w
            body[s, i, 0] = forward
            body[s, i, 1] = orthogonal
            # R(theta) (a^B + omega J v^B), J v^B = (-v_o, v_f).
            bx = forward - w * vb[s, i, 1]
            by = orthogonal + w * vb[s, i, 0]
            world[s, i, 0] = c * bx - sn * by
            world[s, i, 1] = sn * bx + c * by


@numba.njit(cache=True, error_model="numpy")
def _hsfm_integrate(pos, theta, vb, omega, goal, radius, vpref, active, rpos, rvel, rrad,
                    rseen, rspace, has_robot, discs, disc_mask, segs, seg_mask, labels,
                    use_groups, prm, gprm, hprm, n_sub, h, terms, wvel, body, angular, world):
    """Advances ``pos``, ``theta``, ``vb``, ``omega`` in place by ``n_sub`` sub-steps of ``h``;
    ``terms``, ``wvel``, ``body``, ``angular``, ``world`` are scratch arrays."""
    factor = prm[_P_VMAX_FACTOR]
    robot = rpos.copy()
    n_scenes, n_agents = active.shape
    for _ in range(n_sub):
        _world_velocities(theta, vb, active, wvel)
        _force_terms(pos, wvel, goal, radius, vpref, active, robot, rvel, rrad, rseen,
                     rspace, has_robot, discs, disc_mask, segs, seg_mask, labels, use_groups,
                     prm, gprm, terms)
        _headed_controls(theta, vb, omega, active, terms, prm, hprm, body, angular, world)
        for s in range(n_scenes):
            for i in range(n_agents):
                if not active[s, i]:
                    continue
                vf, vo = _cap_speed(vb[s, i, 0] + h * body[s, i, 0],
                                    vb[s, i, 1] + h * body[s, i, 1], factor * vpref[s, i])
                vb[s, i, 0] = vf
                vb[s, i, 1] = vo
                omega[s, i] += h * angular[s, i]
                th = _wrap_angle(theta[s, i] + h * omega[s, i])
                theta[s, i] = th
                c = math.cos(th)
                sn = math.sin(th)
                pos[s, i, 0] += h * (c * vf - sn * vo)
                pos[s, i, 1] += h * (sn * vf + c * vo)
            robot[s, 0] += h * rvel[s, 0]
            robot[s, 1] += h * rvel[s, 1]


_DEFAULT_HEADED_PARAMS = HeadedSocialForceParams()


def _check_headed(params):
    if params is None:
        return _DEFAULT_HEADED_PARAMS
    if not isinstance(params, HeadedSocialForceParams):
        raise ValueError(f"params must be a HeadedSocialForceParams or None, got {params!r}")
    return params


def _headed_state(positions, headings, body_velocities, angular_velocities):
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[2] != 2:
        raise ValueError(f"positions must have shape (N, A, 2), got {pos.shape}")
    n, a = pos.shape[:2]
    theta = _float_array("headings", headings, (n, a))
    vb = _float_array("body_velocities", body_velocities, (n, a, 2))
    omega = _float_array("angular_velocities", angular_velocities, (n, a))
    _check_values([("headings", theta), ("body_velocities", vb),
                   ("angular_velocities", omega)], [])
    return theta, vb, omega


def body_to_world(headings, body_velocities) -> np.ndarray:
    """(N, A, 2) world velocities ``R(theta) v^B`` from (N, A) headings and (N, A, 2)
    forward/orthogonal body velocities."""
    theta = np.asarray(headings, dtype=np.float64)
    vb = _float_array("body_velocities", body_velocities, theta.shape + (2,))
    _check_values([("headings", theta), ("body_velocities", vb)], [])
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c * vb[..., 0] - s * vb[..., 1], s * vb[..., 0] + c * vb[..., 1]], axis=-1)


def headed_forces(
    positions,
    headings,
    body_velocities,
    angular_velocities,
    goals,
    radii,
    v_pref,
    params: HeadedSocialForceParams | None = None,
    *,
    active=None,
    robot: Robot | None = None,
    obstacles: Obstacles | None = None,
    groups=None,
    group_params: GroupParams | None = None,
) -> HeadedAccelerations:
    """The headed model's accelerations of every agent of N scenes (module docstring).

    Args:
        positions: (N, A, 2) positions (m).
        headings: (N, A) headings theta (rad).
        body_velocities: (N, A, 2) forward and orthogonal velocities (m/s).
        angular_velocities: (N, A) angular velocities omega (rad/s).
        goals, radii, v_pref, active, robot, obstacles, groups, group_params: as in
            :func:`scr_mj.social_force.social_forces`.
        params: the headed model's parameters (default ``HeadedSocialForceParams()``).

    Returns:
        :class:`HeadedAccelerations`.

    Raises:
        ValueError: on bad shapes, non-finite values or bad parameters, naming the argument.
    """
    params = _check_headed(params)
    theta, vb, omega = _headed_state(positions, headings, body_velocities, angular_velocities)
    n, a = theta.shape
    scene = _prepare(positions, np.zeros(vb.shape), goals, radii, v_pref, active, robot,
                     obstacles, groups)
    wvel = np.empty((n, a, 2))
    _world_velocities(theta, vb, scene.active, wvel)
    scene = scene._replace(vel=wvel)
    terms = np.empty((n, a, N_TERMS, 2))
    _force_terms(*scene, params.forces._vector, _group_vector(group_params), terms)
    body = np.empty((n, a, 2))
    angular = np.empty((n, a))
    world = np.empty((n, a, 2))
    _headed_controls(theta, vb, omega, scene.active, terms, params.forces._vector,
                     params._vector, body, angular, world)
    return HeadedAccelerations(body, angular, world,
                               ForceTerms(*(terms[:, :, t] for t in range(N_TERMS))))


def headed_step(
    positions,
    headings,
    body_velocities,
    angular_velocities,
    goals,
    radii,
    v_pref,
    params: HeadedSocialForceParams | None = None,
    *,
    active=None,
    robot: Robot | None = None,
    obstacles: Obstacles | None = None,
    groups=None,
    group_params: GroupParams | None = None,
    duration: float = 0.25,
    dt: float = DEFAULT_TIME_STEP,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Moves every agent of N scenes by the headed model for ``duration`` seconds.

    Args:
        positions, headings, body_velocities, angular_velocities, goals, radii, v_pref,
            params, active, robot, obstacles, groups, group_params: as in
            :func:`headed_forces`.
        duration: the time to advance (s), e.g. the 0.25 s control step.
        dt: the largest sub-step (s), see :func:`scr_mj.social_force.substeps`.

    Returns:
        New arrays ``(positions, headings, body_velocities, angular_velocities)``; headings
        wrapped to [-pi, pi).

    Raises:
        ValueError: on bad inputs, or a sub-step the stability rule refuses
            (:func:`scr_mj.social_force.check_stability`).
    """
    params = _check_headed(params)
    theta, vb, omega = _headed_state(positions, headings, body_velocities, angular_velocities)
    scene = _prepare(positions, np.zeros(vb.shape), goals, radii, v_pref, active, robot,
                     obstacles, groups)
    n_sub, h = substeps(duration, dt)
    _check_scene_stability(params, scene, h, group_params or _DEFAULT_GROUP_PARAMS)
    n, a = theta.shape
    pos = scene.pos.copy()
    theta = theta.copy()
    vb = vb.copy()
    omega = omega.copy()
    _hsfm_integrate(pos, theta, vb, omega, *scene[2:], params.forces._vector,
                    _group_vector(group_params), params._vector, n_sub, h,
                    np.empty((n, a, N_TERMS, 2)), np.empty((n, a, 2)), np.empty((n, a, 2)),
                    np.empty((n, a)), np.empty((n, a, 2)))
    return pos, theta, vb, omega
