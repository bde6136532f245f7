"""The batched Gymnasium vector env: scene i plays what the single env plays, info, wrappers."""

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, VectorEnv

import scr_mj.gym  # noqa: F401 (registers the ids)
from scr_mj import actions, scenes
from scr_mj.batch import Batch, ScenePhysicsError
from scr_mj.gym import DiscreteVectorActions, FlatVectorObservation
from scr_mj.gym.vector import STEP_INFO, CrowdNavVectorEnv
from scr_mj.tasks import load

ID = "scr_mj/CircleCrossing-v1"


def _vec(num_envs, id=ID, **kwargs):
    return gymnasium.make_vec(id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                              **kwargs)


def _row(observation, i):
    return {key: value[i] for key, value in observation.items()}


def _assert_obs_equal(a, b):
    assert list(a) == list(b)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def _assert_info_equal(vector_info, i, single_info):
    """Scene i's entries of a vector info (a dict of masked arrays) equal a single info."""
    for key, value in single_info.items():
        assert vector_info[f"_{key}"][i], key
        if isinstance(value, dict):
            _assert_info_equal(vector_info[key], i, value)
        else:
            assert vector_info[key][i] == value, key


def test_make_vec_gives_the_batched_env():
    env = _vec(4, dynamics="kinematic")
    assert isinstance(env.unwrapped, CrowdNavVectorEnv)
    assert isinstance(env, VectorEnv)
    assert isinstance(env.unwrapped.batch, Batch)
    assert env.unwrapped.batch.num_scenes == 4
    assert env.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    single = gymnasium.make(ID, dynamics="kinematic")
    assert env.single_observation_space == single.observation_space
    assert env.single_action_space == single.action_space
    assert env.observation_space["humans"].shape == (4, 5, 5)
    assert env.action_space.shape == (4, 2)
    observation, _ = env.reset(seed=0)
    assert env.observation_space.contains(observation)


def test_the_humans_reaction_reaches_the_task_of_make_and_make_vec():
    single = gymnasium.make(ID, human_reaction="yield", reaction_params={"yield_horizon": 2.0})
    assert single.unwrapped.dm_env.task.human_reaction == "yield"
    assert single.unwrapped.dm_env.task.reaction_params.yield_horizon == 2.0
    vec = _vec(2, human_reaction="hurry")
    assert vec.unwrapped.batch.task.human_reaction == "hurry"
    with pytest.raises(ValueError, match="human_reaction.*'run'"):
        _vec(2, human_reaction="run")


@pytest.mark.parametrize("id, kwargs", [
    (ID, {"dynamics": "kinematic"}),
    (ID, {"dynamics": "dynamic"}),
    ("scr_mj/CircleCrossingPillars-v1", {"dynamics": "kinematic", "human_num": 3}),
    (ID, {"dynamics": "kinematic", "human_reaction": "yield",
          "reaction_params": {"yield_distance": 2.0}}),
    (ID, {"dynamics": "dynamic", "human_reaction": "hurry"}),
])
def test_scene_i_plays_the_single_envs_episodes(id, kwargs):
    # A 3 s time limit: episodes end (by collision, success or time) and scenes reset.
    n = 3
    kwargs = {**kwargs, "time_limit": 3.0}
    env = _vec(n, id, **kwargs)
    singles = [gymnasium.make(id, **kwargs).unwrapped for _ in range(n)]
    observation, info = env.reset(seed=20)
    np.testing.assert_array_equal(info["case"], [20, 21, 22])
    single_obs = []
    for i, single in enumerate(singles):
        obs, single_info = single.reset(seed=20 + i)
        assert single_info["case"] == info["case"][i]
        _assert_obs_equal(_row(observation, i), obs)
        single_obs.append(obs)
    rng = np.random.default_rng(1)
    ended = 0
    for _ in range(30):
        a = rng.uniform(-1, 1, (n, 2))
        observation, reward, terminated, truncated, info = env.step(a)
        for i, single in enumerate(singles):
            obs, r, term, trunc, single_info = single.step(a[i])
            assert (reward[i], terminated[i], truncated[i]) == (r, term, trunc)
            if term or trunc:
                ended += 1
                _assert_obs_equal(info["final_obs"][i], obs)
                _assert_info_equal(info["final_info"], i, single_info)
                case = info["final_info"]["case"][i]
                assert case == single.task.case
                # The scene goes on with its case + N, starting where a fresh reset starts.
                obs, _ = single.reset(options={"case": case + n})
                assert info["case"][i] == case + n
                assert not info["_event"][i]
            else:
                _assert_info_equal(info, i, single_info)
                assert not info.get("_final_obs", np.zeros(n, bool))[i]
            _assert_obs_equal(_row(observation, i), obs)
    assert ended >= n


def test_seeds_and_options_choose_the_cases():
    env = _vec(3, dynamics="kinematic")
    _, info = env.reset(seed=[7, 3, 100])
    np.testing.assert_array_equal(info["case"], [7, 3, 100])
    _, info = env.reset(options={"case": 498, "phase": "test"})
    np.testing.assert_array_equal(info["case"], [498, 499, 0])
    assert list(info["phase"]) == ["test"] * 3
    assert env.unwrapped.phase == "test"
    expected = load("circle_crossing", task_kwargs={"phase": "test", "case": 499}).reset()
    observation, _ = env.reset(options={"case": 499})
    np.testing.assert_array_equal(observation["humans"][0], expected.observation["humans"])
    _, info = env.reset(seed=scenes.CASE_COUNTS["test"] + 1)
    np.testing.assert_array_equal(info["case"], [1, 2, 3])
    # A task made with a case of one phase switches to a phase without that case.
    env = _vec(2, dynamics="kinematic", phase="test", case=400)
    _, info = env.reset(options={"phase": "val", "case": 99})
    np.testing.assert_array_equal(info["case"], [99, 0])


