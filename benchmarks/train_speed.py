"""Training speed of the value-based policies on this machine.

Prints, for each policy: the greedy decision time (81-candidate look-ahead, one batched network
call), the time of one RL training episode (1 sampled episode + 100 batches of 100, median over
episodes), the GFLOP/s a training batch achieves (forward + backward matrix FLOPs counted by
torch's FlopCounterMode) beside the GFLOP/s of a large matrix product in the same process, and
the projected time of the full default schedule (3000 demonstrations, 50 imitation epochs on
the replay memory they fill, 10,000 RL episodes, with a validation every 1000 episodes and a
checkpoint every 250). Row ``scr_fast`` is SCR's faster schedule (`SCHEDULES`); its RL episode
includes the amortised recomputation of the snapshot bonus of a full replay memory. Row
``scr_bf16`` is the SCR code's schedule with the empowerment networks' matrix products in
bfloat16; the large product's bfloat16 rate is printed beside the float32 one for it.

    python benchmarks/train_speed.py [--policies sarl,cadrl,lstm_rl,scr,scr_fast,scr_bf16]
                                     [--episodes 30]
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from scr_mj.evaluation import run_episode
from scr_mj.training.config import SCHEDULES, TrainConfig
from scr_mj.training.memory import RAW_FIELDS, ReplayMemory
from scr_mj.training.run import TrainingRun, transitions


def matmul_gflops(threads: int, n: int = 2048, reps: int = 10,
                  dtype: torch.dtype = torch.float32) -> float:
    torch.set_num_threads(threads)
    a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
    a @ b
    start = time.perf_counter()
    for _ in range(reps):
        a @ b
    return 2 * n**3 * reps / (time.perf_counter() - start) / 1e9


def batch_flops(run: TrainingRun) -> float:
    """Matrix FLOPs of one training step (forward and backward), averaged over a schedule
    cycle of SCR's faster schedule (its empowerment step runs on every k-th batch only)."""
    steps = getattr(run.learner, "empowerment_every", 1)
    with FlopCounterMode(display=False) as counter:
        for _ in range(steps):
            run.learner.step(run.memory.sample(run.config.batch_size, run.sample_rng))
    return float(counter.get_total_flops()) / steps


def fill_memory(memory: ReplayMemory) -> None:
    """Fills `memory` to its capacity with copies of its rows (a full run's checkpoints save
    a full memory)."""
    rows = {name: getattr(memory, name)[:len(memory)].copy() for name in RAW_FIELDS}
    while len(memory) < memory.capacity:
        memory.push(**rows)


#: Benchmark rows: name -> (policy, training settings).
ROWS = {"sarl": ("sarl", {}), "cadrl": ("cadrl", {}), "lstm_rl": ("lstm_rl", {}),
        "scr": ("scr", {}), "scr_fast": ("scr", SCHEDULES["scr_fast"]),
        "scr_bf16": ("scr", SCHEDULES["scr_bf16"])}


def snapshot_refresh_per_episode(run: TrainingRun) -> float:
    """Seconds per RL episode spent recomputing the snapshot bonus of a full memory (SCR's
    faster schedule), amortised over the snapshot period; 0 for the other learners."""
    learner = run.learner
    if getattr(learner, "bonus_source", None) != "snapshot":
        return 0.0
    idx = np.arange(len(run.memory))
    learner.take_snapshot()
    start = time.perf_counter()
    learner._bonus.get(idx)
    per_row = (time.perf_counter() - start) / len(idx)
    c = run.config
    return per_row * c.capacity * c.batches_per_episode / c.bonus_refresh


