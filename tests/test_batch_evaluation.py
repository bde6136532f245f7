"""Batched action selection (`Policy.act_batch`, `ValueNet.infer_blocks`) and batched
evaluation (``run_episodes(..., batch=N)``): the single runner's decisions and records, bit for
bit."""

import dataclasses

import numpy as np
import pytest
import torch

from scr_mj import scenes
from scr_mj.batch import Batch
from scr_mj.evaluation import run_episodes
from scr_mj.evaluation.batched import run_batched
from scr_mj.networks import build_network
from scr_mj.policies import Policy, ValuePolicy, make_policy
from scr_mj.policies.base import BatchEnv, act_scenes
from scr_mj.tasks import load

CASES = range(24)
KINEMATIC_TEST = {"phase": "test", "dynamics": "kinematic"}


@pytest.fixture(autouse=True)
def one_torch_thread():
    """One torch thread, as evaluation workers use (two OpenMP threads on a shared 2-core
    machine can take 100x longer); tests that vary it set it themselves."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def assert_same_records(expected, got):
    """Every field of every record equal: arrays of the same dtype and values (NaN where NaN),
    lists and scalars equal."""
    assert len(expected) == len(got)
    for i, (a, b) in enumerate(zip(expected, got, strict=True)):
        for field in dataclasses.fields(a):
            x, y = getattr(a, field.name), getattr(b, field.name)
            if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
                assert isinstance(x, np.ndarray) and isinstance(y, np.ndarray), (i, field.name)
                assert x.dtype == y.dtype and x.shape == y.shape, (i, field.name)
                assert np.array_equal(x, y, equal_nan=True), (i, field.name)
            else:
                assert type(x) is type(y) and x == y, (i, field.name, x, y)


# -- batched evaluation: the single runner's records ------------------------------------------
_SINGLE: dict = {}


def single_records(name, task_kwargs=KINEMATIC_TEST, task="circle_crossing", cases=CASES):
    """The single runner's records (computed once per setting)."""
    key = (name, task, tuple(sorted(task_kwargs.items())), tuple(cases))
    if key not in _SINGLE:
        _SINGLE[key] = run_episodes(task, make_policy(name), cases, task_kwargs=task_kwargs)
    return _SINGLE[key]


@pytest.mark.parametrize("n", [1, 7, 16])
def test_batched_sarl_evaluation_gives_the_single_runners_records(n):
    records = run_episodes("circle_crossing", make_policy("sarl"), CASES,
                           task_kwargs=KINEMATIC_TEST, batch=n)
    expected = single_records("sarl")
    assert_same_records(expected, records)
    # The cases exercise the replayed continuation and episodes ending while others run on.
    assert sum(r.human_time_continued for r in records) > 0
    assert len({r.num_steps for r in records}) > 5


@pytest.mark.parametrize("name", ["cadrl", "lstm_rl", "scr", "orca"])
@pytest.mark.parametrize("n", [7, pytest.param(1, marks=pytest.mark.slow),
                               pytest.param(16, marks=pytest.mark.slow)])
def test_batched_evaluation_of_each_policy_gives_the_single_runners_records(name, n):
    cases = range(16)
    records = run_episodes("circle_crossing", make_policy(name), cases,
                           task_kwargs=KINEMATIC_TEST, batch=n)
    assert_same_records(single_records(name, cases=cases), records)


def test_batched_dynamic_evaluation_gives_the_single_runners_records():
    kwargs = {"phase": "test", "dynamics": "dynamic"}
    cases = range(8)
    records = run_episodes("circle_crossing", make_policy("sarl"), cases, task_kwargs=kwargs,
                           batch=5)
    assert_same_records(single_records("sarl", kwargs, cases=cases), records)


@pytest.mark.parametrize("task, name", [("mixed", "lstm_rl"), ("circle_crossing_pillars", "sarl"),
                                        ("circle_crossing_pillars", "orca")])
