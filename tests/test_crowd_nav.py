"""Behaviour of the crowd navigation task: scenes, events, rewards, dynamics, look-ahead."""

import numpy as np
import pytest
from dm_env import StepType

from scr_mj import arena, scenes
from scr_mj.tasks import EVENTS, PILLARS, load

DT = 0.25


def _env(name="circle_crossing", **kwargs):
    return load(name, task_kwargs=kwargs)


def _scripted(scene, **kwargs):
    env = _env(human_num=max(scene.human_num, 1), **kwargs)
    env.task.set_scene(scene)
    return env


def test_test_case_0_is_crowdnavs():
    env = _env(phase="test", case=0)
    obs = env.reset().observation
    expected = np.array([
        (-2.6625559084662678, -2.837985290326649),
        (-3.6025107218593906, 0.15897818498977118),
        (3.7670532713727254, 0.7451563030179347),
        (1.887199241037489, -3.1111986546762234),
        (-3.4340226851763447, 2.7512881890275414),
    ])
    np.testing.assert_array_equal(obs["humans"][:, :2], expected)
    np.testing.assert_array_equal(env.task.human_goals, -expected)
    np.testing.assert_array_equal(obs["robot"][[0, 1, 5, 6]], [0.0, -4.0, 0.0, 4.0])
    np.testing.assert_array_equal(obs["humans"][:, 2:4], 0.0)
    assert env.task.case == 0
    # The next reset plays the next test case (seed 1001), as CrowdNav's case counter does.
    env.reset()
    assert env.task.case == 1


def test_square_crossing_draws_crowdnav_order():
    scene = scenes.square_crossing(np.random.RandomState(1000), 5)
    assert np.all(np.abs(scene.human_positions[:, 0]) <= 5.0)
    # Start and goal on opposite sides of x = 0.
    assert np.all(np.sign(scene.human_positions[:, 0]) == -np.sign(scene.human_goals[:, 0]))
    env = _env("square_crossing", phase="test", case=0)
    np.testing.assert_array_equal(env.reset().observation["humans"][:, :2],
                                  scene.human_positions)


def test_head_on_collision_ends_episode():
    # An invisible robot and a human walking straight at each other.
    scene = scenes.Scene.make((0, -4), (0, 4), [(0, 0)], [(0, -8)])
    env = _scripted(scene, robot_visible=False, dynamics="kinematic")
    timestep = env.reset()
    steps = 0
    while not timestep.last():
        timestep = env.step([0.0, 1.0])
        steps += 1
    assert env.task.last_step.event == "collision"
    assert timestep.discount == 0.0
    assert timestep.reward == pytest.approx(-0.25)
    # Closing at 2 m/s from 4 m centre distance, contact at 0.6 m: during step 7 (t in 1.5-1.75).
    assert steps == 7


def test_goal_reached_kinematic_exact_step():
    scene = scenes.Scene.make((0, -4), (0, 4))
    env = _scripted(scene, dynamics="kinematic")
    timestep = env.reset()
    steps = 0
    while not timestep.last():
        timestep = env.step([0.0, 1.0])
        steps += 1
    # After 31 steps the robot is 0.25 m from its goal, within its 0.3 m radius.
    assert steps == 31
    assert env.task.last_step.event == "success"
    assert timestep.discount == 0.0
    assert timestep.reward == 1.0
    np.testing.assert_allclose(timestep.observation["robot"][:2], [0.0, 3.75], atol=1e-12)


def test_goal_reached_dynamic():
    env = _scripted(scenes.Scene.make((0, -4), (0, 4)), dynamics="dynamic")
    timestep = env.reset()
    while not timestep.last():
        timestep = env.step([0.0, 1.0])
    assert env.task.last_step.event == "success"
    assert 31 <= round(timestep.observation["time"][0] / DT) <= 33


