"""The ``scr-mj`` command line: one module per command, each with ``add_parser`` and ``run``.

Building the parser imports every command module, so they import only light modules at the
top; a command imports the simulator (mujoco, whose GL backend is fixed when it is imported:
``render`` chooses it first), torch and the rest when it runs.
"""

from __future__ import annotations

import sys

from scr_mj.cli import (
    compare,
    cross_eval,
    demo,
    evaluate,
    interactive,
    paper_tables,
    plot,
    policies,
    render,
    study,
    sweep,
    tasks,
    train,
)
from scr_mj.cli.args import HelpFormatter, Parser

#: The commands, in the order ``scr-mj --help`` lists them.
COMMANDS = (demo, evaluate, compare, cross_eval, train, sweep, plot, paper_tables, render,
            interactive, study, tasks, policies)


def build_parser() -> Parser:
    """The ``scr-mj`` parser with every command."""
    parser = Parser(prog="scr-mj", formatter_class=HelpFormatter,
                    description="A MuJoCo benchmark for social robot navigation: tasks, "
                                "policies, training, evaluation, videos and the user study.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        command.add_parser(sub)
    return parser


def main(argv=None) -> int:
    """Runs ``scr-mj`` with `argv` (default: the process's arguments); returns the exit status.

    Bad input (an option's value, or a ValueError of the command) prints one line naming it
    and returns 2; nothing is written then.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:  # --help (0), or a bad option that argparse has reported (2)
        return stop.code if isinstance(stop.code, int) else 2
    try:
        return args.func(args)
    except ValueError as error:  # bad input: a clear message, no traceback
        print(f"scr-mj {args.command}: error: {error}", file=sys.stderr)
        return 2


__all__ = ["COMMANDS", "build_parser", "main"]