def test_batched_evaluation_of_varied_crowds_and_pillars(task, name):
    """Crowds of different sizes (the LSTM's packed sequences) and pillars seen as humans."""
    cases = range(10)
    kwargs = dict(KINEMATIC_TEST, scene_params=scenes.SceneParams(randomize_attributes=True))
    records = run_episodes(task, make_policy(name), cases, task_kwargs=kwargs, batch=4)
    assert_same_records(single_records(name, kwargs, task, cases), records)


def test_batched_evaluation_in_worker_processes_and_of_any_case_list():
    """Workers each play a share on a batch of their own; repeated and unordered cases keep
    their places; no human-time run leaves the arrivals of the episode."""
    cases = [5, 3, 3, 11, 0, 7, 2]
    policy = make_policy("orca")
    expected = run_episodes("circle_crossing", policy, cases, task_kwargs=KINEMATIC_TEST,
                            human_time=False)
    for workers in (1, 2):
        got = run_episodes("circle_crossing", policy, cases, task_kwargs=KINEMATIC_TEST,
                           human_time=False, batch=3, workers=workers)
        assert_same_records(expected, got)
    assert not any(r.human_time_continued for r in got)
    assert run_batched("circle_crossing", policy, [], batch=4, human_time_cap=10.0) == []


# -- batched act: act on every scene, bit for bit ---------------------------------------------
def lockstep(task, n, steps, task_kwargs, seed=0):
    """A batch and n single envs stepped with the same actions (partly random): yields
    (observations, batch env, single timesteps, single envs) before every step."""
    sim = Batch(task, n, task_kwargs=task_kwargs)
    envs = [load(task, task_kwargs=task_kwargs) for _ in range(n)]
    observations = sim.reset()
    timesteps = []
    for i, env in enumerate(envs):
        env.task.set_next_case(int(sim.cases[i]))
        timesteps.append(env.reset())
    view = BatchEnv(sim, envs[0].control_timestep())
    orca, rng = make_policy("orca"), np.random.default_rng(seed)
    for _ in range(steps):
        yield observations, view, timesteps, envs
        actions = np.stack([env.task.robot_action(orca.act(ts.observation, env))
                            for ts, env in zip(timesteps, envs, strict=True)])
        random = rng.random(n) < 0.3
        actions[random] = rng.uniform(-1.0, 1.0, (random.sum(), 2))
        step = sim.step(actions)
        for i, env in enumerate(envs):
            timesteps[i] = env.step(actions[i])
            assert timesteps[i].last() == step.last[i]
            if timesteps[i].last():
                env.task.set_next_case(int(sim.cases[i]))
                timesteps[i] = env.reset()
            assert np.array_equal(timesteps[i].observation["robot"], step.observation["robot"][i])
        observations = step.observation


@pytest.mark.parametrize("task, names", [
    ("circle_crossing", ["sarl", "cadrl", "lstm_rl", "scr", "sarl_om", "ib", "orca", "linear"]),
    ("mixed", ["sarl", "lstm_rl", "cadrl", "orca"]),
    ("circle_crossing_pillars", ["sarl", "scr", "orca"]),
])
def test_act_batch_is_act_on_every_scene(task, names):
    policies = [make_policy(name) for name in names]
    kwargs = {"phase": "test", "dynamics": "kinematic",
              "scene_params": scenes.SceneParams(randomize_attributes=task == "mixed")}
    decisions = 0
    for observations, view, timesteps, envs in lockstep(task, 7, 16, kwargs):
        for policy in policies:
            batched = act_scenes(policy, observations, view)
            single = np.stack([policy.act(ts.observation, env)
                               for ts, env in zip(timesteps, envs, strict=True)])
            assert np.array_equal(batched, single), policy.name
            some = [5, 0, 3]
            assert np.array_equal(act_scenes(policy, observations, view, some), single[some])
            decisions += len(batched)
    assert decisions == 7 * 16 * len(names)


def test_act_batch_explores_as_act_in_scene_order():
    a, b = make_policy("sarl", seed=4), make_policy("sarl", seed=4)
    for policy in (a, b):
        policy.exploring, policy.epsilon = True, 0.5
    kwargs = {"phase": "test", "dynamics": "kinematic"}
    for observations, view, timesteps, envs in lockstep("circle_crossing", 6, 6, kwargs):
        batched = a.act_batch(observations, view)
        single = np.stack([b.act(ts.observation, env)
                           for ts, env in zip(timesteps, envs, strict=True)])
        assert np.array_equal(batched, single)


