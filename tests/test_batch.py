"""The batched simulator: scene i of a batch is, bit for bit, the single task on its case.

Every exactness test records a batch run (observations, rewards, events, distances, human
commands, finished episodes) and replays each scene's episodes in `scr_mj.tasks.load` with the
same cases and actions, comparing with ``np.array_equal`` / ``==`` (no tolerance).
"""

import numpy as np
import pytest

from scr_mj import actions, reactions, scenes
from scr_mj.batch import EVENTS, PHYSICS_ERROR, Batch, ScenePhysicsError
from scr_mj.tasks import load


def _policy(robot, rng):
    """Go-to-goal at a random speed with noise: success, collision and timeout all happen."""
    to_goal = robot[5:7] - robot[0:2]
    action = to_goal / max(np.linalg.norm(to_goal), 1e-9) * rng.uniform(0.7, 1.3)
    return action + rng.uniform(-0.2, 0.2, 2)


def _row(observation, i):
    return {key: value[i].copy() for key, value in observation.items()}


def _record(sim, steps, seed=0):
    """Runs `sim` for `steps` steps; per scene, its episodes: (case, first observation, steps,
    outcome), each step (action, final observation, reward, discount, last, event, min
    distance, obstacle distance, discomfort, human commands, reward terms)."""
    n = sim.num_scenes
    rngs = [np.random.RandomState(seed + i) for i in range(n)]
    observation = sim.reset()
    episodes = [[[int(sim.cases[i]), _row(observation, i), [], None]] for i in range(n)]
    for _ in range(steps):
        acts = np.stack([_policy(observation["robot"][i], rngs[i]) for i in range(n)])
        result = sim.step(acts)
        f = result.finished
        for i in range(n):
            episode = episodes[i][-1]
            episode[2].append((
                acts[i], _row(result.final_observation, i), result.reward[i],
                result.discount[i], bool(result.last[i]), EVENTS[result.event[i]],
                result.min_distance[i], result.obstacle_distance[i],
                bool(result.discomfort[i]), result.human_commands[i].copy(),
                {k: v[i] for k, v in result.reward_terms.items()}))
            if result.last[i]:
                k = int(np.flatnonzero(f.scenes == i)[0])
                episode[3] = (int(f.cases[k]), EVENTS[f.events[k]], f.returns[k],
                              int(f.lengths[k]))
                episodes[i].append([int(sim.cases[i]), _row(result.observation, i), [], None])
        observation = result.observation
    return episodes


def _assert_same_observation(single, batched, where):
    assert single.keys() == batched.keys(), where
    for key in single:
        assert single[key].dtype == batched[key].dtype, (where, key)
        assert np.array_equal(single[key], batched[key]), (where, key)


def _replay(task_name, episodes, task_kwargs):
    """Replays the recorded episodes in the single task; returns the steps compared and the
    episodes that ended."""
    env = load(task_name, task_kwargs=task_kwargs)
    compared = ended = 0
    for i, scene_episodes in enumerate(episodes):
        for case, first, steps, outcome in scene_episodes:
            env.task.set_next_case(case)
            timestep = env.reset()
            assert env.task.case == case
            _assert_same_observation(timestep.observation, first, (i, case, "reset"))
            total = 0.0
            for t, (action, obs, reward, discount, last, event, d_min, d_obstacle, discomfort,
                    commands, terms) in enumerate(steps):
                timestep = env.step(action)
                info = env.task.last_step
                where = (i, case, t)
                _assert_same_observation(timestep.observation, obs, where)
                assert timestep.reward == reward, where
                assert timestep.discount == discount, where
                assert timestep.last() == last, where
                assert info.event == event, where
                assert info.min_distance == d_min, where
                assert info.obstacle_distance == d_obstacle, where
                assert info.discomfort == discomfort, where
                assert np.array_equal(info.human_commands, commands), where
                assert info.reward_terms == terms, where
                total += timestep.reward
                compared += 1
            if outcome is not None:
                assert outcome == (case, env.task.last_step.event, total, len(steps)), (i, case)
                ended += 1
    return compared, ended


