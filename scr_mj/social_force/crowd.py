"""The humans of B scenes driven by the Social Force Model or the headed one.

`ForceCrowd` has the role of `scr_mj.humans.OrcaCrowd` for the force models: scenes are set
with `set_scenes` at their resets, and `velocities` is called once per control step with the
agents' state (robot in row 0). What it returns depends on the physics mode:

* ``kinematic``: the crowd integrates the model itself (`sfm_step` / `headed_step`: sub-steps
  of `DEFAULT_TIME_STEP`, body compression included) over the control step and returns each
  human's *chord* velocity ``(p_end - p_start) / T``, so that the kinematic arena's one
  physics step lands on the model's position. The model's own end-of-step velocity (and, for
  the headed model, heading, body velocity and angular velocity) is the crowd's state for the
  next step.
* ``dynamic``: the forces are forces. `velocities` only fixes the step's goals, speeds and
  reactions to the robot (and returns the desired velocities, for the record); `push` is
  then called before every physics step: from the bodies' current state in the simulation's
  arrays (`bind`) it writes the actuator forces (N; and torques, N m, for the headed model)
  that push them. MuJoCo's
  contacts are the bodies, so the body compression is off (``body_stiffness=0``), and the
  speed cap becomes a braking force ``-(|v| - v_max) v / (|v| h)`` on a human faster than
  ``v_max``.

Reactions to the robot (`velocities`'s ``reaction``): an object with four (B, H) arrays,
``sees_robot`` (the robot repulsion's weight is 1, else 0), ``stop`` (the desired velocity is
zero for the step: the human's goal is its position at the step's start, while it keeps its
speed cap and so still avoids others), ``speed_scale`` (multiplies the preferred speed, so the
desired and the largest speed) and ``space_scale`` (multiplies the personal space towards the
robot: the robot repulsion is evaluated at the centre distance divided by it). ``None``:
everyone sees the robot if ``robot_visible``, nobody stops, scales 1.

Groups (Moussaid et al. 2010, ``group_size`` k >= 2): the humans of a scene form groups of k
in slot order (slots 0..k-1, k..2k-1, ...); a last group with a single member walks alone.

Every scene is computed by its own loop iterations, so scene i of a crowd of B scenes gets
exactly the numbers a crowd of one scene gets for it: the single task and the batched
simulator run this class alike.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numba
import numpy as np

from scr_mj.social_force.forces import (
    _P_RHO,
    _P_VMAX_FACTOR,
    N_TERMS,
    Obstacles,
    Robot,
    SceneArrays,
    _force_terms,
    _group_vector,
    prepare_scene,
)
from scr_mj.social_force.headed import _headed_controls, _hsfm_integrate, _world_velocities
from scr_mj.social_force.integration import (
    DEFAULT_TIME_STEP,
    _check_scene_stability,
    _sfm_integrate,
    substeps,
)
from scr_mj.social_force.params import (
    GroupParams,
    HeadedSocialForceParams,
    SocialForceParams,
)
from scr_mj.social_force.stability import check_stability

#: The force-driven human models: the Social Force Model and the headed one.
FORCE_MODELS = ("sfm", "hsfm")
MODES = ("kinematic", "dynamic")


def default_params(model: str):
    """The default parameters of `model` (``"sfm"``: `SocialForceParams`, ``"hsfm"``:
    `HeadedSocialForceParams`)."""
    return HeadedSocialForceParams() if model == "hsfm" else SocialForceParams()


def forces_of(params) -> SocialForceParams:
    """The Social Force terms' parameters of a model's parameters."""
    return params.forces if isinstance(params, HeadedSocialForceParams) else params


def without_compression(params):
    """`params` with ``body_stiffness=0`` (dynamic physics: MuJoCo's contacts are the
    bodies)."""
    forces = dataclasses.replace(forces_of(params), body_stiffness=0.0)
    if isinstance(params, HeadedSocialForceParams):
        return dataclasses.replace(params, forces=forces)
    return forces


def integration_step(dynamics: str, control_timestep: float, physics_timestep: float) -> float:
    """The step (s) the model is integrated at: the kinematic sub-step covering the control
    step in steps of at most `DEFAULT_TIME_STEP`, or the dynamic arena's physics step."""
    if dynamics == "kinematic":
        return substeps(control_timestep, DEFAULT_TIME_STEP)[1]
    return float(physics_timestep)