class Straight(Policy):
    """A policy of one's own, without a batched act."""

    name = "straight"

    def act(self, observation, env):
        robot = observation["robot"]
        to_goal = robot[5:7] - robot[0:2]
        pred = env.task.lookahead(env.physics, np.stack([np.zeros(2), to_goal]))
        return to_goal if pred.events[1] != 1 else np.zeros(2)  # not into a collision


class Peeking(Straight):
    def act(self, observation, env):
        return env.physics.agent_positions()[0]


class Cautious(ValuePolicy):
    """A value policy whose `act` differs from the one its `act_batch` was written for."""

    def act(self, observation, env):
        return 0.5 * super().act(observation, env)


def test_policies_without_their_own_batched_act_act_scene_by_scene():
    cases = range(6)
    expected = run_episodes("circle_crossing", Straight(), cases, task_kwargs=KINEMATIC_TEST)
    got = run_episodes("circle_crossing", Straight(), cases, task_kwargs=KINEMATIC_TEST,
                       batch=4)
    assert_same_records(expected, got)
    sarl = make_policy("sarl")
    cautious = Cautious("cautious", sarl.value_config, net=sarl.net)
    expected = run_episodes("circle_crossing", cautious, range(3), task_kwargs=KINEMATIC_TEST)
    got = run_episodes("circle_crossing", cautious, range(3), task_kwargs=KINEMATIC_TEST,
                       batch=3)
    assert_same_records(expected, got)
    with pytest.raises(AttributeError, match="offers policies only task.lookahead and "
                                             "control_timestep"):
        run_episodes("circle_crossing", Peeking(), cases, task_kwargs=KINEMATIC_TEST, batch=2)


class Counting(Straight):
    """Keeps episode state: evaluated one env at a time even when asked for a batch."""

    def reset(self, env):
        self.steps = 0

    def act(self, observation, env):
        self.steps += 1
        return super().act(observation, env) * min(1.0, 0.2 * self.steps)


def test_a_policy_with_episode_state_is_evaluated_one_env_at_a_time():
    expected = run_episodes("circle_crossing", Counting(), range(3), task_kwargs=KINEMATIC_TEST)
    got = run_episodes("circle_crossing", Counting(), range(3), task_kwargs=KINEMATIC_TEST,
                       batch=3)
    assert_same_records(expected, got)
    with pytest.raises(ValueError, match="keeps episode state"):
        run_batched("circle_crossing", Counting(), range(3), batch=3, human_time_cap=10.0)


# -- the command: scr-mj evaluate --batch N ---------------------------------------------------
def test_evaluate_command_with_batch_writes_the_same_result(tmp_path, capsys):
    """``scr-mj evaluate --batch N`` plays the scenes on the batched simulator (its banner
    says so) and writes the result that the command without it writes, record for record."""
    from scr_mj import cli
    from scr_mj.evaluation import report

    common = ["evaluate", "--policy", "sarl", "--episodes", "5", "--first-case", "3",
              "--dynamics", "kinematic", "--workers", "1", "--quiet"]
    results, banners = {}, {}
    for mode, extra in (("single", []), ("batch", ["--batch", "4"])):
        out = tmp_path / f"{mode}.json"
        assert cli.main([*common, *extra, "--out", str(out)]) == 0
        banners[mode] = capsys.readouterr().out.splitlines()[0]
        results[mode] = report.load_result(out)
    assert banners["single"] == ("evaluating sarl on circle_crossing, test cases 3..7, kinematic "
                                 "physics: one env per process, 1 worker process")
    assert banners["batch"] == ("evaluating sarl on circle_crossing, test cases 3..7, kinematic "
                                "physics: batched, 4 scenes at once per process, 1 worker "
                                "process")
    assert results["batch"]["per_episode"] == results["single"]["per_episode"]
    assert len(results["batch"]["per_episode"]) == 5
    assert results["batch"] == results["single"]


