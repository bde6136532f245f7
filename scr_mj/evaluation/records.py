"""What an evaluation keeps of an episode: every control step's states, action and outcome."""

from __future__ import annotations

import dataclasses

import numpy as np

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
        robot_positions: (T + 1, 2) robot positions.
        robot_velocities: (T + 1, 2) robot velocities (the physical ones, from the joints).
        human_positions: (T + 1, H, 2) human positions.
        human_velocities: (T + 1, H, 2) human velocities.
        actions: (T, 2) robot velocity commands (after the task's clipping to v_pref).
        min_distances: (T,) minimum surface distance robot-human over each step (m).
        rewards: (T,) rewards.
        events: (T,) the step events (`scr_mj.tasks.EVENTS`).
        outcome: "success", "collision" or "timeout".
        human_arrival_times: (H,) first time each human was within its radius of its goal,
            counted from the episode start, including the continuation after a success (NaN:
            never, within the cap).
        human_time_continued: whether the humans were run on after the robot's success.
    """

    case: int | None
    dt: float
    robot_radius: float
    robot_v_pref: float
    human_radii: np.ndarray
    robot_positions: np.ndarray
    robot_velocities: np.ndarray
    human_positions: np.ndarray
    human_velocities: np.ndarray
    actions: np.ndarray
    min_distances: np.ndarray
    rewards: np.ndarray
    events: list
    outcome: str
    human_arrival_times: np.ndarray
    human_time_continued: bool = False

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
        self._robot = [first_observation["robot"][0:4].copy()]
        self._humans = [first_observation["humans"][mask, 0:4].copy()]
        self._actions, self._min_distances, self._rewards, self._events = [], [], [], []

    def add(self, action, timestep, step_info) -> None:
        """Adds one control step: the (clipped) action, the new timestep and the task's info."""
        obs = timestep.observation
        self._robot.append(obs["robot"][0:4].copy())
        self._humans.append(obs["humans"][self._mask, 0:4].copy())
        self._actions.append(np.asarray(action, dtype=float))
        self._min_distances.append(step_info.min_distance)
        self._rewards.append(timestep.reward)
        self._events.append(step_info.event)

    def finish(self, outcome: str, human_arrival_times, continued: bool) -> EpisodeRecord:
        if outcome not in OUTCOMES:
            raise ValueError(f"outcome must be one of {OUTCOMES}, got {outcome!r}")
        robot = np.array(self._robot)
        humans = np.array(self._humans).reshape(len(self._humans), -1, 4)
        return EpisodeRecord(
            case=self.case, dt=self.dt, robot_radius=self.robot_radius,
            robot_v_pref=self.robot_v_pref, human_radii=self.human_radii,
            robot_positions=robot[:, 0:2], robot_velocities=robot[:, 2:4],
            human_positions=humans[..., 0:2], human_velocities=humans[..., 2:4],
            actions=np.array(self._actions).reshape(-1, 2),
            min_distances=np.array(self._min_distances, dtype=float),
            rewards=np.array(self._rewards, dtype=float), events=list(self._events),
            outcome=outcome, human_arrival_times=np.asarray(human_arrival_times, float),
            human_time_continued=continued,
        )
