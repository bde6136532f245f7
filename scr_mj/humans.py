"""How the simulated humans choose their velocity: ORCA from each human's own view.

As in CrowdNav (``crowd_sim/envs/policy/orca.py``), every human runs RVO2 with itself and the
agents it observes: itself with radius ``r + 0.01``, max speed ``v_pref``, its current velocity
and, as preferred velocity, the vector to its goal capped at unit norm (1 m/s, not v_pref);
every observed agent with radius ``r + 0.01`` and its current velocity. Parameters: neighbour
distance 10 m, 10 neighbours, time horizon 5 s, time step 0.25 s. A human that has arrived keeps
running ORCA with a preferred velocity that shrinks to zero: it hovers at its goal and still
dodges. Because an agent's ORCA velocity depends only on its own parameters and the others'
positions, velocities and radii, all these per-human problems are one `orca` call with a
neighbour mask (who sees whom; the robot only when it is visible). Static pillars, where a
task has them, are avoided by everyone with all of the responsibility (`scr_mj.orca`). A
reaction to the robot (`scr_mj.reactions`) changes, per step and human, whether it sees the
robot, its preferred velocity, its speeds and its own radius (`OrcaCrowd.velocities`).
"""

from __future__ import annotations

import math

import numpy as np

from scr_mj.jit import njit
from scr_mj.orca import _orca_kernel

#: CrowdNav inflates every radius by 1 cm in the humans' ORCA simulations.
ORCA_RADIUS_MARGIN = 0.01
#: ORCA parameters of CrowdNav's humans.
NEIGHBOR_DIST = 10.0
MAX_NEIGHBORS = 10
TIME_HORIZON = 5.0


@njit
def _crowd_velocities(positions, velocities, goals, radii, own_radii, max_speeds, pref_caps,
                      stop, neighbor_mask, active, time_step, pref, out, lp3, obstacles,
                      commands):
    """Fills `commands` (B, H, 2) with the humans' ORCA velocities of B scenes; arrays as in
    `OrcaCrowd`, (B, H) `pref_caps` (the preferred speed's cap) and `stop` (preferred velocity
    zero), scratch `pref`, `out` (B, 1 + H, 2) and `lp3` (B, 1 + H)."""
    for b in range(positions.shape[0]):
        for i in range(positions.shape[1]):
            # Preferred velocity: the vector to the goal, capped at unit norm (CrowdNav caps it
            # at 1 m/s whatever v_pref is), times a reaction's speed factor.
            dx = goals[b, i, 0] - positions[b, i, 0]
            dy = goals[b, i, 1] - positions[b, i, 1]
            cap = 1.0 if i == 0 else pref_caps[b, i - 1]
            dist = math.hypot(dx, dy)
            if dist > cap:
                dx = dx / dist * cap
                dy = dy / dist * cap
            if i > 0 and stop[b, i - 1]:
                dx = 0.0
                dy = 0.0
            pref[b, i, 0] = dx
            pref[b, i, 1] = dy
    _orca_kernel(positions, velocities, radii, own_radii, pref, max_speeds, neighbor_mask, True,
                 time_step, NEIGHBOR_DIST, MAX_NEIGHBORS, TIME_HORIZON, out, lp3, obstacles)
    for b in range(commands.shape[0]):
        for h in range(commands.shape[1]):
            for k in range(2):
                commands[b, h, k] = out[b, h + 1, k] if active[b, h] else 0.0


def _check_precision(precision: str):
    if precision not in ("float64", "float32"):
        raise ValueError(f"orca_precision must be 'float64' or 'float32', got {precision!r}")
    return np.float32 if precision == "float32" else np.float64


