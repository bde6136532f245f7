"""The Social Force humans in the task and the batched simulator: physical sanity in both
physics modes, reactions to the robot, bad input, the arena's variants and Gymnasium.

The batched simulator's exactness against the single task (scene i bit for bit) is in
tests/test_batch.py; the force terms against hand values and PySocialForce in
tests/test_social_force.py.
"""

import typing

import gymnasium
import numpy as np
import pytest

import scr_mj.gym  # noqa: F401 - registers the ids
from scr_mj import arena, scenes
from scr_mj.batch import Batch
from scr_mj.social_force import GroupParams, HeadedSocialForceParams, SocialForceParams
from scr_mj.social_force.crowd import ForceCrowd
from scr_mj.tasks import TaskConfig, load

MODELS = ["sfm", "hsfm"]
MODES = ["kinematic", "dynamic"]


def _env(model, dynamics, scene, **kwargs):
    env = load("circle_crossing", dict(dict(human_model=model, dynamics=dynamics,
                                            human_num=len(scene.human_positions),
                                            robot_visible=False), **kwargs))
    env.task.set_scene(scene)
    env.reset()
    return env


def _run(env, steps, action=(0.0, 0.0)):
    """Steps `env` with a fixed robot action; returns the (T, 1 + H, 2) positions after every
    physics step and the (T, 1 + H, 2) velocities after every control step."""
    paths, velocities = [env.physics.agent_positions()[None]], []
    for _ in range(steps):
        env.task.advance(env.physics, np.asarray(action))
        paths.append(env.physics.substep_positions()[1:])
        velocities.append(env.physics.agent_velocities())
    return np.concatenate(paths), np.array(velocities)


# -- physical sanity ------------------------------------------------------------------------
@pytest.mark.parametrize("offset", [0.0, 0.05, 0.2])
@pytest.mark.parametrize("dynamics", MODES)
@pytest.mark.parametrize("model", MODELS)
def test_two_humans_head_on_pass_without_touching(model, dynamics, offset):
    scene = scenes.Scene.make((-10.0, -10.0), (-10.0, 10.0),
                              human_positions=[(0.0, -4.0), (offset, 4.0)],
                              human_goals=[(0.0, 4.0), (offset, -4.0)])
    env = _env(model, dynamics, scene)
    path, _ = _run(env, 60)
    gap = np.linalg.norm(path[:, 1] - path[:, 2], axis=-1) - 0.6
    assert gap.min() > 0.02, gap.min()
    # ... and both get through to their goals.
    assert np.linalg.norm(path[-1, 1:] - np.array([(0.0, 4.0), (offset, -4.0)]),
                          axis=-1).max() < 0.3


