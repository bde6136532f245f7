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


def _task_kwargs(args) -> dict:
    """The task's keyword arguments; a policy trained with the robot invisible (ib) is tested
    that way unless --visible says otherwise."""
    from scr_mj.policies.value import ROBOT_INVISIBLE_POLICIES

    kwargs = {"phase": args.phase, "dynamics": args.dynamics}
    if args.robot_visible is not None:
        kwargs["robot_visible"] = args.robot_visible
    elif args.policy in ROBOT_INVISIBLE_POLICIES:
        kwargs["robot_visible"] = False
        print(f"{args.policy}: trained with the robot invisible, so tested that way "
              f"(--visible to change)")
    return kwargs


def _policy_from_args(args):
    """The policy of ``--policy``/``--weights``/``--safety-space``, validated."""
    from pathlib import Path

    from scr_mj.policies import make_policy

    kwargs = {}
    if args.safety_space is not None:
        if args.policy != "orca":
            raise ValueError(f"--safety-space applies to the orca policy, not {args.policy!r}")
        kwargs["safety_space"] = args.safety_space
    if args.weights is not None and not Path(args.weights).is_file():
        raise ValueError(f"weights file {args.weights!r} does not exist")
    policy = make_policy(args.policy, weights=args.weights, **kwargs)
    if getattr(args, "obstacles_unseen", False):
        if not hasattr(policy, "obstacles_as_humans"):
            raise ValueError(f"--obstacles-unseen applies to value policies, not {args.policy!r}")
        policy.obstacles_as_humans = False
    return policy


def cmd_evaluate(args) -> int:
    """Evaluates a policy on a task's cases and writes the paper's metrics (JSON, Markdown)."""
    from scr_mj import atomic, scenes
    from scr_mj.evaluation import report, run_episodes
    from scr_mj.tasks import ALL_TASKS

    # Every check before any work starts.
    if args.task not in ALL_TASKS:
        raise ValueError(f"unknown task {args.task!r}; available: {', '.join(ALL_TASKS)}")
    policy = _policy_from_args(args)
    size = scenes.CASE_COUNTS[args.phase]
    if args.episodes <= 0:
        raise ValueError(f"--episodes must be > 0, got {args.episodes}")
    if not 0 <= args.first_case or args.first_case + args.episodes > size:
        raise ValueError(f"cases {args.first_case}..{args.first_case + args.episodes - 1} do not "
                         f"fit in phase {args.phase!r}, which has {size}")
    if args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    atomic.check_writable(args.out)
    if args.markdown:
        atomic.check_writable(args.markdown)
    task_kwargs = _task_kwargs(args)
    cases = range(args.first_case, args.first_case + args.episodes)
    records = run_episodes(args.task, policy, cases, task_kwargs=task_kwargs,
                           workers=args.workers, human_time=not args.no_human_time,
                           progress=not args.quiet)
    config = {
        "task": args.task, "task_kwargs": task_kwargs, "cases": [cases.start, cases.stop],
        "policy": policy.config(), **report.weights_provenance(policy.weights_path),
        "human_time": not args.no_human_time,
    }
    result = report.build_result(records, config, time_window=args.success_window)
    report.write_result(args.out, result)
    table = report.markdown_tables([result])
    if args.markdown:
        atomic.write_text(args.markdown, table)
    print(table)
    print(f"wrote {args.out}" + (f" and {args.markdown}" if args.markdown else ""))
    return 0


def cmd_compare(args) -> int:
    """Prints several result files side by side with the paper's numbers."""
    from scr_mj.evaluation import report

    if args.paired and len(args.results) != 2:
        raise ValueError(f"--paired compares exactly two result files, got "
                         f"{len(args.results)}")
    results = [report.load_result(path) for path in args.results]
    print(report.markdown_tables(results))
    if args.paired:
        a, b = results
        if not {r["case"] for r in a["per_episode"]} & {r["case"] for r in b["per_episode"]}:
            raise ValueError(f"{args.results[0]} and {args.results[1]} share no case: "
                             "a paired comparison needs the same scenes")
        print(f"**Paired, on the scenes both succeeded in** (A = {args.results[0]}, "
              f"B = {args.results[1]}; difference A - B)\n")
        print("\n".join(report.paired_markdown(a, b)))
    return 0


