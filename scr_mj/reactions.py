"""How the humans react to the robot: ``avoid``, ``ignore``, ``yield`` or ``hurry``.

A reaction is a rule, evaluated at every control step from the agents' current positions and
velocities (robot in row 0), that tells each human's crowd model four things (`ReactionArrays`,
(B, H) arrays over B scenes of H humans):

- ``sees_robot``: the human takes the robot into account (avoids it);
- ``stop``: the human's desired velocity is zero this step (it still avoids collisions);
- ``speed_scale``: factor on the human's preferred and maximum speed;
- ``space_scale``: factor on the human's personal space towards the robot.

The reactions (`REACTIONS`), with the parameters of `ReactionParams`:

- ``avoid``: the human sees the robot, nothing else changes (the task's ``robot_visible=True``);
- ``ignore``: the human does not see the robot (``robot_visible=False``);
- ``yield``: as ``avoid``, and a human near the robot's path ahead stops. The path is the
  segment from the robot's position p along its current velocity v over ``yield_horizon``
  seconds, [p, p + v T]; the human at x stops when it is ahead of the robot, (x - p) . v > 0,
  and the distance from x to the segment is at most ``yield_distance``. Once the robot has
  passed (the human is beside or behind it) or while the robot stands still (no path), the
  human walks on;
- ``hurry``: as ``avoid``, and a human within ``hurry_distance`` of the robot (centre to
  centre) walks at ``hurry_speed_factor`` times its speeds with ``hurry_space_factor`` times
  its personal space.

`reaction_arrays` evaluates a reaction for a batch of scenes in one compiled loop; the crowd
models read the result (`scr_mj.humans.OrcaCrowd.velocities`).
"""

from __future__ import annotations

import dataclasses
import typing

import numpy as np

from scr_mj import validation
from scr_mj.jit import njit

#: The reactions to the robot, by name.
REACTIONS = ("avoid", "ignore", "yield", "hurry")
_AVOID, _IGNORE, _YIELD, _HURRY = range(len(REACTIONS))


@dataclasses.dataclass(frozen=True)
class ReactionParams:
    """Constants of the ``yield`` and ``hurry`` reactions (the defaults are discussed in
    docs/human-models.md, "Reactions to the robot").

    Attributes:
        yield_distance: a yielding human stops when its centre is at most this far from the
            robot's path ahead (m, >= 0).
        yield_horizon: the robot's path ahead is where its current velocity takes it in this
            many seconds (s, >= 0).
        hurry_distance: a hurrying human hurries when its centre is at most this far from the
            robot's centre (m, >= 0).
        hurry_speed_factor: factor on a hurrying human's preferred and maximum speed (> 0).
        hurry_space_factor: factor on a hurrying human's personal space (> 0).
    """

    yield_distance: float = 1.0
    yield_horizon: float = 3.0
    hurry_distance: float = 2.0
    hurry_speed_factor: float = 1.5
    hurry_space_factor: float = 0.7

    def __post_init__(self):
        for field in dataclasses.fields(self):
            name = f"reaction_params.{field.name}"
            value = getattr(self, field.name)
            if field.name.endswith("_factor"):
                value = validation.real(name, value, minimum=0.0, exclusive_minimum=True)
            else:
                value = validation.real(name, value, minimum=0.0)
            object.__setattr__(self, field.name, value)


class ReactionArrays(typing.NamedTuple):
    """What a reaction tells the crowd model about each human this step, (B, H) arrays.

    Attributes:
        sees_robot: bool, the human takes the robot into account.
        stop: bool, the human's desired velocity is zero (it still avoids collisions).
        speed_scale: factor on the human's preferred and maximum speed.
        space_scale: factor on the human's personal space towards the robot.
    """

    sees_robot: np.ndarray
    stop: np.ndarray
    speed_scale: np.ndarray
    space_scale: np.ndarray


def check_reaction(reaction) -> str:
    """`reaction`, checked to be one of `REACTIONS`.

    Raises:
        ValueError: naming the value and the reactions.
    """
    return validation.choice("human_reaction", reaction, REACTIONS)