def check_model_stability(params, dynamics: str, control_timestep: float,
                          physics_timestep: float, *, max_v_pref: float,
                          min_contact_distance: float, group_params=None) -> None:
    """Refuses (``ValueError`` with the reason, `scr_mj.social_force.check_stability`) model
    parameters the crowd of `dynamics` mode would integrate unstably."""
    used = params if dynamics == "kinematic" else without_compression(params)
    check_stability(used, integration_step(dynamics, control_timestep, physics_timestep),
                    max_v_pref=max_v_pref, min_contact_distance=min_contact_distance,
                    group_params=group_params)


@numba.njit(cache=True, error_model="numpy")
def _apply_reaction(positions, goal0, vpref0, sees, stop, speed, space, goal, vpref, rseen,
                    rspace):
    """Writes the step's goals, preferred speeds and robot weights/space scales of k scenes
    from the base values and a reaction (positions (k, 1 + H, 2), robot first)."""
    for s in range(goal.shape[0]):
        for i in range(goal.shape[1]):
            if stop[s, i]:
                goal[s, i, 0] = positions[s, i + 1, 0]
                goal[s, i, 1] = positions[s, i + 1, 1]
            else:
                goal[s, i, 0] = goal0[s, i, 0]
                goal[s, i, 1] = goal0[s, i, 1]
            vpref[s, i] = vpref0[s, i] * speed[s, i]
            rseen[s, i] = 1.0 if sees[s, i] else 0.0
            rspace[s, i] = space[s, i]


@numba.njit(cache=True, error_model="numpy")
def _desired_velocities(pos, goal, vpref, active, rho, out):
    """(k, H, 2) desired velocities ``v0 (g - p) / max(|g - p|, rho)`` (0: inactive)."""
    for s in range(pos.shape[0]):
        for i in range(pos.shape[1]):
            if not active[s, i]:
                out[s, i, 0] = 0.0
                out[s, i, 1] = 0.0
                continue
            gx = goal[s, i, 0] - pos[s, i, 0]
            gy = goal[s, i, 1] - pos[s, i, 1]
            reach = max(math.hypot(gx, gy), rho)
            scale = vpref[s, i] / reach if reach > 0.0 else 0.0
            out[s, i, 0] = scale * gx
            out[s, i, 1] = scale * gy


@numba.njit(cache=True, error_model="numpy")
def _braked(fx, fy, vx, vy, vmax, h):
    """The acceleration (fx, fy) plus the speed cap's braking of a human moving at (vx, vy)
    faster than ``vmax``: ``-(|v| - vmax) v / (|v| h)``, back to ``vmax`` within one physics
    step ``h``."""
    speed = math.hypot(vx, vy)
    if speed > vmax:
        brake = (speed - vmax) / (speed * h)
        fx -= brake * vx
        fy -= brake * vy
    return fx, fy


@numba.njit(cache=True, error_model="numpy")
def _sfm_controls(vel, vpref, active, terms, factor, h, mass, out):
    """(B, H, 2) actuator forces (N): mass times the sum of the force terms, plus the braking
    of a human faster than ``factor * v0`` within one physics step ``h``."""
    for s in range(vel.shape[0]):
        for i in range(vel.shape[1]):
            if not active[s, i]:
                out[s, i, 0] = 0.0
                out[s, i, 1] = 0.0
                continue
            fx = 0.0
            fy = 0.0
            for t in range(N_TERMS):
                fx += terms[s, i, t, 0]
                fy += terms[s, i, t, 1]
            fx, fy = _braked(fx, fy, vel[s, i, 0], vel[s, i, 1], factor * vpref[s, i], h)
            out[s, i, 0] = mass * fx
            out[s, i, 1] = mass * fy


