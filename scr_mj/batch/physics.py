"""The physics stage of the batched simulator: N arenas advanced through one control step.

Two backends with one interface (`positions`, `velocities`, `time`, `reset`, `step`):

* `DynamicPhysics`: the N scenes are N simulations of the task's MuJoCo model on
  `mujoco.batch.Batch` (a thread pool inside MuJoCo; bit-identical to stepping one MjData per
  scene). Per-scene model values (agent radii, pillar placement, goal markers) are the
  batch's per-simulation model fields.
* `KinematicPhysics`: what MuJoCo's step of the kinematic arena computes, on arrays: the task
  sets every joint velocity to its command, the unlimited servo holds it exactly, contacts are
  off, so each physics step is ``p += v * dt`` and ``time += dt`` (bit for bit MuJoCo's
  result while the commands are within the servos' control range; a scene whose commands are
  not is reported as failed rather than stepped differently).

`step` returns the agents' positions at the start and after every physics substep, which the
task's rules need for the minimum distance over the whole step, and which scenes failed.

With force-model humans (`scr_mj.social_force.crowd.ForceCrowd` in dynamic mode) `step` takes
the crowd and sets the humans' motor controls from the current state before every physics
step, as the single task's `Physics.step` does: the batch is then stepped one physics step at
a time.
"""

from __future__ import annotations

import types

import mujoco
import mujoco.batch as mjb
import numpy as np

from scr_mj import arena


def _slice(indices) -> slice:
    """The slice of consecutive `indices` (the arena's agent joints and actuators are)."""
    indices = np.asarray(indices)
    if not (len(indices) and np.all(np.diff(indices) == 1)):
        raise ValueError(f"agent joints/actuators are not consecutive: {indices.tolist()}")
    return slice(int(indices[0]), int(indices[-1]) + 1)


def _index(indices):
    """A slice for consecutive `indices`, else the index array (the headed humans' yaw
    joints sit between their slide joints)."""
    indices = np.asarray(indices)
    if len(indices) and np.all(np.diff(indices) == 1):
        return slice(int(indices[0]), int(indices[-1]) + 1)
    return indices


class StepFailures:
    """Scenes whose physics went wrong in a step: a bool (N,) mask and a message each."""

    def __init__(self, num_scenes: int):
        self.mask = np.zeros(num_scenes, dtype=bool)
        self.messages: dict[int, str] = {}

    def add(self, scene: int, message: str) -> None:
        if not self.mask[scene]:
            self.mask[scene] = True
            self.messages[int(scene)] = message


class KinematicPhysics:
    """N kinematic arenas: velocities held exactly, ``p += v * dt`` per physics step.

    Args:
        model: the task's compiled kinematic arena (`mujoco.MjModel`): its timestep and its
            agent actuators' control ranges.
        num_scenes: N.
        num_agents: A = 1 + H agents per scene.
        substeps: physics steps per control step.
    """

    def __init__(self, model: mujoco.MjModel, num_scenes: int, num_agents: int, substeps: int):
        n, a = num_scenes, num_agents
        layout = arena.agent_elements(model)
        self.timestep = float(model.opt.timestep)
        self.substeps = int(substeps)
        ctrl_range = model.actuator_ctrlrange[layout["ctrl"]].reshape(a, 2, 2)
        self._ctrl_low = np.ascontiguousarray(ctrl_range[..., 0])
        self._ctrl_high = np.ascontiguousarray(ctrl_range[..., 1])
        self.positions = np.zeros((n, a, 2))
        self.velocities = np.zeros((n, a, 2))
        self.time = np.zeros(n)
        self._paths = np.empty((n, self.substeps + 1, a, 2))

    def reset(self, ids, positions, radii, goals, obstacles, headings=None) -> None:
        """Starts scenes `ids` at rest at `positions` (k, A, 2) at time 0 (`radii`, `goals`,
        `obstacles` and `headings` are the dynamic backend's model values; kinematics needs
        none)."""
        self.positions[ids] = positions
        self.velocities[ids] = 0.0
        self.time[ids] = 0.0

    def step(self, commands: np.ndarray, crowd=None) -> tuple[np.ndarray, StepFailures]:
        """Advances every scene one control step at velocity commands (N, A, 2); returns the
        (N, S + 1, A, 2) positions along the step and the failures (`crowd`: unused, the
        kinematic humans move at their commands)."""
        failures = StepFailures(len(commands))
        outside = ((commands < self._ctrl_low) | (commands > self._ctrl_high)).any(axis=(1, 2))
        for scene in np.flatnonzero(outside):
            failures.add(scene, f"a velocity command {commands[scene].tolist()} is outside the "
                                f"servos' control range: the kinematic arena would not hold it")
        paths = self._paths
        paths[:, 0] = self.positions
        self.velocities[:] = commands
        for k in range(self.substeps):
            self.positions += commands * self.timestep
            self.time += self.timestep
            paths[:, k + 1] = self.positions
        return paths, failures


