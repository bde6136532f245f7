"""The force terms of the Social Force Model, batched over scenes (numba kernels).

Every term is a force per unit mass (m/s^2) on each agent ``i`` of each scene; all inputs are
``(N scenes, A agents, ...)`` arrays (see :func:`social_forces`).

* **Desired force** (Helbing & Molnar 1995): ``(v_des - v_i) / tau`` with
  ``v_des = v0_i (g_i - p_i) / max(|g_i - p_i|, rho)`` (``rho``:
  ``SocialForceParams.goal_slowdown_distance``).
* **Agent repulsion** (Moussaid et al. 2009), from every other active agent
  ``j`` (with equal parameters ``f_ji = -f_ij``): with ``d`` the centre distance, ``e`` the
  unit vector from ``i`` to ``j``, the interaction vector ``D = lambda (v_i - v_j) + e``, its
  direction ``t = D / |D|``, ``n`` the left normal of ``t``, ``theta`` the signed angle from
  ``t`` to ``e`` and ``B = gamma |D|``::

      f_ij = -A exp(-d / B) [exp(-(n' B theta)^2) t + K exp(-(n B theta)^2) n],

  ``K = sign(theta)``: a deceleration along ``t`` plus a sideways push away from ``j``, both
  narrower (and so anisotropic: strongest for an agent ahead on a collision course) the
  faster the approach. ``K = +1`` at ``theta = 0`` exactly, a tie-break the paper leaves
  open: in a perfectly symmetric head-on encounter both agents step to their right.
* **Robot repulsion**: the same term with the robot as ``j``, times a per-agent weight
  ``Robot.seen_by`` (0: the agent ignores the robot; what a human does about the robot is the
  business of a reaction layer above this module).
* **Obstacle repulsion** (Helbing, Farkas & Vicsek 2000, the wall term without the contact
  forces): ``A_w exp(-s / B_w) n_iW`` summed over every disc (pillar) and segment (wall), ``s``
  the clearance between the agent's disc and the obstacle, ``n_iW`` the unit vector from the
  obstacle's nearest point to the agent's centre.
* **Body compression** (Helbing et al. 2000): ``k g n`` for every agent, robot or obstacle
  that overlaps the agent's disc by ``g > 0``, ``n`` the unit vector pushing them apart; the
  robot's counts whatever ``seen_by`` says (bodies touch whether or not they look). It stands
  in for contacts in kinematic simulation (``SocialForceParams.body_stiffness``). Helbing et
  al.'s sliding friction is left out: its damping rate grows with the overlap without bound,
  beyond any fixed explicit step.
* **Group terms** (Moussaid et al. 2010), see :mod:`scr_mj.social_force.params`
  (``GroupParams``): for each agent with a group label shared by other active agents,
  ``-beta_1 alpha_i v_i`` (gaze: ``alpha_i`` the angle by which the others' centre of mass
  lies outside the vision field ``phi`` around the walking direction), ``beta_2 U_i`` when
  farther than ``(N_g - 1) * 0.5 m`` from the group's centre of mass (``U_i`` the unit vector
  to it) and ``beta_3 W_ik`` for each member ``k`` it overlaps (``W_ik`` the unit vector from
  ``k`` to ``i``).

Coincident centres (``d = 0``) exert no force (the direction is undefined). The exponent of
the obstacle term is capped at 100, so an agent deep inside an obstacle gets a huge but finite
push (the integrator's speed cap then bounds what it does).

Public entry points: :func:`social_forces`, which validates its inputs on every call; and,
for a simulator's hot loop, :func:`prepare_scene` (validate once) with :func:`scene_forces`
(evaluate, updating the moving arrays in place in between).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numba
import numpy as np

from scr_mj.social_force.params import GroupParams, SocialForceParams

__all__ = [
    "N_TERMS",
    "T_CONTACT",
    "T_DESIRED",
    "ForceTerms",
    "Obstacles",
    "Robot",
    "SceneArrays",
    "prepare_scene",
    "scene_forces",
    "social_forces",
]

# Indices into SocialForceParams._vector (module-level ints: constants in the kernels).
_P_TAU = 0
_P_VMAX_FACTOR = 1
_P_RHO = 2
_P_A = 3
_P_LAMBDA = 4
_P_GAMMA = 5
_P_N = 6
_P_N_PRIME = 7
_P_AW = 8
_P_BW = 9
_P_K_BODY = 10
# Indices into GroupParams._vector.
_G_BETA1 = 0
_G_BETA2 = 1
_G_BETA3 = 2
_G_PHI = 3
_G_ATTRACTION_PER_MEMBER = 4
_G_MARGIN = 5
# Term axis of the kernels' (N, A, N_TERMS, 2) output.
T_DESIRED = 0
T_AGENTS = 1
T_ROBOT = 2
T_OBSTACLES = 3
T_GROUPS = 4
T_CONTACT = 5
N_TERMS = 6
#: Cap on the exponent of the obstacle repulsion (an agent inside an obstacle).
EXP_CAP = 100.0


class ForceTerms(NamedTuple):
    """The force terms (per unit mass, m/s^2) on every agent, each ``(N, A, 2)``; zero for
    inactive agents and for terms that do not apply."""

    desired: np.ndarray
    agents: np.ndarray
    robot: np.ndarray
    obstacles: np.ndarray
    groups: np.ndarray
    contact: np.ndarray

    @property
    def total(self) -> np.ndarray:
        """(N, A, 2) the sum of the terms."""
        return (self.desired + self.agents + self.robot + self.obstacles + self.groups
                + self.contact)


@dataclasses.dataclass(frozen=True, eq=False)
class Robot:
    """The robot as the agents of each scene see it.

    Attributes:
        positions: (N, 2) robot positions (m).
        velocities: (N, 2) robot velocities (m/s); an integrator moves the robot at this
            constant velocity during its sub-steps.
        radii: (N,) robot radii (m), or a scalar.
        seen_by: (N, A) weights >= 0 of the robot repulsion on each agent (1: the agent
            reacts to the robot as to any agent, 0: it ignores the robot), or a scalar.
        space_scale: (N, A) factors > 0 on each agent's personal space towards the robot, or
            a scalar: the robot repulsion is evaluated at the centre distance divided by it
            (2: the agent keeps twice the distance it would keep from an agent; 1: the same).
    """

    positions: np.ndarray
    velocities: np.ndarray
    radii: np.ndarray | float = 0.3
    seen_by: np.ndarray | float = 1.0
    space_scale: np.ndarray | float = 1.0


@dataclasses.dataclass(frozen=True, eq=False)
class Obstacles:
    """Static obstacles of each scene (shared by all scenes when given without the N axis).

    Attributes:
        discs: (N, M, 3) or (M, 3) pillars (x, y, radius); None: none.
        segments: (N, K, 4) or (K, 4) walls (x0, y0, x1, y1); None: none.
        disc_mask: optional (N, M) bool, which discs exist (padding for scenes with fewer).
        segment_mask: optional (N, K) bool, which segments exist.
    """

    discs: np.ndarray | None = None
    segments: np.ndarray | None = None
    disc_mask: np.ndarray | None = None
    segment_mask: np.ndarray | None = None


# ---------------------------------------------------------------------------------------------
# Kernels
# ---------------------------------------------------------------------------------------------


@numba.njit(cache=True, error_model="numpy")
def _moussaid_pair(px, py, vx, vy, qx, qy, ux, uy, strength, lam, gamma, n, n_prime):
    """Moussaid et al. 2009 repulsion on an agent at (px, py) moving at (vx, vy) from one at
    (qx, qy) moving at (ux, uy); returns (fx, fy) per unit mass."""
    ex = qx - px
    ey = qy - py
    d = math.sqrt(ex * ex + ey * ey)
    if d == 0.0:
        return 0.0, 0.0
    ex /= d
    ey /= d
    dx = lam * (vx - ux) + ex
    dy = lam * (vy - uy) + ey
    dn = math.sqrt(dx * dx + dy * dy)
    if dn == 0.0:
        return 0.0, 0.0
    tx = dx / dn
    ty = dy / dn
    # Signed angle from the interaction direction t to the direction e of the other agent.
    theta = math.atan2(tx * ey - ty * ex, tx * ex + ty * ey)
    b = gamma * dn
    k = 1.0 if theta >= 0.0 else -1.0
    radial = -d / b
    along = strength * math.exp(radial - (n_prime * b * theta) ** 2)
    side = strength * k * math.exp(radial - (n * b * theta) ** 2)
    # n = left normal of t = (-ty, tx); f = -(along t + side n).
    return -(along * tx - side * ty), -(along * ty + side * tx)


@numba.njit(cache=True, error_model="numpy")
def _compression(px, py, qx, qy, contact, stiffness):
    """Body compression on a disc at (px, py) from one at (qx, qy) whose centres touch at
    distance ``contact``: ``stiffness * overlap`` away from (qx, qy); returns (fx, fy)."""
    dx = px - qx
    dy = py - qy
    d = math.sqrt(dx * dx + dy * dy)
    if d == 0.0 or d >= contact:
        return 0.0, 0.0
    f = stiffness * (contact - d) / d
    return f * dx, f * dy


@numba.njit(cache=True, error_model="numpy")
def _obstacle_push(px, py, qx, qy, clearance_offset, strength, decay):
    """Helbing et al. 2000 wall repulsion on an agent at (px, py) from its nearest obstacle
    point (qx, qy); ``clearance_offset`` is subtracted from the centre distance to get the
    clearance (agent radius plus disc radius)."""
    dx = px - qx
    dy = py - qy
    d = math.hypot(dx, dy)
    if d == 0.0:
        return 0.0, 0.0
    arg = min(-(d - clearance_offset) / decay, EXP_CAP)
    f = strength * math.exp(arg) / d
    return f * dx, f * dy


@numba.njit(cache=True, error_model="numpy")
def _force_terms(pos, vel, goal, radius, vpref, active, rpos, rvel, rrad, rseen, rspace,
                 has_robot,
                 discs, disc_mask, segs, seg_mask, labels, use_groups, prm, gprm, out):
    """Fills ``out`` (N, A, N_TERMS, 2) with every force term (see the module docstring).

    Arrays: ``pos, vel, goal`` (N, A, 2); ``radius, vpref`` (N, A); ``active`` (N, A) bool;
    ``rpos, rvel`` (N, 2), ``rrad`` (N,), ``rseen``, ``rspace`` (N, A) (read only if
    ``has_robot``);
    ``discs`` (N, M, 3), ``disc_mask`` (N, M); ``segs`` (N, K, 4), ``seg_mask`` (N, K);
    ``labels`` (N, A) int64 (read only if ``use_groups``; < 0: no group); ``prm``, ``gprm``
    the vectors of ``SocialForceParams`` and ``GroupParams``. All float64, C-contiguous.
    """
    tau = prm[_P_TAU]
    rho = prm[_P_RHO]
    strength = prm[_P_A]
    lam = prm[_P_LAMBDA]
    gamma = prm[_P_GAMMA]
    n_exp = prm[_P_N]
    n_prime = prm[_P_N_PRIME]
    aw = prm[_P_AW]
    bw = prm[_P_BW]
    k_body = prm[_P_K_BODY]
    n_scenes, n_agents = active.shape
    out[:] = 0.0
    for s in range(n_scenes):
        for i in range(n_agents):
            if not active[s, i]:
                continue
            px = pos[s, i, 0]
            py = pos[s, i, 1]
            vx = vel[s, i, 0]
            vy = vel[s, i, 1]
            # Desired force.
            gx = goal[s, i, 0] - px
            gy = goal[s, i, 1] - py
            reach = max(math.hypot(gx, gy), rho)
            scale = vpref[s, i] / reach if reach > 0.0 else 0.0
            out[s, i, T_DESIRED, 0] = (scale * gx - vx) / tau
            out[s, i, T_DESIRED, 1] = (scale * gy - vy) / tau
            # Agent repulsion: f_ji = -f_ij exactly (D_ji = -D_ij, theta_ji = theta_ij), so
            # each pair is evaluated once.
            for j in range(i + 1, n_agents):
                if not active[s, j]:
                    continue
                ax, ay = _moussaid_pair(px, py, vx, vy, pos[s, j, 0], pos[s, j, 1],
                                        vel[s, j, 0], vel[s, j, 1], strength, lam, gamma,
                                        n_exp, n_prime)
                out[s, i, T_AGENTS, 0] += ax
                out[s, i, T_AGENTS, 1] += ay
                out[s, j, T_AGENTS, 0] -= ax
                out[s, j, T_AGENTS, 1] -= ay
                if k_body > 0.0:
                    ax, ay = _compression(px, py, pos[s, j, 0], pos[s, j, 1],
                                          radius[s, i] + radius[s, j], k_body)
                    out[s, i, T_CONTACT, 0] += ax
                    out[s, i, T_CONTACT, 1] += ay
                    out[s, j, T_CONTACT, 0] -= ax
                    out[s, j, T_CONTACT, 1] -= ay
            # Robot repulsion.
            if has_robot and rseen[s, i] != 0.0:
                qx = rpos[s, 0]
                qy = rpos[s, 1]
                space = rspace[s, i]
                if space != 1.0:  # personal space x space: the robot seems that much closer
                    qx = px + (qx - px) / space
                    qy = py + (qy - py) / space
                ax, ay = _moussaid_pair(px, py, vx, vy, qx, qy, rvel[s, 0],
                                        rvel[s, 1], strength, lam, gamma, n_exp, n_prime)
                out[s, i, T_ROBOT, 0] = rseen[s, i] * ax
                out[s, i, T_ROBOT, 1] = rseen[s, i] * ay
            if has_robot and k_body > 0.0:
                ax, ay = _compression(px, py, rpos[s, 0], rpos[s, 1], radius[s, i] + rrad[s],
                                      k_body)
                out[s, i, T_CONTACT, 0] += ax
                out[s, i, T_CONTACT, 1] += ay
            # Obstacle repulsion: discs, then segments (nearest point of each).
            fx = 0.0
            fy = 0.0
            for k in range(discs.shape[1]):
                if not disc_mask[s, k]:
                    continue
                contact = radius[s, i] + discs[s, k, 2]
                ax, ay = _obstacle_push(px, py, discs[s, k, 0], discs[s, k, 1], contact, aw, bw)
                fx += ax
                fy += ay
                if k_body > 0.0:
                    ax, ay = _compression(px, py, discs[s, k, 0], discs[s, k, 1], contact,
                                          k_body)
                    out[s, i, T_CONTACT, 0] += ax
                    out[s, i, T_CONTACT, 1] += ay
            for k in range(segs.shape[1]):
                if not seg_mask[s, k]:
                    continue
                x0 = segs[s, k, 0]
                y0 = segs[s, k, 1]
                sx = segs[s, k, 2] - x0
                sy = segs[s, k, 3] - y0
                ss = sx * sx + sy * sy
                u = 0.0
                if ss > 0.0:
                    u = min(max(((px - x0) * sx + (py - y0) * sy) / ss, 0.0), 1.0)
                ax, ay = _obstacle_push(px, py, x0 + u * sx, y0 + u * sy, radius[s, i], aw, bw)
                fx += ax
                fy += ay
                if k_body > 0.0:
                    ax, ay = _compression(px, py, x0 + u * sx, y0 + u * sy, radius[s, i],
                                          k_body)
                    out[s, i, T_CONTACT, 0] += ax
                    out[s, i, T_CONTACT, 1] += ay
            out[s, i, T_OBSTACLES, 0] = fx
            out[s, i, T_OBSTACLES, 1] = fy
        if use_groups:
            _group_terms(s, pos, vel, radius, active, labels, gprm, out)


@numba.njit(cache=True, error_model="numpy")
def _group_terms(s, pos, vel, radius, active, labels, gprm, out):
    """Adds Moussaid et al. 2010's group terms of scene ``s`` to ``out[s, :, T_GROUPS]``."""
    beta1 = gprm[_G_BETA1]
    beta2 = gprm[_G_BETA2]
    beta3 = gprm[_G_BETA3]
    phi = gprm[_G_PHI]
    per_member = gprm[_G_ATTRACTION_PER_MEMBER]
    margin = gprm[_G_MARGIN]
    n_agents = active.shape[1]
    for i in range(n_agents):
        label = labels[s, i]
        if label < 0 or not active[s, i]:
            continue
        px = pos[s, i, 0]
        py = pos[s, i, 1]
        count = 0
        sum_x = 0.0
        sum_y = 0.0
        for j in range(n_agents):
            if active[s, j] and labels[s, j] == label:
                count += 1
                sum_x += pos[s, j, 0]
                sum_y += pos[s, j, 1]
        if count < 2:
            continue
        fx = 0.0
        fy = 0.0
        # Gaze: the head turns by alpha to keep the others' centre of mass in view.
        vx = vel[s, i, 0]
        vy = vel[s, i, 1]
        speed = math.hypot(vx, vy)
        wx = (sum_x - px) / (count - 1) - px
        wy = (sum_y - py) / (count - 1) - py
        wn = math.hypot(wx, wy)
        if speed > 0.0 and wn > 0.0:
            cos_angle = min(max((vx * wx + vy * wy) / (speed * wn), -1.0), 1.0)
            alpha = math.acos(cos_angle) - phi
            if alpha > 0.0:
                fx -= beta1 * alpha * vx
                fy -= beta1 * alpha * vy
        # Attraction to the group's centre of mass (i included).
        cx = sum_x / count - px
        cy = sum_y / count - py
        cn = math.hypot(cx, cy)
        if cn > per_member * (count - 1) and cn > 0.0:
            fx += beta2 * cx / cn
            fy += beta2 * cy / cn
        # Repulsion from overlapping members.
        for k in range(n_agents):
            if k == i or not active[s, k] or labels[s, k] != label:
                continue
            dx = px - pos[s, k, 0]
            dy = py - pos[s, k, 1]
            d = math.hypot(dx, dy)
            if 0.0 < d < radius[s, i] + radius[s, k] + margin:
                fx += beta3 * dx / d
                fy += beta3 * dy / d
        out[s, i, T_GROUPS, 0] = fx
        out[s, i, T_GROUPS, 1] = fy


