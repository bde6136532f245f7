"""`Batch`: N scenes of one crowd-navigation task stepped together, by the task's own rules.

A control step of all N scenes, each stage one call over the scene axis:

1. the actions (N, 2) are validated as a whole, then clipped to each robot's v_pref
   (`scr_mj.rules.clip_speeds`): the robots' velocity commands;
2. physics (`scr_mj.batch.physics`): the robots' commands and the humans' commands from the
   previous human stage drive every scene through the step (``dynamic``: `mujoco.batch`;
   ``kinematic``: velocities held, ``p += v * dt``);
3. the step's outcome by the task's rules (`scr_mj.rules.step_outcomes`): distances over the
   step, arrivals, reward terms, events;
4. the human stage: every scene's humans' next velocities in one call of the task's crowd
   (`scr_mj.tasks.make_crowd`: ORCA's `scr_mj.humans.OrcaCrowd`, or a Social Force model's
   `scr_mj.social_force.crowd.ForceCrowd`, whose forces the dynamic physics sets before every
   physics step of stage 2), under the task's reaction to the robot
   (`scr_mj.reactions`);
5. observations (`scr_mj.rules.states`); scenes whose episode ended report it and start their
   next case (auto-reset).

Scene i of a batch plays exactly what `scr_mj.tasks.load` with the same task arguments plays
for the same case and actions (bit for bit: observations, rewards, events, distances).
"""

from __future__ import annotations

import dataclasses
import reprlib
import typing

import numpy as np
from dm_control.rl import control

from scr_mj import reactions, rewards, rules, scenes
from scr_mj import tasks as _tasks

from .physics import DynamicPhysics, KinematicPhysics

#: Events of a batch step: the task's `scr_mj.tasks.EVENTS`, then ``"physics_error"`` for a
#: scene whose physics went wrong (its episode ends there).
EVENTS = rules.EVENTS + ("physics_error",)
PHYSICS_ERROR = len(rules.EVENTS)

ON_PHYSICS_ERROR = ("raise", "reset")


class FinishedEpisodes(typing.NamedTuple):
    """The episodes that ended in a step, one entry each (k of them).

    Attributes:
        scenes: (k,) the scenes' indices in the batch.
        cases: (k,) the cases they played (of the task's phase).
        events: (k,) their last step's event, indices into `EVENTS`.
        returns: (k,) the sums of their rewards.
        lengths: (k,) their numbers of control steps.
    """

    scenes: np.ndarray
    cases: np.ndarray
    events: np.ndarray
    returns: np.ndarray
    lengths: np.ndarray


@dataclasses.dataclass
class BatchStep:
    """What a control step of the batch gave, one row per scene.

    Attributes:
        observation: the scenes' observations after the step, (N, ...) arrays with the task's
            layout (``robot`` (N, 9), ``humans`` (N, H, 5), ``human_mask`` (N, H), ``time``
            (N, 1), and on tasks with pillars ``obstacles`` (N, M, 3), ``obstacle_mask``
            (N, M)); a scene whose episode ended has started its next one: its row is that
            episode's first observation.
        final_observation: the same before those resets (the ended episodes' last
            observations; a failed scene's row is its observation before the step).
        reward: (N,) the step's rewards.
        discount: (N,) as dm_control's: 0 where the episode ended by collision or success,
            1 otherwise (also at the time limit).
        last: (N,) whether the scene's episode ended with this step.
        event: (N,) the step's event, indices into `EVENTS`.
        reward_terms: the named reward terms (`scr_mj.rewards.REWARD_TERMS`), (N,) each.
        min_distance: (N,) minimum surface distance robot-human over the step (m; inf: no
            humans).
        obstacle_distance: (N,) the same robot-pillar (inf: no pillars).
        discomfort: (N,) whether 0 <= min_distance < the discomfort distance.
        human_commands: (N, H, 2) the velocities the humans were commanded in the step.
        failed: (N,) whether the scene's physics went wrong (event ``physics_error``).
        finished: the episodes that ended (`FinishedEpisodes`).
    """

    observation: dict
    final_observation: dict
    reward: np.ndarray
    discount: np.ndarray
    last: np.ndarray
    event: np.ndarray
    reward_terms: dict
    min_distance: np.ndarray
    obstacle_distance: np.ndarray
    discomfort: np.ndarray
    human_commands: np.ndarray
    failed: np.ndarray
    finished: FinishedEpisodes