def test_evaluate_command_says_when_a_policy_cannot_be_batched():
    from scr_mj.cli.evaluate import mode_text
    from scr_mj.evaluation.batched import batchable

    assert mode_text(Counting(), 8, 2, batchable) == (
        f"one env per process, 2 worker processes (--batch 8 not used: {Counting.name} keeps "
        "episode state)")
    assert mode_text(make_policy("orca"), 8, 2, batchable) == (
        "batched, 8 scenes at once per process, 2 worker processes")


# -- the networks: each block as infer computes it alone --------------------------------------
@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("kind, features", [("sarl", 13), ("sarl", 61), ("cadrl", 13),
                                            ("lstm_rl", 13)])
def test_infer_blocks_is_infer_on_each_block(kind, features, threads):
    torch.manual_seed(0)
    torch.set_num_threads(threads)
    net = build_network(kind, features).eval()
    rng = np.random.default_rng(1)
    shapes = [(1, 81, 5, True), (7, 81, 5, True), (16, 81, 5, False), (9, 81, 9, False)]
    if threads == 1:  # (two threads are slow on a busy machine)
        shapes += [(64, 81, 5, True), (130, 81, 5, False)]
    for blocks, k, h, full in shapes:
        x = torch.from_numpy(rng.normal(size=(blocks, k, h, features)).astype(np.float32))
        mask = np.ones((blocks, 1, h), bool) if full else rng.random((blocks, 1, h)) < 0.7
        mask = torch.from_numpy(np.ascontiguousarray(np.broadcast_to(mask, (blocks, k, h))))
        single = torch.cat([net.infer(x[i].contiguous(), mask[i].contiguous())
                            for i in range(blocks)])
        together = net.infer_blocks(x.reshape(-1, h, features), mask.reshape(-1, h), blocks)
        assert torch.equal(single, together), (kind, blocks, h, full)
        if kind == "sarl":
            assert net.last_weights.shape == (blocks * k, h)


# -- bad input ---------------------------------------------------------------------------------
def test_bad_batch_input_is_named_before_work():
    policy = make_policy("linear")
    for bad in (0, -2):
        with pytest.raises(ValueError, match=rf"batch must be >= 1 \(scenes played at once\), "
                                             rf"got {bad}"):
            run_episodes("circle_crossing", policy, [0], batch=bad)
    for bad in (2.0, True, "4"):
        with pytest.raises(ValueError, match="batch must be an int >= 1"):
            run_episodes("circle_crossing", policy, [0], batch=bad)
    with pytest.raises(ValueError, match="human_time_cap"):
        run_batched("circle_crossing", policy, [0], batch=2, human_time_cap=-1.0)
    with pytest.raises(ValueError, match="workers must be an int >= 1, got 0"):
        run_batched("circle_crossing", policy, [0], batch=2, workers=0, human_time_cap=10.0)
    sim = Batch("circle_crossing", 3, task_kwargs={"dynamics": "kinematic"})
    observations = sim.reset()
    with pytest.raises(ValueError, match="control_timestep must be a number > 0, got 0"):
        BatchEnv(sim, 0)
    view = BatchEnv(sim, 0.25)
    for name in ("sarl", "orca", "linear", "straight"):
        policy = Straight() if name == "straight" else make_policy(name)
        with pytest.raises(ValueError, match=r"scenes must be in \[0, 3\), got 3"):
            policy.act_batch(observations, view, [0, 3])
        with pytest.raises(ValueError, match="scenes must be a list of scene indices"):
            policy.act_batch(observations, view, [[0]])
    net = build_network("sarl", 13)
    x, mask = torch.zeros(10, 5, 13), torch.ones(10, 5, dtype=torch.bool)
    with pytest.raises(ValueError, match="blocks=3 does not divide the 10 rows"):
        net.infer_blocks(x, mask, 3)
    with pytest.raises(ValueError, match="blocks must be an int >= 1, got 0"):
        net.infer_blocks(x, mask, 0)