EXACT = [
    # (task, N, threads, steps, task arguments)
    ("circle_crossing", 1, 1, 45, dict(phase="test", case=3)),
    ("circle_crossing", 7, 1, 40, dict(random=1)),
    ("circle_crossing", 7, 2, 40, dict(random=1)),
    ("circle_crossing", 64, 2, 10, dict(random=2, time_limit=1.5)),
    ("circle_crossing_pillars", 7, 2, 40, dict(random=3)),
    ("circle_crossing_invisible", 7, 1, 40, dict(random=4, reward="scr")),
    ("mixed", 7, 2, 40, dict(random=5, reward="paper", time_limit=6.0)),
    ("square_crossing", 7, 1, 30, dict(human_num=3, max_humans=5, orca_precision="float32",
                                       phase="val", case=90)),
    # per-scene radii and speeds: per-simulation model fields in dynamic mode
    ("circle_crossing", 7, 2, 40, dict(random=8, scene_params=scenes.SceneParams(
        randomize_attributes=True))),
    # every reaction to the robot (the ones that depend on the state with wide zones, so
    # they act often), also with pillars and sampled crowds
    *[("circle_crossing", 7, 2, 40, dict(random=20 + k, human_reaction=reaction,
                                         reaction_params={"yield_distance": 2.0,
                                                          "hurry_distance": 3.0}))
      for k, reaction in enumerate(reactions.REACTIONS)],
    ("circle_crossing_pillars", 7, 2, 40, dict(random=25, human_reaction="yield")),
    ("mixed", 7, 2, 40, dict(random=26, human_reaction="hurry", time_limit=6.0)),
]


@pytest.mark.parametrize("dynamics", ["kinematic", "dynamic"])
@pytest.mark.parametrize(("task_name", "n", "threads", "steps", "kwargs"), EXACT)
def test_each_scene_is_the_single_task_bit_for_bit(task_name, n, threads, steps, kwargs,
                                                   dynamics):
    kwargs = dict(kwargs, dynamics=dynamics)
    sim = Batch(task_name, n, task_kwargs=kwargs, threads=threads)
    episodes = _record(sim, steps, seed=10 * n)
    compared, ended = _replay(task_name, episodes, kwargs)
    assert compared == n * steps
    assert ended > 0  # auto-resets happened and were compared too


def test_runs_reach_every_event():
    kwargs = dict(dynamics="kinematic", random=6, time_limit=8.5)
    episodes = _record(Batch("circle_crossing", 16, task_kwargs=kwargs), 90)
    events = {step[5] for scene in episodes for episode in scene for step in episode[2]}
    assert {"success", "collision", "timeout", "discomfort", "none"} <= events


def test_scene_i_plays_its_own_case_stream():
    sim = Batch("circle_crossing", 3, task_kwargs=dict(phase="test", case=498,
                                                       dynamics="kinematic"))
    sim.reset()
    assert sim.cases.tolist() == [498, 499, 0]
    assert sim.next_cases.tolist() == [1, 2, 3]
    sim.set_next_case(1, 42)
    sim = Batch("circle_crossing", 2, task_kwargs=dict(phase="val", dynamics="kinematic"),
                cases=[5, 9])
    sim.reset()
    assert sim.cases.tolist() == [5, 9]
    sim.set_next_case(0, 77)
    sim.reset()
    assert sim.cases.tolist() == [77, 11]
    # train without a case: the first one is the single task's draw from its random state
    first = load("circle_crossing", task_kwargs=dict(random=9)).task
    first.initialize_episode(load("circle_crossing").physics)
    sim = Batch("circle_crossing", 2, task_kwargs=dict(random=9))
    sim.reset()
    assert sim.cases.tolist() == [first.case, first.case + 1]


