"""What the commands share: the parser class, typed option values, lazily listed choices.

Every numeric option takes one of the typed values here (`positive_int`, `finite_float`, ...,
or `numbers` for any `scr_mj.validation.Range`), so a bad value is an argparse error naming the
option and the value: ``scr-mj evaluate: error: argument --success-window: expected a number
> 0, got 'nan'``.
"""

from __future__ import annotations

import argparse
import inspect
import re
from collections.abc import Callable, Iterable

from scr_mj import scenes
from scr_mj.arena import DYNAMICS_MODES, HUMAN_MODELS
from scr_mj.reactions import REACTIONS
from scr_mj.validation import (
    FINITE,
    NONNEGATIVE,
    NONNEGATIVE_INT,
    POSITIVE,
    POSITIVE_INT,
    UNIT_INTERVAL,
    Range,
)


class Parser(argparse.ArgumentParser):
    """An `argparse.ArgumentParser` whose errors are one line, as the commands' own:
    ``scr-mj CMD: error: ...`` (then where the options are listed), exit status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n(`{self.prog} --help` lists the "
                     f"options)\n")


class HelpFormatter(argparse.HelpFormatter):
    """Shows an option's default after its help, unless it has none (None, False) or the help
    already says it."""

    def _get_help_string(self, action):
        text = action.help or ""
        default = action.default
        if ("%(default)" in text or default is None or default is argparse.SUPPRESS
                or isinstance(default, bool) or not action.option_strings):
            return text
        return f"{text} (default: %(default)s)"


def numbers(allowed: Range) -> Callable[[str], int | float]:
    """An argparse ``type``: the command-line string as a number in `allowed`."""

    def parse(text: str):
        try:
            return allowed.parse(text)
        except ValueError as error:
            raise argparse.ArgumentTypeError(str(error)) from None

    parse.__name__ = allowed.describe()
    return parse


positive_int = numbers(POSITIVE_INT)
nonnegative_int = numbers(NONNEGATIVE_INT)
finite_float = numbers(FINITE)
positive_float = numbers(POSITIVE)
nonnegative_float = numbers(NONNEGATIVE)
unit_interval_float = numbers(UNIT_INTERVAL)
port_number = numbers(Range(integer=True, low=0, high=65535))
#: A seed of a generator (numpy's legacy generator takes at most 2**32 - 1).
seed_int = numbers(Range(integer=True, low=0, high=2**32 - 1))


def int_in(low: int, high: int) -> Callable[[str], int]:
    """An argparse ``type``: an integer in [low, high]."""
    return numbers(Range(integer=True, low=low, high=high))


def float_in(low: float, high: float) -> Callable[[str], float]:
    """An argparse ``type``: a finite number in [low, high]."""
    return numbers(Range(low=low, high=high))


class LazyChoices:
    """argparse ``choices`` read from `load` (e.g. the policy registry, which imports torch)
    only when a value is checked or the help lists them, so building the parser stays quick.

    Args:
        load: returns the names.
        open_form: also accept any value containing this (e.g. ``":"`` for ``module:Class``).
    """

    def __init__(self, load: Callable[[], Iterable[str]], open_form: str | None = None):
        self._load = load
        self._names: tuple[str, ...] | None = None
        self.open_form = open_form

    @property
    def names(self) -> tuple[str, ...]:
        if self._names is None:
            self._names = tuple(self._load())
        return self._names

    def __contains__(self, value) -> bool:
        if self.open_form is not None and isinstance(value, str) and self.open_form in value:
            return True
        return value in self.names

    def __iter__(self):
        return iter(self.names)

    def __len__(self) -> int:
        return len(self.names)


def registered_policies() -> tuple[str, ...]:
    """The names of every registered policy (`scr_mj.policies.policy_names`)."""
    from scr_mj.policies import policy_names  # torch (seconds): only when a name is checked

    return policy_names()


def policy_option(p, required: bool = True, **kwargs) -> None:
    """Adds ``--policy NAME``: a registered policy (listed in the help) or ``module:Class``."""
    choices = LazyChoices(registered_policies, open_form=":")

    def policy_name(text: str) -> str:
        if text not in choices:
            raise argparse.ArgumentTypeError(
                f"unknown policy {text!r}; available: {', '.join(choices)} (or module:Class "
                f"for a policy of your own)")
        return text

    p.add_argument("--policy", required=required, metavar="NAME", type=policy_name,
                   choices=choices, help="the robot's policy: %(choices)s, or module:Class "
                                         "for a Policy class of your own", **kwargs)


def task_option(p) -> None:
    """Adds ``--task``."""
    p.add_argument("--task", default="circle_crossing",
                   help="a registered task (`scr-mj tasks` lists them)")


def phase_option(p) -> None:
    """Adds ``--phase``."""
    sizes = ", ".join(f"{phase} ({scenes.CASE_COUNTS[phase]} cases)" for phase in ("val", "test"))
    p.add_argument("--phase", default="test", choices=scenes.PHASES,
                   help=f"the set of seeded scenes: train, {sizes}")


def dynamics_option(p, default: str | None = "dynamic") -> None:
    """Adds ``--dynamics``."""
    p.add_argument("--dynamics", default=default, choices=DYNAMICS_MODES,
                   help="physics: dynamic (agents are bodies driven by velocity servos, "
                        "pushing each other) or kinematic (positions follow p += v dt, overlaps "
                        "detected geometrically, as CrowdNav)")


def reaction_option(p) -> None:
    """Adds ``--human-reaction``: how the humans react to the robot (`reaction_kwargs` turns
    it into task arguments)."""
    p.add_argument("--human-reaction", choices=REACTIONS, default=None,
                   help="how the humans react to the robot: avoid it, ignore it, yield to it "
                        "(stop near its path ahead) or hurry past it (docs/human-models.md; "
                        "default: the task's, avoid when the robot is visible, else ignore)")


def reaction_kwargs(args) -> dict:
    """The task arguments of ``--human-reaction`` (none when it is not given)."""
    reaction = getattr(args, "human_reaction", None)
    return {} if reaction is None else {"human_reaction": reaction}


def human_model_option(p) -> None:
    """Adds ``--human-model``."""
    p.add_argument("--human-model", default="orca", choices=HUMAN_MODELS,
                   help="how the humans move: orca (CrowdNav's ORCA humans), sfm (the Social "
                        "Force Model) or hsfm (the headed Social Force Model); see "
                        "docs/human-models.md")


def human_model_kwargs(args) -> dict:
    """The task arguments of ``--human-model`` (none for the default, ORCA)."""
    model = getattr(args, "human_model", "orca")
    return {} if model == "orca" else {"human_model": model}


def add_parser(subparsers, name: str, run: Callable | None,
               description: str | None = None) -> argparse.ArgumentParser:
    """A command's parser: its one-line help and description from `run`'s docstring (or
    `description`), defaults shown, and ``func`` set to `run` (None: a command of
    sub-commands)."""
    text = description or inspect.getdoc(run)
    summary = text.split("\n\n")[0].replace("\n", " ")
    p = subparsers.add_parser(name, help=summary, description=text,
                              formatter_class=HelpFormatter)
    if run is not None:
        p.set_defaults(func=run)
    return p


_ATTRIBUTE = re.compile(r"^(\s+)(\w+): (.*)$")


def attribute_docs(cls) -> dict[str, str]:
    """Each attribute's text in the ``Attributes:`` section of `cls`'s Google-style docstring,
    joined onto one line."""
    lines = (inspect.getdoc(cls) or "").splitlines()
    docs: dict[str, str] = {}
    try:
        start = lines.index("Attributes:") + 1
    except ValueError:
        return docs
    name, indent = None, None
    for line in lines[start:]:
        if line and not line[0].isspace():
            break  # the next section
        match = _ATTRIBUTE.match(line)
        if match and (indent is None or len(match.group(1)) == indent):
            indent = len(match.group(1))
            name = match.group(2)
            docs[name] = match.group(3).strip()
        elif name is not None and line.strip():
            docs[name] += " " + line.strip()
    return docs


def batch_option(p) -> None:
    """``--batch N``: N scenes at once per worker process on the batched simulator."""
    p.add_argument("--batch", type=positive_int, metavar="N",
                   help="play N scenes at once in each worker process on the batched "
                        "simulator (scr_mj.batch), the policy acting on all of them in one "
                        "call; the records do not depend on it. A policy that keeps episode "
                        "state plays one env at a time (default: one env per process)")
