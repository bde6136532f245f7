"""The crowd navigation task: a robot crosses a crowd of ORCA humans on MuJoCo physics.

Every control step (0.25 s):

1. the robot's action (its velocity, m/s, with the norm clipped to v_pref) becomes the command
   of its two velocity servos;
2. each human's ORCA velocity, computed from its own view at the start of the step (itself with
   its goal direction as preferred velocity, capped at 1 m/s; the other humans, and the robot
   when visible, at their current velocities), becomes the command of its servos;
3. MuJoCo integrates the physics substeps (``dynamic``: force-limited servos and contacts;
   ``kinematic``: velocities held exactly, CrowdNav's ``p += v * dt``);
4. the task measures the step's minimum surface distance robot-human (and robot-obstacle, on
   tasks with static pillars) over the whole step (continuous, between the recorded substep
   states), and decides the event: collision (either distance < 0), success (robot within
   its radius of its goal at the end of the step), timeout (time limit reached), discomfort
   (distance to a human < 0.2 m), or none; then the reward by the chosen preset. Collision
   and success end the episode with discount 0; a timeout ends it with discount 1 (a
   truncation, done by dm_control's time limit).

Differences from CrowdNav, on purpose: collision is the true minimum distance over the step
with the humans' *new* velocities (CrowdNav sweeps their previous ones); the time limit is 25 s
= 100 control steps (CrowdNav's check fires at 24 s); a collision or success on the last step
counts as such, not as a timeout.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import logging
import math

import mujoco as mj
import numpy as np
from dm_control import mujoco
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs

from scr_mj import arena, reactions, rewards, rules, scenes, validation
from scr_mj.humans import HumanCrowdPolicy, OrcaCrowd
from scr_mj.social_force.crowd import ForceCrowd

from .config import CONTROL_TIMESTEP, DEFAULT_TIME_LIMIT, TaskConfig

#: Where humans that are not in the current scene are parked (far outside the arena); unused
#: obstacle pillars stand 10 m beyond them.
PARKING_ORIGIN = rules.PARKING_ORIGIN
OBSTACLE_PARKING = rules.OBSTACLE_PARKING

#: MuJoCo's warnings (names by index of ``data.warning``): each one means a step's state is
#: not to be trusted (a bad position, velocity, acceleration or control, or full memory), so
#: `Physics.step` raises on any new one.
WARNINGS = tuple(name for name in mj.mjtWarning.__members__ if name != "mjNWARNING")
#: MuJoCo resets the whole state on a bad position, velocity or acceleration unless told not
#: to (then a step could report a collision of agents sent back to the origin); the crowd
#: physics turns it off and raises instead (MuJoCo builds without the flag still raise, from
#: the warning).
_NO_AUTORESET = int(getattr(mj.mjtDisableBit, "mjDSBL_AUTORESET", 0))

# The step's rules (events, distances, rewards, states) are array functions in scr_mj.rules,
# shared with the batched simulator (scr_mj.batch).
EVENTS = rules.EVENTS
_SUCCESS, _COLLISION, _TIMEOUT, _DISCOMFORT, _NONE = range(len(EVENTS))


# Observation layout: the columns of `robot`, of each row of `humans` and of `obstacles`.
#: The robot's full state: position (m), velocity (m/s), disc radius (m), goal (m), preferred
#: (and maximum) speed (m/s) and heading (rad; the holonomic robot keeps pi / 2).
ROBOT_FIELDS = ("px", "py", "vx", "vy", "radius", "gx", "gy", "v_pref", "theta")
#: A human's observable state: position (m), velocity (m/s), disc radius (m); zero rows for
#: humans not in the scene (``human_mask`` False).
HUMAN_FIELDS = ("px", "py", "vx", "vy", "radius")
#: A static pillar: centre (m) and radius (m); zero rows for slots not in the scene
#: (``obstacle_mask`` False).
OBSTACLE_FIELDS = ("px", "py", "radius")
#: Observation key -> names along its last axis (`CrowdNavTask.observation_fields`), for the
#: observations whose last axis holds fields (the masks hold one flag per row of ``humans`` and
#: ``obstacles``); ``obstacles`` only on tasks with pillars in the model.
OBSERVATION_FIELDS = {
    "robot": ROBOT_FIELDS,
    "humans": HUMAN_FIELDS,
    "time": ("t",),
    "obstacles": OBSTACLE_FIELDS,
}
#: Name of the action spec: the action is the robot's velocity (vx, vy in m/s) in the box
#: [-v_pref, v_pref]^2, whose norm the task clips to v_pref (the disc).
ACTION_NAME = "robot_velocity_norm_clipped_to_v_pref"


def _real_array(value) -> np.ndarray | None:
    """`value` as a new float array if it holds real numbers only (bools and ints included;
    not strings, objects or ints beyond a float), else None."""
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError, OverflowError):
        return None
    if raw.dtype.kind not in "biuf":
        return None
    return raw.astype(float)


def _as_slice(indices):
    """A slice for consecutive indices (reads through it are views, cheap), else an array."""
    indices = np.asarray(indices)
    if len(indices) and np.all(np.diff(indices) == 1):
        return slice(int(indices[0]), int(indices[-1]) + 1)
    return indices


class Physics(mujoco.Physics):
    """Physics with named accessors for the crowd arena.

    Positions and velocities are read from the agents' slide joints, located by name once per
    model. `step` records the agents' positions after every substep, so the task can measure
    the minimum distance over the whole control step.
    """

    def _reload_from_data(self, data):
        self.__dict__.pop("_crowd_layout", None)  # a new model: locate the joints again
        data.model.opt.disableflags |= _NO_AUTORESET
        super()._reload_from_data(data)

    def _layout(self):
        try:
            return self.__dict__["_crowd_layout"]
        except KeyError:
            layout = self.__dict__["_crowd_layout"] = self._build_layout()
            return layout

    def _build_layout(self):
        e = arena.agent_elements(self.model.ptr)
        return dict(e, num_agents=len(e["names"]), qpos=_as_slice(e["qpos"]),
                    qvel=_as_slice(e["qvel"]), ctrl=_as_slice(e["ctrl"]),
                    qpos_index=e["qpos"], qvel_index=e["qvel"], ctrl_index=e["ctrl"])

    def set_substep_controller(self, controller) -> None:
        """Calls ``controller()`` before every physics step of `step` (e.g. to set force
        controls from the current state); None: none."""
        self.__dict__["_substep_controller"] = controller

    # -- the headed humans' yaw joints --------------------------------------------------------
    def human_headings(self) -> np.ndarray:
        """(H,) the humans' headings (rad; their yaw joints' angles; empty without them)."""
        return self.data.ptr.qpos[self._layout()["yaw_qpos"]].copy()

    def human_yaw_rates(self) -> np.ndarray:
        """(H,) the humans' angular velocities about their yaw axes (rad/s)."""
        return self.data.ptr.qvel[self._layout()["yaw_qvel"]].copy()

    def set_human_headings(self, headings) -> None:
        """Turns the humans' yaw joints to (H,) `headings` (rad), at rest (a no-op for
        humans without yaw joints)."""
        layout = self._layout()
        if len(layout["yaw_qpos"]):
            self.data.ptr.qpos[layout["yaw_qpos"]] = headings
            self.data.ptr.qvel[layout["yaw_qvel"]] = 0.0

    # -- agents as a whole: row 0 is the robot, rows 1.. the humans ---------------------------
    # The hot accessors read the raw MjData (the dm_control wrappers cost ~1 us per access).
    def num_humans(self) -> int:
        """Number of human bodies in the model (the task's maximum crowd size)."""
        return self._layout()["num_agents"] - 1

    def agent_positions(self) -> np.ndarray:
        """(1 + H, 2) positions, robot first (a copy)."""
        return self.data.ptr.qpos[self._layout()["qpos"]].reshape(-1, 2).copy()

    def agent_velocities(self) -> np.ndarray:
        """(1 + H, 2) velocities, robot first (a copy)."""
        return self.data.ptr.qvel[self._layout()["qvel"]].reshape(-1, 2).copy()

    def agent_radii(self) -> np.ndarray:
        """(1 + H,) disc radii, robot first."""
        return self.model.ptr.geom_size[self._layout()["geoms"], 0]

    def set_agent_states(self, positions, velocities) -> None:
        """Writes (1 + H, 2) positions and velocities into the joints."""
        self.set_agent_velocities(velocities)
        self.data.ptr.qpos[self._layout()["qpos"]] = np.asarray(positions, float).reshape(-1)

    def set_agent_velocities(self, velocities) -> None:
        """Writes (1 + H, 2) velocities into the joints."""
        self.data.ptr.qvel[self._layout()["qvel"]] = np.asarray(velocities, float).reshape(-1)

    def set_agent_velocity_commands(self, commands) -> None:
        """Writes (1 + H, 2) velocity commands into the actuators (robot first)."""
        self.data.ptr.ctrl[self._layout()["ctrl"]] = np.asarray(commands, float).reshape(-1)

    def set_agent_radii(self, radii) -> None:
        """Sets the disc radii (and the collision bounding radii) of all agents."""
        arena.set_agent_radii(self.model.ptr, self._layout()["geoms"], radii)

    def set_goal_markers(self, goals) -> None:
        """Moves the goal marker sites to (1 + H, 2) goals (robot first)."""
        sites = self._layout()["sites"]
        self.model.site_pos[sites, :2] = np.asarray(goals, dtype=float)

    # -- static obstacles (pillars) -----------------------------------------------------------
    def num_obstacles(self) -> int:
        """Number of obstacle pillars in the model (the task's maximum)."""
        return len(self._layout()["obstacle_bodies"])

    def obstacles(self) -> np.ndarray:
        """(M, 3) the pillars' (x, y, radius), parked ones included."""
        layout = self._layout()
        return np.concatenate([self.model.ptr.body_pos[layout["obstacle_bodies"], :2],
                               self.model.ptr.geom_size[layout["obstacle_geoms"], :1]], axis=1)

    def set_obstacles(self, obstacles) -> None:
        """Places and sizes the pillars: (M, 3) rows (x, y, radius), one per pillar (their
        bodies move at the next forward pass, as a reset makes)."""
        layout = self._layout()
        arena.place_obstacles(self.model.ptr, layout["obstacle_bodies"],
                              layout["obstacle_geoms"], obstacles)

    # -- named accessors ---------------------------------------------------------------------
    def robot_position(self) -> np.ndarray:
        return self.agent_positions()[0]

    def robot_velocity(self) -> np.ndarray:
        return self.agent_velocities()[0]

    def human_positions(self) -> np.ndarray:
        return self.agent_positions()[1:]

    def human_velocities(self) -> np.ndarray:
        return self.agent_velocities()[1:]

    def min_surface_distance(self) -> float:
        """Current minimum surface distance between the robot and any human (inf if none)."""
        positions, radii = self.agent_positions(), self.agent_radii()
        if len(positions) == 1:
            return float("inf")
        centre = np.linalg.norm(positions[1:] - positions[0], axis=1)
        return float(np.min(centre - radii[1:] - radii[0]))

    def substep_positions(self) -> np.ndarray:
        """(S + 1, 1 + H, 2) agent positions at the start and after each substep of the last
        `step` call (robot first)."""
        return self.__dict__["_substep_positions"]

    def step(self, nstep: int = 1) -> None:
        """Advances `nstep` physics steps, recording the agents' positions after each.

        Raises:
            dm_control.rl.control.PhysicsError: if MuJoCo raised a warning during the steps
                (see `WARNINGS`: e.g. a velocity too large, or NaN) or reset the state; the
                message names the warning, the element and the time. The state is then left
                as MuJoCo had it: reset the environment before stepping on. Inside
                ``physics.suppress_physics_errors()`` the error is logged instead.
        """
        model, data = self.model.ptr, self.data.ptr
        layout = self._layout()
        index = layout["qpos"]
        path = np.empty((nstep + 1, layout["num_agents"] * 2))
        qpos = data.qpos
        warnings = data.warning.number
        before = warnings.tolist()  # (lists compare faster than small arrays)
        start = data.time
        path[0] = qpos[index]
        controller = self.__dict__.get("_substep_controller")
        if controller is None:
            for k in range(nstep):
                mj.mj_step(model, data)
                path[k + 1] = qpos[index]
        else:
            for k in range(nstep):
                controller()
                mj.mj_step(model, data)
                path[k + 1] = qpos[index]
        # Bring positions of bodies, geoms and sites up to date for renderers and users.
        mj.mj_kinematics(model, data)
        self.__dict__["_substep_positions"] = path.reshape(nstep + 1, -1, 2)
        # A reset sets the time back (and may leave a warning's count as it was).
        reset = data.time < start + 0.5 * nstep * model.opt.timestep
        if reset or warnings.tolist() != before:
            self._invalid_step(before, start, nstep, reset)

    def _invalid_step(self, before, start: float, nstep: int, reset: bool) -> None:
        """Raises (or logs, when suppressed) the PhysicsError of an invalid step."""
        model, data = self.model.ptr, self.data.ptr
        new = [i for i, count in enumerate(data.warning.number) if count != before[i]]
        parts = [self._warning_text(i) for i in new]
        if reset:
            parts.append("MuJoCo reset the state")
        message = (f"invalid physics step from t={start:.4g} s ({nstep} substeps of "
                   f"{model.opt.timestep:g} s): {'; '.join(parts)}; reset the environment")
        if getattr(self, "_warnings_cause_exception", True):
            raise control.PhysicsError(message)
        logging.warning(message)

    def _warning_text(self, index: int) -> str:
        """MuJoCo's warning `index` with the element it names (a joint or an actuator)."""
        model = self.model.ptr
        name, info = WARNINGS[index], int(self.data.ptr.warning[index].lastinfo)
        element = ""
        if name in ("mjWARN_BADQVEL", "mjWARN_BADQACC") and 0 <= info < model.nv:
            joint = mj.mj_id2name(model, mj.mjtObj.mjOBJ_JOINT, int(model.dof_jntid[info]))
            element = f" at joint {joint!r}"
        elif name == "mjWARN_BADQPOS" and 0 <= info < model.nq:
            joint = int(np.searchsorted(model.jnt_qposadr, info, side="right") - 1)
            element = f" at joint {mj.mj_id2name(model, mj.mjtObj.mjOBJ_JOINT, joint)!r}"
        elif name == "mjWARN_BADCTRL" and 0 <= info < model.nu:
            element = f" at actuator {mj.mj_id2name(model, mj.mjtObj.mjOBJ_ACTUATOR, info)!r}"
        meaning = {"mjWARN_BADQPOS": "a position is NaN, inf or huge",
                   "mjWARN_BADQVEL": "a velocity is NaN, inf or huge",
                   "mjWARN_BADQACC": "an acceleration is NaN, inf or huge",
                   "mjWARN_BADCTRL": "a control is NaN, inf or huge",
                   "mjWARN_CONTACTFULL": "too many contacts for MuJoCo's memory",
                   "mjWARN_CNSTRFULL": "too many constraints for MuJoCo's memory",
                   "mjWARN_INERTIA": "a body's inertia is invalid"}.get(name, "")
        return f"{name}{element}" + (f" ({meaning})" if meaning else "")