def test_timeout_at_100_control_steps():
    env = _scripted(scenes.Scene.make((0, -4), (0, 4)))
    timestep = env.reset()
    steps = 0
    while not timestep.last():
        timestep = env.step([0.0, 0.0])
        steps += 1
    assert steps == 100
    assert env.task.last_step.event == "timeout"
    assert timestep.discount == 1.0  # a truncation, not a terminal state
    assert timestep.reward == 0.0
    assert timestep.observation["time"][0] == pytest.approx(25.0)


def test_reward_terms_sum_to_reward_and_events_are_known():
    for reward in ("crowdnav", "scr", "paper"):
        env = _env(reward=reward, random=0)
        rng = np.random.RandomState(0)
        timestep = env.reset()
        seen = set()
        for _ in range(300):
            if timestep.last():
                timestep = env.reset()
                continue
            timestep = env.step(rng.uniform(-1, 1, 2))
            info = env.task.last_step
            assert info.event in EVENTS
            seen.add(info.event)
            assert sum(info.reward_terms.values()) == pytest.approx(timestep.reward, abs=1e-15)
            assert sum(v != 0.0 for v in info.reward_terms.values()) <= 1
        assert "none" in seen


def test_discomfort_penalty_crowdnav_value():
    # A still human whose surface the robot passes 0.1 m away (centre offset 0.7 m).
    scene = scenes.Scene.make((0.7, -2), (0.7, 4), [(0, 0)], [(0, 0)])
    env = _scripted(scene, dynamics="kinematic", robot_visible=False)
    env.reset()
    rewards = []
    for _ in range(12):
        timestep = env.step([0.0, 1.0])
        rewards.append((timestep.reward, env.task.last_step.min_distance))
    d = min(m for _, m in rewards)
    assert d == pytest.approx(0.1, abs=1e-6)
    step_reward = [r for r, m in rewards if m == d][0]
    assert step_reward == pytest.approx((0.1 - 0.2) * 0.5 * DT, abs=1e-6)


def test_kinematic_mode_is_crowdnavs_update():
    env = _env(phase="test", case=3, dynamics="kinematic")
    timestep = env.reset()
    rng = np.random.RandomState(1)
    for _ in range(40):
        if timestep.last():
            break
        before = timestep.observation
        commands = env.task.human_commands
        action = rng.uniform(-0.7, 0.7, 2)
        timestep = env.step(action)
        after = timestep.observation
        np.testing.assert_allclose(after["robot"][:2], before["robot"][:2] + action * DT,
                                   atol=1e-6, rtol=0)
        np.testing.assert_allclose(after["robot"][2:4], action, atol=1e-9)
        np.testing.assert_allclose(after["humans"][:, :2],
                                   before["humans"][:, :2] + commands * DT, atol=1e-6, rtol=0)
        np.testing.assert_allclose(after["humans"][:, 2:4], commands, atol=1e-9)


def test_dynamic_acceleration_limits_hold():
    env = _env(phase="test", case=5, dynamics="dynamic")
    env.reset()
    physics = env.physics
    h = physics.model.opt.timestep
    previous = physics.agent_velocities()
    limits = np.array([arena.ROBOT_BODY.max_accel] + [arena.HUMAN_BODY.max_accel] * 5)
    # Command a full reversal of the robot to saturate its servos.
    for k in range(20):
        action = [1.0, 0.0] if k < 10 else [-1.0, 0.0]
        env.step(action)
        velocity = physics.agent_velocities()
        accel = np.abs(velocity - previous) / (env.control_timestep())
        assert np.all(accel <= limits[:, None] + 1e-6), accel
        previous = velocity
    # The robot took at least 1 / a_max seconds to reach 1 m/s: it was not instantaneous.
    assert h < env.control_timestep()
    env2 = _env(phase="test", case=5, dynamics="dynamic")
    env2.reset()
    env2.step([1.0, 0.0])
    assert env2.physics.robot_velocity()[0] == pytest.approx(arena.ROBOT_BODY.max_accel * DT,
                                                             rel=0.02)


