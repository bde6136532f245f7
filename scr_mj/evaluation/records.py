"""What an evaluation keeps of an episode: every control step's states, action and outcome."""

from __future__ import annotations

import dataclasses

import numpy as np

from scr_mj import state

OUTCOMES = ("success", "collision", "timeout")


@dataclasses.dataclass
class EpisodeRecord:
    """One episode, sampled at the control steps (T steps, T + 1 instants).

    Attributes:
        case: the case index in its phase (None for a hand-made scene).
        dt: control step (s).
        robot_radius: robot disc radius (m).
        robot_v_pref: robot preferred speed (m/s); the discount is 0.9 per dt * v_pref.
        human_radii: (H,) radii of the humans in the scene.
        robot_states: (T + 1, 9) the robot rows of the observations (px, py, vx, vy, radius,
            gx, gy, v_pref, theta; velocities are the physical ones, from the joints).
        human_states: (T + 1, H, 5) the rows of the humans in the scene (px, py, vx, vy, r).
        actions: (T, 2) robot velocity commands (after the task's clipping to v_pref).
        min_distances: (T,) minimum surface distance robot-human over each step (m).
        rewards: (T,) rewards.
        events: (T,) the step events (`scr_mj.tasks.EVENTS`).
        outcome: "success", "collision" or "timeout".
        human_arrival_times: (H,) first time each human was within its radius of its goal,
            counted from the episode start, including the continuation after a success (NaN:
            never, within the cap).
        human_time_continued: whether the humans were run on after the robot's success.
        obstacle_distances: (T,) minimum surface distance robot-obstacle over each step (m;
            inf without obstacles); None in records from before obstacles existed.
        obstacles: (M, 3) the scene's static obstacles (x, y, radius); None on tasks
            without obstacles.
    """

    case: int | None
    dt: float
    robot_radius: float
    robot_v_pref: float
    human_radii: np.ndarray
    robot_states: np.ndarray
    human_states: np.ndarray
    actions: np.ndarray
    min_distances: np.ndarray
    rewards: np.ndarray
    events: list
    outcome: str
    human_arrival_times: np.ndarray
    human_time_continued: bool = False
    obstacle_distances: np.ndarray | None = None
    obstacles: np.ndarray | None = None

    @property
    def robot_positions(self) -> np.ndarray:
        return self.robot_states[:, 0:2]

    @property
    def robot_velocities(self) -> np.ndarray:
        return self.robot_states[:, 2:4]

    @property
    def human_positions(self) -> np.ndarray:
        return self.human_states[..., 0:2]

    @property
    def human_velocities(self) -> np.ndarray:
        return self.human_states[..., 2:4]

    @property
    def num_steps(self) -> int:
        return len(self.rewards)

    @property
    def nav_time(self) -> float:
        """Episode duration (s): the robot's navigation time when it succeeded."""
        return self.num_steps * self.dt

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The record as arrays (for ``np.savez``)."""
        out = {}
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            out[field.name] = np.asarray(-1 if value is None else value)
        return out


class EpisodeRecorder:
    """Collects an `EpisodeRecord` from an environment, step by step."""

    def __init__(self, env, first_observation):
        task = env.task
        mask = first_observation["human_mask"]
        self._mask = mask.copy()
        self.case = task.case
        self.dt = env.control_timestep()
        self.robot_radius = float(first_observation["robot"][4])
        self.robot_v_pref = float(first_observation["robot"][7])
        self.human_radii = first_observation["humans"][mask, 4].copy()
        self.obstacles = state.observed_obstacles(first_observation)
        self._robot = [first_observation["robot"].copy()]
        self._humans = [first_observation["humans"][mask].copy()]
        self._actions, self._min_distances, self._rewards, self._events = [], [], [], []
        self._obstacle_distances = []

    def add(self, action, timestep, step_info) -> None:
        """Adds one control step: the (clipped) action, the new timestep and the task's info."""
        obs = timestep.observation
        self._robot.append(obs["robot"].copy())
        self._humans.append(obs["humans"][self._mask].copy())
        self._actions.append(np.asarray(action, dtype=float))
        self._min_distances.append(step_info.min_distance)
        self._obstacle_distances.append(step_info.obstacle_distance)
        self._rewards.append(timestep.reward)
        self._events.append(step_info.event)

    def finish(self, outcome: str, human_arrival_times, continued: bool) -> EpisodeRecord:
        if outcome not in OUTCOMES:
            raise ValueError(f"outcome must be one of {OUTCOMES}, got {outcome!r}")
        return EpisodeRecord(
            case=self.case, dt=self.dt, robot_radius=self.robot_radius,
            robot_v_pref=self.robot_v_pref, human_radii=self.human_radii,
            robot_states=np.array(self._robot),
            human_states=np.array(self._humans).reshape(len(self._humans), -1, 5),
            actions=np.array(self._actions).reshape(-1, 2),
            min_distances=np.array(self._min_distances, dtype=float),
            rewards=np.array(self._rewards, dtype=float), events=list(self._events),
            outcome=outcome, human_arrival_times=np.asarray(human_arrival_times, float),
            human_time_continued=continued,
            obstacle_distances=np.array(self._obstacle_distances, dtype=float),
            obstacles=self.obstacles,
        )