def test_observations_follow_the_task_specs_with_a_scene_axis():
    sim = Batch("circle_crossing_pillars", 5, task_kwargs=dict(dynamics="kinematic", random=0))
    observation = sim.reset()
    spec = sim.observation_spec()
    assert list(observation) == list(spec)
    for key, s in spec.items():
        assert observation[key].shape == (5, *s.shape) and observation[key].dtype == s.dtype
    assert sim.action_spec().shape == (2,)


@pytest.mark.parametrize("dynamics", ["kinematic", "dynamic"])
@pytest.mark.parametrize("task_name", ["circle_crossing", "circle_crossing_pillars", "mixed"])
def test_lookahead_of_every_scene_is_the_single_tasks(task_name, dynamics):
    kwargs = dict(dynamics=dynamics, random=7, reward="scr")
    n, steps = 6, 9
    sim = Batch(task_name, n, task_kwargs=kwargs, threads=2)
    episodes = _record(sim, steps, seed=3)
    candidates = actions.holonomic_actions(1.0) * 1.2  # beyond v_pref: clipped
    per_scene = np.stack([candidates * (0.5 + 0.1 * i) for i in range(n)])
    shared, own = sim.lookahead(candidates), sim.lookahead(per_scene)
    assert shared.robot_states.shape == (n, len(candidates), 9)
    assert shared.human_states.shape == (n, sim.task.max_humans, 5)
    env = load(task_name, task_kwargs=kwargs)
    for i, scene_episodes in enumerate(episodes):
        case, _, steps_, _ = scene_episodes[-1]
        env.task.set_next_case(case)
        env.reset()
        for step in steps_:
            env.step(step[0])
        for batched, cands in ((shared, candidates), (own, per_scene[i])):
            single = env.task.lookahead(env.physics, cands)
            for field in single._fields:
                a, b = getattr(single, field), getattr(batched, field)[i]
                assert a.dtype == b.dtype and np.array_equal(a, b), (i, field)


def test_bad_batch_arguments_are_named():
    for n in (0, -3):
        with pytest.raises(ValueError, match=rf"num_scenes must be >= 1, got {n}"):
            Batch("circle_crossing", n)
    for n in (2.0, True, "4"):
        with pytest.raises(ValueError, match="num_scenes must be an int"):
            Batch("circle_crossing", n)
    with pytest.raises(ValueError, match="threads must be >= 0, got -1"):
        Batch("circle_crossing", 2, threads=-1)
    with pytest.raises(ValueError, match="on_physics_error must be one of"):
        Batch("circle_crossing", 2, on_physics_error="ignore")
    with pytest.raises(ValueError, match="unknown task 'circle'"):
        Batch("circle", 2)
    with pytest.raises(ValueError, match="unknown task keyword argument"):
        Batch("circle_crossing", 2, task_kwargs={"humans": 3})
    with pytest.raises(ValueError, match="dynamics must be one of"):
        Batch("circle_crossing", 2, task_kwargs={"dynamics": "fast"})
    with pytest.raises(ValueError, match=r"cases must be 2 ints"):
        Batch("circle_crossing", 2, cases=[1, 2, 3])
    with pytest.raises(ValueError, match=r"case must be in \[0, 500\)"):
        Batch("circle_crossing", 2, task_kwargs={"phase": "test"}, cases=[1, 500])
    sim = Batch("circle_crossing", 2, task_kwargs={"phase": "test"})
    with pytest.raises(ValueError, match="scene must be < num_scenes=2, got 2"):
        sim.set_next_case(2, 0)
    with pytest.raises(ValueError, match=r"case must be in \[0, 500\)"):
        sim.set_next_case(0, -1)
    with pytest.raises(RuntimeError, match="reset"):
        sim.step(np.zeros((2, 2)))


