"""Stable-Baselines3 PPO on scr_mj's batched Gymnasium env, then `scr-mj evaluate` on it.

Train for a fixed budget of control steps (all scenes summed) on N scenes stepped together::

    python examples/sb3_ppo.py --timesteps 1000000 --num-envs 64 --out runs/ppo

This writes ``runs/ppo/model.zip`` (the PPO model), ``runs/ppo/training.json`` (the
settings, the wall-clock time and the last episodes' outcomes) and ``runs/ppo/curve.csv`` (one
row per PPO iteration, rewritten after each: the training curve). Then evaluate the model on the
500 test scenes, as any policy, through `PPOPolicy` (run from the repository root, so that
``examples`` is importable)::

    scr-mj evaluate --policy examples.sb3_ppo:PPOPolicy --weights runs/ppo/model.zip \\
        --out runs/ppo/test.json

The policy sees the flat observation vector (`scr_mj.gym.FlatObservation`) and outputs the
robot's velocity (m/s); the task clips its norm to v_pref.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np
import stable_baselines3
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import KVWriter, Logger
from tqdm import tqdm

import scr_mj
from scr_mj import atomic
from scr_mj.gym import ENV_IDS, spaces
from scr_mj.gym.sb3 import make_sb3_vec_env
from scr_mj.policies import Policy

TASK = "circle_crossing"
#: The training episodes the summary's (and the bar's) recent outcome rates are over.
RECENT = 500
#: The events an episode can end with (the batched env's ``physics_error`` included).
OUTCOMES = ("success", "collision", "timeout", "physics_error")
ENV_ID = ENV_IDS[TASK]


class EpisodeMonitor(BaseCallback):
    """Counts the training episodes' outcomes (the task's event of each ended episode) and
    shows a tqdm bar over the control steps (Stable-Baselines3's own bar needs ``rich``).

    Attributes:
        outcomes: every ended episode's event, in order.
    """

    def __init__(self, total: int, progress: bool = True):
        super().__init__()
        self.total = total
        self.progress = progress
        self.outcomes: list[str] = []
        self.bar = None

    def _on_training_start(self) -> None:
        self.bar = tqdm(total=self.total, unit="step", desc="PPO", smoothing=0.05,
                        disable=not self.progress)

    def _on_step(self) -> bool:
        infos = self.locals["infos"]
        for i in np.flatnonzero(self.locals["dones"]):
            self.outcomes.append(infos[i]["event"])
        self.bar.update(self.training_env.num_envs)
        recent = self.outcomes[-RECENT:]
        if recent and self.n_calls % 20 == 0:
            self.bar.set_postfix(episodes=len(self.outcomes),
                                 success=f"{recent.count('success') / len(recent):.2f}")
        return True

    def _on_rollout_end(self) -> None:
        recent = self.outcomes[-RECENT:]
        self.logger.record("rollout/episodes", len(self.outcomes))
        for event in ("success", "collision"):
            self.logger.record(f"rollout/{event}_rate",
                               recent.count(event) / len(recent) if recent else float("nan"))

    def _on_training_end(self) -> None:
        self.bar.close()


#: The training curve's columns (``curve.csv``): Stable-Baselines3's logged keys. A row's
#: ``rollout/`` values are its iteration's; its ``train/`` values are the update before it
#: (Stable-Baselines3 logs an update's losses with the next iteration's rollout).
CURVE_COLUMNS = ("time/total_timesteps", "time/time_elapsed", "rollout/episodes",
                 "rollout/success_rate", "rollout/collision_rate", "rollout/ep_rew_mean",
                 "rollout/ep_len_mean", "train/loss", "train/value_loss",
                 "train/policy_gradient_loss", "train/entropy_loss", "train/approx_kl",
                 "train/explained_variance")


class UpdateRecorder(KVWriter):
    """Keeps every update's logged values (Stable-Baselines3 clears them after each dump) and,
    given a path, rewrites the training curve there (atomically) after each.

    Attributes:
        updates: one dict per logged iteration (``train/loss``, ``rollout/ep_rew_mean``...).
    """

    def __init__(self, curve: Path | None = None):
        self.updates: list[dict] = []
        self.curve = curve

    def write(self, key_values, key_excluded, step=0) -> None:
        self.updates.append({k: v for k, v in key_values.items()
                             if isinstance(v, (int, float, np.floating, np.integer))})
        if self.curve is not None:
            atomic.write_text(self.curve, curve_csv(self.updates))

    def close(self) -> None:
        pass


def save_model(model: PPO, path: Path) -> None:
    """Saves `model` to `path` atomically: to a temporary name first, then renamed, so that a
    killed run leaves no half-written model."""
    partial = path.with_name(f".{path.stem}.partial.zip")
    model.save(partial)
    atomic.write_bytes(path, partial.read_bytes())
    partial.unlink()


class Checkpointer(BaseCallback):
    """Saves the model under training to `path` (atomically) every `every` control steps.

    Attributes:
        saved: the control steps at each save.
    """

    def __init__(self, path: Path, every: int):
        super().__init__()
        self.path, self.every = path, every
        self.saved: list[int] = []

    def _on_step(self) -> bool:
        if self.num_timesteps // self.every > len(self.saved):
            save_model(self.model, self.path)
            self.saved.append(self.num_timesteps)
        return True


def curve_csv(updates: list[dict]) -> str:
    """The training curve as CSV text: `CURVE_COLUMNS`, one row per logged iteration (empty
    where an iteration did not log a value, e.g. the losses before the first update)."""
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(CURVE_COLUMNS)
    for update in updates:
        writer.writerow([_cell(update.get(k)) for k in CURVE_COLUMNS])
    return text.getvalue()


def _cell(value) -> str:
    """A curve value as text: counts in full, other numbers to 6 significant digits."""
    if value is None:
        return ""
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return f"{float(value):.6g}"


def make_model(env, seed: int = 0, n_steps: int | None = None, **ppo_kwargs) -> PPO:
    """PPO with an MLP policy on `env`, a rollout of about 4096 steps per update.

    Args:
        env: a Stable-Baselines3 VecEnv of flat observations (`make_sb3_vec_env`).
        seed: PPO's seed.
        n_steps: rollout length per scene; default ``max(32, 4096 // num_envs)``.
        **ppo_kwargs: more `stable_baselines3.PPO` arguments.
    """
    n_steps = n_steps or max(32, 4096 // env.num_envs)
    settings = dict(n_steps=n_steps, batch_size=min(1024, n_steps * env.num_envs),
                    n_epochs=10, gamma=0.99, gae_lambda=0.95, learning_rate=3e-4,
                    policy_kwargs={"net_arch": [256, 256]})
    settings.update(ppo_kwargs)
    return PPO("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **settings)


def train(timesteps: int, num_envs: int, out: Path, seed: int = 0,
          dynamics: str = "dynamic", progress: bool = True, torch_threads: int = 1,
          threads: int = 0, checkpoint_every: int = 0) -> dict:
    """Trains PPO for `timesteps` control steps on `num_envs` batched scenes and saves
    ``out/model.zip``, ``out/training.json`` and ``out/curve.csv``; returns the content of
    ``training.json`` (settings, wall-clock time, the episodes played, the last 500's outcome
    rates, the last 100's mean return and length, the last update's losses).

    `threads` are the batched simulator's (``mujoco.batch``) threads, 0: one per CPU. With
    `checkpoint_every` > 0, the model under training is also saved to ``out/checkpoint.zip``
    every that many control steps (a run stopped early keeps its last one).

    Raises:
        ValueError: on a budget or scene count < 1, or an output folder that cannot be made.
    """
    if timesteps < 1 or num_envs < 1:
        raise ValueError(f"--timesteps and --num-envs must be >= 1, got {timesteps}, {num_envs}")
    if threads < 0 or checkpoint_every < 0:
        raise ValueError(f"--threads and --checkpoint-every must be >= 0, got {threads}, "
                         f"{checkpoint_every}")
    out.mkdir(parents=True, exist_ok=True)
    atomic.check_writable(out / "model.zip")
    torch.set_num_threads(torch_threads)
    # A scene whose physics fails ends its episode (event physics_error, counted in the
    # outcomes) instead of stopping the whole training.
    env = make_sb3_vec_env(ENV_ID, num_envs, dynamics=dynamics, on_physics_error="reset",
                           threads=threads)
    env.seed(seed)
    model = make_model(env, seed=seed)
    recorder = UpdateRecorder(out / "curve.csv")
    model.set_logger(Logger(folder=None, output_formats=[recorder]))
    start = time.perf_counter()
    monitor = EpisodeMonitor(timesteps, progress)
    callbacks = [monitor]
    if checkpoint_every:
        callbacks.append(Checkpointer(out / "checkpoint.zip", checkpoint_every))
    model.learn(timesteps, callback=callbacks)
    # The last update's values (learn leaves them), as the curve's last row.
    model.logger.record("time/total_timesteps", model.num_timesteps)
    model.logger.dump(model.num_timesteps)
    seconds = time.perf_counter() - start
    save_model(model, out / "model.zip")
    episodes = list(model.ep_info_buffer)
    trained = [u for u in recorder.updates if "train/loss" in u]
    recent = monitor.outcomes[-RECENT:]
    summary = {
        "env_id": ENV_ID, "task_kwargs": {"dynamics": dynamics}, "timesteps": timesteps,
        "num_envs": num_envs, "seed": seed, "torch_threads": torch_threads,
        "threads": threads,
        "wall_clock_s": round(seconds, 1),
        "steps_per_s": round(model.num_timesteps / seconds, 1),
        "episodes": len(monitor.outcomes),
        "recent_outcomes": {event: recent.count(event) / len(recent) for event in OUTCOMES}
        if recent else None,
        "recent_return_mean": float(np.mean([e["r"] for e in episodes])) if episodes else None,
        "recent_length_mean": float(np.mean([e["l"] for e in episodes])) if episodes else None,
        "updates": len(trained),
        "last_update": {k.removeprefix("train/"): float(v) for k, v in trained[-1].items()
                        if k.startswith("train/")} if trained else None,
        "ppo": {"n_steps": model.n_steps, "batch_size": model.batch_size,
                "n_epochs": model.n_epochs, "gamma": model.gamma,
                "gae_lambda": model.gae_lambda, "learning_rate": model.learning_rate,
                "net_arch": model.policy_kwargs.get("net_arch")},
        "versions": {"scr_mj": scr_mj.__version__, "stable_baselines3":
                     stable_baselines3.__version__, "torch": torch.__version__,
                     "python": platform.python_version()},
    }
    atomic.write_text(out / "training.json", json.dumps(summary, indent=2) + "\n")
    env.close()
    return summary


class PPOPolicy(Policy):
    """A PPO model trained by this example as a scr_mj policy (``scr-mj evaluate --policy
    examples.sb3_ppo:PPOPolicy --weights MODEL.zip``): the task's observation, flattened as
    `scr_mj.gym.FlatObservation` does, to PPO's deterministic action.

    Args:
        weights: the ``model.zip`` that `train` saved.
    """

    name = "sb3_ppo"
    learned = True

    def __init__(self, weights: str | None = None):
        if weights is None:
            raise ValueError("PPOPolicy needs --weights MODEL.zip (written by "
                             "examples/sb3_ppo.py)")
        self.weights_path = str(weights)
        self.model = PPO.load(weights, device="cpu")
        self._space = None

    def reset(self, env) -> None:
        self._space = spaces.observation_space(env.observation_spec())
        size = spaces.flat_observation_space(self._space).shape
        if size != self.model.observation_space.shape:
            raise ValueError(f"{self.weights_path}: the model takes observations of shape "
                             f"{self.model.observation_space.shape}, this task gives {size}")

    def act(self, observation, env) -> np.ndarray:
        flat = spaces.flatten_observation(self._space, observation)
        action, _ = self.model.predict(flat, deterministic=True)
        return np.asarray(action, dtype=np.float64)

    def config(self) -> dict:
        return {"name": self.name, "model": "stable_baselines3.PPO MlpPolicy"}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=1_000_000,
                        help="training budget in control steps, all scenes summed")
    parser.add_argument("--num-envs", type=int, default=64, help="scenes stepped together")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--dynamics", default="dynamic", choices=("dynamic", "kinematic"))
    parser.add_argument("--torch-threads", type=int, default=1,
                        help="torch intra-op threads (1 suits PPO's small networks)")
    parser.add_argument("--threads", type=int, default=0,
                        help="threads of the batched simulator's physics (0: one per CPU)")
    parser.add_argument("--checkpoint-every", type=int, default=0, metavar="STEPS",
                        help="also save the model to OUT/checkpoint.zip every STEPS control "
                             "steps (0: never)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    summary = train(args.timesteps, args.num_envs, args.out, seed=args.seed,
                    dynamics=args.dynamics, progress=not args.quiet,
                    torch_threads=args.torch_threads, threads=args.threads,
                    checkpoint_every=args.checkpoint_every)
    print(json.dumps(summary, indent=2))
    print(f"wrote {args.out / 'model.zip'}; evaluate with: scr-mj evaluate --policy "
          f"examples.sb3_ppo:PPOPolicy --weights {args.out / 'model.zip'} --out "
          f"{args.out / 'test.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
