"""``scr-mj paper-tables``: every shipped policy on the test scenes, the paper's two tables."""

from __future__ import annotations

from scr_mj import scenes
from scr_mj.cli import args as cli_args


def add_parser(subparsers) -> None:
    p = cli_args.add_parser(subparsers, "paper-tables", run)
    p.add_argument("--out-dir", default="results", metavar="DIR",
                   help="folder of the tables and the per-policy result files (kept: a rerun "
                        "evaluates only what is missing)")
    p.add_argument("--episodes", type=cli_args.int_in(1, scenes.CASE_COUNTS["test"]),
                   default=scenes.CASE_COUNTS["test"], help="test cases per policy")
    p.add_argument("--workers", type=cli_args.positive_int, default=2,
                   help="worker processes (the results do not depend on it)")
    cli_args.batch_option(p)
    cli_args.dynamics_option(p)
    p.add_argument("--sweep", action="append", metavar="DIR",
                   help="also the tables over seeds of the finished runs in these scr-mj "
                        "sweep folders (repeatable), with the shipped rows of the policies "
                        "the sweep does not train, into OUT_DIR/seeds/")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def run(args) -> int:
    """Evaluates every shipped policy on the test scenes and writes the paper's two tables."""
    # torch and the simulator: only when the command runs
    from scr_mj.evaluation.paper_tables import paper_tables

    path = paper_tables(args.out_dir, episodes=args.episodes, workers=args.workers,
                        dynamics=args.dynamics, progress=not args.quiet, batch=args.batch)
    print(path.read_text())
    print(f"wrote {path}")
    if args.sweep:
        from pathlib import Path

        from scr_mj.evaluation.paper_tables import table_results
        from scr_mj.sweep.aggregate import collect, not_covered, write_tables

        results, unfinished = collect(args.sweep)
        if not results:
            raise ValueError(f"no finished run in {', '.join(args.sweep)}")
        shipped = not_covered(results, table_results(args.out_dir, args.dynamics))
        written = write_tables(results + shipped, Path(args.out_dir) / "seeds", unfinished)
        print(written["files"][0].read_text())
        print(f"wrote {', '.join(str(f) for f in written['files'])}")
    return 0