@pytest.mark.parametrize(("actions_", "message"), [
    (np.zeros((3, 2)), r"shape \(4, 2\).*got \(3, 2\)"),
    (np.zeros((4, 3)), r"shape \(4, 2\).*got \(4, 3\)"),
    (np.zeros(2), r"shape \(4, 2\).*got \(2,\)"),
    ([[0, 1], [0, 1], [0, np.nan], [0, 1]], r"finite: scene 2 has \[0.0, nan\]"),
    ([[0, 1], [np.inf, 1], [0, 1], [0, 1]], r"finite: scene 1 has \[inf, 1.0\]"),
    ("fast", r"numeric \(4, 2\) array"),
    ([[0, 1], [0, 1], [0, 1], [0, None]], r"finite: scene 3 has \[0.0, nan\]"),
    ([[0, 1], [0, 1], [0, 1], [0, 1j]], r"numeric \(4, 2\) array"),
])
@pytest.mark.parametrize("dynamics", ["kinematic", "dynamic"])
def test_bad_actions_step_nothing(actions_, message, dynamics):
    sim = Batch("circle_crossing", 4, task_kwargs={"dynamics": dynamics, "random": 0})
    sim.reset()
    sim.step(np.tile([0.0, 1.0], (4, 1)))
    before = (sim.steps, sim._physics.positions.copy(), sim._physics.time.copy(),
              sim.human_commands)
    with pytest.raises(ValueError, match=message):
        sim.step(actions_)
    after = (sim.steps, sim._physics.positions, sim._physics.time, sim.human_commands)
    for a, b in zip(before, after, strict=True):
        assert np.array_equal(a, b)


def test_bad_lookahead_candidates_are_named():
    sim = Batch("circle_crossing", 3, task_kwargs={"dynamics": "kinematic"})
    with pytest.raises(RuntimeError, match="reset"):
        sim.lookahead(np.zeros((2, 2)))
    sim.reset()
    with pytest.raises(ValueError, match=r"shape \(K, 2\) or \(3, K, 2\), got \(2, 5, 2\)"):
        sim.lookahead(np.zeros((2, 5, 2)))
    with pytest.raises(ValueError, match="finite.*scene 1"):
        sim.lookahead([np.zeros((4, 2)), np.full((4, 2), np.nan), np.zeros((4, 2))])


def _integrator(sim):
    return sim._physics.mj.expand("opt.integrator")


@pytest.mark.parametrize("on_physics_error", ["raise", "reset"])
def test_a_failing_scene_is_reported_and_the_others_go_on_exactly(on_physics_error):
    kwargs = dict(dynamics="dynamic", phase="test", case=20)
    sim = Batch("circle_crossing", 4, task_kwargs=kwargs, threads=2,
                on_physics_error=on_physics_error)
    twin = Batch("circle_crossing", 4, task_kwargs=kwargs, threads=2)
    observation = sim.reset()
    twin.reset()
    go = np.tile([0.0, 1.0], (4, 1))
    for _ in range(3):
        observation = sim.step(go).observation
        twin.step(go)
    integrator = _integrator(sim)
    good = integrator[2]
    integrator[2] = 99  # MuJoCo raises in scene 2: unknown integrator
    if on_physics_error == "raise":
        with pytest.raises(ScenePhysicsError, match=r"1 of 4 scenes: scene 2 \(case 22\)"
                                                    r".*invalid integrator") as caught:
            sim.step(go)
        error = caught.value
        assert error.scenes.tolist() == [2] and error.cases.tolist() == [22]
        result = error.result
    else:
        result = sim.step(go)
    twin_result = twin.step(go)
    assert result.failed.tolist() == [False, False, True, False]
    assert result.event[2] == PHYSICS_ERROR and EVENTS[PHYSICS_ERROR] == "physics_error"
    assert result.last[2] and result.reward[2] == 0.0
    assert result.finished.scenes.tolist() == [2] and result.finished.cases.tolist() == [22]
    # The failed scene's final observation is its state before the step; it was reset.
    assert np.array_equal(result.final_observation["robot"][2], observation["robot"][2])
    assert sim.cases[2] == 26 and sim.steps[2] == 0
    integrator[2] = good
    for key in result.observation:
        keep = [0, 1, 3]
        assert np.array_equal(result.observation[key][keep], twin_result.observation[key][keep])
    for _ in range(4):
        a, b = sim.step(go), twin.step(go)
        assert np.array_equal(a.reward[[0, 1, 3]], b.reward[[0, 1, 3]])
        assert np.array_equal(a.observation["humans"][[0, 1, 3]],
                              b.observation["humans"][[0, 1, 3]])
        assert not a.failed.any()