@pytest.mark.parametrize("seed, match", [
    (1.5, "1.5"), ("3", "'3'"), (True, "True"), (-1, "-1"), ([1, 2], r"\[1, 2\]"),
    ([1, 2, 3.5], "3.5"), ([1, None, 2], "None"),
])
def test_bad_seeds_are_named(seed, match):
    env = _vec(3, dynamics="kinematic")
    with pytest.raises(ValueError, match=match):
        env.reset(seed=seed)


def test_bad_input_is_named():
    for n in (0, -2, 2.0, "4", True):
        with pytest.raises(ValueError, match="num_envs"):
            _vec(n)
    with pytest.raises(ValueError, match="humans_num"):
        _vec(2, humans_num=3)
    with pytest.raises(gymnasium.error.Error, match="CircleCrosing"):
        gymnasium.make_vec("scr_mj/CircleCrosing-v1", num_envs=2,
                           vectorization_mode="vector_entry_point")
    env = _vec(3, dynamics="kinematic")
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros((3, 2)))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"\(3, 2\).*\(2, 2\)"):
        env.step(np.zeros((2, 2)))
    bad = np.zeros((3, 2))
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match="scene 1"):
        env.step(bad)
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"cases": [1, 2, 3]})
    # Nothing stepped: the scenes are still at time 0.
    observation, *_ = env.step(np.zeros((3, 2)))
    np.testing.assert_allclose(observation["time"], 0.25)


def test_flat_vector_observation_matches_the_single_flattening():
    env = FlatVectorObservation(_vec(2, "scr_mj/CircleCrossingPillars-v1",
                                     dynamics="kinematic", human_num=0))
    dict_env = _vec(2, "scr_mj/CircleCrossingPillars-v1", dynamics="kinematic", human_num=0)
    flat, _ = env.reset(seed=0)
    observation, _ = dict_env.reset(seed=0)
    space = dict_env.single_observation_space
    assert flat.shape == (2, 9 + 1 + 9 + 3) == env.observation_space.shape  # no humans
    for i in range(2):
        np.testing.assert_array_equal(flat[i],
                                      gymnasium.spaces.flatten(space, _row(observation, i)))
    # Straight at the central pillar: both episodes end by collision, final_obs flattened.
    for _ in range(100):
        a = np.tile([0.0, 1.0], (2, 1))
        flat, _, terminated, _, info = env.step(a)
        _, _, _, _, dict_info = dict_env.step(a)
        if terminated.any():
            break
    assert terminated.all()
    for i in range(2):
        np.testing.assert_array_equal(
            info["final_obs"][i], gymnasium.spaces.flatten(space, dict_info["final_obs"][i]))
    assert info["final_info"]["event"][0] == "collision"


def test_discrete_vector_actions_drive_every_scene():
    env = DiscreteVectorActions(_vec(3, dynamics="kinematic", human_num=0))
    assert env.single_action_space == gymnasium.spaces.Discrete(81)
    assert env.action_space == gymnasium.spaces.MultiDiscrete([81, 81, 81])
    env.reset(seed=0)
    indices = np.array([0, 7, 80])
    observation, *_ = env.step(indices)
    np.testing.assert_allclose(observation["robot"][:, 2:4],
                               actions.holonomic_actions(1.0)[indices], atol=1e-12)
    for bad in ([0, 1], [0, 1, 81], [0.0, 1.0, 2.0]):
        with pytest.raises(ValueError, match="discrete actions"):
            env.step(np.asarray(bad))


def test_step_info_keys():
    env = _vec(2, dynamics="kinematic")
    env.reset(seed=0)
    _, reward, *_, info = env.step(np.zeros((2, 2)))
    for key in STEP_INFO:
        assert info[f"_{key}"].all()
    terms = info["reward_terms"]
    np.testing.assert_allclose(reward, terms["goal"] + terms["collision"] + terms["discomfort"])
    assert "final_obs" not in info


@pytest.mark.parametrize("on_physics_error", ["raise", "reset"])
def test_a_scene_whose_physics_fails_is_named_or_truncated(on_physics_error):
    # An invalid integrator makes MuJoCo fail scene 0 alone (as in tests/test_batch.py).
    env = _vec(2, dynamics="dynamic", on_physics_error=on_physics_error)
    env.reset(seed=5)
    env.unwrapped.batch._physics.mj.expand("opt.integrator")[0] = 99
    actions = np.array([[0.0, 1.0], [0.0, 1.0]])
    if on_physics_error == "raise":
        with pytest.raises(ScenePhysicsError, match=r"scene 0 \(case 5\)"):
            env.step(actions)
        return
    observation, reward, terminated, truncated, info = env.step(actions)
    assert (terminated.tolist(), truncated.tolist()) == ([False, False], [True, False])
    assert info["final_info"]["event"][0] == "physics_error"
    assert info["final_info"]["case"][0] == 5 and info["case"][0] == 7
    assert reward[0] == 0.0
    assert observation["time"][0, 0] == 0.0 and observation["time"][1, 0] == pytest.approx(0.25)