def cmd_train(args) -> int:
    """Trains a value-based policy: ORCA imitation, then TD learning (resumable)."""
    import dataclasses
    import json
    from pathlib import Path

    from scr_mj.training import layout
    from scr_mj.training.config import SCHEDULES, TrainConfig
    from scr_mj.training.run import train

    if args.schedule not in SCHEDULES:
        raise ValueError(f"--schedule must be one of {tuple(SCHEDULES)}, got "
                         f"{args.schedule!r}")
    settings = dict(SCHEDULES[args.schedule])
    if args.config:
        settings.update(TrainConfig.read_settings(args.config))
    # An existing run's own config is the base when resuming without --config.
    saved = Path(args.out) / "config.json"
    if args.resume and not args.config and saved.is_file():
        settings = TrainConfig.read_settings(saved)
        if args.schedule != "default":
            settings.update(SCHEDULES[args.schedule])  # the checkpoint check catches changes
    if "policy" in settings and settings["policy"] != args.policy:
        raise ValueError(f"--policy {args.policy} differs from the config's "
                         f"{settings['policy']!r}")
    overrides = {
        "policy": args.policy, "seed": args.seed, "il_episodes": args.il_episodes,
        "il_epochs": args.il_epochs, "episodes": args.episodes, "dynamics": args.dynamics,
        "workers": args.workers, "torch_threads": args.torch_threads,
        "robot_visible": False if args.invisible else None,
    }
    settings.update({k: v for k, v in overrides.items() if v is not None})
    config = TrainConfig.from_dict(settings)
    if Path(args.out).exists() and not Path(args.out).is_dir():
        raise ValueError(f"--out {args.out!r} exists and is not a folder")
    print("training", json.dumps(dataclasses.asdict(config), sort_keys=True))
    train(config, args.out, resume=args.resume, progress=not args.quiet)
    print(f"done: {Path(args.out) / 'policy.pt'}")
    best = layout.best_validation(args.out)
    if best is not None:
        episode, row, weights = best
        print(f"best validation: RL episode {episode} (success {row['success_rate']}, "
              f"time {row['nav_time'] or '-'} s): {weights}")
    return 0


def cmd_plot(args) -> int:
    """Draws a run's training curves (success, collision, time, return) as PNG."""
    from scr_mj.training.plot import plot_run

    print(f"wrote {plot_run(args.run_dir, args.out, window=args.window)}")
    return 0