# ---------------------------------------------------------------------------------------------
# Input preparation
# ---------------------------------------------------------------------------------------------


def _float_array(name: str, value, shape: tuple) -> np.ndarray:
    """``value`` as a C-contiguous float64 array of ``shape`` (broadcast; values are checked
    by :func:`_check_values`)."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a float array, got {value!r}") from exc
    if arr.shape == shape:
        return np.ascontiguousarray(arr)
    if arr.ndim == 0:
        return np.full(shape, float(arr))
    try:
        return np.ascontiguousarray(np.broadcast_to(arr, shape))
    except ValueError:
        raise ValueError(f"{name} must have shape {shape} (or broadcast to it), "
                         f"got {arr.shape}") from None


def _bool_array(name: str, value, shape: tuple) -> np.ndarray:
    arr = np.asarray(value)
    if arr.dtype != np.bool_:
        raise ValueError(f"{name} must be a bool array, got dtype {arr.dtype}")
    if arr.shape == shape:
        return np.ascontiguousarray(arr)
    try:
        return np.ascontiguousarray(np.broadcast_to(arr, shape))
    except ValueError:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}") from None


@numba.njit(cache=True)
def _finite(arr) -> bool:
    for x in arr.ravel():
        if not math.isfinite(x):
            return False
    return True


@numba.njit(cache=True)
def _finite_non_negative(arr) -> bool:
    for x in arr.ravel():
        if not (math.isfinite(x) and x >= 0.0):
            return False
    return True


@numba.njit(cache=True)
def _scene_values_ok(pos, vel, goal, rad, vpref, rpos, rvel, rrad, rseen, rspace, discs,
                     segs) -> bool:
    """Whether every value of a scene is finite, every radius, speed and weight >= 0 and
    every space scale > 0."""
    if not (_finite(pos) and _finite(vel) and _finite(goal) and _finite(rpos)
            and _finite(rvel) and _finite(discs) and _finite(segs)):
        return False
    if not (_finite_non_negative(rad) and _finite_non_negative(vpref)
            and _finite_non_negative(rrad) and _finite_non_negative(rseen)):
        return False
    for x in rspace.ravel():
        if not (math.isfinite(x) and x > 0.0):
            return False
    for k in range(discs.shape[1]):
        for s in range(discs.shape[0]):
            if discs[s, k, 2] < 0.0:
                return False
    return True


def _check_values(finite: list, non_negative: list) -> None:
    """Raises ``ValueError`` naming the first array (``(name, array)`` pairs) with a
    non-finite value, or, for ``non_negative``, a negative one."""
    for name, arr in finite + non_negative:
        if not np.isfinite(arr).all():
            idx = tuple(int(k) for k in np.argwhere(~np.isfinite(arr))[0])
            raise ValueError(f"{name} contains a non-finite value {float(arr[idx])!r} at {idx}")
    for name, arr in non_negative:
        if (arr < 0.0).any():
            idx = tuple(int(k) for k in np.argwhere(arr < 0.0)[0])
            raise ValueError(f"{name} must be >= 0, got {float(arr[idx])!r} at {idx}")


class SceneArrays(NamedTuple):
    """The validated, C-contiguous float64 (bool, int64) arrays of N scenes, as the kernels
    read them (:func:`prepare_scene`). A simulator may update ``pos``, ``vel``, ``goal``,
    ``vpref``, ``active``, ``rpos``, ``rvel``, ``rseen`` and ``rspace`` in place between
    :func:`scene_forces` calls (keeping shapes, dtypes and valid values)."""

    pos: np.ndarray
    vel: np.ndarray
    goal: np.ndarray
    radius: np.ndarray
    vpref: np.ndarray
    active: np.ndarray
    rpos: np.ndarray
    rvel: np.ndarray
    rrad: np.ndarray
    rseen: np.ndarray
    rspace: np.ndarray
    has_robot: bool
    discs: np.ndarray
    disc_mask: np.ndarray
    segs: np.ndarray
    seg_mask: np.ndarray
    labels: np.ndarray
    use_groups: bool


_NO_LABELS = np.zeros((1, 1), dtype=np.int64)


def _prepare(positions, velocities, goals, radii, v_pref, active, robot, obstacles,
             groups) -> SceneArrays:
    """Validates and converts the arguments of :func:`social_forces` (see there)."""
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[2] != 2:
        raise ValueError(f"positions must have shape (N, A, 2), got {pos.shape}")
    n, a = pos.shape[:2]
    pos = np.ascontiguousarray(pos)
    vel = _float_array("velocities", velocities, (n, a, 2))
    goal = _float_array("goals", goals, (n, a, 2))
    rad = _float_array("radii", radii, (n, a))
    vpref = _float_array("v_pref", v_pref, (n, a))
    act = (np.ones((n, a), dtype=np.bool_) if active is None
           else _bool_array("active", active, (n, a)))

    if robot is None:
        rpos = rvel = np.zeros((n, 2))
        rrad = np.zeros(n)
        rseen = np.zeros((n, a))
        rspace = np.ones((n, a))
    else:
        if not isinstance(robot, Robot):
            raise ValueError(f"robot must be a Robot or None, got {robot!r}")
        rpos = _float_array("robot.positions", robot.positions, (n, 2))
        rvel = _float_array("robot.velocities", robot.velocities, (n, 2))
        rrad = _float_array("robot.radii", robot.radii, (n,))
        rseen = _float_array("robot.seen_by", robot.seen_by, (n, a))
        rspace = _float_array("robot.space_scale", robot.space_scale, (n, a))

    if obstacles is None:
        discs, disc_mask = np.zeros((n, 0, 3)), np.zeros((n, 0), dtype=np.bool_)
        segs, seg_mask = np.zeros((n, 0, 4)), np.zeros((n, 0), dtype=np.bool_)
    elif not isinstance(obstacles, Obstacles):
        raise ValueError(f"obstacles must be an Obstacles or None, got {obstacles!r}")
    else:
        discs, disc_mask = _obstacle_array("obstacles.discs", obstacles.discs,
                                           "obstacles.disc_mask", obstacles.disc_mask, n, 3)
        segs, seg_mask = _obstacle_array("obstacles.segments", obstacles.segments,
                                         "obstacles.segment_mask", obstacles.segment_mask, n, 4)
    if not _scene_values_ok(pos, vel, goal, rad, vpref, rpos, rvel, rrad, rseen, rspace, discs,
                            segs):
        _check_values(
            [("positions", pos), ("velocities", vel), ("goals", goal), ("robot.positions", rpos),
             ("robot.velocities", rvel), ("obstacles.discs", discs),
             ("obstacles.segments", segs)],
            [("radii", rad), ("v_pref", vpref), ("robot.radii", rrad), ("robot.seen_by", rseen),
             ("obstacles.discs radii", discs[..., 2])],
        )
        if not (rspace > 0.0).all():
            idx = tuple(int(k) for k in np.argwhere(~(rspace > 0.0))[0])
            raise ValueError(f"robot.space_scale must be > 0, got {float(rspace[idx])!r} at "
                             f"{idx}")
        raise AssertionError("unreachable: a value failed the compiled check")  # pragma: no cover

    if groups is None:
        labels = _NO_LABELS
    else:
        raw = np.asarray(groups)
        if raw.dtype.kind not in "iu":
            raise ValueError(f"groups must be an integer array of labels, got dtype {raw.dtype}")
        try:
            labels = np.ascontiguousarray(np.broadcast_to(raw, (n, a)), dtype=np.int64)
        except ValueError:
            raise ValueError(f"groups must have shape {(n, a)}, got {raw.shape}") from None
    return SceneArrays(pos, vel, goal, rad, vpref, act, rpos, rvel, rrad, rseen, rspace,
                       robot is not None, discs, disc_mask, segs, seg_mask, labels,
                       groups is not None)


def _obstacle_array(name, value, mask_name, mask, n, width):
    """(N, M, width) float64 obstacles and their (N, M) bool mask from None, (M, width) or
    (N, M, width)."""
    if value is None:
        if mask is not None:
            raise ValueError(f"{mask_name} given without {name}")
        return np.zeros((n, 0, width)), np.zeros((n, 0), dtype=np.bool_)
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 2 and arr.shape[1] == width:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[2] != width or arr.shape[0] not in (1, n):
        raise ValueError(f"{name} must have shape (M, {width}) or ({n}, M, {width}), "
                         f"got {np.shape(value)}")
    shape = (n, arr.shape[1], width)
    arr = _float_array(name, arr, shape)
    m = (np.ones(shape[:2], dtype=np.bool_) if mask is None
         else _bool_array(mask_name, mask, shape[:2]))
    return arr, m


def social_forces(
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
) -> ForceTerms:
    """Every Social Force term on every agent of N scenes (see the module docstring).

    Args:
        positions: (N, A, 2) agent positions (m).
        velocities: (N, A, 2) agent velocities (m/s).
        goals: (N, A, 2) goals (m).
        radii: (N, A) radii (m), >= 0 (broadcast; a scalar works).
        v_pref: (N, A) preferred speeds v0 (m/s), >= 0 (broadcast).
        params: the model's parameters (default ``SocialForceParams()``).
        active: optional (N, A) bool, which agents exist; inactive ones exert and receive
            no force. None: all.
        robot: the robot the agents see (:class:`Robot`); None: no robot.
        obstacles: pillars and walls (:class:`Obstacles`); None: none.
        groups: optional (N, A) integer group labels (< 0: alone); None: no group terms.
        group_params: the group terms' parameters (default ``GroupParams()``).

    Returns:
        :class:`ForceTerms`, each (N, A, 2) float64 in m/s^2.

    Raises:
        ValueError: on bad shapes, non-finite values, negative radii / speeds / weights,
            non-bool masks or non-integer labels; the message names the argument.
    """
    params = _check_params(params)
    scene = _prepare(positions, velocities, goals, radii, v_pref, active, robot, obstacles,
                     groups)
    gprm = _group_vector(group_params)
    n, a = scene.active.shape
    out = np.empty((n, a, N_TERMS, 2))
    _force_terms(*scene, params._vector, gprm, out)
    return ForceTerms(*(out[:, :, t] for t in range(N_TERMS)))


def prepare_scene(positions, velocities, goals, radii, v_pref, *, active=None,
                  robot: Robot | None = None, obstacles: Obstacles | None = None,
                  groups=None) -> SceneArrays:
    """Validates the arguments of :func:`social_forces` once and returns the kernel's arrays
    (copies: they never alias the caller's), for a simulator that evaluates the forces many
    times (e.g. at every physics step) and updates the moving parts in place (see
    :class:`SceneArrays`).

    Raises:
        ValueError: as :func:`social_forces`.
    """
    scene = _prepare(positions, velocities, goals, radii, v_pref, active, robot, obstacles,
                     groups)
    return SceneArrays(*(x.copy() if isinstance(x, np.ndarray) else x for x in scene))


def scene_forces(scene: SceneArrays, params: SocialForceParams | None = None,
                 group_params: GroupParams | None = None, out=None) -> np.ndarray:
    """Every force term of a prepared scene, without re-validating its arrays.

    Args:
        scene: from :func:`prepare_scene` (possibly updated in place since).
        params, group_params: as in :func:`social_forces`.
        out: optional (N, A, N_TERMS, 2) float64 C-contiguous array to fill.

    Returns:
        ``out``, (N, A, N_TERMS, 2): the terms along axis 2 in the order of
        :class:`ForceTerms` (``T_DESIRED`` ... ``T_CONTACT``); ``out.sum(axis=2)`` is the total.
    """
    params = _check_params(params)
    n, a = scene.active.shape
    if out is None:
        out = np.empty((n, a, N_TERMS, 2))
    elif (not isinstance(out, np.ndarray) or out.shape != (n, a, N_TERMS, 2)
          or out.dtype != np.float64 or not out.flags.c_contiguous):
        raise ValueError(f"out must be a C-contiguous float64 array of shape "
                         f"{(n, a, N_TERMS, 2)}")
    _force_terms(*scene, params._vector, _group_vector(group_params), out)
    return out


_DEFAULT_PARAMS = SocialForceParams()
_DEFAULT_GROUP_PARAMS = GroupParams()


def _check_params(params: SocialForceParams | None) -> SocialForceParams:
    if params is None:
        return _DEFAULT_PARAMS
    if not isinstance(params, SocialForceParams):
        raise ValueError(f"params must be a SocialForceParams or None, got {params!r}")
    return params


def _group_vector(group_params: GroupParams | None) -> np.ndarray:
    if group_params is None:
        group_params = _DEFAULT_GROUP_PARAMS
    if not isinstance(group_params, GroupParams):
        raise ValueError(f"group_params must be a GroupParams or None, got {group_params!r}")
    return group_params._vector
