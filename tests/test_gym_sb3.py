"""Stable-Baselines3 on the Gymnasium envs: the VecEnv adapter, a short PPO run, the example."""

import csv
import json
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import scr_mj.gym  # noqa: F401 (registers the ids)
from scr_mj import cli
from scr_mj.gym import FlatVectorObservation
from scr_mj.gym.sb3 import SB3VecEnv

ID = "scr_mj/CircleCrossing-v1"


def _sync(num_envs, mode=AutoresetMode.SAME_STEP, **kwargs):
    return gymnasium.make_vec(ID, num_envs=num_envs, vectorization_mode="sync",
                              vector_kwargs={"autoreset_mode": mode}, **kwargs)


def test_adapter_reports_episode_ends_as_sb3_expects():
    # A 1 s time limit: every episode is truncated after 4 steps.
    env = SB3VecEnv(FlatVectorObservation(_sync(3, dynamics="kinematic", time_limit=1.0)))
    env.seed(10)
    observations = env.reset()
    assert observations.shape == (3, 9 + 25 + 5 + 1)
    assert [info["case"] for info in env.reset_infos] == [10, 11, 12]
    actions = np.zeros((3, 2))
    for step in range(4):
        env.step_async(actions)
        observations, rewards, dones, infos = env.step_wait()
        assert rewards.dtype == np.float32 and rewards.shape == (3,)
        if step < 3:
            assert not dones.any() and infos == [{}, {}, {}]
    assert dones.all()
    for info in infos:
        assert info["TimeLimit.truncated"] is True
        assert info["event"] == "timeout"
        assert info["terminal_observation"].shape == (40,)
        assert info["terminal_observation"][-1] == pytest.approx(1.0)  # time at the end
    # The returned observations start the next episodes.
    np.testing.assert_array_equal(observations[:, -1], 0.0)


def test_adapter_refuses_next_step_autoreset():
    with pytest.raises(ValueError, match="NEXT_STEP"):
        SB3VecEnv(_sync(2, mode=AutoresetMode.NEXT_STEP, dynamics="kinematic"))
    with pytest.raises(ValueError, match="VectorEnv"):
        SB3VecEnv(gymnasium.make(ID))


def test_adapter_attribute_access():
    env = SB3VecEnv(_sync(2, dynamics="kinematic"))
    assert env.get_attr("num_envs") == [2, 2]
    assert env.get_attr("num_envs", indices=1) == [2]
    assert env.env_is_wrapped(gymnasium.Wrapper) == [False, False]
    with pytest.raises(AttributeError, match="render_mode"):
        env.set_attr("render_mode", "human")
    with pytest.raises(AttributeError, match="reset"):
        env.env_method("reset")


def test_ppo_learns_on_the_batched_env(tmp_path, monkeypatch):
    """The example's training (PPO through the adapter on the batched vector env) for a few
    thousand steps, then `scr-mj evaluate --policy examples.sb3_ppo:PPOPolicy` on its model."""
    monkeypatch.chdir(Path(__file__).resolve().parents[1])  # `examples` importable
    from examples import sb3_ppo

    summary = sb3_ppo.train(4096, 8, tmp_path, dynamics="kinematic", progress=False,
                            threads=1, checkpoint_every=2048)
    assert summary["updates"] >= 1
    losses = summary["last_update"]
    for key in ("loss", "value_loss", "policy_gradient_loss", "entropy_loss", "approx_kl"):
        assert np.isfinite(losses[key]), key
    assert summary["episodes"] >= 8  # every scene finished at least one 100-step episode
    assert sum(summary["recent_outcomes"].values()) == pytest.approx(1.0)
    training = json.loads((tmp_path / "training.json").read_text())
    assert training["timesteps"] == 4096 and training["num_envs"] == 8
    model = tmp_path / "model.zip"
    assert model.is_file() and (tmp_path / "checkpoint.zip").is_file()
    # The training curve: a row per logged iteration, the last one the last update's losses.
    with open(tmp_path / "curve.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == sb3_ppo.CURVE_COLUMNS
    assert rows[0]["time/total_timesteps"] == "4096" and rows[0]["rollout/episodes"] != ""
    assert float(rows[-1]["train/loss"]) == pytest.approx(losses["loss"], rel=1e-5)

    out = tmp_path / "test.json"
    code = cli.main(["evaluate", "--policy", "examples.sb3_ppo:PPOPolicy", "--weights",
                     str(model), "--episodes", "3", "--workers", "1", "--dynamics",
                     "kinematic", "--no-human-time", "--quiet", "--out", str(out)])
    assert code == 0
    result = json.loads(out.read_text())
    assert result["config"]["policy"]["name"] == "sb3_ppo"
    assert result["episodes"] == len(result["per_episode"]) == 3


def test_ppo_policy_refuses_a_model_of_another_task(tmp_path, monkeypatch):
    monkeypatch.chdir(Path(__file__).resolve().parents[1])
    from examples import sb3_ppo
    from scr_mj.tasks import load

    env = SB3VecEnv(FlatVectorObservation(_sync(1, dynamics="kinematic", human_num=2)))
    sb3_ppo.make_model(env, n_steps=32).save(tmp_path / "small.zip")
    policy = sb3_ppo.PPOPolicy(weights=str(tmp_path / "small.zip"))
    with pytest.raises(ValueError, match=r"shape \(22,\).*\(40,\)"):
        policy.reset(load("circle_crossing"))
    with pytest.raises(ValueError, match="weights"):
        sb3_ppo.PPOPolicy()
