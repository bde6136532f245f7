"""The `scr-mj` command line."""

from __future__ import annotations

import argparse
import sys

import numpy as np


def _straight_to_goal(observation) -> np.ndarray:
    robot = observation["robot"]
    to_goal = robot[5:7] - robot[0:2]
    dist = float(np.hypot(*to_goal))
    return to_goal * (robot[7] / dist) if dist > 1e-9 else np.zeros(2)


def cmd_demo(args) -> int:
    """Plays one episode with a robot driving straight at its goal and prints every step."""
    from scr_mj.tasks import load

    env = load(args.task, task_kwargs={
        "phase": args.phase, "case": args.case, "dynamics": args.dynamics,
    })
    timestep = env.reset()
    task = env.task
    print(f"task {args.task}, phase {args.phase}, case {task.case}, dynamics {args.dynamics}, "
          f"{int(timestep.observation['human_mask'].sum())} humans, "
          f"robot visible: {task.robot_visible}")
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


def cmd_tasks(args) -> int:
    """Lists the registered tasks with their tags."""
    from scr_mj.tasks import SUITE

    for name in SUITE:
        tags = sorted(tag for tag in SUITE.tags() if name in SUITE.tagged(tag))
        print(f"{name:<28} {', '.join(tags)}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from scr_mj import scenes
    from scr_mj.arena import DYNAMICS_MODES

    parser = argparse.ArgumentParser(prog="scr-mj", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help=cmd_demo.__doc__)
    demo.add_argument("--task", default="circle_crossing")
    demo.add_argument("--phase", default="test", choices=scenes.PHASES)
    demo.add_argument("--case", type=int, default=0)
    demo.add_argument("--dynamics", default="dynamic", choices=DYNAMICS_MODES)
    demo.set_defaults(func=cmd_demo)

    tasks = sub.add_parser("tasks", help=cmd_tasks.__doc__)
    tasks.set_defaults(func=cmd_tasks)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as error:  # bad input: a clear message, no traceback
        print(f"scr-mj {args.command}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