@numba.njit(cache=True, error_model="numpy")
def _body_state(theta, vel, active, vb):
    """Fills ``vb`` (B, H, 2) with the body-frame velocities ``R(-theta) v``."""
    for s in range(theta.shape[0]):
        for i in range(theta.shape[1]):
            if not active[s, i]:
                vb[s, i, 0] = 0.0
                vb[s, i, 1] = 0.0
                continue
            c = math.cos(theta[s, i])
            sn = math.sin(theta[s, i])
            vb[s, i, 0] = c * vel[s, i, 0] + sn * vel[s, i, 1]
            vb[s, i, 1] = -sn * vel[s, i, 0] + c * vel[s, i, 1]


@numba.njit(cache=True, error_model="numpy")
def _hsfm_controls(vel, vpref, active, world, angular, factor, h, mass, inertia, out):
    """(B, H, 3) actuator forces (N) and torques (N m) of the headed model: mass times the
    world-frame acceleration (plus the speed cap's braking) and inertia times the angular
    acceleration."""
    for s in range(vel.shape[0]):
        for i in range(vel.shape[1]):
            if not active[s, i]:
                out[s, i, 0] = 0.0
                out[s, i, 1] = 0.0
                out[s, i, 2] = 0.0
                continue
            fx = world[s, i, 0]
            fy = world[s, i, 1]
            fx, fy = _braked(fx, fy, vel[s, i, 0], vel[s, i, 1], factor * vpref[s, i], h)
            out[s, i, 0] = mass * fx
            out[s, i, 1] = mass * fy
            out[s, i, 2] = inertia * angular[s, i]


@numba.njit(cache=True, error_model="numpy")
def _chords(start, end, active, duration, out):
    """(k, H, 2) chord velocities ``(end - start) / duration`` (0: inactive)."""
    for s in range(start.shape[0]):
        for i in range(start.shape[1]):
            for d in range(2):
                out[s, i, d] = ((end[s, i, d] - start[s, i, d]) / duration
                                if active[s, i] else 0.0)