class DynamicPhysics:
    """N dynamic arenas as the simulations of one `mujoco.batch.Batch`.

    Args:
        model: the task's compiled arena (`mujoco.MjModel`, its timestep set); the batch runs
            copies of it.
        num_scenes: N.
        num_agents: A = 1 + H agents per scene.
        substeps: physics steps per control step.
        threads: the batch's threads (0: all CPUs).
    """

    def __init__(self, model: mujoco.MjModel, num_scenes: int, num_agents: int, substeps: int,
                 threads: int):
        n, a = num_scenes, num_agents
        layout = arena.agent_elements(model)
        self.substeps = int(substeps)
        self.mj = mjb.Batch(model, n, threads)
        qpos, qvel = self.mj.bind("qpos"), self.mj.bind("qvel")
        q = _index(layout["qpos"])
        self._q = q
        self._qv = _index(layout["qvel"])
        # Consecutive joints: views of the state rows; the headed humans' (yaw joints between
        # their slides): copies, refreshed after every change of the state.
        self._views = isinstance(q, slice) and isinstance(self._qv, slice)
        self.positions = qpos[:, q].reshape(n, a, 2)
        self.velocities = qvel[:, self._qv].reshape(n, a, 2)
        if self._views and not (np.shares_memory(self.positions, qpos)
                                and np.shares_memory(self.velocities, qvel)):
            raise ValueError("the agents' joints are not the model's consecutive joints")
        self._yaw_q, self._yaw_v = layout["yaw_qpos"], layout["yaw_qvel"]
        self._qpos, self._qvel = qpos, qvel
        self._ctrl = self.mj.bind("ctrl")
        self._c = _index(layout["ctrl"])
        self._bound = None  # the crowd bound to the simulations' arrays
        self.time = self.mj.bind("time")
        # Per-scene model values: the fields the single task's Physics writes at a reset.
        self._fields = {name: self.mj.expand(name) for name in
                        ("geom_size", "geom_rbound", "geom_aabb", "body_pos", "site_pos")}
        self._layout = layout
        # A simulation is its state row: the row of a reset simulation starts a scene (as
        # Batch.reset would, without its per-call cost).
        self.mj.reset(np.array([0]), stage=mujoco.mjtStage.mjSTAGE_NONE)
        self._reset_row = self.mj.state[0].copy()
        self._record = {"qpos": np.empty((n, self.substeps, model.nq))}
        self._record_one = {"qpos": np.empty((n, 1, model.nq))}
        self._paths = np.empty((n, self.substeps + 1, a, 2))

    def _sync(self) -> None:
        """Refreshes the agents' position and velocity copies from the state rows."""
        if not self._views:
            n = len(self.positions)
            self.positions[:] = self._qpos[:, self._q].reshape(n, -1, 2)
            self.velocities[:] = self._qvel[:, self._qv].reshape(n, -1, 2)

    def reset(self, ids, positions, radii, goals, obstacles, headings=None) -> None:
        """Starts scenes `ids` (sorted) at rest at `positions` (k, A, 2), time 0, with agent
        `radii` (k, A), goal markers `goals` (k, A, 2) and pillars `obstacles` (k, M_max, 3) in
        their models; `headings` (k, H): the headed humans' start yaw angles."""
        ids = np.asarray(ids)
        f, layout = self._fields, self._layout
        # The scenes' rows of the per-simulation model fields, written as the single task
        # writes its model, then stored back.
        model = types.SimpleNamespace(**{name: value[ids] for name, value in f.items()})
        arena.place_obstacles(model, layout["obstacle_bodies"], layout["obstacle_geoms"],
                              obstacles)
        arena.set_agent_radii(model, layout["geoms"], radii)
        model.site_pos[:, layout["sites"], :2] = goals
        for name, value in f.items():
            value[ids] = getattr(model, name)
        self.mj.state[ids] = self._reset_row
        if self._views:
            self._qpos[ids, self._q] = np.asarray(positions).reshape(len(ids), -1)
        else:
            self._qpos[np.ix_(ids, self._q)] = np.asarray(positions).reshape(len(ids), -1)
        if headings is not None and len(self._yaw_q):
            self._qpos[np.ix_(ids, self._yaw_q)] = headings
        self._sync()

    def step(self, commands: np.ndarray, crowd=None) -> tuple[np.ndarray, StepFailures]:
        """Advances every scene one control step with servo commands (N, A, 2); returns the
        (N, S + 1, A, 2) positions along the step and the failures (scenes where MuJoCo raised,
        which kept their state, or whose warning counters rose, which stopped there).

        `crowd`: a force-model crowd whose ``controls`` set the humans' motors before every
        physics step (None: the commands hold for the whole step)."""
        n = len(commands)
        failures = StepFailures(n)
        self._ctrl[:, self._c] = commands.reshape(n, -1)
        paths = self._paths
        paths[:, 0] = self.positions
        warnings = self.mj.warning[:, :, 1].copy()
        try:
            if crowd is None:
                self.mj.rollout(self.substeps, record=("qpos",), out=self._record)
            else:
                self._force_steps(crowd)
        except mjb.SimulationError as error:
            for scene in error.ids:
                failures.add(scene, f"MuJoCo raised: {self.mj.error(int(scene))}")
        self._sync()
        risen = self.mj.warning[:, :, 1] > warnings
        for scene in np.flatnonzero(risen.any(axis=1)):
            names = [mujoco.mjtWarning(w).name for w in np.flatnonzero(risen[scene])]
            failures.add(scene, f"MuJoCo warning {', '.join(names)} at t="
                                f"{self.time[scene]:.3f} s")
        paths[:, 1:] = self._record["qpos"][:, :, self._q].reshape(paths[:, 1:].shape)
        return paths, failures

    def _force_steps(self, crowd) -> None:
        """The control step one physics step at a time, the humans' motors set before each
        from the crowd's forces at the current state (recording qpos as `rollout` does)."""
        if self._bound is not crowd:
            layout = self._layout
            crowd.bind(self._qpos, self._qvel, self._ctrl, layout["qpos"], layout["qvel"],
                       layout["ctrl"][2:], layout["yaw_qpos"], layout["yaw_qvel"],
                       layout["yaw_ctrl"])
            self._bound = crowd
        record, one = self._record["qpos"], self._record_one
        for k in range(self.substeps):
            crowd.push()
            self.mj.rollout(1, record=("qpos",), out=one)
            record[:, k] = one["qpos"][:, 0]

    def model(self, scene: int) -> mujoco.MjModel:
        """A copy of scene `scene`'s model (its radii, pillars and goal markers), e.g. to
        render it with the state of `data`."""
        return self.mj.get_model(scene)

    def data(self, scene: int) -> mujoco.MjData:
        """Scene `scene`'s state as an MjData (derived fields computed by mj_forward)."""
        model = self.model(scene)
        data = self.mj.get_data(scene, mujoco.MjData(model))
        mujoco.mj_forward(model, data)
        return data
