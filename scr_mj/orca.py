"""ORCA velocity computation (agents only), reproducing RVO2's ``RVOSimulator::doStep``.

This module is a from-scratch, numba-compiled implementation of the velocity update that the
RVO2 library (van den Berg, Guy, Snape, Lin, Manocha; the C++ library wrapped by the ``pyrvo``
and ``Python-RVO2`` packages and used by CrowdNav) performs in ``doStep()``, restricted to
agent-agent interactions (no static obstacles). For every agent ``i`` it reproduces:

1. **Neighbour selection** (``KdTree::computeAgentNeighbors`` / ``Agent::insertAgentNeighbor``):
   the ``max_neighbors`` nearest *other* agents whose squared distance is strictly below
   ``neighbor_dist**2``, with the same shrinking-range insertion (once the list is full a new
   candidate must be strictly closer than the current farthest one), ordered by increasing
   distance. The order matters because the incremental linear program processes the ORCA
   half-planes in that order.
2. **ORCA half-plane construction** (``Agent::computeNewVelocity``): for a non-colliding pair,
   projection of the relative velocity on the cut-off circle (time horizon ``time_horizon``) or
   on the left/right leg of the velocity-obstacle cone; for a colliding pair (centre distance
   <= combined radius) projection on the cut-off circle of time ``time_step``. Each agent takes
   half of the responsibility: ``line.point = velocity + 0.5 * u``.
3. **Linear programs**: ``linearProgram2`` (closest velocity to the preferred velocity inside the
   ``max_speed`` disc and all half-planes) and, if that is infeasible, ``linearProgram3``
   (minimise the maximum half-plane violation), with the same ``RVO_EPSILON`` (the float32
   value of ``1e-5``) and the same branch logic, including the way NaN comparisons fall through
   (e.g. two agents at exactly the same position with exactly the same velocity produce a NaN
   line, which RVO2's comparisons effectively ignore; we reproduce that instead of raising).

Precision: RVO2 computes in float32 (``float`` everywhere; the bindings cast inputs to float32);
this module computes in float64 and is otherwise the same algorithm operation by operation (a
float32 transcription of it reproduces RVO2 bit for bit in the tests). For float32-representable
inputs the results agree to a few 1e-5 m/s whenever the linear program is feasible. When it is
infeasible (``linearProgram3``, typical of crowded, overlapping agents), RVO2's float32 result
can be badly conditioned: the projected lines pass through intersections of nearly parallel ORCA
lines, far outside the max-speed disc, and ``linearProgram1``'s discriminant
``(p.d)^2 + r^2 - |p|^2`` then cancels catastrophically (the square root amplifies it further).
In random crowded scenes about 0.5% of agents differ from RVO2 by more than 1e-4 m/s for that
reason (up to several m/s; RVO2 then even exceeds ``max_speed``), while our float64 value
agrees with an extended-precision evaluation of the same algorithm to < 1e-5.
Exact ties between neighbour distances are broken by agent index, which is what RVO2 does when
the scene has at most 10 agents (a single k-d tree leaf visited in insertion order); with more
agents RVO2's tree order (which also depends on the simulator's history) can differ on ties.

"Each agent's own view": RVO2 uses a single radius per agent, both for itself and as seen by
others. ``safety_space`` adds a margin to agent ``i``'s *own* radius only when agent ``i``
computes its velocity (others still see ``radii[j]``), so an agent's safety margin is invisible
to the others. Likewise ``neighbor_mask[..., i, j]`` says whether agent ``i`` takes agent ``j``
into account at all (e.g. an invisible robot), which equals running, for agent ``i``, an RVO2
simulation containing only the agents it sees. With both options every agent effectively solves
its own RVO2 problem, all in one call. Only the combined radius ``r_i + r_j`` enters agent
``i``'s computation, so a per-agent simulator in which *every* agent is inflated by ``delta``
(CrowdNav's ORCA policy adds all agents with ``radius + 0.01 + safety_space``) is reproduced
by ``safety_space[i] = 2 * delta_i`` (tested).

Public entry point: :func:`orca_velocities`. Simulator hot loops that already hold validated,
C-contiguous float64 arrays can call :func:`_orca_kernel` directly (see its docstring).
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["RVO_EPSILON", "orca_velocities"]

#: RVO2's ``RVO_EPSILON`` (``0.00001F``), i.e. the float32 value nearest to 1e-5, as a float64.
RVO_EPSILON = float(np.float32(1e-5))

_EPS = RVO_EPSILON  # module-level float constant: frozen into the compiled kernels
_NO_MASK = np.zeros((1, 1, 1), dtype=np.bool_)  # placeholder mask when neighbor_mask is None


# --------------------------------------------------------------------------------------------
# Linear programs (numba). A set of lines is stored as four 1-D arrays: direction (dx, dy) and
# point (px, py); the feasible side of a line is to the left of its direction.
# --------------------------------------------------------------------------------------------


@numba.njit(cache=True, error_model="numpy")
def _lp1(dx, dy, px, py, line_no, radius, opt_x, opt_y, direction_opt):
    """1-D linear program on line ``line_no`` (RVO2 ``linearProgram1``).

    Finds the optimum on line ``line_no`` subject to the half-planes ``0 .. line_no - 1`` and to
    the disc of radius ``radius``. With ``direction_opt`` the objective is to go as far as
    possible along the unit vector ``opt``; otherwise it is the point closest to ``opt``.

    Returns ``(ok, x, y)``; ``ok`` is False when the constraints are infeasible on that line.
    """
    ldx = dx[line_no]
    ldy = dy[line_no]
    lpx = px[line_no]
    lpy = py[line_no]
    dot = lpx * ldx + lpy * ldy
    discriminant = dot * dot + radius * radius - (lpx * lpx + lpy * lpy)
    if discriminant < 0.0:
        # The max-speed disc fully invalidates this line.
        return False, 0.0, 0.0

    sqrt_disc = math.sqrt(discriminant)
    t_left = -dot - sqrt_disc
    t_right = -dot + sqrt_disc

    for i in range(line_no):
        denominator = ldx * dy[i] - ldy * dx[i]  # det(dir_lineNo, dir_i)
        numerator = dx[i] * (lpy - py[i]) - dy[i] * (lpx - px[i])  # det(dir_i, p_no - p_i)
        if abs(denominator) <= _EPS:
            # (Almost) parallel lines: either line i excludes the whole line, or is redundant.
            if numerator < 0.0:
                return False, 0.0, 0.0
            continue
        t = numerator / denominator
        # The explicit comparisons mirror std::min / std::max (NaN behaviour included).
        if denominator >= 0.0:
            if t < t_right:  # line i bounds the line on the right
                t_right = t
        else:
            if t_left < t:  # line i bounds the line on the left
                t_left = t
        if t_left > t_right:
            return False, 0.0, 0.0

    if direction_opt:
        t = t_right if opt_x * ldx + opt_y * ldy > 0.0 else t_left
    else:
        t = ldx * (opt_x - lpx) + ldy * (opt_y - lpy)
        if t < t_left:
            t = t_left
        elif t > t_right:
            t = t_right
    return True, lpx + t * ldx, lpy + t * ldy


@numba.njit(cache=True, error_model="numpy")
def _lp2(dx, dy, px, py, n_lines, radius, opt_x, opt_y, direction_opt):
    """2-D incremental linear program (RVO2 ``linearProgram2``).

    Processes the first ``n_lines`` lines in order; whenever the current optimum violates a
    line, re-optimises on that line with :func:`_lp1`.

    Returns ``(fail, x, y)``: ``fail`` is the index of the first line on which the program
    became infeasible (``x, y`` is then the optimum for the lines before it), or ``n_lines``
    on success.
    """
    if direction_opt:
        # opt is a unit vector in this case.
        rx = opt_x * radius
        ry = opt_y * radius
    elif opt_x * opt_x + opt_y * opt_y > radius * radius:
        inv_norm = 1.0 / math.sqrt(opt_x * opt_x + opt_y * opt_y)
        rx = opt_x * inv_norm * radius
        ry = opt_y * inv_norm * radius
    else:
        rx = opt_x
        ry = opt_y

    for i in range(n_lines):
        if dx[i] * (py[i] - ry) - dy[i] * (px[i] - rx) > 0.0:
            # The current optimum violates line i.
            ok, nx, ny = _lp1(dx, dy, px, py, i, radius, opt_x, opt_y, direction_opt)
            if not ok:
                return i, rx, ry
            rx = nx
            ry = ny
    return n_lines, rx, ry


@numba.njit(cache=True, error_model="numpy")
def _lp3(dx, dy, px, py, n_lines, begin_line, radius, rx, ry, qdx, qdy, qpx, qpy):
    """Infeasible case (RVO2 ``linearProgram3`` with no obstacle lines).

    Starting from ``(rx, ry)`` (the partial result of :func:`_lp2`, which failed on line
    ``begin_line``), finds the velocity that minimises the maximum penetration into the
    half-planes, by solving, for each line that is violated more than the current distance, a
    direction-optimising 2-D program on the bisector lines ("projected lines"). ``qdx, qdy,
    qpx, qpy`` are scratch arrays with room for ``n_lines`` lines. Returns ``(x, y)``.
    """
    distance = 0.0
    for i in range(begin_line, n_lines):
        idx = dx[i]
        idy = dy[i]
        ipx = px[i]
        ipy = py[i]
        if idx * (ipy - ry) - idy * (ipx - rx) > distance:
            # The result does not satisfy line i: build the projected lines.
            m = 0
            for j in range(i):
                determinant = idx * dy[j] - idy * dx[j]  # det(dir_i, dir_j)
                if abs(determinant) <= _EPS:
                    if idx * dx[j] + idy * dy[j] > 0.0:
                        continue  # parallel, same direction
                    # parallel, opposite directions
                    qx = 0.5 * (ipx + px[j])
                    qy = 0.5 * (ipy + py[j])
                else:
                    s = (dx[j] * (ipy - py[j]) - dy[j] * (ipx - px[j])) / determinant
                    qx = ipx + s * idx
                    qy = ipy + s * idy
                ux = dx[j] - idx
                uy = dy[j] - idy
                inv_norm = 1.0 / math.sqrt(ux * ux + uy * uy)
                qdx[m] = ux * inv_norm
                qdy[m] = uy * inv_norm
                qpx[m] = qx
                qpy[m] = qy
                m += 1

            fail, nx, ny = _lp2(qdx, qdy, qpx, qpy, m, radius, -idy, idx, True)
            # Failure "should in principle not happen" (float round-off): keep the result.
            if fail >= m:
                rx = nx
                ry = ny
            distance = idx * (ipy - ry) - idy * (ipx - rx)
    return rx, ry


# --------------------------------------------------------------------------------------------
# Per-scene / batched kernel
# --------------------------------------------------------------------------------------------


@numba.njit(cache=True, error_model="numpy")
def _orca_kernel(
    positions,
    velocities,
    radii,
    own_radii,
    pref_velocities,
    max_speeds,
    neighbor_mask,
    use_mask,
    time_step,
    neighbor_dist,
    max_neighbors,
    time_horizon,
    out,
    lp3_used,
):
    """Compiled ORCA step for a batch of scenes; writes the new velocities into ``out``.

    This is the fast path without any validation, for simulators that call ORCA every control
    step with preallocated arrays. All arrays must be C-contiguous (other layouts work but
    trigger a separate compilation) and already validated:

    - ``positions``, ``velocities``, ``pref_velocities``, ``out``: float64 ``(B, N, 2)``
    - ``radii`` (radius seen by others), ``own_radii`` (radius an agent uses for itself, i.e.
      ``radii + safety_space``; pass ``radii`` itself when there is no safety space),
      ``max_speeds``: float64 ``(B, N)``
    - ``neighbor_mask``: bool ``(B, N, N)``, read only if ``use_mask`` is True (otherwise any
      bool 3-D array, e.g. ``np.zeros((1, 1, 1), bool)``)
    - ``time_step`` > 0, ``neighbor_dist`` >= 0, ``time_horizon`` > 0: float;
      ``max_neighbors`` >= 0: int
    - ``lp3_used``: bool ``(B, N)``, set to whether agent's linear program was infeasible and
      ``linearProgram3`` was run (diagnostics).

    ``out`` must not alias ``velocities``. Typical use, with arrays allocated once::

        out = np.empty((B, N, 2)); lp3 = np.empty((B, N), bool)
        no_mask = np.zeros((1, 1, 1), bool)
        # every control step, after filling positions, velocities, ... in place:
        _orca_kernel(positions, velocities, radii, radii, pref_velocities, max_speeds,
                     no_mask, False, 0.25, 10.0, 10, 5.0, out, lp3)
    """
    n_scenes = positions.shape[0]
    n_agents = positions.shape[1]
    k_max = min(max_neighbors, n_agents - 1)
    if k_max < 0:
        k_max = 0
    cap = max(k_max, 1)

    nb_idx = np.empty(cap, dtype=np.int64)
    nb_dist = np.empty(cap, dtype=np.float64)
    ldx = np.empty(cap, dtype=np.float64)
    ldy = np.empty(cap, dtype=np.float64)
    lpx = np.empty(cap, dtype=np.float64)
    lpy = np.empty(cap, dtype=np.float64)
    qdx = np.empty(cap, dtype=np.float64)
    qdy = np.empty(cap, dtype=np.float64)
    qpx = np.empty(cap, dtype=np.float64)
    qpy = np.empty(cap, dtype=np.float64)

    inv_time_horizon = 1.0 / time_horizon
    inv_time_step = 1.0 / time_step
    range_sq0 = neighbor_dist * neighbor_dist

    for b in range(n_scenes):
        for i in range(n_agents):
            pix = positions[b, i, 0]
            piy = positions[b, i, 1]
            vix = velocities[b, i, 0]
            viy = velocities[b, i, 1]
            r_own = own_radii[b, i]

            # ---- neighbours: shrinking-range insertion sort, as Agent::insertAgentNeighbor.
            n_nb = 0
            if k_max > 0:
                range_sq = range_sq0
                for j in range(n_agents):
                    if j == i:
                        continue
                    if use_mask and not neighbor_mask[b, i, j]:
                        continue
                    ddx = pix - positions[b, j, 0]
                    ddy = piy - positions[b, j, 1]
                    dist_sq = ddx * ddx + ddy * ddy
                    if dist_sq < range_sq:
                        if n_nb < k_max:
                            n_nb += 1
                        s = n_nb - 1
                        while s != 0 and dist_sq < nb_dist[s - 1]:
                            nb_dist[s] = nb_dist[s - 1]
                            nb_idx[s] = nb_idx[s - 1]
                            s -= 1
                        nb_dist[s] = dist_sq
                        nb_idx[s] = j
                        if n_nb == k_max:
                            range_sq = nb_dist[n_nb - 1]

            # ---- ORCA half-planes, one per neighbour, in order of increasing distance.
            for k in range(n_nb):
                j = nb_idx[k]
                rpx = positions[b, j, 0] - pix
                rpy = positions[b, j, 1] - piy
                rvx = vix - velocities[b, j, 0]
                rvy = viy - velocities[b, j, 1]
                dist_sq = rpx * rpx + rpy * rpy
                comb_r = r_own + radii[b, j]
                comb_r_sq = comb_r * comb_r

                if dist_sq > comb_r_sq:
                    # No collision. w: from the cut-off circle centre to the relative velocity.
                    wx = rvx - inv_time_horizon * rpx
                    wy = rvy - inv_time_horizon * rpy
                    w_len_sq = wx * wx + wy * wy
                    dot = wx * rpx + wy * rpy
                    if dot < 0.0 and dot * dot > comb_r_sq * w_len_sq:
                        # Project on the cut-off circle.
                        w_len = math.sqrt(w_len_sq)
                        inv_w = 1.0 / w_len
                        uwx = wx * inv_w
                        uwy = wy * inv_w
                        dirx = uwy
                        diry = -uwx
                        scale = comb_r * inv_time_horizon - w_len
                        ux = scale * uwx
                        uy = scale * uwy
                    else:
                        # Project on the legs.
                        leg = math.sqrt(dist_sq - comb_r_sq)
                        inv_d = 1.0 / dist_sq
                        if rpx * wy - rpy * wx > 0.0:
                            # left leg
                            dirx = (rpx * leg - rpy * comb_r) * inv_d
                            diry = (rpx * comb_r + rpy * leg) * inv_d
                        else:
                            # right leg
                            dirx = -((rpx * leg + rpy * comb_r) * inv_d)
                            diry = -((-rpx * comb_r + rpy * leg) * inv_d)
                        proj = rvx * dirx + rvy * diry
                        ux = proj * dirx - rvx
                        uy = proj * diry - rvy
                else:
                    # Collision: project on the cut-off circle of time time_step.
                    wx = rvx - inv_time_step * rpx
                    wy = rvy - inv_time_step * rpy
                    w_len = math.sqrt(wx * wx + wy * wy)
                    inv_w = 1.0 / w_len
                    uwx = wx * inv_w
                    uwy = wy * inv_w
                    dirx = uwy
                    diry = -uwx
                    scale = comb_r * inv_time_step - w_len
                    ux = scale * uwx
                    uy = scale * uwy

                ldx[k] = dirx
                ldy[k] = diry
                lpx[k] = vix + 0.5 * ux
                lpy[k] = viy + 0.5 * uy

            # ---- linear programs.
            max_speed = max_speeds[b, i]
            fail, rx, ry = _lp2(
                ldx, ldy, lpx, lpy, n_nb, max_speed,
                pref_velocities[b, i, 0], pref_velocities[b, i, 1], False,
            )  # fmt: skip
            infeasible = fail < n_nb
            if infeasible:
                rx, ry = _lp3(ldx, ldy, lpx, lpy, n_nb, fail, max_speed, rx, ry, qdx, qdy, qpx, qpy)
            out[b, i, 0] = rx
            out[b, i, 1] = ry
            lp3_used[b, i] = infeasible


@numba.njit(cache=True)
def _all_finite(a):
    for x in a.flat:
        if not np.isfinite(x):
            return False
    return True


@numba.njit(cache=True)
def _all_finite_non_negative(a):
    for x in a.flat:
        if not (np.isfinite(x) and x >= 0.0):
            return False
    return True


@numba.njit(cache=True)
def _values_ok(positions, velocities, pref_velocities, radii, own_radii, max_speeds):
    """True iff all values are finite and the radii and max speeds are >= 0 (fast check)."""
    return (
        _all_finite(positions)
        and _all_finite(velocities)
        and _all_finite(pref_velocities)
        and _all_finite_non_negative(radii)
        and _all_finite_non_negative(own_radii)
        and _all_finite_non_negative(max_speeds)
    )


# --------------------------------------------------------------------------------------------
# Python wrapper
# --------------------------------------------------------------------------------------------


def _as_float_array(name, value):
    try:
        return np.asarray(value, dtype=np.float64, order="C")
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array, got {value!r}") from exc


def _check_scalar(name, value, *, positive=False, allow_inf=False):
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real number, got {value!r}") from exc
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if positive and not v > 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    if not positive and v < 0.0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return v


def _raise_bad_values(arrays, own_radii):
    """Slow path: find the first bad entry and raise a ValueError that names it."""
    for name, arr, non_negative in arrays:
        if arr is None:
            continue
        bad = ~np.isfinite(arr)
        what = "non-finite"
        if non_negative and not bad.any():
            bad = arr < 0.0
            what = "negative"
        if bad.any():
            idx = tuple(int(k) for k in np.argwhere(bad)[0])
            raise ValueError(f"{name} contains a {what} value {float(arr[idx])!r} at index {idx}")
    bad = np.argwhere(own_radii < 0.0)
    if len(bad):
        b, i = (int(k) for k in bad[0])
        raise ValueError(
            f"safety_space makes an agent's own radius negative (radii + safety_space = "
            f"{float(own_radii[b, i])!r} for agent {i} of flattened scene {b})"
        )
    raise AssertionError("unreachable: _values_ok reported a bad value")  # pragma: no cover


def _prepare(
    positions, velocities, radii, pref_velocities, max_speeds, time_step, neighbor_dist,
    max_neighbors, time_horizon, neighbor_mask, safety_space,
):  # fmt: skip
    """Validate and convert the inputs of :func:`orca_velocities`.

    Returns ``(batch_shape, args)`` where ``args`` are the leading arguments of
    :func:`_orca_kernel` (everything except ``out`` and ``lp3_used``).
    """
    pos = _as_float_array("positions", positions)
    if pos.ndim < 2 or pos.shape[-1] != 2:
        raise ValueError(f"positions must have shape (..., N, 2), got {pos.shape}")
    lead = pos.shape[:-1]  # (..., N)
    batch_shape = pos.shape[:-2]
    n = pos.shape[-2]
    nb = math.prod(batch_shape)

    vel = _as_float_array("velocities", velocities)
    if vel.shape != pos.shape:
        raise ValueError(f"velocities must have shape {pos.shape} like positions, got {vel.shape}")
    pref = _as_float_array("pref_velocities", pref_velocities)
    if pref.shape != pos.shape:
        raise ValueError(
            f"pref_velocities must have shape {pos.shape} like positions, got {pref.shape}"
        )
    rad = _as_float_array("radii", radii)
    if rad.shape != lead:
        raise ValueError(f"radii must have shape {lead} (positions.shape[:-1]), got {rad.shape}")
    vmax = _as_float_array("max_speeds", max_speeds)
    if vmax.shape != lead:
        raise ValueError(
            f"max_speeds must have shape {lead} (positions.shape[:-1]), got {vmax.shape}"
        )
    safety = None
    if safety_space is not None:
        safety = _as_float_array("safety_space", safety_space)
        if safety.shape != () and safety.shape != lead:
            raise ValueError(
                f"safety_space must be a scalar or have shape {lead}, got {safety.shape}"
            )

    dt = _check_scalar("time_step", time_step, positive=True)
    nd = _check_scalar("neighbor_dist", neighbor_dist, allow_inf=True)
    th = _check_scalar("time_horizon", time_horizon, positive=True)
    if isinstance(max_neighbors, bool | np.bool_) or not isinstance(
        max_neighbors, int | np.integer
    ):
        raise ValueError(f"max_neighbors must be an integer, got {max_neighbors!r}")
    max_nb = int(max_neighbors)
    if max_nb < 0:
        raise ValueError(f"max_neighbors must be >= 0, got {max_neighbors!r}")
    max_nb = min(max_nb, max(n - 1, 0))  # no effect on the result; keeps it in int64 range

    if neighbor_mask is None:
        mask = _NO_MASK
        use_mask = False
    else:
        mask = np.asarray(neighbor_mask)
        if mask.dtype != np.bool_:
            raise ValueError(f"neighbor_mask must be a bool array, got dtype {mask.dtype}")
        if mask.shape != lead + (n,):
            raise ValueError(f"neighbor_mask must have shape {lead + (n,)}, got {mask.shape}")
        mask = np.asarray(mask, order="C").reshape(nb, n, n)
        use_mask = True

    pos3 = pos.reshape(nb, n, 2)
    vel3 = vel.reshape(nb, n, 2)
    pref3 = pref.reshape(nb, n, 2)
    rad2 = rad.reshape(nb, n)
    vmax2 = vmax.reshape(nb, n)
    if safety is None:
        own2 = rad2
    else:
        own2 = (rad + safety).reshape(nb, n)  # fresh array of shape lead
    if not _values_ok(pos3, vel3, pref3, rad2, own2, vmax2):
        _raise_bad_values(
            [
                ("positions", pos, False),
                ("velocities", vel, False),
                ("pref_velocities", pref, False),
                ("radii", rad, True),
                ("max_speeds", vmax, True),
                ("safety_space", safety, False),
            ],
            own_radii=own2,
        )
    args = (pos3, vel3, rad2, own2, pref3, vmax2, mask, use_mask, dt, nd, max_nb, th)
    return batch_shape, args


def orca_velocities(
    positions,
    velocities,
    radii,
    pref_velocities,
    max_speeds,
    *,
    time_step,
    neighbor_dist=10.0,
    max_neighbors=10,
    time_horizon=5.0,
    neighbor_mask=None,
    safety_space=None,
) -> np.ndarray:
    """New ORCA velocities for every agent, as RVO2's ``RVOSimulator::doStep()`` sets them.

    Every agent ``j`` of a scene is treated as an RVO2 agent with the given position, velocity,
    radius, max speed and preferred velocity, and the simulator parameters ``neighbor_dist``,
    ``max_neighbors``, ``time_horizon`` and ``time_step`` (no obstacles). Positions are not
    advanced; only the velocities RVO2 would assign are returned.

    Args:
        positions: ``(..., N, 2)`` agent positions (m). Any number of leading batch dimensions
            (including none); scenes in a batch are independent.
        velocities: ``(..., N, 2)`` current velocities (m/s).
        radii: ``(..., N)`` radii (m), >= 0.
        pref_velocities: ``(..., N, 2)`` preferred velocities (m/s).
        max_speeds: ``(..., N)`` maximum speeds (m/s), >= 0.
        time_step: simulation time step (s), > 0; used for the colliding case.
        neighbor_dist: neighbours are agents at distance strictly below this (m), >= 0
            (``inf`` allowed).
        max_neighbors: maximum number of (nearest) neighbours taken into account, >= 0.
        time_horizon: time horizon (s) of the velocity obstacles, > 0.
        neighbor_mask: optional bool ``(..., N, N)``; ``neighbor_mask[..., i, j]`` says whether
            agent ``i`` takes agent ``j`` into account. The diagonal is ignored (an agent never
            counts itself).
        safety_space: optional scalar or ``(..., N)`` added to agent ``i``'s own radius only
            when agent ``i`` computes its velocity (others still see ``radii[i]``);
            ``radii + safety_space`` must be >= 0.

    Returns:
        float64 array ``(..., N, 2)`` of new velocities.

    Raises:
        ValueError: on bad shapes, non-finite values, negative radii / max speeds / own radii,
            ``time_step <= 0``, ``time_horizon <= 0``, ``neighbor_dist < 0`` or
            ``max_neighbors < 0``; the message names the argument.
    """
    batch_shape, args = _prepare(
        positions, velocities, radii, pref_velocities, max_speeds, time_step, neighbor_dist,
        max_neighbors, time_horizon, neighbor_mask, safety_space,
    )  # fmt: skip
    pos3 = args[0]
    out = np.empty(pos3.shape, dtype=np.float64)
    lp3_used = np.empty(pos3.shape[:2], dtype=np.bool_)
    _orca_kernel(*args, out, lp3_used)
    return out.reshape(batch_shape + (pos3.shape[1], 2))


def _orca_velocities_debug(positions, velocities, radii, pref_velocities, max_speeds, **kwargs):
    """Like :func:`orca_velocities` but also returns a bool ``(..., N)`` array telling which
    agents' linear program was infeasible (``linearProgram3`` was run). For tests/diagnostics."""
    kw = dict(neighbor_dist=10.0, max_neighbors=10, time_horizon=5.0)
    kw.update(kwargs)
    batch_shape, args = _prepare(
        positions, velocities, radii, pref_velocities, max_speeds, kw.pop("time_step"),
        kw.pop("neighbor_dist"), kw.pop("max_neighbors"), kw.pop("time_horizon"),
        kw.pop("neighbor_mask", None), kw.pop("safety_space", None),
    )  # fmt: skip
    if kw:
        raise TypeError(f"unexpected keyword arguments: {sorted(kw)}")
    pos3 = args[0]
    n = pos3.shape[1]
    out = np.empty(pos3.shape, dtype=np.float64)
    lp3_used = np.empty(pos3.shape[:2], dtype=np.bool_)
    _orca_kernel(*args, out, lp3_used)
    return out.reshape(batch_shape + (n, 2)), lp3_used.reshape(batch_shape + (n,))
