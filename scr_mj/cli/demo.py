"""``scr-mj demo``: one episode with a robot driving straight at its goal, printed step by step."""

from __future__ import annotations

import numpy as np

from scr_mj.cli import args as cli_args


def add_parser(subparsers) -> None:
    p = cli_args.add_parser(subparsers, "demo", run)
    cli_args.task_option(p)
    cli_args.phase_option(p)
    p.add_argument("--case", type=cli_args.nonnegative_int, default=0,
                   help="the case (seeded scene) of the phase")
    cli_args.dynamics_option(p)
    cli_args.reaction_option(p)
    cli_args.human_model_option(p)


def _straight_to_goal(observation) -> np.ndarray:
    robot = observation["robot"]
    to_goal = robot[5:7] - robot[0:2]
    dist = float(np.hypot(*to_goal))
    return to_goal * (robot[7] / dist) if dist > 1e-9 else np.zeros(2)


def run(args) -> int:
    """Plays one episode with a robot driving straight at its goal and prints every step."""
    from scr_mj.tasks import load  # the simulator: only when the command runs

    env = load(args.task, task_kwargs={
        "phase": args.phase, "case": args.case, "dynamics": args.dynamics,
        **cli_args.reaction_kwargs(args),
        **cli_args.human_model_kwargs(args),
    })
    timestep = env.reset()
    task = env.task
    print(f"task {args.task}, phase {args.phase}, case {task.case}, dynamics {args.dynamics}, "
          f"humans: {task.human_model}, "
          f"{int(timestep.observation['human_mask'].sum())} humans, "
          f"robot visible: {task.robot_visible}, humans' reaction: {task.human_reaction}")
    print(f"{'t (s)':>6} {'robot x':>8} {'robot y':>8} {'vx':>6} {'vy':>6} {'d_min':>7} "
          f"{'reward':>8}  event")
    ret, discount = 0.0, 1.0
    gamma = 0.9 ** (env.control_timestep() * task.scene.robot_v_pref)
    while not timestep.last():
        timestep = env.step(_straight_to_goal(timestep.observation))
        info = task.last_step
        ret += discount * timestep.reward
        discount *= gamma
        r = timestep.observation["robot"]
        print(f"{timestep.observation['time'][0]:6.2f} {r[0]:8.3f} {r[1]:8.3f} {r[2]:6.2f} "
              f"{r[3]:6.2f} {info.min_distance:7.3f} {timestep.reward:8.4f}  {info.event}")
    print(f"outcome: {task.last_step.event}; discounted return {ret:.4f}")
    return 0