@pytest.mark.parametrize("v_pref", [0.6, 1.0, 1.4])
@pytest.mark.parametrize("dynamics", MODES)
@pytest.mark.parametrize("model", MODELS)
def test_a_free_walker_reaches_its_goal_at_its_preferred_speed(model, dynamics, v_pref):
    scene = scenes.Scene.make((-10.0, -10.0), (-10.0, 10.0), human_positions=[(0.0, -5.0)],
                              human_goals=[(0.0, 5.0)], human_v_pref=v_pref)
    env = _env(model, dynamics, scene)
    path, velocity = _run(env, int(10.0 / v_pref / 0.25) + 24)
    speeds = np.linalg.norm(velocity[:, 1], axis=-1)
    # Cruising (from 4 m after the start, five relaxation times at 1.4 m/s, to 2 m before
    # the goal): at v_pref.
    y = path[::len(path) // len(speeds)][1:, 1, 1]
    cruise = speeds[(y > -1.0) & (y < 3.0)]
    assert len(cruise) > 4
    assert np.abs(cruise / v_pref - 1.0).max() < 0.01, cruise
    assert np.linalg.norm(path[-1, 1] - (0.0, 5.0)) < 0.05
    assert speeds[-1] < 0.05


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("dynamics", MODES)
def test_random_crowds_stay_finite_bounded_and_out_of_the_pillars(model, dynamics):
    """Crowds of 5-20 humans (batched), with the pillars of circle_crossing_pillars: every
    state finite, speeds within the cap (kinematic) or the servos' range (dynamic), nobody
    far out of the arena, no human's disc more than half a radius inside a pillar.
    (benchmarks/human_model_sanity.py runs thousands of scenes: docs/human-models.md.)"""
    scenes_per_size = 12 if dynamics == "kinematic" else 4
    for human_num in (5, 10, 15, 20):
        sim = Batch("circle_crossing_pillars", scenes_per_size, threads=1, task_kwargs=dict(
            human_model=model, dynamics=dynamics, human_num=human_num, random=human_num,
            human_groups=2 if human_num == 10 else 0, time_limit=15.0))
        observation = sim.reset()
        pillars = observation["obstacles"]
        for _ in range(60):
            result = sim.step(np.zeros((scenes_per_size, 2)))
            humans, mask = result.final_observation["humans"], result.final_observation[
                "human_mask"]
            assert np.isfinite(humans).all()
            speed = np.linalg.norm(humans[..., 2:4], axis=-1)[mask]
            limit = 1.3 * 1.5 + 1e-9 if dynamics == "kinematic" else arena.CONTROL_LIMIT
            assert speed.max() <= limit, speed.max()
            assert np.abs(humans[..., :2][mask]).max() < 12.0
            clearance = (np.linalg.norm(humans[:, :, None, :2] - pillars[:, None, :, :2],
                                        axis=-1) - humans[:, :, None, 4] - pillars[:, None, :, 2])
            assert clearance[mask].min() > -0.15, clearance[mask].min()
            assert not result.failed.any()


# -- reactions to the robot (the crowd's reaction argument) ---------------------------------
class Reaction(typing.NamedTuple):
    sees_robot: np.ndarray
    stop: np.ndarray
    speed_scale: np.ndarray
    space_scale: np.ndarray


def _walker_and_robot(model, reaction=None, steps=40, robot_visible=True):
    """A human walking from (0, -4) to (0, 4) past a robot standing at (0.7, 0), 0.1 m clear
    of its path: the human's positions and model speeds over the steps (kinematic crowd;
    `reaction` a reaction or a function of the step giving one)."""
    crowd = ForceCrowd(1, 1, model, robot_visible=robot_visible)
    agents = np.array([[[0.7, 0.0], [0.0, -4.0]]])
    crowd.set_scenes([0], np.full((1, 2), 0.3), np.ones((1, 2)),
                     np.array([[[0.7, 0.0], [0.0, 4.0]]]), np.ones((1, 1), bool),
                     positions=agents)
    positions, speeds = [], []
    for step in range(steps):
        chord = crowd.velocities(agents, np.zeros_like(agents),
                                 reaction=reaction(step) if callable(reaction) else reaction)
        agents = agents.copy()
        agents[:, 1:] += 0.25 * chord
        positions.append(agents[0, 1].copy())
        speeds.append(np.linalg.norm(crowd.model_velocities[0, 0]))
    return np.array(positions), np.array(speeds)


def _reaction(sees=True, stop=False, speed=1.0, space=1.0):
    return Reaction(np.full((1, 1), sees), np.full((1, 1), stop), np.full((1, 1), speed),
                    np.full((1, 1), space))


def _closest(positions):
    return np.linalg.norm(positions - (0.7, 0.0), axis=-1).min()


@pytest.mark.parametrize("model", MODELS)
def test_reactions_change_what_the_humans_do(model):
    seen, _ = _walker_and_robot(model)
    assert np.array_equal(_walker_and_robot(model, _reaction())[0], seen)  # None = default
    ignored, _ = _walker_and_robot(model, _reaction(sees=False))
    invisible, _ = _walker_and_robot(model, robot_visible=False)
    assert np.array_equal(ignored, invisible)
    # Seeing the robot keeps the human farther from it than ignoring it.
    assert _closest(seen) > _closest(ignored) + 0.05
    wide, _ = _walker_and_robot(model, _reaction(space=2.0))
    assert _closest(wide) > _closest(seen) + 0.05
    # Stopping after 2 s of walking: it comes to rest and stays where it stopped.
    positions, speeds = _walker_and_robot(
        model, lambda step: _reaction(stop=step >= 8), steps=20)
    assert speeds[7] > 0.8
    assert speeds[-1] < 0.02 and np.ptp(positions[-4:, 1]) < 0.01
    # Hurrying: a faster cruise (ignoring the robot, to see the speed alone).
    _, fast = _walker_and_robot(model, _reaction(sees=False, speed=1.4), steps=14)
    assert abs(fast[-1] - 1.4) < 0.02


def test_a_space_scale_is_the_robot_repulsion_at_the_distance_divided_by_it():
    from scr_mj.social_force import Robot, social_forces

    def robot_term(robot, space):
        return social_forces(np.zeros((1, 1, 2)), np.array([[[0.0, 1.0]]]),
                             np.array([[[0.0, 8.0]]]), 0.3, 1.0,
                             robot=Robot(np.array([robot]), np.zeros((1, 2)),
                                         space_scale=space)).robot[0, 0]

    assert robot_term((0.1, 3.0), 2.0) == pytest.approx(robot_term((0.05, 1.5), 1.0),
                                                         rel=1e-12)
    assert (np.linalg.norm(robot_term((0.1, 3.0), 2.0))
            > 2 * np.linalg.norm(robot_term((0.1, 3.0), 1.0)))
    with pytest.raises(ValueError, match="robot.space_scale must be > 0, got 0.0"):
        robot_term((0.1, 3.0), 0.0)


def test_bad_reactions_are_named():
    crowd = ForceCrowd(1, 2, "sfm")
    agents = np.zeros((1, 3, 2))
    crowd.set_scenes([0], np.full((1, 3), 0.3), np.ones((1, 3)), agents, np.ones((1, 2), bool))
    bad = Reaction(np.ones((1, 3), bool), np.zeros((1, 2), bool), np.ones((1, 2)),
                   np.ones((1, 2)))
    with pytest.raises(ValueError, match="reaction.sees_robot must have shape"):
        crowd.velocities(agents, agents, reaction=bad)
    bad = _reaction()._replace(space_scale=np.zeros((1, 2)), sees_robot=np.ones((1, 2), bool),
                               stop=np.zeros((1, 2), bool), speed_scale=np.ones((1, 2)))
    with pytest.raises(ValueError, match="space_scale must be finite and > 0"):
        crowd.velocities(agents, agents, reaction=bad)


# -- bad input ------------------------------------------------------------------------------
@pytest.mark.parametrize(("kwargs", "message"), [
    (dict(human_model="rvo"), "'rvo'"),
    (dict(human_model="sfm", human_model_params={"relaxation_time": -1.0}),
     "relaxation_time must be > 0, got -1.0"),
    (dict(human_model="sfm", human_model_params={"agent_strength": float("nan")}),
     "agent_strength must be finite, got nan"),
    (dict(human_model="hsfm", human_model_params={"forces": {"obstacle_range": -0.1}}),
     "forces: SocialForceParams.obstacle_range must be > 0, got -0.1"),
    (dict(human_model="sfm", human_model_params={"speed": 1.0}), "unknown field"),
    (dict(human_model="sfm", human_model_params=3), "must be a SocialForceParams"),
    (dict(human_model="orca", human_model_params={}), "human_model='orca' takes none"),
    (dict(human_model="orca", human_groups=2), "needs a force model"),
    (dict(human_model="sfm", human_groups=1), "forms no group"),
    (dict(human_model="sfm", human_groups=-2), "human_groups"),
    (dict(human_model="sfm", human_group_params={"gaze_strength": 1.0}),
     "needs human_groups >= 2"),
    (dict(human_model="sfm", human_groups=2, human_group_params={"gaze_strength": -1.0}),
     "gaze_strength must be >= 0, got -1.0"),
    # Unstable at the step used: the kinematic sub-step (body compression) ...
    (dict(human_model="sfm", dynamics="kinematic",
          human_model_params={"body_stiffness": 20000.0}),
     r"unstable .*body compression.*allows dt <"),
    # ... and the dynamic physics step (a short-ranged, strong wall).
    (dict(human_model="sfm", dynamics="dynamic", human_model_params={"obstacle_range": 0.01}),
     r"dt = 0.025 s is unstable .*obstacle repulsion"),
    (dict(human_model="hsfm", dynamics="dynamic", human_model_params={"k_lambda": 3.0}),
     r"unstable for the headed Social Force Model.*heading"),
])
def test_bad_human_model_arguments_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        TaskConfig(**kwargs)


def test_model_parameters_are_stored_resolved_and_round_trip():
    config = TaskConfig(human_model="hsfm", human_model_params={
        "k_damping": 400.0, "forces": {"agent_strength": 4.0}}, human_groups=3)
    assert config.human_model_params == HeadedSocialForceParams(
        k_damping=400.0, forces=SocialForceParams(relaxation_time=0.54, agent_strength=4.0))
    assert config.human_group_params == GroupParams()
    assert TaskConfig.from_dict(config.to_dict()) == config
    assert TaskConfig(human_model="sfm").human_model_params == SocialForceParams()
    old = TaskConfig().to_dict()
    for name in ("human_model", "human_model_params", "human_groups", "human_group_params"):
        del old[name]
    assert TaskConfig.from_dict(old) == TaskConfig()  # records from before the fields


# -- the arena ------------------------------------------------------------------------------
def test_orca_and_kinematic_sfm_keep_the_arena_and_force_models_get_motors():
    default = arena.build_arena_xml(3, "dynamic", num_obstacles=1)
    assert arena.build_arena_xml(3, "dynamic", num_obstacles=1, human_model="orca") == default
    assert arena.build_arena_xml(3, "kinematic", human_model="sfm") == arena.build_arena_xml(
        3, "kinematic")
    sfm = arena.build_arena_xml(3, "dynamic", human_model="sfm")
    assert 'name="human_fx_0"' in sfm and 'name="human_vx_0"' not in sfm
    assert 'name="robot_vx"' in sfm and 'forcerange="-210 210"' in sfm
    hsfm = arena.build_arena_xml(3, "dynamic", human_model="hsfm")
    assert 'name="human_yaw_2"' in hsfm and 'name="human_tau_2"' in hsfm
    assert 'name="human_nose_0"' in hsfm
    with pytest.raises(ValueError, match="'boids'"):
        arena.build_arena_xml(3, human_model="boids")


@pytest.mark.parametrize("dynamics", MODES)
def test_headed_humans_turn_their_yaw_joints(dynamics):
    scene = scenes.Scene.make((-10.0, -10.0), (-10.0, 10.0), human_positions=[(0.0, -4.0)],
                              human_goals=[(4.0, -4.0)])
    env = _env("hsfm", dynamics, scene)
    assert env.physics.human_headings() == pytest.approx([0.0])  # faces its goal
    env.task.set_scene(scenes.Scene.make((-10.0, -10.0), (-10.0, 10.0),
                                         human_positions=[(0.0, -4.0)],
                                         human_goals=[(0.0, 4.0)]))
    env.reset()
    assert env.physics.human_headings() == pytest.approx([np.pi / 2])
    _run(env, 8)
    assert abs(env.physics.human_headings()[0] - np.pi / 2) < 0.05


# -- Gymnasium ------------------------------------------------------------------------------
def test_gymnasium_make_and_make_vec_take_the_human_model():
    env = gymnasium.make("scr_mj/CircleCrossing-v1", human_model="sfm", dynamics="kinematic")
    assert env.unwrapped.dm_env.task.human_model == "sfm"
    env.reset(seed=0)
    env.step(env.action_space.sample())
    env.close()
    vec = gymnasium.make_vec("scr_mj/CircleCrossing-v1", num_envs=3, vectorization_mode=None,
                             human_model="hsfm", human_groups=2)
    vec.reset(seed=0)
    vec.step(np.zeros((3, 2)))
    vec.close()


# -- the command line -------------------------------------------------------------------------
def test_the_demo_runs_the_chosen_human_model(capsys):
    from scr_mj import cli

    assert cli.main(["demo", "--human-model", "hsfm", "--dynamics", "kinematic",
                     "--case", "1"]) == 0
    assert "humans: hsfm" in capsys.readouterr().out
    assert cli.main(["demo", "--human-model", "boids"]) != 0
    assert "invalid choice: 'boids'" in capsys.readouterr().err