class OrcaCrowd:
    """ORCA velocities of the humans of B scenes, robot in row 0 of every scene's arrays.

    The human-command stage of a step: from the agents' current positions and velocities, the
    velocity each human is commanded next. The robot's own row (it sees every human) is
    solved too, see `robot_velocities`. Scenes are set with `set_scenes` (at their resets).

    Args:
        num_scenes: B.
        num_humans: H, human slots per scene.
        robot_visible: whether humans take the robot into account.
        time_step: the control step (s).
        precision: ``"float64"``, or ``"float32"`` to compute exactly as RVO2 (and so
            CrowdNav) does, rounding included.
        num_obstacles: M, static discs (x, y, radius) per scene that everyone avoids
            (`scr_mj.orca`), with the same 1 cm margin as the agents.
    """

    def __init__(self, num_scenes: int, num_humans: int, robot_visible: bool,
                 time_step: float, precision: str = "float64", num_obstacles: int = 0):
        self._dtype = _check_precision(precision)
        b, n = int(num_scenes), int(num_humans) + 1
        self.robot_visible = bool(robot_visible)
        self.active = np.zeros((b, n - 1), dtype=bool)
        self.neighbor_mask = np.zeros((b, n, n), dtype=bool)
        self._radii = np.zeros((b, n))
        self._max_speeds = np.zeros((b, n))
        self._goals = np.zeros((b, n, 2))
        self._time_step = float(time_step)
        self._pref = np.empty((b, n, 2))
        self._out = np.zeros((b, n, 2))
        self._lp3 = np.empty((b, n), dtype=np.bool_)
        self._obstacles = np.zeros((b, int(num_obstacles), 3))
        self._ones = np.ones((b, n - 1))  # no reaction: speed caps 1, nobody stops
        self._no_stop = np.zeros((b, n - 1), dtype=bool)

    def set_scenes(self, ids, radii, v_prefs, goals, active, obstacles=None) -> None:
        """Sets the agents of scenes `ids` (k indices) for their new episodes.

        Args:
            radii: (k, 1 + H) true disc radii of robot and humans.
            v_prefs: (k, 1 + H) preferred speeds (the humans' ORCA max speed).
            goals: (k, 1 + H, 2) goals (the robot's row: its own ORCA's goal).
            active: (k, H) bool, which humans are in the scene (others are ignored and
                get 0).
            obstacles: (k, M, 3) static discs, or None for none.
        """
        active = np.asarray(active, dtype=bool)
        agents = np.concatenate([np.ones((len(active), 1), dtype=bool), active], axis=1)
        sees = agents[:, :, None] & agents[:, None, :]
        sees[:, 1:, 0] &= self.robot_visible
        diagonal = np.arange(agents.shape[1])
        sees[:, diagonal, diagonal] = False
        self.active[ids] = active
        self.neighbor_mask[ids] = sees
        self._radii[ids] = np.asarray(radii, dtype=float) + ORCA_RADIUS_MARGIN
        # Row 0 is the robot's own ORCA towards its goal: `robot_velocities`, used to run the
        # humans on after the episode (CrowdNav's human-time continuation moves it by ORCA).
        self._max_speeds[ids] = v_prefs
        self._goals[ids] = goals
        if self._obstacles.shape[1]:
            obstacles = np.array(obstacles, dtype=float)
            obstacles[..., 2] += ORCA_RADIUS_MARGIN
            self._obstacles[ids] = obstacles

    def velocities(self, positions: np.ndarray, velocities: np.ndarray, ids=None,
                   reaction=None) -> np.ndarray:
        """(B, H, 2) new velocities of the humans from (B, 1 + H, 2) agent states (or, with
        `ids`, (k, H, 2) of those k scenes from their (k, 1 + H, 2) states).

        Args:
            positions, velocities: the agents' states, robot in row 0.
            ids: the scenes of the rows, or None for all.
            reaction: the humans' reaction to the robot this step (a
                `scr_mj.reactions.ReactionArrays`, or any object with its four (B, H) or (k, H)
                fields), or None for the crowd's `robot_visible` alone. ``sees_robot`` decides
                whether the human sees the robot (instead of `robot_visible`); ``stop`` makes
                its preferred velocity zero (ORCA still dodges); ``speed_scale`` multiplies
                its preferred-speed cap and its max speed; ``space_scale`` multiplies the
                radius the human uses for itself (ORCA has one own radius per agent, in every
                pair; see docs/human-models.md).
        """
        # The kernel computes in the dtype of the positions (see scr_mj.orca).
        positions = np.ascontiguousarray(positions, dtype=self._dtype)
        velocities = np.ascontiguousarray(velocities, dtype=float)
        if ids is None:
            arrays = (self._goals, self._radii, self._max_speeds, self.neighbor_mask,
                      self.active, self._pref, self._out, self._lp3, self._obstacles)
        else:
            arrays = (self._goals[ids], self._radii[ids], self._max_speeds[ids],
                      self.neighbor_mask[ids], self.active[ids], self._pref[ids],
                      np.empty((len(positions), *self._out.shape[1:])), self._lp3[ids],
                      self._obstacles[ids])
        goals, radii, max_speeds, mask, active, pref, out, lp3, obstacles = arrays
        own_radii = radii
        if reaction is None:
            caps = self._ones if ids is None else self._ones[ids]
            stop = self._no_stop if ids is None else self._no_stop[ids]
        else:
            shape = active.shape
            sees = np.broadcast_to(np.asarray(reaction.sees_robot, dtype=bool), shape)
            stop = np.ascontiguousarray(np.broadcast_to(
                np.asarray(reaction.stop, dtype=bool), shape))
            caps = np.ascontiguousarray(np.broadcast_to(
                np.asarray(reaction.speed_scale, dtype=float), shape))
            space = np.broadcast_to(np.asarray(reaction.space_scale, dtype=float), shape)
            mask = mask.copy()
            mask[:, 1:, 0] = active & sees
            max_speeds = max_speeds.copy()
            max_speeds[:, 1:] *= caps
            own_radii = radii.copy()
            own_radii[:, 1:] *= space
        commands = np.empty((len(positions), self.active.shape[1], 2))
        _crowd_velocities(positions, velocities, goals, radii, own_radii, max_speeds, caps,
                          stop, mask, active, self._time_step, pref, out, lp3, obstacles,
                          commands)
        if ids is not None:
            self._out[ids] = out
        return commands

    @property
    def robot_velocities(self) -> np.ndarray:
        """(B, 2) each robot's ORCA velocity towards its goal from the last `velocities` call
        on its scene, seeing every human."""
        return self._out[:, 0].copy()