@dataclasses.dataclass
class StepInfo:
    """What happened in the last control step.

    Attributes:
        event: one of `EVENTS`.
        reward: the step's reward (the sum of `reward_terms`).
        reward_terms: the named reward terms (`scr_mj.rewards.REWARD_TERMS`).
        min_distance: minimum surface distance robot-human over the step (m; inf: no humans).
        discomfort: whether 0 <= min_distance < discomfort distance (also on terminal steps).
        human_commands: (H, 2) the velocities the humans were commanded (ORCA's; the
            Social Force models': kinematic, the chord of the model's step; dynamic, the
            desired velocity at the step's start, the forces pushing them towards it).
        obstacle_distance: minimum surface distance robot-obstacle over the step (m; inf: no
            obstacles). Below 0 it is a collision.
    """

    event: str
    reward: float
    reward_terms: dict
    min_distance: float
    discomfort: bool
    human_commands: np.ndarray
    obstacle_distance: float = float("inf")


Lookahead = collections.namedtuple(
    "Lookahead",
    ["human_states", "human_mask", "robot_states", "rewards", "dones", "events",
     "min_distances"],
)
Lookahead.__doc__ = """One-step prediction for K candidate robot velocities.

Attributes:
    human_states: (H, 5) humans' next (px, py, vx, vy, radius) under this step's ORCA commands.
    human_mask: (H,) which humans are in the scene.
    robot_states: (K, 9) robot's next full state (the `robot` observation layout).
    rewards: (K,) each candidate's reward.
    dones: (K,) whether the episode would end (collision, success or time limit).
    events: (K,) each candidate's event, as indices into `EVENTS`.
    min_distances: (K,) each candidate's minimum surface distance to the humans over the step
        (the distance to an obstacle where that one is hit: negative).
"""