def measure(row: str, episodes: int, threads: int, demos: int) -> dict:
    policy, settings = ROWS[row]
    config = TrainConfig(policy=policy, il_episodes=demos, il_epochs=1, episodes=0,
                         val_every=0, torch_threads=threads, workers=2, **settings)
    with tempfile.TemporaryDirectory() as tmp:
        run = TrainingRun(config, tmp, progress=False)
        start = time.perf_counter()
        run._demonstrations()
        demo_time = (time.perf_counter() - start) / demos
        start = time.perf_counter()
        run.learner.set_learning_rate(config.il_lr)
        run.learner.epoch()
        epoch_time = (time.perf_counter() - start) / len(run.memory)  # per transition
        run.learner.set_learning_rate(config.rl_lr)
        torch.set_num_threads(threads)
        # Greedy decisions on a fresh episode.
        env = run.env
        env.task.set_next_case(10_000)
        timestep = env.reset()
        run.policy.act(timestep.observation, env)
        start = time.perf_counter()
        for _ in range(200):
            run.policy.act(timestep.observation, env)
        decision = (time.perf_counter() - start) / 200
        # RL episodes exactly as the training loop runs them.
        times, steps = [], []
        run.policy.exploring, run.policy.epsilon = True, 0.3
        for k in range(episodes):
            start = time.perf_counter()
            record = run_episode(env, run.policy, case=20_000 + k, human_time=False)
            arrays = transitions([record], run.max_humans, 0.9, False, imitation=False)
            if arrays:
                run.memory.push(**arrays)
            run.learner.optimize(config.batches_per_episode)
            times.append(time.perf_counter() - start)
            steps.append(record.num_steps)
        start = time.perf_counter()
        run.learner.optimize(config.batches_per_episode)
        batch_time = (time.perf_counter() - start) / config.batches_per_episode
        flops = batch_flops(run)
        refresh = snapshot_refresh_per_episode(run)
        demo_transitions = len(run.memory) / demos
        # The full run's overheads: a validation (100 val episodes) every 1000 episodes and a
        # checkpoint, with the full replay memory, every 250.
        start = time.perf_counter()
        run.validate()
        validation = time.perf_counter() - start
        fill_memory(run.memory)
        start = time.perf_counter()
        run.save_checkpoint()
        checkpoint = time.perf_counter() - start
    episode = float(np.median(times)) + refresh
    d = TrainConfig()
    il_transitions = min(d.il_episodes * demo_transitions, d.capacity)
    full = (demo_time * d.il_episodes + epoch_time * d.il_epochs * il_transitions
            + episode * d.episodes + validation * d.episodes / d.val_every
            + checkpoint * d.episodes / d.checkpoint_every) / 60
    return dict(decision_ms=decision * 1e3, episode_s=episode, steps=float(np.mean(steps)),
                batch_ms=batch_time * 1e3, gflop=flops / 1e9, gflops=flops / batch_time / 1e9,
                full_min=full)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policies", default=",".join(ROWS),
                        help=f"rows among {','.join(ROWS)} (scr_fast: SCR's faster schedule; "
                             "scr_bf16: SCR's schedule, empowerment products in bfloat16)")
    parser.add_argument("--episodes", type=int, default=30, help="RL episodes measured")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: "
                        "the training default, TrainConfig.torch_threads)")
    parser.add_argument("--demos", type=int, default=300, help="demonstrations measured "
                        "(enough to amortise the worker processes' start)")
    args = parser.parse_args()
    rows = args.policies.split(",")
    unknown = [r for r in rows if r not in ROWS]
    if unknown:
        parser.error(f"unknown row(s) {unknown}; choose from {','.join(ROWS)}")
    threads = args.threads or TrainConfig().torch_threads
    peak1, peak2 = matmul_gflops(1), matmul_gflops(2)
    print(f"matrix product 2048^2: {peak1:.1f} GFLOP/s on 1 thread, {peak2:.1f} on 2")
    bf1, bf2 = (matmul_gflops(t, dtype=torch.bfloat16) for t in (1, 2))
    print(f"matrix product 2048^2 in bfloat16: {bf1:.1f} GFLOP/s on 1 thread, {bf2:.1f} on 2")
    print(f"torch threads for training: {threads}")
    print(f"{'policy':<9} {'decision':>9} {'RL episode':>11} {'steps':>6} {'batch':>8} "
          f"{'GFLOP/batch':>12} {'GFLOP/s':>8} {'full schedule':>14}")
    for policy in rows:
        r = measure(policy, args.episodes, threads, args.demos)
        print(f"{policy:<9} {r['decision_ms']:>7.2f}ms {r['episode_s']:>10.3f}s "
              f"{r['steps']:>6.1f} {r['batch_ms']:>6.2f}ms {r['gflop']:>12.3f} "
              f"{r['gflops']:>8.1f} {r['full_min']:>11.0f} min")
    print("targets: SARL decision <= 2 ms, RL episode <= 0.4 s, full schedule <= 75 min; "
          "SCR RL episode <= 1.0 s")


if __name__ == "__main__":
    main()
