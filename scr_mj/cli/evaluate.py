"""``scr-mj evaluate``: a policy on a task's cases, the paper's metrics written as JSON/Markdown."""

from __future__ import annotations

from pathlib import Path

from scr_mj import atomic, scenes
from scr_mj.cli import args as cli_args


def add_parser(subparsers) -> None:
    p = cli_args.add_parser(subparsers, "evaluate", run)
    cli_args.policy_option(p)
    p.add_argument("--weights", metavar="FILE",
                   help="weights file of a learned policy (default: its shipped weights)")
    p.add_argument("--safety-space", type=cli_args.nonnegative_float, metavar="M",
                   help="orca only: extra clearance per agent in m (default: 0.15, the paper's)")
    cli_args.task_option(p)
    cli_args.phase_option(p)
    p.add_argument("--episodes", type=cli_args.positive_int, default=500,
                   help="how many cases, from --first-case on")
    p.add_argument("--first-case", type=cli_args.nonnegative_int, default=0,
                   help="the first case of the phase")
    cli_args.dynamics_option(p)
    cli_args.human_model_option(p)
    visibility = p.add_mutually_exclusive_group()
    visibility.add_argument("--visible", dest="robot_visible", action="store_true",
                            default=None, help="humans see the robot (the default, but for ib)")
    visibility.add_argument("--invisible", dest="robot_visible", action="store_false",
                            help="humans do not see the robot (the default for ib)")
    cli_args.reaction_option(p)
    p.add_argument("--workers", type=cli_args.positive_int, default=2,
                   help="worker processes (the results do not depend on it)")
    cli_args.batch_option(p)
    p.add_argument("--out", required=True, metavar="FILE",
                   help="result JSON (written atomically)")
    p.add_argument("--markdown", metavar="FILE", help="also write the tables as Markdown")
    p.add_argument("--success-window", type=cli_args.positive_float, metavar="S",
                   help="count a success only within this many seconds, a later one as a "
                        "timeout (the paper's tables: 20; default: every success counts)")
    p.add_argument("--no-human-time", action="store_true",
                   help="skip running the humans on after successes (no human-time metric)")
    p.add_argument("--obstacles-unseen", action="store_true",
                   help="value policies on tasks with static obstacles: hide them "
                   "from the network (by default it sees each as a standing human)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def mode_text(policy, batch: int | None, workers: int, batchable) -> str:
    """How the episodes are played, for the run's banner: `batch` scenes at once (if given
    and `batchable(policy)`) or one env, in up to `workers` processes."""
    processes = f"{workers} worker process{'es' if workers > 1 else ''}"
    if batch is None:
        return f"one env per process, {processes}"
    if not batchable(policy):
        return (f"one env per process, {processes} (--batch {batch} not used: "
                f"{policy.name} keeps episode state)")
    return f"batched, {batch} scenes at once per process, {processes}"


def policy_from_args(args, make_policy):
    """The policy of ``--policy``/``--weights``/``--safety-space``, validated."""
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


def run(args) -> int:
    """Evaluates a policy on a task's cases and writes the paper's metrics (JSON, Markdown)."""
    # torch and the simulator: only when the command runs
    from scr_mj.evaluation import batched, report, run_episodes
    from scr_mj.policies import make_policy
    from scr_mj.policies.value import ROBOT_INVISIBLE_POLICIES
    from scr_mj.tasks import ALL_TASKS

    # Every check before any work starts.
    if args.task not in ALL_TASKS:
        raise ValueError(f"unknown task {args.task!r}; available: {', '.join(ALL_TASKS)}")
    policy = policy_from_args(args, make_policy)
    size = scenes.CASE_COUNTS[args.phase]
    if args.first_case + args.episodes > size:
        raise ValueError(f"cases {args.first_case}..{args.first_case + args.episodes - 1} do not "
                         f"fit in phase {args.phase!r}, which has {size}")
    atomic.check_writable(args.out)
    if args.markdown:
        atomic.check_writable(args.markdown)
    # A policy trained with the robot invisible (ib) is tested that way unless --visible or
    # --human-reaction says otherwise.
    kwargs = {"phase": args.phase, "dynamics": args.dynamics, **cli_args.reaction_kwargs(args),
              **cli_args.human_model_kwargs(args)}
    if args.robot_visible is not None:
        kwargs["robot_visible"] = args.robot_visible
    elif args.policy in ROBOT_INVISIBLE_POLICIES and args.human_reaction is None:
        kwargs["robot_visible"] = False
        print(f"{args.policy}: trained with the robot invisible, so tested that way "
              f"(--visible to change)")
    cases = range(args.first_case, args.first_case + args.episodes)
    print(f"evaluating {policy.name} on {args.task}, {args.phase} cases {cases.start}.."
          f"{cases.stop - 1}, {args.dynamics} physics: "
          f"{mode_text(policy, args.batch, args.workers, batched.batchable)}")
    records = run_episodes(args.task, policy, cases, task_kwargs=kwargs,
                           workers=args.workers, human_time=not args.no_human_time,
                           progress=not args.quiet, batch=args.batch)
    config = {
        "task": args.task, "task_kwargs": kwargs, "cases": [cases.start, cases.stop],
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