class HumanCrowdPolicy:
    """ORCA velocities of the humans of one scene (`OrcaCrowd` of one scene).

    Args:
        radii: (1 + H,) true disc radii of robot and humans.
        v_prefs: (1 + H,) preferred speeds (the humans' ORCA max speed).
        goals: (1 + H, 2) goals (the robot's row: its own ORCA's goal).
        active: (H,) bool, which humans are in the scene (others are ignored and get 0).
        robot_visible: whether humans take the robot into account.
        time_step: the control step (s).
        precision: ``"float64"``, or ``"float32"`` to compute exactly as RVO2 (and so
            CrowdNav) does, rounding included.
        obstacles: (M, 3) static discs (x, y, radius) everyone avoids (`scr_mj.orca`), with
            the same 1 cm margin as the agents; None: none.
    """

    def __init__(self, radii, v_prefs, goals, active, robot_visible: bool, time_step: float,
                 precision: str = "float64", obstacles=None):
        obstacles = np.zeros((0, 3)) if obstacles is None else np.asarray(obstacles, float)
        self.active = np.asarray(active, dtype=bool)
        self._crowd = OrcaCrowd(1, len(self.active), robot_visible, time_step, precision,
                                num_obstacles=len(obstacles))
        self._crowd.set_scenes([0], np.asarray(radii)[None], np.asarray(v_prefs)[None],
                               np.asarray(goals)[None], self.active[None], obstacles[None])
        self.neighbor_mask = self._crowd.neighbor_mask

    def velocities(self, positions: np.ndarray, velocities: np.ndarray,
                   reaction=None) -> np.ndarray:
        """(H, 2) new velocities of the humans from (1 + H, 2) current agent states; `reaction`
        as for `OrcaCrowd.velocities`, of one scene ((1, H) arrays), or None."""
        return self._crowd.velocities(np.asarray(positions)[None],
                                      np.asarray(velocities)[None], reaction=reaction)[0]

    @property
    def robot_velocity(self) -> np.ndarray:
        """(2,) the robot's ORCA velocity towards its goal from the last `velocities` call,
        seeing every human."""
        return self._crowd.robot_velocities[0]