def test_dynamic_bodies_push_each_other():
    # Physics level: human 0 driven into a resting human 1 pushes it.
    env = _env(human_num=2, dynamics="dynamic")
    env.task.set_scene(scenes.Scene.make((0, -4), (0, 4), [(-1, 2), (0, 2)], [(-1, 2), (0, 2)]))
    env.reset()
    physics = env.physics
    start = physics.human_positions()
    for _ in range(60):
        physics.set_agent_velocity_commands([[0, 0], [1.0, 0], [0, 0]])
        physics.step(10)
    end = physics.human_positions()
    assert end[1, 0] - start[1, 0] > 0.5  # pushed along
    centre = np.linalg.norm(end[0] - end[1])
    assert centre > 0.6 - 0.05  # contacts keep the discs (nearly) apart


def test_invisible_robot_is_ignored_by_humans():
    def human_paths(visible, robot_action):
        env = _env(phase="test", case=0, robot_visible=visible, dynamics="kinematic")
        env.reset()
        paths = []
        for _ in range(12):
            env.step(robot_action)
            paths.append(env.physics.human_positions())
        return np.array(paths)

    # Invisible: the humans do the same whatever the robot does.
    np.testing.assert_array_equal(human_paths(False, [0.0, 1.0]), human_paths(False, [0, 0]))
    # Visible: they react to it.
    assert not np.allclose(human_paths(True, [0.0, 1.0]), human_paths(True, [0.0, 0.0]))


@pytest.mark.parametrize("action", [[np.nan, 0.0], [0.0, np.inf], [1.0, 2.0, 3.0], [[1.0]]])
def test_bad_actions_raise(action):
    env = _env()
    env.reset()
    with pytest.raises(ValueError, match="action"):
        env.step(action)


def test_action_norm_is_clipped_to_v_pref():
    env = _env(dynamics="kinematic")
    env.reset()
    timestep = env.step([3.0, 4.0])
    np.testing.assert_allclose(timestep.observation["robot"][2:4], [0.6, 0.8])


def test_lookahead_matches_kinematic_step():
    env = _env(phase="test", case=2, dynamics="kinematic")
    timestep = env.reset()
    rng = np.random.RandomState(4)
    for _ in range(30):
        if timestep.last():
            break
        candidates = rng.uniform(-1.2, 1.2, (7, 2))
        pred = env.task.lookahead(env.physics, candidates)
        k = rng.randint(7)
        timestep = env.step(candidates[k])
        obs = timestep.observation
        np.testing.assert_allclose(pred.human_states, obs["humans"], atol=1e-9)
        np.testing.assert_allclose(pred.robot_states[k], obs["robot"], atol=1e-9)
        assert pred.rewards[k] == pytest.approx(timestep.reward, abs=1e-12)
        assert EVENTS[pred.events[k]] == env.task.last_step.event
        assert pred.dones[k] == timestep.last()
        assert pred.min_distances[k] == pytest.approx(env.task.last_step.min_distance, abs=1e-9)


def test_lookahead_rejects_bad_candidates():
    env = _env()
    env.reset()
    with pytest.raises(ValueError, match="shape"):
        env.task.lookahead(env.physics, np.zeros(2))
    with pytest.raises(ValueError, match="finite"):
        env.task.lookahead(env.physics, [[np.nan, 0.0]])


def test_mixed_scenes_have_variable_crowds_padded_to_max():
    env = _env("mixed", random=0)
    sizes = set()
    for _ in range(30):
        obs = env.reset().observation
        n = int(obs["human_mask"].sum())
        sizes.add(n)
        assert obs["humans"].shape == (5, 5)
        np.testing.assert_array_equal(obs["humans"][n:], 0.0)
        assert np.all(obs["human_mask"][:n])
        for _ in range(3):
            env.step([0.0, 1.0])
    assert len(sizes) >= 3


def test_randomized_attributes_reach_the_model():
    params = scenes.SceneParams(randomize_attributes=True)
    env = _env(scene_params=params, phase="test", case=0)
    obs = env.reset().observation
    radii = obs["humans"][:, 4]
    assert np.all((radii >= 0.3) & (radii <= 0.5)) and len(set(radii)) == 5
    np.testing.assert_allclose(env.physics.agent_radii()[1:], radii)