def test_a_scene_with_a_physics_warning_fails_alone():
    sim = Batch("circle_crossing", 3, task_kwargs=dict(dynamics="dynamic", phase="val"))
    sim.reset()
    sim._physics.positions[1, 0, 0] = np.nan  # MuJoCo warns (bad qpos) and resets the data
    with pytest.raises(ScenePhysicsError, match=r"scene 1 \(case 1\): MuJoCo warning "
                                                r"mjWARN_BADQPOS") as caught:
        sim.step(np.zeros((3, 2)))
    result = caught.value.result
    assert result.failed.tolist() == [False, True, False]
    assert np.isfinite(result.observation["robot"]).all()


def test_a_robot_v_pref_beyond_the_servo_range_is_refused():
    # The task config refuses a v_pref the velocity servos cannot reach, so no batch of
    # scenes is built whose clipped commands could leave the servos' range.
    params = scenes.SceneParams(robot_v_pref=4.0)
    with pytest.raises(ValueError, match="robot_v_pref=4 m/s is beyond the velocity servos"):
        Batch("circle_crossing", 2, task_kwargs=dict(dynamics="kinematic", scene_params=params))


@pytest.mark.parametrize("task_name", ["circle_crossing_pillars", "mixed"])
def test_each_scenes_model_is_the_single_tasks(task_name):
    kwargs = dict(dynamics="dynamic", random=11,
                  scene_params=scenes.SceneParams(randomize_attributes=True))
    if task_name == "circle_crossing_pillars":
        kwargs["max_obstacles"] = 4  # a parked pillar slot too
    sim = Batch(task_name, 5, task_kwargs=kwargs)
    sim.reset()
    env = load(task_name, task_kwargs=kwargs)
    for i, case in enumerate(sim.cases.tolist()):
        env.task.set_next_case(case)
        env.reset()
        single, batched = env.physics.model.ptr, sim._physics.model(i)
        for field in ("geom_size", "geom_rbound", "geom_aabb", "body_pos", "site_pos"):
            assert np.array_equal(getattr(single, field), getattr(batched, field)), (i, field)
        assert np.array_equal(env.physics.data.qpos, sim._physics.data(i).qpos)


EXACT_FORCE_MODELS = [
    # (task, N, threads, steps, task arguments): the Social Force models' crowds
    ("circle_crossing", 7, 2, 40, dict(random=11)),
    ("circle_crossing_pillars", 5, 2, 40, dict(random=12)),
    ("circle_crossing_invisible", 5, 1, 30, dict(random=13)),
    ("mixed", 5, 2, 40, dict(random=14, time_limit=6.0, human_groups=2)),
]


@pytest.mark.parametrize("human_model", ["sfm", "hsfm"])
@pytest.mark.parametrize("dynamics", ["kinematic", "dynamic"])
@pytest.mark.parametrize(("task_name", "n", "threads", "steps", "kwargs"), EXACT_FORCE_MODELS)
def test_each_scene_is_the_single_task_bit_for_bit_with_force_models(
        task_name, n, threads, steps, kwargs, dynamics, human_model):
    kwargs = dict(kwargs, dynamics=dynamics, human_model=human_model)
    sim = Batch(task_name, n, task_kwargs=kwargs, threads=threads)
    episodes = _record(sim, steps, seed=10 * n)
    compared, ended = _replay(task_name, episodes, kwargs)
    assert compared == n * steps
    assert ended > 0