#: Task arguments whose default is None (a config given beside them must leave them None).
_NONE_DEFAULTS = ("obstacles", "human_model_params", "human_group_params")


def make_crowd(config: TaskConfig, num_scenes: int, model: mj.MjModel):
    """The human stage of `num_scenes` scenes of a task of `config` on its compiled arena
    `model`: an `scr_mj.humans.OrcaCrowd` for ``human_model="orca"``, else a
    `scr_mj.social_force.crowd.ForceCrowd` (its bodies' mass and yaw inertia read from
    `model`). The single task and the batched simulator both build their crowd here."""
    obstacles = len(scenes.as_obstacles(config.resolved_scene_params.obstacles))
    if config.human_model == "orca":
        return OrcaCrowd(num_scenes, config.human_bodies, config.robot_visible,
                         config.control_timestep, config.orca_precision,
                         num_obstacles=obstacles)
    bodies = arena.agent_elements(model)["bodies"]
    human = int(bodies[1]) if len(bodies) > 1 else None
    return ForceCrowd(
        num_scenes, config.human_bodies, config.human_model, config.human_model_params,
        robot_visible=config.robot_visible, control_timestep=config.control_timestep,
        dynamics=config.dynamics, physics_timestep=config.physics_timestep,
        num_obstacles=obstacles, group_size=config.human_groups,
        group_params=config.human_group_params,
        body_mass=float(model.body_mass[human]) if human is not None else 1.0,
        yaw_inertia=float(model.body_inertia[human, 2]) if human is not None else 1.0)


