"""Reactions to the robot (`scr_mj.reactions`): the geometry of each reaction on hand-computed
cases, their effect on the ORCA humans, the task arguments and their bad values."""

import math

import numpy as np
import pytest

from scr_mj import reactions
from scr_mj.humans import OrcaCrowd
from scr_mj.reactions import REACTIONS, ReactionParams, crowd_reaction, reaction_arrays
from scr_mj.tasks import TaskConfig, load
from scr_mj.validation import ArgumentError


def _states(robot, robot_velocity, humans):
    """(1, 1 + H, 2) positions and velocities: the robot at `robot` moving at
    `robot_velocity`, humans at rest at `humans`."""
    positions = np.array([[robot, *humans]], dtype=float)
    velocities = np.zeros_like(positions)
    velocities[0, 0] = robot_velocity
    return positions, velocities


# -- geometry ------------------------------------------------------------------------------
# The robot at the origin walks along +y at 1 m/s; with the 3 s horizon its path ahead is the
# segment from (0, 0) to (0, 3); yield distance 1 m.
YIELD_CASES = [
    ((0.99, 1.5), True),    # 0.99 m beside the path
    ((1.01, 1.5), False),   # 1.01 m beside it
    ((-0.5, 2.9), True),    # the other side
    ((0.0, 3.9), True),     # 0.9 m beyond the path's end (the distance to its end point)
    ((0.0, 4.1), False),    # 1.1 m beyond it
    ((0.6, 3.9), False),    # hypot(0.6, 0.9) = 1.08 m from the end point
    ((0.5, -0.5), False),   # behind the robot, 0.71 m from it: it has passed
    ((0.5, 0.0), False),    # exactly beside the robot: (x - p) . v = 0, not ahead
    ((0.5, 0.01), True),    # just ahead of it
]


@pytest.mark.parametrize(("human", "stops"), YIELD_CASES)
def test_yield_stops_a_human_within_the_distance_of_the_path_ahead(human, stops):
    positions, velocities = _states((0.0, 0.0), (0.0, 1.0), [human])
    out = reaction_arrays("yield", ReactionParams(), positions, velocities)
    assert out.stop.tolist() == [[stops]]
    assert out.sees_robot.tolist() == [[True]]
    assert out.speed_scale.tolist() == [[1.0]] and out.space_scale.tolist() == [[1.0]]


def test_the_yield_path_follows_the_robots_velocity_and_horizon():
    # Robot at (1, 1) going (-0.5, 0) m/s, horizon 4 s: the path is (1, 1) -> (-1, 1).
    params = ReactionParams(yield_distance=0.5, yield_horizon=4.0)
    humans = [(-0.9, 1.4), (-1.2, 1.4), (-1.0, 0.45), (0.0, 1.0)]
    positions, velocities = _states((1.0, 1.0), (-0.5, 0.0), humans)
    out = reaction_arrays("yield", params, positions, velocities)
    # (-1.2, 1.4) is hypot(0.2, 0.4) = 0.447 from the end point; (-1, 0.45) 0.55 below it.
    assert out.stop.tolist() == [[True, True, False, True]]


def test_no_one_yields_to_a_robot_standing_still():
    positions, velocities = _states((0.0, 0.0), (0.0, 0.0), [(0.0, 0.5), (0.3, 0.0)])
    assert not reaction_arrays("yield", ReactionParams(), positions, velocities).stop.any()


def test_hurry_acts_within_its_distance_of_the_robot():
    # Robot at (1, 1); hurry distance 2 m, factors 1.5 and 0.7.
    humans = [(2.9, 1.0), (3.1, 1.0), (1.0, -0.9), (2.5, 2.5)]  # 1.9, 2.1, 1.9, 2.12 m
    positions, velocities = _states((1.0, 1.0), (1.0, 0.0), humans)
    out = reaction_arrays("hurry", ReactionParams(), positions, velocities)
    assert out.speed_scale.tolist() == [[1.5, 1.0, 1.5, 1.0]]
    assert out.space_scale.tolist() == [[0.7, 1.0, 0.7, 1.0]]
    assert not out.stop.any() and out.sees_robot.all()


@pytest.mark.parametrize(("reaction", "sees"), [("avoid", True), ("ignore", False)])
def test_avoid_and_ignore_only_set_the_robots_visibility(reaction, sees):
    positions, velocities = _states((0.0, 0.0), (0.0, 1.0), [(0.0, 1.0), (0.1, 0.2)])
    out = reaction_arrays(reaction, ReactionParams(), positions, velocities)
    assert out.sees_robot.tolist() == [[sees, sees]]
    assert not out.stop.any()
    assert (out.speed_scale == 1.0).all() and (out.space_scale == 1.0).all()
    # the crowd gets nothing for them: its robot visibility says it all
    assert crowd_reaction(reaction, ReactionParams(), positions, velocities) is None


