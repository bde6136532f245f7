"""``scr-mj cross-eval``: the shipped policies under every human model x reaction to the robot."""

from __future__ import annotations

from scr_mj import scenes
from scr_mj.cli import args as cli_args
from scr_mj.reactions import REACTIONS


def _names(text: str) -> tuple[str, ...]:
    return tuple(name.strip() for name in text.split(",") if name.strip())


def add_parser(subparsers) -> None:
    p = cli_args.add_parser(subparsers, "cross-eval", run)
    p.add_argument("--out-dir", default="results/cross_eval", metavar="DIR",
                   help="folder of the table (cross_eval.md, cross_eval.json) and of one "
                        "result file per cell in DIR/cells (kept: a rerun evaluates only the "
                        "cells missing or of another configuration)")
    p.add_argument("--policies", type=_names, metavar="A,B",
                   help="the rows: registered policies, comma-separated (default: the paper "
                        "tables' orca, cadrl, lstm_rl, sarl, scr, ib, sarl_om)")
    p.add_argument("--human-models", type=_names, metavar="A,B",
                   help="the column groups: human models the tasks accept, comma-separated "
                        "(default: all of them)")
    p.add_argument("--reactions", type=_names, metavar="A,B", default=REACTIONS,
                   help=f"the columns of each group: reactions to the robot, comma-separated "
                        f"(default: {','.join(REACTIONS)})")
    p.add_argument("--episodes", type=cli_args.int_in(1, scenes.CASE_COUNTS["test"]),
                   default=scenes.CASE_COUNTS["test"], help="test scenes per cell")
    cli_args.dynamics_option(p)
    p.add_argument("--human-time", action="store_true",
                   help="also run the humans on after successes (the human-time figure; "
                        "slower)")
    p.add_argument("--workers", type=cli_args.positive_int, default=2,
                   help="worker processes (the results do not depend on it)")
    p.add_argument("--batch", type=cli_args.positive_int, default=32, metavar="N",
                   help="scenes each worker plays at once on the batched simulator (the "
                        "results do not depend on it)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def run(args) -> int:
    """Evaluates the shipped policies under every human model and reaction to the robot on
    the test scenes, and writes one table: a row per policy, a column group per human
    model."""
    # torch and the simulator: only when the command runs
    from scr_mj.evaluation.cross_eval import DEFAULT_POLICIES, CrossEvalConfig, cross_eval

    config = CrossEvalConfig(
        policies=args.policies or DEFAULT_POLICIES, human_models=args.human_models,
        reactions=args.reactions, episodes=args.episodes, dynamics=args.dynamics,
        human_time=args.human_time)
    say = (lambda *a: None) if args.quiet else print
    written = cross_eval(args.out_dir, config, workers=args.workers, batch=args.batch,
                         progress=not args.quiet, say=say)
    print(written["markdown"].read_text())
    print(f"wrote {written['markdown']} and {written['json']} ({written['evaluated']} cells "
          f"evaluated, {written['reused']} reused)")
    return 0