def cmd_paper_tables(args) -> int:
    """Evaluates every shipped policy on the test scenes and writes the paper's two tables."""
    from scr_mj.evaluation.paper_tables import paper_tables

    if args.episodes <= 0 or args.episodes > 500:
        raise ValueError(f"--episodes must be in 1..500, got {args.episodes}")
    if args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    path = paper_tables(args.out_dir, episodes=args.episodes, workers=args.workers,
                        dynamics=args.dynamics, progress=not args.quiet)
    print(path.read_text())
    print(f"wrote {path}")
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

    evaluate = sub.add_parser("evaluate", help=cmd_evaluate.__doc__)
    evaluate.add_argument("--policy", required=True, help="a registered policy, e.g. orca")
    evaluate.add_argument("--weights", help="weights file of a learned policy")
    evaluate.add_argument("--safety-space", type=float, help="orca: clearance per agent (m)")
    evaluate.add_argument("--task", default="circle_crossing")
    evaluate.add_argument("--phase", default="test", choices=scenes.PHASES)
    evaluate.add_argument("--episodes", type=int, default=500)
    evaluate.add_argument("--first-case", type=int, default=0)
    evaluate.add_argument("--dynamics", default="dynamic", choices=DYNAMICS_MODES)
    visibility = evaluate.add_mutually_exclusive_group()
    visibility.add_argument("--visible", dest="robot_visible", action="store_true",
                            default=None, help="humans see the robot (the default, but for ib)")
    visibility.add_argument("--invisible", dest="robot_visible", action="store_false",
                            help="humans do not see the robot (the default for ib)")
    evaluate.add_argument("--workers", type=int, default=2)
    evaluate.add_argument("--out", required=True, help="result JSON (written atomically)")
    evaluate.add_argument("--markdown", help="also write the tables as Markdown")
    evaluate.add_argument("--success-window", type=float,
                          help="count successes only within this time (the paper's 20 s)")
    evaluate.add_argument("--no-human-time", action="store_true",
                          help="skip running the humans on after successes")
    evaluate.add_argument("--obstacles-unseen", action="store_true",
                          help="value policies on tasks with static obstacles: hide them "
                          "from the network (by default it sees each as a standing human)")
    evaluate.add_argument("--quiet", action="store_true", help="no progress bar")
    evaluate.set_defaults(func=cmd_evaluate)

    compare = sub.add_parser("compare", help=cmd_compare.__doc__)
    compare.add_argument("results", nargs="+", help="result JSON files of scr-mj evaluate")
    compare.add_argument("--paired", action="store_true",
                         help="two files of the same cases: also the per-scene differences "
                         "A - B of time, path, human time, separation, jerk and return, with "
                         "bootstrap intervals and permutation p-values")
    compare.set_defaults(func=cmd_compare)

    train = sub.add_parser("train", help=cmd_train.__doc__)
    # VALUE_POLICIES' names, spelled out so that building the parser does not import torch
    # (tests/test_training.py keeps the two equal).
    train.add_argument("--policy", required=True,
                       choices=("cadrl", "lstm_rl", "sarl", "sarl_om", "ib", "scr"))
    train.add_argument("--out", required=True, help="run folder (checkpoints, logs, weights)")
    train.add_argument("--seed", type=int)
    train.add_argument("--config", help="TOML or JSON file of TrainConfig settings")
    train.add_argument("--schedule", default="default",
                       help="named settings under the config file's: default (the paper's), "
                            "scr_fast (SCR's faster schedule) or scr_bf16 (SCR's schedule, "
                            "empowerment products in bfloat16)")
    train.add_argument("--il-episodes", type=int, help="ORCA demonstration episodes")
    train.add_argument("--il-epochs", type=int, help="imitation epochs")
    train.add_argument("--episodes", type=int, help="RL training episodes")
    train.add_argument("--dynamics", choices=DYNAMICS_MODES)
    train.add_argument("--invisible", action="store_true", help="humans do not see the robot")
    train.add_argument("--workers", type=int, help="processes for demonstrations/validation")
    train.add_argument("--torch-threads", type=int)
    train.add_argument("--resume", action="store_true", help="continue the run in --out")
    train.add_argument("--quiet", action="store_true", help="no progress bars")
    train.set_defaults(func=cmd_train)

    plot = sub.add_parser("plot", help=cmd_plot.__doc__)
    plot.add_argument("run_dir")
    plot.add_argument("--out", help="PNG path (default RUN_DIR/curves.png)")
    plot.add_argument("--window", type=int, default=200, help="running-mean window")
    plot.set_defaults(func=cmd_plot)

    tables = sub.add_parser("paper-tables", help=cmd_paper_tables.__doc__)
    tables.add_argument("--out-dir", default="results")
    tables.add_argument("--episodes", type=int, default=500)
    tables.add_argument("--workers", type=int, default=2)
    tables.add_argument("--dynamics", default="dynamic", choices=DYNAMICS_MODES)
    tables.add_argument("--quiet", action="store_true")
    tables.set_defaults(func=cmd_paper_tables)

    from scr_mj import interactive, rendering

    rendering.add_render_parser(sub)
    interactive.add_interactive_parsers(sub)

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