def test_a_batch_of_scenes_is_evaluated_scene_by_scene():
    rng = np.random.RandomState(0)
    positions = rng.uniform(-3, 3, (5, 4, 2))
    velocities = rng.uniform(-1, 1, (5, 4, 2))
    for reaction in REACTIONS:
        whole = reaction_arrays(reaction, ReactionParams(), positions, velocities)
        for b in range(5):
            one = reaction_arrays(reaction, ReactionParams(), positions[b:b + 1],
                                  velocities[b:b + 1])
            for field in reactions.ReactionArrays._fields:
                assert np.array_equal(getattr(whole, field)[b:b + 1], getattr(one, field))
        assert whole.stop.shape == (5, 3) and whole.speed_scale.dtype == np.float64


# -- the ORCA humans ---------------------------------------------------------------------------
def _crowd(reaction_positions, goals, v_pref=1.0):
    """An OrcaCrowd of one scene: the robot and the humans at `reaction_positions`, radius 0.3,
    the given goals (robot first)."""
    n = len(reaction_positions)
    crowd = OrcaCrowd(1, n - 1, True, 0.25)
    crowd.set_scenes([0], np.full((1, n), 0.3), np.full((1, n), v_pref),
                     np.array([goals], dtype=float), np.ones((1, n - 1), bool))
    return crowd


def _velocity(reaction, params, robot, robot_velocity, human, goal, human_velocity=(0, 0)):
    positions, velocities = _states(robot, robot_velocity, [human])
    velocities[0, 1] = human_velocity
    crowd = _crowd(positions[0], [(0.0, 10.0), goal])
    arrays = (None if reaction is None
              else reaction_arrays(reaction, params, positions, velocities))
    return crowd.velocities(positions, velocities, reaction=arrays)[0, 0]


def test_a_yielding_human_stands_still_when_nothing_threatens_it():
    # 0.9 m beside the robot's path, which passes it at more than the 0.62 m of two discs.
    args = ((0.0, 0.0), (0.0, 1.0), (0.9, 2.0), (5.0, 2.0))
    assert np.allclose(_velocity("avoid", ReactionParams(), *args), [1.0, 0.0])
    assert np.array_equal(_velocity("yield", ReactionParams(), *args), [0.0, 0.0])


def test_a_yielding_human_still_dodges():
    # Standing on the path of a robot that comes at it: ORCA still moves it aside.
    velocity = _velocity("yield", ReactionParams(), (0.0, 0.0), (0.0, 1.0), (0.0, 1.2),
                         (0.0, 1.2))
    assert np.hypot(*velocity) > 0.05


def test_a_hurrying_human_walks_faster():
    # Beside a robot at rest, walking away along y: nothing in its way.
    args = ((0.0, 0.0), (0.0, 0.0), (1.5, 0.0), (1.5, 10.0))
    assert np.allclose(_velocity("avoid", ReactionParams(), *args), [0.0, 1.0])
    assert np.allclose(_velocity("hurry", ReactionParams(), *args), [0.0, 1.5])
    assert np.allclose(_velocity("hurry", ReactionParams(hurry_distance=1.4), *args), [0, 1])


def test_a_hurrying_human_passes_closer():
    # Walking up at 1 m/s past a robot at rest 0.55 m to its side: two discs of 0.3 m (and
    # ORCA's 1 cm margins) need 0.62 m, so it swerves; with 0.7 times its own 0.31 m it needs
    # 0.527 m and walks straight on.
    params = ReactionParams(hurry_distance=5.0, hurry_speed_factor=1.0)
    args = ((0.0, 0.0), (0.0, 0.0), (-0.55, -3.0), (-0.55, 10.0), (0.0, 1.0))
    swerve = _velocity("avoid", params, *args)
    assert swerve[0] < -1e-3
    assert np.allclose(_velocity("hurry", params, *args), [0.0, 1.0])


def test_an_ignoring_human_walks_through_the_robots_place():
    args = ((0.0, 0.0), (0.0, 0.0), (0.0, -2.0), (0.0, 10.0), (0.0, 1.0))
    assert not np.allclose(_velocity("avoid", ReactionParams(), *args), [0.0, 1.0])
    assert np.allclose(_velocity("ignore", ReactionParams(), *args), [0.0, 1.0])