class ForceCrowd:
    """Social-force humans of B scenes (see the module docstring).

    Args:
        num_scenes: B.
        num_humans: H, human slots per scene.
        model: ``"sfm"`` or ``"hsfm"``.
        params: the model's parameters (`SocialForceParams` for ``"sfm"``,
            `HeadedSocialForceParams` for ``"hsfm"``); None: the defaults.
        robot_visible: whether humans take the robot into account (without a reaction).
        control_timestep: the control step T (s).
        dynamics: ``"kinematic"`` or ``"dynamic"``.
        physics_timestep: the dynamic arena's physics step h (s), at which `controls` is
            called (unused in kinematic mode).
        num_obstacles: M, static pillars (x, y, radius) per scene.
        group_size: k >= 2: groups of k consecutive humans; 0: no groups.
        group_params: the group terms' parameters (None: the defaults).
        body_mass: the human bodies' mass (kg): forces are mass times the model's
            accelerations.
        yaw_inertia: the human bodies' moment of inertia about their yaw axis (kg m^2), for
            the headed model's torque.

    Raises:
        ValueError: on an unknown model or mode, parameters of the wrong kind, or parameters
            unstable at the step used (`check_model_stability`, checked again at every step
            for the speeds and radii of the scenes).
    """

    def __init__(self, num_scenes: int, num_humans: int, model: str, params=None, *,
                 robot_visible: bool = True, control_timestep: float = 0.25,
                 dynamics: str = "kinematic", physics_timestep: float = 0.025,
                 num_obstacles: int = 0, group_size: int = 0,
                 group_params: GroupParams | None = None, body_mass: float = 70.0,
                 yaw_inertia: float = 1.0):
        if model not in FORCE_MODELS:
            raise ValueError(f"model must be one of {FORCE_MODELS}, got {model!r}")
        if dynamics not in MODES:
            raise ValueError(f"dynamics must be one of {MODES}, got {dynamics!r}")
        params = default_params(model) if params is None else params
        kind = HeadedSocialForceParams if model == "hsfm" else SocialForceParams
        if not isinstance(params, kind):
            raise ValueError(f"params of {model!r} must be a {kind.__name__}, got {params!r}")
        b, h, m = int(num_scenes), int(num_humans), int(num_obstacles)
        self.model = model
        self.headed = model == "hsfm"
        self.dynamics = dynamics
        #: Whether `controls` drives the humans by forces at every physics step.
        self.drives_forces = dynamics == "dynamic"
        self.params = params if dynamics == "kinematic" else without_compression(params)
        self._forces = forces_of(self.params)
        self.robot_visible = bool(robot_visible)
        self.control_timestep = float(control_timestep)
        self._h = integration_step(dynamics, control_timestep, physics_timestep)
        self._n_sub = substeps(control_timestep, DEFAULT_TIME_STEP)[0]
        self.group_size = int(group_size)
        self.group_params = (group_params or GroupParams()) if self.group_size >= 2 else None
        self._gprm = _group_vector(self.group_params)
        self.body_mass = float(body_mass)
        self.yaw_inertia = float(yaw_inertia)
        labels = None
        if self.group_size >= 2:
            labels = np.broadcast_to(np.arange(h) // self.group_size, (b, h)).copy()
        self._scene: SceneArrays = prepare_scene(
            np.zeros((b, h, 2)), np.zeros((b, h, 2)), np.zeros((b, h, 2)), 0.3, 0.0,
            active=np.zeros((b, h), dtype=bool),
            robot=Robot(np.zeros((b, 2)), np.zeros((b, 2)), 0.3, 0.0),
            obstacles=Obstacles(discs=np.zeros((b, m, 3)),
                                disc_mask=np.ones((b, m), dtype=bool)),
            groups=labels)
        # The scene's float and bool arrays as views of two buffers, so that the per-physics
        # step kernel takes few arguments (numba unboxes each one at every call).
        sc = self._scene
        self._fbuf, floats = _pack([sc.pos, sc.vel, sc.goal, sc.radius, sc.vpref, sc.rpos,
                                    sc.rvel, sc.rrad, sc.rseen, sc.rspace, sc.discs, sc.segs])
        self._bbuf, bools = _pack([sc.active, sc.disc_mask, sc.seg_mask])
        names = ("pos", "vel", "goal", "radius", "vpref", "rpos", "rvel", "rrad", "rseen",
                 "rspace", "discs", "segs")
        self._scene = sc._replace(**dict(zip(names, floats, strict=True)), active=bools[0],
                                  disc_mask=bools[1], seg_mask=bools[2])
        self.active = self._scene.active
        self._goal0 = np.zeros((b, h, 2))
        self._vpref0 = np.zeros((b, h))
        #: (B, H, 2) the model's velocities (kinematic: its state between steps).
        self.model_velocities = np.zeros((b, h, 2))
        #: (B, H) headings (rad) of the headed model: kinematic, the model's state; dynamic,
        #: the start headings of the scenes' episodes (the yaw joints carry them on).
        self.headings = np.zeros((b, h))
        self._vb = np.zeros((b, h, 2))
        self._omega = np.zeros((b, h))
        # Scratch of the per-physics-step kernel (`_push`), in its order.
        self._sbuf, scratch = _pack([np.zeros(shape) for shape in (
            (b, h, N_TERMS, 2), (b, h), (b, h), (b, h, 2), (b, h, 2), (b, h), (b, h, 2),
            (b, h, 3 if self.headed else 2))])
        self._terms, _, _, self._vb, self._body, self._angular, self._world = scratch[:7]
        self._controls = scratch[7]
        self._no_reaction = None
        self._reacted = np.zeros(b, dtype=bool)

    def _rows(self, rows) -> SceneArrays:
        """The scene arrays of scenes `rows` (all: the crowd's own, else copies)."""
        sc = self._scene
        if isinstance(rows, slice):
            return sc
        b = len(self.active)
        return SceneArrays(*(x[rows] if isinstance(x, np.ndarray) and x.shape[:1] == (b,)
                             else x for x in sc))

    def _check(self, rows) -> None:
        """Refuses (ValueError) the scenes' speeds and radii if the model would integrate
        them unstably at its step (`scr_mj.social_force.check_stability`, cached)."""
        _check_scene_stability(self.params, self._rows(rows), self._h,
                               self.group_params or GroupParams())

    # -- episodes ------------------------------------------------------------------------
    def set_scenes(self, ids, radii, v_prefs, goals, active, obstacles=None,
                   positions=None) -> None:
        """Sets the agents of scenes `ids` (k indices) for their new episodes, at rest.

        Args:
            radii: (k, 1 + H) true disc radii of robot and humans.
            v_prefs: (k, 1 + H) preferred speeds (the robot's is unused).
            goals: (k, 1 + H, 2) goals (the robot's is unused).
            active: (k, H) bool, which humans are in the scene.
            obstacles: (k, M, 3) pillars, or None for none.
            positions: (k, 1 + H, 2) start positions: headed humans start facing their goals
                (None: heading 0).
        """
        sc = self._scene
        active = np.asarray(active, dtype=bool)
        radii = np.asarray(radii, dtype=float)
        goals = np.asarray(goals, dtype=float)
        sc.active[ids] = active
        sc.radius[ids] = radii[:, 1:]
        sc.rrad[ids] = radii[:, 0]
        self._goal0[ids] = goals[:, 1:]
        sc.goal[ids] = goals[:, 1:]
        self._vpref0[ids] = np.asarray(v_prefs, dtype=float)[:, 1:]
        sc.vpref[ids] = self._vpref0[ids]
        sc.rseen[ids] = 1.0 if self.robot_visible else 0.0
        sc.rspace[ids] = 1.0
        if sc.discs.shape[1]:
            sc.discs[ids] = np.asarray(obstacles, dtype=float)
        self.model_velocities[ids] = 0.0
        self._vb[ids] = 0.0
        self._omega[ids] = 0.0
        self._reacted[ids] = False
        self._check(ids)
        if positions is None:
            self.headings[ids] = 0.0
        else:
            d = goals[:, 1:] - np.asarray(positions, dtype=float)[:, 1:]
            self.headings[ids] = np.where(active, np.arctan2(d[..., 1], d[..., 0]), 0.0)

    # -- the control step -----------------------------------------------------------------
    def _reaction_arrays(self, k: int, reaction):
        h = self.active.shape[1]
        if reaction is None:
            if self._no_reaction is None or len(self._no_reaction[0]) != k:
                self._no_reaction = (np.full((k, h), self.robot_visible),
                                     np.zeros((k, h), dtype=bool), np.ones((k, h)),
                                     np.ones((k, h)))
            return self._no_reaction
        arrays = []
        for name, dtype in (("sees_robot", bool), ("stop", bool), ("speed_scale", float),
                            ("space_scale", float)):
            value = np.ascontiguousarray(getattr(reaction, name), dtype=dtype)
            if value.shape != (k, h):
                raise ValueError(f"reaction.{name} must have shape {(k, h)}, got "
                                 f"{value.shape}")
            arrays.append(value)
        speed, space = arrays[2], arrays[3]
        if not (np.isfinite(speed).all() and (speed >= 0).all()):
            raise ValueError(f"reaction.speed_scale must be finite and >= 0, got {speed}")
        if not (np.isfinite(space).all() and (space > 0).all()):
            raise ValueError(f"reaction.space_scale must be finite and > 0, got {space}")
        return tuple(arrays)

    def velocities(self, positions: np.ndarray, velocities: np.ndarray, ids=None,
                   reaction=None) -> np.ndarray:
        """The humans' velocities for the control step starting now.

        Args:
            positions, velocities: (k, 1 + H, 2) agent states, robot first, of every scene
                (k = B) or of scenes `ids`. Kinematic mode reads the humans' velocities from
                its own state (the model's, not the chord's) and only the robot's from here.
            ids: the scenes (None: all).
            reaction: the humans' reactions to the robot for the step, (k, H) arrays (see the
                module docstring), or None.

        Returns:
            (k, H, 2): kinematic, the chord velocities to command; dynamic, the desired
            velocities (the forces come from `push`).

        Raises:
            ValueError: if a reaction's speeds make the model unstable at its step.
        """
        positions = np.ascontiguousarray(positions, dtype=float)
        velocities = np.ascontiguousarray(velocities, dtype=float)
        rows = slice(None) if ids is None else np.asarray(ids)
        k = len(positions)
        sc = self._scene
        if reaction is not None or self._reacted[rows].any():
            sees, stop, speed, space = self._reaction_arrays(k, reaction)
            goal, vpref = np.empty((k, *sc.goal.shape[1:])), np.empty((k, sc.vpref.shape[1]))
            rseen, rspace = np.empty(vpref.shape), np.empty(vpref.shape)
            _apply_reaction(positions, self._goal0[rows], self._vpref0[rows], sees, stop,
                            speed, space, goal, vpref, rseen, rspace)
            sc.goal[rows], sc.vpref[rows], sc.rseen[rows], sc.rspace[rows] = (
                goal, vpref, rseen, rspace)
            self._reacted[rows] = reaction is not None
            self._check(rows)
        out = np.empty((k, sc.goal.shape[1], 2))
        sub = self._rows(rows)
        if self.dynamics == "dynamic":
            _desired_velocities(positions[:, 1:], sub.goal, sub.vpref, sub.active,
                                self._forces._vector[_P_RHO], out)
            return out
        # Copies: the kinematic integrators move them in place.
        sub = sub._replace(pos=np.array(positions[:, 1:]), rpos=np.array(positions[:, 0]),
                           rvel=np.array(velocities[:, 0]))
        start = sub.pos.copy()
        end = sub.pos
        n, a = sub.active.shape
        terms = np.empty((n, a, N_TERMS, 2))
        if self.headed:
            theta = self.headings[rows].copy()
            vb = self._vb[rows].copy()
            omega = self._omega[rows].copy()
            _hsfm_integrate(end, theta, vb, omega, *sub[2:], self._forces._vector, self._gprm,
                            self.params._vector, self._n_sub, self._h, terms,
                            np.empty((n, a, 2)), np.empty((n, a, 2)), np.empty((n, a)),
                            np.empty((n, a, 2)))
            self.headings[rows], self._vb[rows], self._omega[rows] = theta, vb, omega
            wvel = np.empty((n, a, 2))
            _world_velocities(theta, vb, sub.active, wvel)
            self.model_velocities[rows] = wvel
        else:
            vel = self.model_velocities[rows].copy()
            _sfm_integrate(end, vel, *sub[2:], self._forces._vector, self._gprm, self._n_sub,
                           self._h, terms)
            self.model_velocities[rows] = vel
        _chords(start, end, sub.active, self.control_timestep, out)
        return out

    # -- the physics step (dynamic mode) ---------------------------------------------------
    def bind(self, qpos, qvel, ctrl, qpos_index, qvel_index, human_ctrl, yaw_qpos=None,
             yaw_qvel=None, yaw_ctrl=None) -> None:
        """Binds the crowd to the physics state of its B scenes, for `push`.

        Args:
            qpos, qvel, ctrl: (B, nq), (B, nv), (B, nu) float64 arrays, the simulations'
                state and controls (views of MuJoCo's memory; kept until the next `bind`).
            qpos_index, qvel_index: (2 (1 + H),) addresses of the agents' x and y joints,
                robot first.
            human_ctrl: (2 H,) addresses of the humans' x and y force motors.
            yaw_qpos, yaw_qvel, yaw_ctrl: (H,) the headed humans' yaw joint and torque motor
                addresses (the headed model only).
        """
        def index(value):
            return np.zeros(0, dtype=np.int64) if value is None else np.asarray(value, np.int64)

        sc = self._scene
        b, h = sc.active.shape
        yaws = (yaw_qpos, yaw_qvel, yaw_ctrl) if self.headed else (None, None, None)
        self._bound = (
            qpos, qvel, ctrl,
            np.concatenate([index(qpos_index), index(qvel_index), index(human_ctrl),
                            *map(index, yaws)]),
            self._fbuf, self._bbuf, sc.labels, self._sbuf, self._forces._vector, self._gprm,
            self.params._vector if self.headed else np.zeros(6), b, h, sc.discs.shape[1],
            sc.segs.shape[1], sc.has_robot, sc.use_groups, self.headed, self._h,
            self.body_mass, self.yaw_inertia)
        # The compiled function for these argument types, called without numba's dispatch
        # (which costs more than the kernel itself for a scene of a few humans). The single
        # task binds again at every reset: the entry point is looked up by a cheap signature
        # of the arguments (what numba's array types are made of) rather than by typing them.
        signature = tuple(_array_signature(x) for x in self._bound)
        entry = _PUSH_ENTRIES.get(signature)
        if entry is None:
            _push(*self._bound)  # compiles for these types, if needed
            key = tuple(numba.typeof(x) for x in self._bound)
            entry = _PUSH_ENTRIES[signature] = _push.overloads[key].entry_point
        else:
            entry(*self._bound)  # the controls of the bound state, as the first call sets them
        #: Sets the humans' force (and torque) controls of every bound scene from its
        #: current state: mass times the model's acceleration (plus the speed cap's
        #: braking), inertia times the headed model's angular acceleration; zero for humans
        #: not in the scene. Call it (no arguments) before every physics step.
        self.push = functools.partial(entry, *self._bound)

    @property
    def controls(self) -> np.ndarray:
        """(B, H, 2) the forces (N) of the last `push` (headed: (B, H, 3), torque last)."""
        return self._controls


#: `_push`'s compiled entry points by `_array_signature` of their arguments.
_PUSH_ENTRIES: dict = {}


def _array_signature(x):
    """What numba's type of `x` depends on: an array's dtype, dimensions, layout, writability
    and alignment; another value's Python type."""
    if isinstance(x, np.ndarray):
        f = x.flags
        return (x.dtype, x.ndim, f.c_contiguous, f.f_contiguous, f.writeable, f.aligned)
    return type(x)


def _pack(arrays):
    """One float (or bool) buffer holding copies of `arrays` in order, and views of it shaped
    as they are."""
    buffer = np.concatenate([np.ravel(a) for a in arrays]) if arrays else np.zeros(0)
    views, offset = [], 0
    for a in arrays:
        views.append(buffer[offset:offset + a.size].reshape(a.shape))
        offset += a.size
    return buffer, views


@numba.njit(cache=True, error_model="numpy")
def _push(qpos, qvel, ctrl, index, fbuf, bbuf, labels, sbuf, prm, gprm, hprm, n, a, m, k,
          has_robot, use_groups, headed, h, mass, inertia):
    """`ForceCrowd.push`: reads the agents' state from ``qpos``/``qvel`` into the scene
    arrays, evaluates the model and writes the humans' controls into ``ctrl``. The scene's
    arrays are views of ``fbuf``/``bbuf`` and the scratch of ``sbuf`` in the orders of
    `ForceCrowd`; ``index`` holds the joint and actuator addresses of `ForceCrowd.bind`."""
    o = 0
    pos = fbuf[o:o + n * a * 2].reshape((n, a, 2))
    o += n * a * 2
    vel = fbuf[o:o + n * a * 2].reshape((n, a, 2))
    o += n * a * 2
    goal = fbuf[o:o + n * a * 2].reshape((n, a, 2))
    o += n * a * 2
    radius = fbuf[o:o + n * a].reshape((n, a))
    o += n * a
    vpref = fbuf[o:o + n * a].reshape((n, a))
    o += n * a
    rpos = fbuf[o:o + n * 2].reshape((n, 2))
    o += n * 2
    rvel = fbuf[o:o + n * 2].reshape((n, 2))
    o += n * 2
    rrad = fbuf[o:o + n]
    o += n
    rseen = fbuf[o:o + n * a].reshape((n, a))
    o += n * a
    rspace = fbuf[o:o + n * a].reshape((n, a))
    o += n * a
    discs = fbuf[o:o + n * m * 3].reshape((n, m, 3))
    o += n * m * 3
    segs = fbuf[o:o + n * k * 4].reshape((n, k, 4))
    active = bbuf[0:n * a].reshape((n, a))
    disc_mask = bbuf[n * a:n * a + n * m].reshape((n, m))
    seg_mask = bbuf[n * a + n * m:n * a + n * m + n * k].reshape((n, k))
    o = 0
    terms = sbuf[o:o + n * a * N_TERMS * 2].reshape((n, a, N_TERMS, 2))
    o += n * a * N_TERMS * 2
    theta = sbuf[o:o + n * a].reshape((n, a))
    o += n * a
    omega = sbuf[o:o + n * a].reshape((n, a))
    o += n * a
    vb = sbuf[o:o + n * a * 2].reshape((n, a, 2))
    o += n * a * 2
    body = sbuf[o:o + n * a * 2].reshape((n, a, 2))
    o += n * a * 2
    angular = sbuf[o:o + n * a].reshape((n, a))
    o += n * a
    world = sbuf[o:o + n * a * 2].reshape((n, a, 2))
    o += n * a * 2
    width = 3 if headed else 2
    out = sbuf[o:o + n * a * width].reshape((n, a, width))
    qidx = index[0:2 * a + 2]
    vidx = index[2 * a + 2:4 * a + 4]
    cidx = index[4 * a + 4:6 * a + 4]
    yq = index[6 * a + 4:7 * a + 4]
    yv = index[7 * a + 4:8 * a + 4]
    yc = index[8 * a + 4:9 * a + 4]
    for s in range(n):
        rpos[s, 0] = qpos[s, qidx[0]]
        rpos[s, 1] = qpos[s, qidx[1]]
        rvel[s, 0] = qvel[s, vidx[0]]
        rvel[s, 1] = qvel[s, vidx[1]]
        for i in range(a):
            pos[s, i, 0] = qpos[s, qidx[2 + 2 * i]]
            pos[s, i, 1] = qpos[s, qidx[3 + 2 * i]]
            vel[s, i, 0] = qvel[s, vidx[2 + 2 * i]]
            vel[s, i, 1] = qvel[s, vidx[3 + 2 * i]]
            if headed:
                theta[s, i] = qpos[s, yq[i]]
                omega[s, i] = qvel[s, yv[i]]
    _force_terms(pos, vel, goal, radius, vpref, active, rpos, rvel, rrad, rseen, rspace,
                 has_robot, discs, disc_mask, segs, seg_mask, labels, use_groups, prm, gprm,
                 terms)
    factor = prm[_P_VMAX_FACTOR]
    if headed:
        _body_state(theta, vel, active, vb)
        _headed_controls(theta, vb, omega, active, terms, prm, hprm, body, angular, world)
        _hsfm_controls(vel, vpref, active, world, angular, factor, h, mass, inertia, out)
    else:
        _sfm_controls(vel, vpref, active, terms, factor, h, mass, out)
    for s in range(n):
        for i in range(a):
            ctrl[s, cidx[2 * i]] = out[s, i, 0]
            ctrl[s, cidx[2 * i + 1]] = out[s, i, 1]
            if headed:
                ctrl[s, yc[i]] = out[s, i, 2]


__all__ = ["FORCE_MODELS", "ForceCrowd", "check_model_stability", "default_params", "forces_of",
           "integration_step", "without_compression"]