class ScenePhysicsError(control.PhysicsError):
    """The physics of some scenes went wrong in a step; the other scenes stepped normally.

    The failed scenes' episodes ended there (event ``physics_error``) and they started their
    next cases, so the batch can go on stepping.

    Attributes:
        scenes: (k,) the failed scenes' indices.
        cases: (k,) the cases they were playing.
        messages: what went wrong in each, in the same order.
        result: the step's `BatchStep` (all scenes).
    """

    def __init__(self, scenes_, cases, messages, result):
        self.scenes = np.asarray(scenes_)
        self.cases = np.asarray(cases)
        self.messages = list(messages)
        self.result = result
        shown = "; ".join(f"scene {s} (case {c}): {m}" for s, c, m in
                          zip(self.scenes[:3], self.cases[:3], self.messages[:3], strict=True))
        more = f"; and {len(self.scenes) - 3} more" if len(self.scenes) > 3 else ""
        super().__init__(f"physics went wrong in {len(self.scenes)} of "
                         f"{len(result.reward)} scenes: {shown}{more}")


def _check_int(name: str, value, minimum: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an int, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value!r}")
    return int(value)


class Batch:
    """N scenes of one task configuration, stepped together in one process.

    Args:
        task_name: a name in `scr_mj.tasks.ALL_TASKS`.
        num_scenes: N >= 1.
        task_kwargs: the task's arguments, as for `scr_mj.tasks.load` (``dynamics``,
            ``human_num``, ``phase``, ``case``, ``random``, ``time_limit``, ...).
        threads: threads of `mujoco.batch` in dynamic mode (0: all CPUs); unused in kinematic
            mode (the compiled stages run on the calling thread).
        cases: (N,) the first case of each scene; default: scene i starts at case
            ``case + i`` (``case`` of `task_kwargs`, or, in phase ``train`` without one, drawn
            from the task's random state as the single task draws it). After an episode a
            scene plays its case + N (mod the phase's number of cases), unless
            `set_next_case` says otherwise.
        on_physics_error: what a step does when some scenes' physics went wrong: ``"raise"``
            a `ScenePhysicsError` once every scene has stepped (the failed ones reset), or
            ``"reset"`` them silently but for their ``physics_error`` event and `failed` flag.

    Raises:
        ValueError: on a bad argument (naming it), as the task's own checks do.
    """

    def __init__(self, task_name: str = "circle_crossing", num_scenes: int = 1,
                 task_kwargs=None, threads: int = 0, cases=None,
                 on_physics_error: str = "raise"):
        n = _check_int("num_scenes", num_scenes, 1)
        threads = _check_int("threads", threads, 0)
        if on_physics_error not in ON_PHYSICS_ERROR:
            raise ValueError(f"on_physics_error must be one of {ON_PHYSICS_ERROR}, got "
                             f"{on_physics_error!r}")
        env = _tasks.load(task_name, task_kwargs)  # validates the name and the arguments
        task = env.task
        model = env.physics.model.ptr
        self.task_name = task_name
        #: The `scr_mj.tasks.CrowdNavTask` holding the configuration (not stepped itself).
        self.task = task
        self.num_scenes = n
        self.threads = threads
        self.on_physics_error = on_physics_error
        self._spec_physics = env.physics
        self._reward_code = rewards.preset_code(task.reward_preset)
        self._case_count = scenes.CASE_COUNTS[task.phase]
        substeps = control.compute_n_steps(task.control_timestep, model.opt.timestep)
        # dm_control's Environment: the episode is over after this many steps.
        self._step_limit = task.time_limit / (model.opt.timestep * substeps)
        h = task.max_humans
        a = h + 1
        self._max_humans = h
        self._max_obstacles = task.max_obstacles
        self._num_obstacles = len(scenes.as_obstacles(task.scene_params.obstacles))
        m, m_max = self._num_obstacles, self._max_obstacles
        if task.dynamics == "dynamic":
            self._physics = DynamicPhysics(model, n, a, substeps, threads)
        else:
            self._physics = KinematicPhysics(model, n, a, substeps)
        # The human stage: the next velocity commands of every scene's humans (ORCA, or a
        # force model's crowd, whose forces the dynamic physics applies at every physics step).
        self._humans = _tasks.make_crowd(task.config, n, model)
        self._force_model = task.human_model != "orca"
        self._pushing = self._humans if getattr(self._humans, "drives_forces", False) else None
        self._human_commands = np.zeros((n, h, 2))
        # Per-scene episode constants (set at the scene's reset).
        self._goals = np.zeros((n, a, 2))
        self._radii = np.zeros((n, a))
        self._v_prefs = np.zeros((n, a))
        self._human_mask = np.zeros((n, h), dtype=bool)
        self._robot_constants = np.zeros((n, 5))
        self._obstacles = np.zeros((n, m, 3))
        self._obstacle_radii = np.zeros((n, 1 + m))
        self._observed_obstacles = np.zeros((n, m_max, 3))
        self._obstacle_mask = np.zeros((n, m_max), dtype=bool)
        # Per-scene episode state.
        self._arrival_times = np.full((n, h), np.nan)
        self._case = np.full(n, -1, dtype=np.int64)
        self._steps = np.zeros(n, dtype=np.int64)
        self._returns = np.zeros(n)
        self._rng = np.random.RandomState()
        self._next_case = self._first_cases(cases)
        self._observation: dict | None = None

    # -- cases ----------------------------------------------------------------------------
    def _first_cases(self, cases) -> np.ndarray:
        n = self.num_scenes
        if cases is None:
            first = self.task._take_case()  # the single task's first case (drawn in train)
            return (first + np.arange(n, dtype=np.int64)) % self._case_count
        try:
            given = np.asarray(cases)
        except (TypeError, ValueError):
            given = None
        if given is None or given.shape != (n,) or not np.issubdtype(given.dtype, np.integer):
            raise ValueError(f"cases must be {n} ints (a first case per scene), got "
                             f"{reprlib.repr(cases)}")
        for case in given.tolist():
            scenes.case_rng(self.task.phase, case)  # validates the range
        return given.astype(np.int64)

    def set_next_case(self, scene: int, case: int) -> None:
        """Makes scene `scene`'s next episode play case `case` of the task's phase.

        Raises:
            ValueError: for a scene index or case out of range.
        """
        scene = _check_int("scene", scene, 0)
        if scene >= self.num_scenes:
            raise ValueError(f"scene must be < num_scenes={self.num_scenes}, got {scene}")
        if isinstance(case, (bool, np.bool_)) or not isinstance(case, (int, np.integer)):
            raise ValueError(f"case must be an int, got {case!r}")
        scenes.case_rng(self.task.phase, int(case))  # validates the range
        self._next_case[scene] = int(case)

    @property
    def cases(self) -> np.ndarray:
        """(N,) the case each scene plays (-1 before the first reset)."""
        return self._case.copy()

    @property
    def next_cases(self) -> np.ndarray:
        """(N,) the case each scene plays after its current episode."""
        return self._next_case.copy()

    @property
    def steps(self) -> np.ndarray:
        """(N,) control steps each scene's episode has run."""
        return self._steps.copy()

    # -- specs ----------------------------------------------------------------------------
    def observation_spec(self):
        """The task's observation spec of one scene (a batch's arrays add a leading N)."""
        return self.task.observation_spec(self._spec_physics)

    def action_spec(self):
        """The task's action spec of one scene (actions are (N, 2))."""
        return self.task.action_spec(self._spec_physics)

    # -- episodes --------------------------------------------------------------------------
    def reset(self) -> dict:
        """Starts a new episode in every scene (each on its next case); returns the (N, ...)
        observations."""
        self._reset_scenes(np.arange(self.num_scenes))
        self._observation = self._observe()
        return _copy(self._observation)

    def _reset_scenes(self, ids: np.ndarray) -> None:
        """Starts the next episode of scenes `ids` (sorted indices)."""
        task = self.task
        drawn = []
        for scene in ids.tolist():
            case = int(self._next_case[scene])
            drawn.append(task.draw_scene(case, self._rng))
            self._case[scene] = case
            self._next_case[scene] = (case + self.num_scenes) % self._case_count
        if any(s.obstacle_num != self._num_obstacles for s in drawn):
            raise ValueError(f"a case drew a scene whose pillars differ from the batch's "
                             f"{self._num_obstacles}")
        arrays = rules.scene_arrays(drawn, self._max_humans, self._max_obstacles,
                                    task.scene_params.human_radius)
        self._goals[ids] = arrays.goals
        self._radii[ids] = arrays.radii
        self._v_prefs[ids] = arrays.v_prefs
        self._human_mask[ids] = arrays.human_mask
        self._robot_constants[ids] = arrays.robot_constants
        self._obstacles[ids] = arrays.obstacles
        self._obstacle_radii[ids] = arrays.obstacle_radii
        self._obstacle_mask[ids] = arrays.obstacle_mask
        self._observed_obstacles[ids] = 0.0
        self._observed_obstacles[ids, :self._num_obstacles] = arrays.obstacles
        if self._force_model:
            self._humans.set_scenes(ids, arrays.radii, arrays.v_prefs, arrays.goals,
                                    arrays.human_mask, arrays.obstacles,
                                    positions=arrays.positions)
            headings = self._humans.headings[ids]
        else:
            self._humans.set_scenes(ids, arrays.radii, arrays.v_prefs, arrays.goals,
                                    arrays.human_mask, arrays.obstacles)
            headings = None
        self._physics.reset(ids, arrays.positions, arrays.radii, arrays.goals,
                            arrays.model_obstacles, headings)
        self._human_commands[ids] = self._crowd_velocities(
            arrays.positions, np.zeros_like(arrays.positions), ids)
        self._arrival_times[ids] = np.nan
        self._steps[ids] = 0
        self._returns[ids] = 0.0

    def _observe(self, ids=None) -> dict:
        """The observations (N, ...) of every scene, or (k, ...) of scenes `ids`."""
        p = self._physics
        if ids is None:
            ids = slice(None)
        robot, human_states = rules.states(
            p.positions[ids], p.velocities[ids], self._radii[ids], self._human_mask[ids],
            self._robot_constants[ids])
        observation = {"robot": robot[:, 0], "humans": human_states,
                       "human_mask": self._human_mask[ids].copy(),
                       "time": p.time[ids].reshape(-1, 1).copy()}
        if self._max_obstacles:
            observation["obstacles"] = self._observed_obstacles[ids].copy()
            observation["obstacle_mask"] = self._obstacle_mask[ids].copy()
        return observation

    # -- stepping ---------------------------------------------------------------------------
    def _validated_actions(self, actions) -> np.ndarray:
        n = self.num_scenes
        try:
            a = np.array(actions, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"actions must be a numeric ({n}, 2) array (vx, vy in m/s per "
                             f"scene), got {reprlib.repr(actions)}") from None
        if a.shape != (n, 2):
            raise ValueError(f"actions must have shape ({n}, 2) (vx, vy in m/s per scene), got "
                             f"{a.shape}")
        bad = ~np.isfinite(a)
        if bad.any():
            scene = int(np.argwhere(bad)[0, 0])
            raise ValueError(f"actions must be finite: scene {scene} has {a[scene].tolist()}")
        return a

    def step(self, actions) -> BatchStep:
        """Advances every scene one control step.

        Args:
            actions: (N, 2) the robots' velocities (m/s), norms clipped to v_pref.

        Returns:
            A `BatchStep`; scenes whose episode ended have started their next one.

        Raises:
            ValueError: if the actions are not a finite (N, 2) array (nothing is stepped).
            RuntimeError: before the first `reset`.
            ScenePhysicsError: with ``on_physics_error="raise"``, if some scenes' physics went
                wrong (after every scene stepped; see the class).
        """
        if self._observation is None:
            raise RuntimeError("call reset() before step()")
        robot_commands = self._validated_actions(actions)
        n = self.num_scenes
        task = self.task
        p = self._physics
        rules.clip_speeds(robot_commands, self._v_prefs[:, 0])
        commands = np.empty((n, self._max_humans + 1, 2))
        commands[:, 0] = robot_commands
        commands[:, 1:] = self._human_commands
        speeds_before = rules.speeds(p.velocities[:, 0])
        paths, failures = p.step(commands, self._pushing)
        out = rules.step_outcomes(
            paths, self._radii, self._human_mask, self._obstacles, self._obstacle_radii,
            self._goals, self._arrival_times, p.time, task.time_limit, speeds_before,
            task.control_timestep, self._reward_code, task.reward_params)
        human_commands = self._human_commands
        self._human_commands = self._human_stage()
        failed = failures.mask
        event, reward = out.event, out.reward
        if failed.any():
            event[failed] = PHYSICS_ERROR
            reward[failed] = 0.0
            out.reward_terms[failed] = 0.0
        self._steps += 1
        self._returns += reward
        terminal = (event == rules.COLLISION) | (event == rules.SUCCESS)
        at_limit = self._steps >= self._step_limit
        last = terminal | at_limit | failed
        discount = np.where(terminal & ~at_limit, 0.0, 1.0)
        final = self._observe()
        if failed.any():
            for key, value in self._observation.items():
                final[key][failed] = value[failed]
        ended = np.flatnonzero(last)
        finished = FinishedEpisodes(
            scenes=ended, cases=self._case[ended], events=event[ended],
            returns=self._returns[ended], lengths=self._steps[ended])
        observation = _copy(final)
        if len(ended):
            self._reset_scenes(ended)
            for key, value in self._observe(ended).items():
                observation[key][ended] = value
        self._observation = observation
        terms = out.reward_terms
        result = BatchStep(
            observation=_copy(observation), final_observation=final, reward=reward,
            discount=discount, last=last, event=event,
            reward_terms={"goal": terms[:, 0], "collision": terms[:, 1],
                          "discomfort": terms[:, 2]},
            min_distance=out.min_distance, obstacle_distance=out.obstacle_distance,
            discomfort=out.discomfort, human_commands=human_commands, failed=failed,
            finished=finished)
        if failed.any() and self.on_physics_error == "raise":
            bad = np.flatnonzero(failed)
            raise ScenePhysicsError(bad, finished.cases[np.isin(ended, bad)],
                                    [failures.messages[int(i)] for i in bad], result)
        return result

    def _human_stage(self) -> np.ndarray:
        """(N, H, 2) the humans' velocity commands for the next step, from the agents' state
        after this one (ORCA from each human's own view, every scene in one call)."""
        p = self._physics
        return self._crowd_velocities(p.positions, p.velocities)

    def _crowd_velocities(self, positions, velocities, ids=None) -> np.ndarray:
        """The crowd's velocities from (N or k, 1 + H, 2) agent states (of scenes `ids`)
        under the task's reaction to the robot, as the single task computes them."""
        task = self.task
        reaction = reactions.crowd_reaction(task.human_reaction, task.reaction_params,
                                            positions, velocities)
        return self._humans.velocities(positions, velocities, ids=ids, reaction=reaction)

    # -- look-ahead -------------------------------------------------------------------------
    def lookahead(self, robot_velocities) -> _tasks.Lookahead:
        """Predicts one control step of every scene for K candidate robot velocities, without
        stepping, as the single task's `lookahead` does for each scene.

        Args:
            robot_velocities: (K, 2) candidates shared by every scene, or (N, K, 2) (m/s).

        Returns:
            A `scr_mj.tasks.Lookahead` whose arrays have a leading scene axis: human_states
            (N, H, 5), human_mask (N, H), robot_states (N, K, 9), rewards, dones, events and
            min_distances (N, K).

        Raises:
            ValueError: if the candidates are not finite (K, 2) or (N, K, 2) arrays.
        """
        if self._observation is None:
            raise RuntimeError("call reset() before lookahead()")
        n = self.num_scenes
        try:
            a = np.array(robot_velocities, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"robot_velocities must be a numeric (K, 2) or ({n}, K, 2) array, "
                             f"got {reprlib.repr(robot_velocities)}") from None
        if a.ndim == 2 and a.shape[1] == 2:
            a = np.broadcast_to(a, (n, *a.shape)).copy()
        if a.ndim != 3 or a.shape[0] != n or a.shape[2] != 2:
            raise ValueError(f"robot_velocities must have shape (K, 2) or ({n}, K, 2), got "
                             f"{a.shape}")
        if not np.isfinite(a).all():
            scene = int(np.argwhere(~np.isfinite(a))[0, 0])
            raise ValueError(f"robot_velocities must be finite (scene {scene} has a "
                             f"non-finite candidate)")
        task, p = self.task, self._physics
        out = rules.lookahead(
            a, p.positions, p.velocities[:, 0], self._human_commands, self._radii,
            self._human_mask, self._obstacles, self._obstacle_radii, self._robot_constants,
            p.time, task.time_limit, task.control_timestep, self._reward_code,
            task.reward_params)
        return _tasks.Lookahead(
            human_states=out.human_states, human_mask=self._human_mask.copy(),
            robot_states=out.robot_states, rewards=out.rewards, dones=out.dones,
            events=out.events, min_distances=out.min_distances)

    # -- inspection -------------------------------------------------------------------------
    @property
    def human_commands(self) -> np.ndarray:
        """(N, H, 2) the velocities the humans will be commanded on the next step."""
        return self._human_commands.copy()

    @property
    def human_arrival_times(self) -> np.ndarray:
        """(N, H) first arrival times of the humans in the current episodes (NaN: not yet, or
        not in the scene)."""
        return self._arrival_times.copy()


def _copy(observation: dict) -> dict:
    return {key: value.copy() for key, value in observation.items()}