def test_no_reaction_keeps_the_crowds_velocities_exactly():
    rng = np.random.RandomState(3)
    positions = rng.uniform(-2, 2, (4, 6, 2))
    velocities = rng.uniform(-1, 1, (4, 6, 2))
    crowd = OrcaCrowd(4, 5, True, 0.25)
    crowd.set_scenes(np.arange(4), np.full((4, 6), 0.3), np.full((4, 6), 1.0),
                     rng.uniform(-4, 4, (4, 6, 2)), np.ones((4, 5), bool))
    plain = crowd.velocities(positions, velocities)
    arrays = reaction_arrays("avoid", ReactionParams(), positions, velocities)
    assert np.array_equal(crowd.velocities(positions, velocities, reaction=arrays), plain)
    hurry = reaction_arrays("hurry", ReactionParams(hurry_distance=100.0), positions,
                            velocities)
    assert not np.allclose(crowd.velocities(positions, velocities, reaction=hurry), plain)


# -- task arguments ----------------------------------------------------------------------------
def test_the_reaction_combines_with_robot_visible():
    assert TaskConfig().reaction == "avoid"
    assert TaskConfig(robot_visible=False).reaction == "ignore"
    ignore = TaskConfig(human_reaction="ignore")
    assert ignore.robot_visible is False and ignore == TaskConfig(robot_visible=False)
    assert TaskConfig(human_reaction="avoid") == TaskConfig()
    assert TaskConfig(human_reaction="yield").reaction == "yield"
    with pytest.raises(ArgumentError, match="human_reaction='hurry'.*robot_visible=False"):
        TaskConfig(human_reaction="hurry", robot_visible=False)
    # the invisible tasks fix robot_visible: only ignore (or nothing) goes with them
    assert load("circle_crossing_invisible", {"human_reaction": "ignore"}).task.human_reaction \
        == "ignore"
    with pytest.raises(ValueError, match="human_reaction='yield'"):
        load("circle_crossing_invisible", {"human_reaction": "yield"})


def test_reaction_params_are_recorded_and_rebuilt():
    config = TaskConfig(human_reaction="yield", reaction_params={"yield_distance": 0.5})
    record = config.to_dict()
    assert record["human_reaction"] == "yield"
    assert record["reaction_params"]["yield_distance"] == 0.5
    assert TaskConfig.from_dict(record) == config
    # records written before reactions existed: today's visible or invisible robot
    old = {k: v for k, v in TaskConfig(robot_visible=False).to_dict().items()
           if k not in ("human_reaction", "reaction_params")}
    assert TaskConfig.from_dict(old).reaction == "ignore"


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"human_reaction": "flee"}, "human_reaction.*'flee'"),
    ({"human_reaction": 3}, "human_reaction"),
    ({"reaction_params": {"yield_distance": -1.0}}, r"reaction_params.yield_distance.*-1"),
    ({"reaction_params": {"yield_horizon": math.nan}}, r"reaction_params.yield_horizon.*nan"),
    ({"reaction_params": {"hurry_speed_factor": 0.0}}, "reaction_params.hurry_speed_factor"),
    ({"reaction_params": {"hurry_space_factor": math.inf}}, "hurry_space_factor.*inf"),
    ({"reaction_params": {"walk": 1.0}}, r"reaction_params has unknown field.*walk"),
    ({"reaction_params": 2.0}, "reaction_params must be a ReactionParams"),
    ({"human_reaction": "hurry", "reaction_params": {"hurry_speed_factor": 4.0}},
     r"hurry_speed_factor=4 .*servos' range of 3 m/s"),
])
def test_bad_reactions_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        TaskConfig(**kwargs)
    with pytest.raises(ValueError, match=message):
        load("circle_crossing", kwargs)


def test_a_reaction_changes_the_episode_and_avoid_does_not():
    def commands(**kwargs):
        env = load("circle_crossing", {"phase": "test", "case": 2, **kwargs})
        env.reset()
        out = []
        for _ in range(12):
            env.step([0.0, 1.0])
            out.append(env.task.last_step.human_commands.copy())
        return np.array(out)

    default = commands()
    assert np.array_equal(commands(human_reaction="avoid"), default)
    for reaction in ("ignore", "yield", "hurry"):
        assert not np.array_equal(commands(human_reaction=reaction,
                                           reaction_params={"yield_distance": 2.0,
                                                            "hurry_distance": 3.0}), default)