class CrowdNavTask(base.Task):
    """A robot crossing a crowd of ORCA humans. See the module docstring for a step.

    Scenes: in phases ``val`` and ``test``, reset k plays case ``(case + k) mod size``, drawn
    from ``RandomState(offset + case)`` as CrowdNav does (val 0-99, test 1000-1499). In phase
    ``train`` cases count up from ``case`` (train seeds 2000+); with ``case=None`` the first one
    is drawn from the task's random state, so ``random`` selects the training stream.

    Action: the robot's velocity (vx, vy) in m/s, a `BoundedArray` of shape (2,) with bounds
    -v_pref and v_pref on each axis and the name `ACTION_NAME`: inside that box the task clips
    the norm to v_pref (``[1, 1]`` becomes ``(0.707, 0.707)`` for v_pref 1), so the actions
    that are carried out form the disc of radius v_pref.

    Observation: an OrderedDict (`observation_spec`): ``robot`` (9,) with the columns
    `ROBOT_FIELDS`, ``humans`` (max_humans, 5) with `HUMAN_FIELDS`, ``human_mask``
    (max_humans,), ``time`` (1,), and with pillars in the model ``obstacles`` (max_obstacles,
    3) with `OBSTACLE_FIELDS` and ``obstacle_mask``; `observation_fields` names them all.

    Every task argument is a field of the task's `TaskConfig` (`config`), which checks them;
    the attributes of the same names read it.
    """

    def __init__(
        self,
        scene_rule: str = "circle_crossing",
        human_num: int | None = 5,
        max_humans: int | None = None,
        robot_visible: bool = True,
        dynamics: str = "dynamic",
        reward: str = "crowdnav",
        reward_params: rewards.RewardParams = rewards.RewardParams(),
        phase: str = "train",
        case: int | None = None,
        time_limit: float = DEFAULT_TIME_LIMIT,
        control_timestep: float = CONTROL_TIMESTEP,
        scene_params: scenes.SceneParams = scenes.SceneParams(),
        orca_precision: str = "float64",
        obstacles=None,
        max_obstacles: int | None = None,
        human_model: str = "orca",
        human_model_params=None,
        human_groups: int = 0,
        human_group_params=None,
        random=None,
        *,
        human_reaction: str | None = None,
        reaction_params: reactions.ReactionParams = reactions.ReactionParams(),
        config: TaskConfig | None = None,
    ):
        """Initialises the task; every argument is checked and a bad one raises ValueError.

        The arguments from `scene_rule` to `human_group_params`, `human_reaction` and
        `reaction_params` are the task's, the fields of `TaskConfig` (documented there).

        Args:
            random: seed or RandomState of the task (train-phase stream).
            config: a `TaskConfig` to use instead of the separate arguments (which must then
                be left at their defaults).

        Raises:
            ValueError: on a bad argument (`scr_mj.validation.ArgumentError`, naming it).
        """
        given = dict(
            scene_rule=scene_rule, human_num=human_num, max_humans=max_humans,
            robot_visible=robot_visible, dynamics=dynamics, reward=reward,
            reward_params=reward_params, phase=phase, case=case, time_limit=time_limit,
            control_timestep=control_timestep, scene_params=scene_params,
            orca_precision=orca_precision, obstacles=obstacles, max_obstacles=max_obstacles,
            human_reaction=human_reaction, reaction_params=reaction_params,
            human_model=human_model, human_model_params=human_model_params,
            human_groups=human_groups, human_group_params=human_group_params,
        )
        if config is None:
            config = TaskConfig(**given)
        elif not isinstance(config, TaskConfig):
            raise validation.ArgumentTypeError(
                "config", config, f"config must be a TaskConfig, got {type(config).__name__}")
        else:
            defaults = TaskConfig()
            changed = sorted(k for k, v in given.items()
                             if ((v is not None) if k in _NONE_DEFAULTS
                                 else v != getattr(defaults, k)))
            if changed:
                raise validation.ArgumentError(
                    changed[0], given[changed[0]], f"give the task arguments {changed} in "
                    f"the config, not beside it")
        super().__init__(random=random)
        self.config = config
        self._reward_code = rewards.preset_code(config.reward)
        self._next_case = config.case
        self._fixed_scene: scenes.Scene | None = None
        self.case: int | None = None
        self.scene: scenes.Scene | None = None
        self.last_step: StepInfo | None = None
        self._pushing = None  # (physics, crowd) pushing force-model humans (dynamic mode)

    @classmethod
    def from_config(cls, config: TaskConfig, random=None) -> CrowdNavTask:
        """The task of `config`, with the seed or RandomState `random` (train-phase stream)."""
        return cls(config=config, random=random)

    # -- the config's values, under the task's attribute names ------------------------------
    scene_rule = property(lambda self: self.config.scene_rule,
                          doc="The scene rule (`TaskConfig.scene_rule`).")
    human_num = property(lambda self: self.config.human_num,
                         doc="Humans per scene; None: sampled sizes (`TaskConfig.human_num`).")
    max_humans = property(lambda self: self.config.human_bodies,
                          doc="Human bodies in the model (`TaskConfig.human_bodies`).")
    robot_visible = property(lambda self: self.config.robot_visible,
                             doc="Whether humans see the robot (`TaskConfig.robot_visible`).")
    dynamics = property(lambda self: self.config.dynamics,
                        doc="Physics mode (`TaskConfig.dynamics`).")
    reward_preset = property(lambda self: self.config.reward,
                             doc="The reward preset (`TaskConfig.reward`).")
    reward_params = property(lambda self: self.config.reward_params,
                             doc="Reward constants (`TaskConfig.reward_params`).")
    phase = property(lambda self: self.config.phase, doc="The phase (`TaskConfig.phase`).")
    time_limit = property(lambda self: self.config.time_limit,
                          doc="Episode length in s (`TaskConfig.time_limit`).")
    control_timestep = property(lambda self: self.config.control_timestep,
                                doc="Control step in s (`TaskConfig.control_timestep`).")
    scene_params = property(lambda self: self.config.resolved_scene_params,
                            doc="Scene geometry with the task's obstacles "
                                "(`TaskConfig.resolved_scene_params`).")
    orca_precision = property(lambda self: self.config.orca_precision,
                              doc="The humans' ORCA arithmetic (`TaskConfig.orca_precision`).")
    human_model = property(lambda self: self.config.human_model,
                           doc="How the humans move (`TaskConfig.human_model`).")
    max_obstacles = property(lambda self: self.config.obstacle_bodies,
                             doc="Pillars in the model (`TaskConfig.obstacle_bodies`).")
    human_reaction = property(lambda self: self.config.reaction,
                              doc="The humans' reaction to the robot, a name "
                                  "(`TaskConfig.reaction`).")
    reaction_params = property(lambda self: self.config.reaction_params,
                               doc="The reactions' constants (`TaskConfig.reaction_params`).")

    # -- episode set-up -------------------------------------------------------------------
    def set_next_case(self, case: int, phase: str | None = None) -> None:
        """Makes the next reset play case `case` of `phase` (default: the task's phase).

        A different `phase` becomes the task's own (its ``config.phase``, first case unset), so
        later resets go on along that phase's cases.
        """
        phase = self.phase if phase is None else phase
        scenes.case_rng(phase, case)  # validates both
        if phase != self.phase:
            self.config = dataclasses.replace(self.config, phase=phase, case=None)
        self._next_case = int(case)

    def set_scene(self, scene: scenes.Scene | None) -> None:
        """Makes every following reset start from `scene` (e.g. a scripted situation) instead
        of drawing a case; ``None`` goes back to drawing cases. A scene without obstacles on a
        task with obstacles gets the task's.

        Raises:
            ValueError: if the scene has more humans or obstacles than the model
                (`max_humans`, `max_obstacles`), a value that is not finite, a radius that is
                not positive, a preferred speed beyond the velocity servos' range, or an
                obstacle that covers a start or a goal.
        """
        if scene is not None and not scene.obstacle_num and self.scene_params.obstacles:
            scene = dataclasses.replace(
                scene, obstacles=scenes.as_obstacles(self.scene_params.obstacles))
        if scene is not None and scene.human_num > self.max_humans:
            raise ValueError(
                f"scene has {scene.human_num} humans, the task's model holds {self.max_humans}"
            )
        if scene is not None and scene.obstacle_num > self.max_obstacles:
            raise ValueError(f"scene has {scene.obstacle_num} obstacles, the task's model holds "
                             f"{self.max_obstacles} (task argument max_obstacles)")
        if scene is not None:
            scenes.check_scene(scene, speed_limit=arena.CONTROL_LIMIT)
            scenes.check_obstacles_clear(scene)
        self._fixed_scene = scene

    def draw_scene(self, case: int, rng: np.random.RandomState | None = None) -> scenes.Scene:
        """The scene of case `case` of the task's phase (`rng`: a RandomState to reseed for the
        draws instead of a new one)."""
        return self.config.draw_scene(case, rng)

    def _take_case(self) -> int:
        if self._next_case is None:
            if self.phase == "train":
                self._next_case = int(self.random.randint(0, scenes.CASE_COUNTS["train"]))
            else:
                self._next_case = 0
        case = self._next_case
        self._next_case = (case + 1) % scenes.CASE_COUNTS[self.phase]
        return case

    def initialize_episode(self, physics: Physics) -> None:
        if physics.num_humans() != self.max_humans:
            raise ValueError(
                f"physics has {physics.num_humans()} humans, the task needs {self.max_humans}"
            )
        if physics.num_obstacles() != self.max_obstacles:
            raise ValueError(f"physics has {physics.num_obstacles()} obstacles, the task needs "
                             f"{self.max_obstacles}")
        if self._fixed_scene is not None:
            self.case = None
            self.scene = self._fixed_scene
        else:
            self.case = self._take_case()
            self.scene = self.draw_scene(self.case)
        s = self.scene
        arrays = rules.SceneArrays(*(column[0] for column in rules.scene_arrays(
            [s], self.max_humans, self.max_obstacles, self.scene_params.human_radius)))
        self.human_mask = arrays.human_mask
        positions, goals, radii = arrays.positions, arrays.goals, arrays.radii
        self._goals = goals
        self.robot_goal = s.robot_goal.copy()
        self.human_goals = goals[1:].copy()
        self._radii = radii
        self._v_prefs = arrays.v_prefs
        self.robot_theta = rules.ROBOT_THETA
        # radius, gx, gy, v_pref, theta: the robot state's constant part
        self._robot_constants = arrays.robot_constants
        self._obstacles = arrays.obstacles
        self.obstacle_mask = arrays.obstacle_mask
        self._obstacle_radii = arrays.obstacle_radii
        physics.set_obstacles(arrays.model_obstacles)
        physics.set_agent_radii(radii)
        physics.set_goal_markers(goals)
        physics.set_agent_states(positions, np.zeros_like(positions))
        physics.set_agent_velocity_commands(np.zeros_like(positions))
        if self.human_model == "orca":
            self._pushing = None
            physics.set_substep_controller(None)
            self.crowd_policy = HumanCrowdPolicy(
                radii, self._v_prefs, goals, self.human_mask, self.robot_visible,
                self.control_timestep, self.orca_precision, obstacles=self._obstacles,
            )
        else:
            self.crowd_policy = self._start_force_crowd(physics, positions)
        self.human_arrival_times = np.full(self.max_humans, np.nan)
        # The episode's arrays as one scene of the rules' (N, ...) arrays.
        self._scene = (self._radii[None], self.human_mask[None], self._obstacles[None],
                       self._obstacle_radii[None], self._goals[None],
                       self.human_arrival_times[None], self._robot_constants[None])
        self._outcome = rules.step_outcome_arrays(1)
        self._clock = np.zeros(1)  # the step's end time and the robot's speed before it
        self._speed = np.zeros(1)
        self.last_step = None
        self._human_overrides: dict[int, np.ndarray] = {}
        self._human_commands = self._crowd_commands(positions, np.zeros_like(positions))

    # -- dynamics ---------------------------------------------------------------------------
    @property
    def human_commands(self) -> np.ndarray:
        """(H, 2) the ORCA velocities the humans will be commanded on the next step."""
        return self._human_commands.copy()

    def robot_action(self, action) -> np.ndarray:
        """Validates a robot velocity and clips its norm to v_pref (the disc).

        Args:
            action: the robot's velocity (vx, vy) in m/s: two finite real numbers, of any
                size (a norm beyond the largest float is scaled down first, so a huge action
                goes at v_pref in its direction).

        Returns:
            The velocity the robot is commanded, a (2,) float array of norm at most v_pref.

        Raises:
            ValueError: if `action` is not two finite real numbers (naming what it is).
        """
        a = _real_array(action)
        if a is None:
            raise ValueError(f"action must be two real numbers (vx, vy in m/s), got "
                             f"{validation.brief(action)}")
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,) (vx, vy in m/s), got {a.shape}: "
                             f"{validation.brief(action)}")
        vx, vy = float(a[0]), float(a[1])
        if not (math.isfinite(vx) and math.isfinite(vy)):
            raise ValueError(f"action must be finite, got {[vx, vy]}")
        a[0], a[1] = rules.clip_speed(vx, vy, self._v_prefs[0])
        return a

    def before_step(self, action, physics: Physics) -> None:
        commands = np.empty((self.max_humans + 1, 2))
        commands[0] = self.robot_action(action)
        commands[1:] = self._human_commands
        velocity = physics.robot_velocity()
        self._speed_before = rules.hypot(velocity[0], velocity[1])
        physics.set_agent_velocity_commands(commands)
        if self.dynamics == "kinematic":
            physics.set_agent_velocities(commands)

    def after_step(self, physics: Physics) -> None:
        path = physics.substep_positions()
        self._clock[0] = physics.time()
        self._speed[0] = self._speed_before
        out = rules.step_outcomes(
            path[None], *self._scene[:6], self._clock, self.time_limit, self._speed,
            self.control_timestep, self._reward_code, self.reward_params, out=self._outcome)
        goal, collision, discomfort_term = out.reward_terms[0].tolist()
        self.last_step = StepInfo(
            event=EVENTS[out.event[0]], reward=float(out.reward[0]),
            reward_terms={"goal": goal, "collision": collision, "discomfort": discomfort_term},
            min_distance=float(out.min_distance[0]), discomfort=bool(out.discomfort[0]),
            human_commands=self._human_commands,
            obstacle_distance=float(out.obstacle_distance[0]),
        )
        if self.human_model == "hsfm" and self.dynamics == "kinematic":
            physics.set_human_headings(self.crowd_policy.headings[0])
        self._human_commands = self._crowd_commands(path[-1], physics.agent_velocities())

    # -- the force models' humans ------------------------------------------------------------
    def _start_force_crowd(self, physics: Physics, positions) -> ForceCrowd:
        """The episode's force-model crowd (one per physics model), set to the scene."""
        key = id(physics.model.ptr)
        cached = self.__dict__.get("_force_crowd")
        if cached is None or cached[0] != key:
            cached = (key, make_crowd(self.config, 1, physics.model.ptr))
            self.__dict__["_force_crowd"] = cached
        crowd = cached[1]
        crowd.set_scenes([0], self._radii[None], self._v_prefs[None], self._goals[None],
                         self.human_mask[None], self._obstacles[None], positions=positions[None])
        physics.set_human_headings(crowd.headings[0])
        if crowd.drives_forces:
            layout, data = physics._layout(), physics.data.ptr
            crowd.bind(data.qpos.reshape(1, -1), data.qvel.reshape(1, -1),
                       data.ctrl.reshape(1, -1), layout["qpos_index"], layout["qvel_index"],
                       layout["ctrl_index"][2:], layout["yaw_qpos"], layout["yaw_qvel"],
                       layout["yaw_ctrl"])
        self._pushing = (physics, crowd) if crowd.drives_forces else None
        self._human_overrides = {}
        self._set_pusher()
        return crowd

    def _set_pusher(self) -> None:
        """Makes the dynamic physics push the force-model humans before every physics step:
        the crowd's compiled push, or with `set_human_velocity` overrides `_push_humans`."""
        if self._pushing is not None:
            physics, crowd = self._pushing
            physics.set_substep_controller(
                functools.partial(self._push_humans, physics) if self._human_overrides
                else crowd.push)

    def _crowd_velocities(self, positions, velocities, reaction=None) -> np.ndarray:
        """(H, 2) the crowd's commands for the step from (1 + H, 2) agent states, under the
        reactions `reaction` ((1, H) arrays, or None)."""
        if self.human_model == "orca":
            return self.crowd_policy.velocities(positions, velocities, reaction)
        return self.crowd_policy.velocities(positions[None], velocities[None],
                                            reaction=reaction)[0]

    def _push_humans(self, physics: Physics) -> None:
        """Sets the force-model humans' motor controls from the current state (before each
        physics step, dynamic mode). A human driven by `set_human_velocity` is pushed as its
        velocity servo would push it (``kv (v_cmd - v)``, force-limited by its motors)."""
        self.crowd_policy.push()
        if self._human_overrides:  # (set_human_velocity keeps them non-empty here)
            layout = physics._layout()
            data = physics.data.ptr
            body = arena.HUMAN_BODY
            limit = body.mass * body.max_accel
            for index, command in self._human_overrides.items():
                axes = slice(2 * index + 2, 2 * index + 4)
                velocity = data.qvel[layout["qvel_index"][axes]]
                force = body.mass / body.servo_time_constant * (command - velocity)
                data.ctrl[layout["ctrl_index"][axes]] = np.clip(force, -limit, limit)

    def run_humans_to_goals(self, physics: Physics, max_time: float = 1000.0) -> np.ndarray:
        """Simulates on after the episode until every human has reached its goal.

        The robot moves by ORCA towards its own goal (so it makes way at its goal rather than
        blocking it), as CrowdNav's ``get_human_times`` continuation does; humans keep their
        usual ORCA view. Stops at `max_time` seconds from the episode start.

        Returns:
            (H,) first-arrival times from the episode start (NaN: not within `max_time`, or
            not in the scene).
        """
        max_time = validation.real("max_time", max_time, minimum=0.0)
        while (np.isnan(self.human_arrival_times[self.human_mask]).any()
               and physics.time() < max_time - 1e-9):
            self.advance(physics, self._continuation_velocity(physics))
        return self.human_arrival_times.copy()

    def _continuation_velocity(self, physics: Physics) -> np.ndarray:
        """The robot's ORCA velocity towards its goal after the episode (with force-model
        humans, from an ORCA view of the current state that sees every human)."""
        if self.human_model == "orca":
            return self.crowd_policy.robot_velocity
        view = HumanCrowdPolicy(self._radii, self._v_prefs, self._goals, self.human_mask,
                                True, self.control_timestep, self.orca_precision,
                                obstacles=self._obstacles)
        view.velocities(physics.agent_positions(), physics.agent_velocities())
        return view.robot_velocity

    def advance(self, physics: Physics, action) -> StepInfo:
        """One control step outside dm_control's episode bookkeeping: no time limit, no
        termination (e.g. to run the humans on after an episode, or for the interactive study,
        where a collision of the robot does not end the trial). Returns the step's info."""
        substeps = max(1, round(self.control_timestep / physics.model.opt.timestep))
        self.before_step(action, physics)
        physics.step(substeps)
        self.after_step(physics)
        return self.last_step

    def set_human_velocity(self, index: int, velocity) -> None:
        """Drives human `index` by a given velocity (m/s) instead of ORCA from now on (e.g. a
        person steering it); ``None`` hands it back to ORCA. The look-ahead predicts such a
        human at its given velocity.

        Raises:
            ValueError: for a human not in the scene, or a velocity that is not two finite
                numbers within the velocity servos' range (`scr_mj.arena.CONTROL_LIMIT` m/s
                per axis).
        """
        if (isinstance(index, bool) or not isinstance(index, int | np.integer)
                or not (0 <= index < self.max_humans and self.human_mask[index])):
            raise ValueError(f"human {index!r} is not in the scene")
        if velocity is None:
            self._human_overrides.pop(index, None)
            self._human_commands[index] = self._orca_commands[index]
            self._set_pusher()
            return
        v = _real_array(velocity)
        if v is None or v.shape != (2,) or not np.all(np.isfinite(v)):
            raise ValueError(f"velocity must be two finite numbers, got "
                             f"{validation.brief(velocity)}")
        if np.abs(v).max() > arena.CONTROL_LIMIT:
            raise ValueError(f"velocity {v.tolist()} m/s is beyond the velocity servos' range "
                             f"of {arena.CONTROL_LIMIT:g} m/s per axis")
        self._human_overrides[index] = v
        self._human_commands[index] = v
        self._set_pusher()

    def _crowd_commands(self, positions, velocities) -> np.ndarray:
        """The humans' next commands from (1 + H, 2) agent states: the crowd's velocities
        under the task's reaction to the robot, with the overrides applied."""
        reaction = reactions.crowd_reaction(self.human_reaction, self.reaction_params,
                                            positions[None], velocities[None])
        return self._apply_overrides(self._crowd_velocities(positions, velocities, reaction))

    def _apply_overrides(self, commands: np.ndarray) -> np.ndarray:
        """Keeps the humans' ORCA velocities and returns them with the overrides applied."""
        self._orca_commands = commands.copy()
        for index, velocity in self._human_overrides.items():
            commands[index] = velocity
        return commands

    # -- the dm_control interface ------------------------------------------------------------
    def action_spec(self, physics: Physics) -> specs.BoundedArray:
        """The robot's velocity (vx, vy) in m/s: shape (2,), bounds of that shape at -v_pref
        and v_pref, named `ACTION_NAME` because the task clips the norm to v_pref (the box's
        corners are cut to the disc; see `robot_action`)."""
        v = float(self.scene_params.robot_v_pref)
        return specs.BoundedArray((2,), np.float64, np.full(2, -v), np.full(2, v),
                                  name=ACTION_NAME)

    def observation_fields(self) -> dict[str, tuple[str, ...]]:
        """The names along the last axis of each observation that holds fields
        (`OBSERVATION_FIELDS`, for the keys of `observation_spec`; not the masks, which hold
        one flag per row): e.g. ``fields["robot"].index("gx")`` is the column of the robot's
        goal x."""
        return {key: OBSERVATION_FIELDS[key] for key in self.observation_spec(None)
                if key in OBSERVATION_FIELDS}

    def observation_spec(self, physics: Physics) -> collections.OrderedDict:
        """Specs of the observation, named by their keys; their columns are named by
        `observation_fields`:

        * ``robot`` (9,): `ROBOT_FIELDS` (px, py, vx, vy, radius, gx, gy, v_pref, theta);
        * ``humans`` (max_humans, 5): `HUMAN_FIELDS` (px, py, vx, vy, radius), zero rows for
          humans not in the scene;
        * ``human_mask`` (max_humans,) bool: which rows of ``humans`` are in the scene;
        * ``time`` (1,): the physics time in s;
        * on tasks with pillars (max_obstacles > 0): ``obstacles`` (max_obstacles, 3):
          `OBSTACLE_FIELDS` (px, py, radius), and ``obstacle_mask`` (max_obstacles,) bool.
        """
        h = self.max_humans
        spec = collections.OrderedDict(
            robot=specs.Array((len(ROBOT_FIELDS),), np.float64, name="robot"),
            humans=specs.Array((h, len(HUMAN_FIELDS)), np.float64, name="humans"),
            human_mask=specs.Array((h,), np.bool_, name="human_mask"),
            time=specs.Array((1,), np.float64, name="time"),
        )
        if self.max_obstacles:
            m = self.max_obstacles
            spec["obstacles"] = specs.Array((m, len(OBSTACLE_FIELDS)), np.float64,
                                            name="obstacles")
            spec["obstacle_mask"] = specs.Array((m,), np.bool_, name="obstacle_mask")
        return spec

    def _states(self, positions, velocities, num_robot_rows: int = 1):
        """Robot full states (K, 9) and human observable states (H, 5) from (K + H, 2)
        positions and velocities, the K robot rows first."""
        robot = np.empty((1, num_robot_rows, len(ROBOT_FIELDS)))
        humans = np.empty((1, self.max_humans, len(HUMAN_FIELDS)))
        rules.fill_states(positions[None], velocities[None], self._scene[0], self._scene[1],
                          self._scene[6], robot, humans)
        return robot[0], humans[0]

    def get_observation(self, physics: Physics) -> collections.OrderedDict:
        robot, humans = self._states(physics.agent_positions(), physics.agent_velocities())
        observation = collections.OrderedDict(
            robot=robot[0], humans=humans, human_mask=self.human_mask.copy(),
            time=np.array([physics.time()]),
        )
        if self.max_obstacles:
            obstacles = np.zeros((self.max_obstacles, len(OBSTACLE_FIELDS)))
            obstacles[:len(self._obstacles)] = self._obstacles
            observation["obstacles"] = obstacles
            observation["obstacle_mask"] = self.obstacle_mask.copy()
        return observation

    def get_reward(self, physics: Physics) -> float:
        return 0.0 if self.last_step is None else self.last_step.reward

    def get_termination(self, physics: Physics):
        if self.last_step is not None and self.last_step.event in ("collision", "success"):
            return 0.0
        return None

    # -- look-ahead -------------------------------------------------------------------------
    def lookahead(self, physics: Physics, robot_velocities) -> Lookahead:
        """Predicts one control step for K candidate robot velocities, without stepping physics.

        The humans move at this step's ORCA commands (which do not depend on the robot's
        candidate: ORCA sees the robot's current velocity), the robot at its candidate (norm
        clipped to v_pref), both in straight lines over the step: the kinematic model, exact in
        kinematic mode. Rewards, events and done flags follow the task's rules.

        Args:
            physics: the task's physics, in the state the next `step` starts from.
            robot_velocities: (K, 2) candidate robot velocities (m/s).

        Returns:
            A `Lookahead` of arrays over the K candidates.

        Raises:
            ValueError: if the candidates are not a finite (K, 2) array of real numbers.
        """
        a = _real_array(robot_velocities)
        if a is None:
            raise ValueError(f"robot_velocities must be a (K, 2) array of real numbers, got "
                             f"{validation.brief(robot_velocities)}")
        if a.ndim != 2 or a.shape[1] != 2:
            raise ValueError(f"robot_velocities must have shape (K, 2), got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError("robot_velocities must be finite")
        huge = np.isinf(np.einsum("ki,ki->k", a, a))
        if huge.any():  # the squared norm overflows: scale the components first
            a[huge] /= np.abs(a[huge]).max(axis=1, keepdims=True)
        positions = physics.agent_positions()
        out = rules.lookahead(
            a[None], positions[None], physics.robot_velocity()[None], self._human_commands[None],
            self._radii[None], self.human_mask[None], self._obstacles[None],
            self._obstacle_radii[None], self._robot_constants[None], np.array([physics.time()]),
            self.time_limit, self.control_timestep, self._reward_code, self.reward_params)
        return Lookahead(
            human_states=out.human_states[0],
            human_mask=self.human_mask.copy(),
            robot_states=out.robot_states[0],
            rewards=out.rewards[0],
            dones=out.dones[0],
            events=out.events[0],
            min_distances=out.min_distances[0],
        )
