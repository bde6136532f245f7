"""Registry-wide checks of every task, in the spirit of dm_control's suite_test.py."""

import numpy as np
import pytest
from dm_env import StepType

from scr_mj import tasks

# Scenes without any randomness: the user-study crossing puts its one human at a fixed place.
FIXED_SCENE_TASKS = {"crossing_90"}


def _go_to_goal(timestep):
    robot = timestep.observation["robot"]
    to_goal = robot[5:7] - robot[0:2]
    return to_goal / max(np.linalg.norm(to_goal), 1e-9)


def _rollout(env, steps, rng=None):
    """Observations of `steps` control steps (resetting when an episode ends)."""
    timestep = env.reset()
    out = [timestep]
    for _ in range(steps):
        action = _go_to_goal(timestep)
        if rng is not None:
            action = action + rng.uniform(-0.5, 0.5, 2)
        timestep = env.step(action) if not timestep.last() else env.reset()
        out.append(timestep)
    return out


@pytest.fixture(params=tasks.ALL_TASKS)
def task_name(request):
    return request.param


@pytest.mark.parametrize("dynamics", ["dynamic", "kinematic"])
def test_deterministic_under_seed(task_name, dynamics):
    runs = []
    for _ in range(2):
        env = tasks.load(task_name, task_kwargs={"random": 7, "dynamics": dynamics})
        runs.append(_rollout(env, 60, rng=np.random.RandomState(3)))
    for a, b in zip(*runs, strict=True):
        assert a.step_type == b.step_type
        assert a.reward == b.reward
        for key in a.observation:
            np.testing.assert_array_equal(a.observation[key], b.observation[key])


def test_observations_match_specs_and_are_finite(task_name):
    env = tasks.load(task_name)
    obs_spec = env.observation_spec()
    action_spec = env.action_spec()
    assert action_spec.shape == (2,)
    for timestep in _rollout(env, 120, rng=np.random.RandomState(0)):
        assert list(timestep.observation) == list(obs_spec)
        for name, spec in obs_spec.items():
            value = timestep.observation[name]
            spec.validate(value)
            assert spec.name == name  # components named
            assert np.all(np.isfinite(value))
        if timestep.step_type != StepType.FIRST:
            assert np.isfinite(timestep.reward)
            assert 0.0 <= timestep.discount <= 1.0


def test_train_phase_starts_are_randomised(task_name):
    env = tasks.load(task_name, task_kwargs={"random": 1})
    starts = [env.reset().observation["humans"].copy() for _ in range(4)]
    distinct = {s.tobytes() for s in starts}
    if task_name in FIXED_SCENE_TASKS:
        assert len(distinct) == 1
    else:
        assert len(distinct) == 4
    # A different seed gives a different training stream.
    other = tasks.load(task_name, task_kwargs={"random": 2}).reset().observation["humans"]
    assert (task_name in FIXED_SCENE_TASKS) == np.array_equal(other, starts[0])


def test_unknown_task_name_is_named():
    with pytest.raises(ValueError, match="circle_crosing"):
        tasks.load("circle_crosing")


@pytest.mark.parametrize(
    "kwargs, needle",
    [
        ({"human_num": -1}, "human_num"),
        ({"human_num": 2.5}, "2.5"),
        ({"dynamics": "rigid"}, "rigid"),
        ({"reward": "sparse"}, "sparse"),
        ({"phase": "dev"}, "dev"),
        ({"phase": "test", "case": 500}, "500"),
        ({"phase": "val", "case": -1}, "-1"),
        ({"time_limit": 0}, "time_limit"),
        ({"max_humans": 2}, "max_humans"),
        ({"robot_visible": "yes"}, "yes"),
        ({"humans": 5}, "humans"),
        ({"human_num": None}, "human_num"),
        ({"orca_precision": "half"}, "half"),
    ],
)
def test_bad_task_kwargs_are_named(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        tasks.load("circle_crossing", task_kwargs=kwargs)


def test_invisible_task_refuses_visible_robot():
    with pytest.raises(ValueError, match="robot_visible"):
        tasks.load("circle_crossing_invisible", task_kwargs={"robot_visible": True})
    # The same value is fine.
    tasks.load("circle_crossing_invisible", task_kwargs={"robot_visible": False})