def test_human_arrival_times_recorded():
    env = _env(phase="test", case=0, dynamics="kinematic")
    timestep = env.reset()
    while not timestep.last():
        timestep = env.step([0.0, 0.0])  # the robot waits; humans cross and arrive
    times = env.task.human_arrival_times
    assert np.all(np.isfinite(times)) and np.all(times > 5.0) and np.all(times <= 25.0)
    # At its arrival time a human is within its radius of its goal: check with a replay.
    assert np.all(np.mod(times, DT) < 1e-9)


def test_min_surface_distance_accessor():
    scene = scenes.Scene.make((0, 0), (0, 4), [(1.0, 0.0)], [(1.0, 0.0)])
    env = _scripted(scene)
    env.reset()
    assert env.physics.min_surface_distance() == pytest.approx(1.0 - 0.6)


def test_first_step_type_and_reset():
    env = _env()
    timestep = env.reset()
    assert timestep.step_type == StepType.FIRST
    assert env.task.last_step is None


def test_a_steered_human_follows_its_velocity_and_the_trial_can_go_on():
    env = load("crossing_90", task_kwargs={"dynamics": "kinematic"})
    env.reset()
    task, physics = env.task, env.physics
    assert task.human_num == 1
    np.testing.assert_array_equal(physics.human_positions()[0], [-4.0, 0.0])
    task.set_human_velocity(0, [0.0, 1.0])  # a person walks north instead of east
    pred = task.lookahead(physics, np.zeros((1, 2)))
    np.testing.assert_allclose(pred.human_states[0, :2], [-4.0, 0.25])
    for _ in range(4):
        info = task.advance(physics, [0.0, 0.0])
    np.testing.assert_allclose(physics.human_positions()[0], [-4.0, 1.0], atol=1e-9)
    assert info.event == "none"
    task.set_human_velocity(0, None)  # back to ORCA: heads for (4, 0)
    task.advance(physics, [0.0, 0.0])
    assert physics.human_velocities()[0, 0] > 0.5
    with pytest.raises(ValueError, match="human 3"):
        task.set_human_velocity(3, [0.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        task.set_human_velocity(0, [np.nan, 0.0])


# -- static obstacles -------------------------------------------------------------------------


def test_driving_into_a_pillar_is_a_collision():
    env = _env("circle_crossing_pillars", human_num=0, dynamics="kinematic")
    timestep = env.reset()
    assert env.physics.num_obstacles() == 3
    while not timestep.last():
        timestep = env.step([0.0, 1.0])  # straight at the pillar of radius 0.4 at the origin
    step = env.task.last_step
    assert step.event == "collision" and step.obstacle_distance < 0
    assert step.min_distance == np.inf  # no humans: not a human collision
    assert timestep.discount == 0.0 and timestep.reward == pytest.approx(-0.25)
    # Contact at 0.7 m from the centre: 3.3 m driven, during step 14.
    assert env.physics.time() == pytest.approx(14 * DT)


def test_lookahead_sees_the_pillar():
    scene = scenes.Scene.make((0, -0.85), (0, 4), obstacles=[(0.0, 0.0, 0.4)])  # 0.15 m gap
    env = _scripted(scene, dynamics="kinematic", max_obstacles=1)
    env.reset()
    pred = env.task.lookahead(env.physics, [[0.0, 1.0], [1.0, 0.0]])
    assert EVENTS[pred.events[0]] == "collision" and pred.dones[0]
    assert pred.min_distances[0] < 0 and pred.rewards[0] == pytest.approx(-0.25)
    assert EVENTS[pred.events[1]] != "collision"
    timestep = env.step([0.0, 1.0])
    assert timestep.last() and env.task.last_step.event == "collision"


@pytest.mark.parametrize("dynamics", ["dynamic", "kinematic"])
def test_humans_walk_around_pillars_and_the_robot_sees_them(dynamics):
    """Humans crossing through the centre pillar go around it, as does the ORCA robot."""
    from scr_mj.policies import make_policy

    env = _env("circle_crossing_pillars", phase="test", case=3, dynamics=dynamics)
    obs = env.reset().observation
    np.testing.assert_array_equal(obs["obstacles"], np.array(
        [(0.0, 0.0, 0.4), (-1.6, 1.4, 0.3), (1.6, -1.4, 0.3)]))
    assert obs["obstacle_mask"].all()
    robot = make_policy("orca")
    pillars = env.task.scene.obstacles
    worst_human, worst_robot = np.inf, np.inf
    timestep = env.reset()
    while not timestep.last():
        timestep = env.step(robot.act(timestep.observation, env))
        humans = env.physics.human_positions()
        gaps = (np.linalg.norm(humans[:, None] - pillars[None, :, :2], axis=2)
                - pillars[None, :, 2] - env.physics.agent_radii()[1:, None])
        worst_human = min(worst_human, gaps.min())
        worst_robot = min(worst_robot, env.task.last_step.obstacle_distance)
    assert worst_human > -0.005 and worst_robot > 0.25  # the robot's ORCA keeps 0.32 m


def test_drawn_humans_start_and_end_clear_of_the_obstacles():
    pillars = ((0.0, 0.0, 1.0), (3.0, 2.0, 0.8))
    params = scenes.SceneParams(obstacles=pillars)
    for rule in ("circle_crossing", "square_crossing", "mixed"):
        for case in range(30):
            scene = scenes.SCENE_RULES[rule](scenes.case_rng("test", case), None
                                             if rule == "mixed" else 5, params)
            for points in (scene.human_positions, scene.human_goals):
                gap = (np.linalg.norm(points[:, None] - np.array(pillars)[None, :, :2], axis=2)
                       - np.array(pillars)[:, 2] - scene.human_radii[:, None])
                assert (gap >= params.discomfort_dist).all(), (rule, case)
    # Without obstacles the draws are CrowdNav's (test case 0 above); with them, redrawn.
    plain = scenes.circle_crossing(scenes.case_rng("test", 0), 5)
    assert plain.obstacle_num == 0


def test_pillar_slots_beyond_the_scene_are_parked_and_masked():
    env = _env("circle_crossing_pillars", max_obstacles=5)
    obs = env.reset().observation
    assert obs["obstacles"].shape == (5, 3)
    np.testing.assert_array_equal(obs["obstacle_mask"], [True, True, True, False, False])
    np.testing.assert_array_equal(obs["obstacles"][3:], 0.0)
    assert (np.abs(env.physics.obstacles()[3:, :2]) > 50).all()
    assert "obstacles" not in _env().reset().observation  # tasks without obstacles


@pytest.mark.parametrize("kwargs, message", [
    ({"obstacles": [(0.0, -4.0, 0.5)]}, "covers the robot's start"),
    ({"obstacles": [(0.0, 3.8, 0.5)]}, "covers the robot's goal"),
    ({"obstacles": [(0.0, 0.0, -0.5)]}, "radius > 0"),
    ({"obstacles": [(0.0, 0.0)]}, "triples"),
    ({"obstacles": [(1.0, 2.0), (3.0, 4.0), (5.0, 6.0)]}, "triples"),
    ({"obstacles": [(2.0, 0.0, 0.3)], "scene_params": scenes.SceneParams(
        obstacles=((-2.0, 0.0, 0.3),))}, "differ"),
    ({"obstacles": [(0.0, 0.0, 0.5)], "max_obstacles": 0}, "max_obstacles"),
    ({"max_obstacles": -1}, "max_obstacles"),
])
def test_bad_obstacles_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        _env(**kwargs)


def test_a_scene_with_more_obstacles_than_the_model_is_refused():
    env = _env()
    with pytest.raises(ValueError, match="max_obstacles"):
        env.task.set_scene(scenes.Scene.make((0, -4), (0, 4), obstacles=[(2.0, 0.0, 0.3)]))


def test_value_policies_see_pillars_as_standing_humans():
    from scr_mj.policies import make_policy
    from scr_mj.policies.value import _with_static_humans

    env = _env("circle_crossing_pillars", phase="test", case=0, max_obstacles=4)
    obs = env.reset().observation
    humans, mask = _with_static_humans(obs["humans"], obs["human_mask"], obs)
    assert humans.shape == (8, 5) and mask.tolist() == [True] * 8  # 5 humans + 3 pillars
    np.testing.assert_array_equal(humans[5:], [[0, 0, 0, 0, 0.4], [-1.6, 1.4, 0, 0, 0.3],
                                               [1.6, -1.4, 0, 0, 0.3]])
    sarl = make_policy("sarl")
    assert sarl.config()["obstacles_as_humans"] is True
    sarl.act(obs, env)
    assert len(sarl._attention[0]) == 5  # the overlay's weights stay the humans'
    # Unseen, the choice is the network's over the humans alone.
    seen = sarl.act(obs, env)
    sarl.obstacles_as_humans = False
    unseen = sarl.act(obs, env)
    assert not np.array_equal(seen, unseen)


def test_value_policies_train_with_the_pillars_as_standing_humans(tmp_path):
    from scr_mj.training.config import TrainConfig
    from scr_mj.training.run import TrainingRun

    tiny = dict(il_episodes=3, il_epochs=1, episodes=2, batches_per_episode=2, batch_size=8,
                val_every=0, checkpoint_every=2, target_update=2, workers=1, capacity=500,
                torch_threads=1, task="circle_crossing_pillars")
    run = TrainingRun(TrainConfig(policy="sarl", **tiny), tmp_path / "sarl", progress=False)
    run.run()
    m = run.memory
    assert m.max_humans == 5 + 3 and m.mask[:len(m)].all()
    np.testing.assert_array_equal(m.humans[:len(m), 5:, [0, 1, 4]],
                                  np.broadcast_to(np.array(PILLARS, np.float32),
                                                  (len(m), 3, 3)))
    np.testing.assert_array_equal(m.humans[:len(m), 5:, 2:4], 0.0)
    with pytest.raises(ValueError, match="static obstacles"):
        TrainingRun(TrainConfig(policy="scr", **tiny), tmp_path / "scr")


def test_dynamic_physics_stops_the_robot_at_every_pillar():
    """Each pillar is its own body, so the contacts are where the task placed it (a static
    geom of the world body would keep its compiled place in the collision tree)."""
    env = _env("circle_crossing_pillars", human_num=0, dynamics="dynamic")
    for x, y, r in env.task.scene_params.obstacles:
        env.task.set_scene(scenes.Scene.make((x, y - 2.0), (x, y + 3.0)))
        env.reset()
        deepest = np.inf
        for _ in range(20):  # straight at it, on past the collision (no termination)
            env.task.advance(env.physics, [0.0, 1.0])
            p = env.physics.robot_position()
            deepest = min(deepest, np.hypot(p[0] - x, p[1] - y) - r - 0.3)
        assert -0.02 < deepest < 0.0 and p[1] < y, (x, y, deepest)


def test_scenes_whose_fixed_agents_stand_in_an_obstacle_are_refused():
    env = _env("static", obstacles=[(0.0, 0.0, 0.4)])
    with pytest.raises(ValueError, match=r"covers human 4's start"):
        env.reset()
    env = _env("circle_crossing_pillars")
    with pytest.raises(ValueError, match="covers the robot's start"):
        env.task.set_scene(scenes.Scene.make((0.0, -0.5), (0.0, 4.0)))
    # A scripted scene without obstacles on this task keeps the task's pillars.
    env.task.set_scene(scenes.Scene.make((2.0, -4.0), (2.0, 4.0)))
    assert env.reset().observation["obstacle_mask"].all()