@njit
def _reaction_kernel(code, yield_distance, horizon, hurry_distance, speed_factor,
                     space_factor, positions, velocities, sees, stop, speed, space):
    """Fills the (B, H) arrays `sees`, `stop`, `speed`, `space` from (B, 1 + H, 2) states."""
    yield_sq = yield_distance * yield_distance
    hurry_sq = hurry_distance * hurry_distance
    for b in range(positions.shape[0]):
        px = positions[b, 0, 0]
        py = positions[b, 0, 1]
        # The robot's path ahead: the segment from p to p + s, s = v * horizon.
        sx = velocities[b, 0, 0] * horizon
        sy = velocities[b, 0, 1] * horizon
        length_sq = sx * sx + sy * sy
        for h in range(sees.shape[1]):
            sees[b, h] = code != _IGNORE
            stop[b, h] = False
            speed[b, h] = 1.0
            space[b, h] = 1.0
            dx = positions[b, h + 1, 0] - px
            dy = positions[b, h + 1, 1] - py
            if code == _YIELD:
                along = dx * sx + dy * sy
                if along > 0.0:  # ahead of the robot (so the path has a length)
                    t = min(along / length_sq, 1.0)
                    ex = dx - t * sx
                    ey = dy - t * sy
                    stop[b, h] = ex * ex + ey * ey <= yield_sq
            elif code == _HURRY:
                if dx * dx + dy * dy <= hurry_sq:
                    speed[b, h] = speed_factor
                    space[b, h] = space_factor


def reaction_arrays(reaction: str, params: ReactionParams, positions: np.ndarray,
                    velocities: np.ndarray) -> ReactionArrays:
    """The reaction `reaction` of every human of B scenes to its robot this step.

    Args:
        reaction: one of `REACTIONS`.
        params: the reactions' constants.
        positions: (B, 1 + H, 2) agent positions, the robot in row 0 (m).
        velocities: (B, 1 + H, 2) agent velocities, the robot in row 0 (m/s).

    Returns:
        `ReactionArrays` of (B, H) arrays, new ones on every call.

    Raises:
        ValueError: on an unknown reaction or arrays that are not (B, 1 + H, 2).
    """
    code = REACTIONS.index(check_reaction(reaction))
    positions = np.ascontiguousarray(positions, dtype=float)
    velocities = np.ascontiguousarray(velocities, dtype=float)
    if positions.ndim != 3 or positions.shape[1] < 1 or positions.shape[2] != 2:
        raise ValueError(f"positions must be (B, 1 + H, 2), got shape {positions.shape}")
    if velocities.shape != positions.shape:
        raise ValueError(f"velocities must have the positions' shape {positions.shape}, got "
                         f"{velocities.shape}")
    b, h = positions.shape[0], positions.shape[1] - 1
    out = ReactionArrays(np.empty((b, h), dtype=bool), np.empty((b, h), dtype=bool),
                         np.empty((b, h)), np.empty((b, h)))
    p = params
    _reaction_kernel(code, p.yield_distance, p.yield_horizon, p.hurry_distance,
                     p.hurry_speed_factor, p.hurry_space_factor, positions, velocities, *out)
    return out


def crowd_reaction(reaction: str, params: ReactionParams, positions: np.ndarray,
                   velocities: np.ndarray) -> ReactionArrays | None:
    """What a crowd model is given at a human stage: `reaction_arrays` for the reactions that
    depend on the state (``yield``, ``hurry``), None for ``avoid`` and ``ignore``, which the
    crowd's robot visibility expresses (its inputs then stay exactly what they were before
    reactions existed). Arguments as for `reaction_arrays`."""
    if check_reaction(reaction) in ("avoid", "ignore"):
        return None
    return reaction_arrays(reaction, params, positions, velocities)


__all__ = ["REACTIONS", "ReactionArrays", "ReactionParams", "check_reaction",
           "crowd_reaction", "reaction_arrays"]
