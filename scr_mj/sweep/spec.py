"""The sweep file: which trainings a sweep runs and how they are evaluated (docs/seeds.md).

A TOML file of policies x seeds x settings::

    seeds = [0, 1, 2]                 # every run's seeds, unless the run gives its own

    [settings]                        # TrainConfig settings shared by every run
    episodes = 10000

    [evaluate]                        # optional; these are the defaults
    episodes = 500                    # the first test scenes
    settings = ["visible", "invisible"]
    weights = "final"                 # or "best": the run's best validation

    [[runs]]
    policy = ["sarl", "sarl_om"]      # a list expands into one run per value

    [[runs]]
    policy = "scr"
    schedule = "scr_fast"             # a named schedule (`TrainConfig` SCHEDULES)
    scr_blend = "additive_centered"
    scr_beta = [0.1, 0.3]             # any setting may be a list: the product is swept
    seeds = [0, 1, 2, 3, 4]
    adopt = {0 = "shipped"}           # seed 0 is a run trained before: adopted, not trained

Every run is one `TrainConfig` (the schedule's settings, then ``[settings]``, then the run's
own) and one seed. Its folder is ``runs/VARIANT/seedN``: VARIANT is the run's ``name`` (else
its policy), followed by ``-key=value`` for each setting the run table lists several values
of. Everything is checked before anything runs: an error names the file's line.

``adopt`` maps seeds of the run table to runs trained before, which join the sweep as they are
(`scr_mj.sweep.adopt`): ``"shipped"`` (the policy's shipped run, ``scr_mj/pretrained/POLICY``)
or the folder of a `scr-mj train` run (relative to the sweep file). ``[evaluate] reuse`` names
folders of result files that such a run's evaluations may be taken from, when they evaluated
exactly its weights as the sweep would.
"""

from __future__ import annotations

import dataclasses
import difflib
import itertools
import re
from pathlib import Path

try:
    import tomllib
except ImportError:  # Python 3.10: the same parser as a package
    import tomli as tomllib

from scr_mj import scenes
from scr_mj.training.config import SCHEDULES, SEEDS, TrainConfig

#: Settings the sweep sets itself: the seed from ``seeds``, processes and threads from the
#: CPUs each run gets (`RunEntry.train_config`).
MANAGED = ("seed", "workers", "torch_threads")
#: Keys of a ``[[runs]]`` table that are not `TrainConfig` settings.
RUN_KEYS = ("policy", "seeds", "schedule", "name", "adopt")
TOP_KEYS = ("seeds", "settings", "evaluate", "runs")
EVALUATE_KEYS = ("episodes", "settings", "weights", "reuse")
#: ``adopt``'s name for a policy's shipped run.
SHIPPED = "shipped"
EVALUATION_SETTINGS = {"visible": True, "invisible": False}
WEIGHTS = ("final", "best")
_FIELDS = {f.name: f for f in dataclasses.fields(TrainConfig)}
_NAME = re.compile(r"[A-Za-z0-9_.][A-Za-z0-9_.-]*")


class SweepFileError(ValueError):
    """A sweep file that cannot be run, with the line it is about."""


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """How each trained run is evaluated: the first `episodes` test scenes, in each of
    `settings` (robot visible or invisible to the humans), with the run's final weights or
    its best validation's (`weights`)."""

    episodes: int = 500
    settings: tuple[str, ...] = ("visible", "invisible")
    weights: str = "final"
    #: Folders of earlier result files an adopted run's evaluations may be taken from.
    reuse: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        return {"episodes": self.episodes, "settings": list(self.settings),
                "weights": self.weights}


@dataclasses.dataclass(frozen=True)
class RunEntry:
    """One training of the sweep: a policy with its settings and one seed.

    Attributes:
        variant: the folder of the run's variant (``runs/VARIANT``).
        seed: the training seed.
        settings: the `TrainConfig` settings the sweep file gives (the schedule's included),
            without the seed, workers and threads.
        schedule: the named schedule the settings started from.
        line: the line of the run's ``[[runs]]`` table in the sweep file.
        adopt: the run trained before that this run is (``"shipped"``, or the absolute path
            of a training's folder), None for a run the sweep trains.
    """

    variant: str
    seed: int
    settings: dict
    schedule: str = "default"
    line: int = 0
    adopt: str | None = None

    @property
    def policy(self) -> str:
        return self.settings["policy"]

    @property
    def run_id(self) -> str:
        """The run's folder below the sweep's ``runs/``: ``VARIANT/seedN``."""
        return f"{self.variant}/seed{self.seed}"

    def train_config(self, cpus: int = 2) -> TrainConfig:
        """The run's `TrainConfig`, with `cpus` processes and torch threads."""
        return TrainConfig.from_dict({**self.settings, "seed": self.seed, "workers": cpus,
                                      "torch_threads": cpus})

    def identity(self) -> dict:
        """What makes the run this run: its resolved `TrainConfig` without the processes and
        threads it was given."""
        return identity(self.train_config(1).to_dict())

    def to_dict(self) -> dict:
        data = {"variant": self.variant, "seed": self.seed, "schedule": self.schedule,
                "settings": dict(self.settings)}
        if self.adopt is not None:
            data["adopt"] = self.adopt
        return data

    @classmethod
    def from_dict(cls, data: dict) -> RunEntry:
        return cls(variant=data["variant"], seed=data["seed"], settings=dict(data["settings"]),
                   schedule=data.get("schedule", "default"), adopt=data.get("adopt"))


def identity(config: dict) -> dict:
    """A training config without the settings that do not change what it trains."""
    return {k: v for k, v in config.items() if k not in ("workers", "torch_threads")}


@dataclasses.dataclass(frozen=True)
class Sweep:
    """A parsed and checked sweep file."""

    path: str
    runs: tuple[RunEntry, ...]
    evaluation: Evaluation

    def variants(self) -> dict[str, list[RunEntry]]:
        out: dict[str, list[RunEntry]] = {}
        for run in self.runs:
            out.setdefault(run.variant, []).append(run)
        return out


# -- where keys are in the text ---------------------------------------------------------------
_HEADER = re.compile(r"^\s*(\[\[?)\s*([A-Za-z0-9_.\"' -]+?)\s*\]\]?\s*(#.*)?$")
_KEY = re.compile(r"^\s*(?:\"([^\"]+)\"|'([^']+)'|([A-Za-z0-9_-]+))\s*=")


def _depth_change(line: str) -> int:
    """Bracket depth change of a TOML line, outside strings and comments."""
    depth, quote = 0, None
    i = 0
    while i < len(line):
        c = line[i]
        if quote:
            if c == "\\" and quote == '"':
                i += 1
            elif c == quote:
                quote = None
        elif c in "\"'":
            quote = c
        elif c == "#":
            break
        elif c in "[{":
            depth += 1
        elif c in "]}":
            depth -= 1
        i += 1
    return depth


class _Lines:
    """Line numbers of the tables and keys of a TOML text (1-based; 0: not found)."""

    def __init__(self, text: str):
        self.tables: dict = {}
        self.keys: dict = {}
        table: tuple = ()
        runs = -1
        depth = 0
        in_string = False
        for number, line in enumerate(text.splitlines(), 1):
            toggles = bool(line.count('"""') % 2 or line.count("'''") % 2)
            if in_string:  # inside a multi-line string: only its end matters
                in_string = not toggles
                continue
            in_string = toggles
            if depth > 0:  # inside a multi-line array or table
                depth += _depth_change(line)
                continue
            header = _HEADER.match(line)
            if header and _depth_change(line) == 0:
                name = header.group(2).strip().strip("\"'")
                if header.group(1) == "[[":
                    if name == "runs":
                        runs += 1
                        table = ("runs", runs)
                    else:
                        table = (name,)
                else:
                    table = (name,)
                self.tables.setdefault(table, number)
                continue
            key = _KEY.match(line)
            if key:
                name = next(g for g in key.groups() if g is not None)
                self.keys.setdefault((*table, name), number)
                depth += _depth_change(line[key.end():])

    def of(self, *where) -> int:
        """The line of key `where[-1]` in table `where[:-1]` (or of the table itself)."""
        return self.keys.get(tuple(where)) or self.tables.get(tuple(where)) or self.tables.get(
            tuple(where[:-1]), 0)


# -- checks -----------------------------------------------------------------------------------
def _suggest(name: str, known) -> str:
    close = difflib.get_close_matches(name, list(known), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _as_list(value) -> list:
    return list(value) if isinstance(value, list) else [value]


def load_sweep(path) -> Sweep:
    """Reads and checks a sweep file; see the module docstring for its format.

    Raises:
        SweepFileError: naming the file, the line and the problem: a malformed file, an
            unknown key, an unknown policy or schedule, a setting that is not a `TrainConfig`
            field or has a bad value, a seed that is not an int >= 0, a duplicate run, or two
            runs that would share a folder.
    """
    path = Path(path)
    if not path.is_file():
        raise SweepFileError(f"sweep file {str(path)!r} does not exist")
    try:
        text = path.read_text(encoding="utf-8")
        data = tomllib.loads(text)
    except UnicodeDecodeError as error:
        raise SweepFileError(f"{path}: not a UTF-8 text file ({error})") from None
    except tomllib.TOMLDecodeError as error:
        raise SweepFileError(f"{path}: not a valid TOML file: {error}") from None
    return parse_sweep(data, text, str(path), base=path.parent)


def parse_sweep(data: dict, text: str = "", source: str = "sweep file", base=".") -> Sweep:
    """Checks a sweep file's parsed contents (`load_sweep`); `text` locates the lines and
    the paths it names are relative to folder `base`."""
    base = Path(base)
    lines = _Lines(text)

    def fail(line: int, message: str):
        where = f"{source}, line {line}" if line else source
        raise SweepFileError(f"{where}: {message}")

    for key in data:
        if key not in TOP_KEYS:
            fail(lines.of(key), f"unknown key {key!r}{_suggest(key, TOP_KEYS)}; a sweep file "
                 f"has {', '.join(TOP_KEYS)}")
    default_seeds = _seeds(data.get("seeds"), lines.of("seeds"), fail) if "seeds" in data \
        else None
    shared = data.get("settings", {})
    if not isinstance(shared, dict):
        fail(lines.of("settings"), "[settings] must be a table of TrainConfig settings")
    for key, value in shared.items():
        line = lines.of("settings", key)
        if key == "schedule":
            continue
        if key == "policy":
            fail(line, "the policy belongs in each [[runs]] table, not in [settings]")
        _check_setting(key, value, line, fail)
    evaluation = _evaluation(data.get("evaluate", {}), lines, fail, base)
    tables = data.get("runs")
    if not tables:
        fail(0, "no [[runs]] table: name at least one policy to train")
    if not isinstance(tables, list):
        fail(lines.of("runs"), "runs must be [[runs]] tables")
    runs: list[RunEntry] = []
    seen: dict = {}
    folders: dict = {}
    for index, table in enumerate(tables):
        header = lines.of("runs", index)
        for key, value in table.items():
            if key in RUN_KEYS:
                continue
            _check_setting(key, value, lines.of("runs", index, key), fail, many=True)
        if "policy" not in table:
            fail(header, "this [[runs]] table has no policy")
        trainable = TrainConfig.choices("policy")
        for policy in _as_list(table["policy"]):
            if not isinstance(policy, str) or policy not in trainable:
                fail(lines.of("runs", index, "policy"), f"unknown policy {policy!r}"
                     f"{_suggest(str(policy), trainable)}; trainable policies: "
                     f"{', '.join(trainable)}")
        if "seeds" in table:
            seeds = _seeds(table["seeds"], lines.of("runs", index, "seeds"), fail)
        elif default_seeds is not None:
            seeds = default_seeds
        else:
            fail(header, "no seeds: give `seeds = [...]` at the top of the file or in the run")
        adopted = _adopt(table.get("adopt"), seeds, lines.of("runs", index, "adopt"), fail,
                         base)
        for schedule in _as_list(table.get("schedule", shared.get("schedule", "default"))):
            if not isinstance(schedule, str) or schedule not in SCHEDULES:
                where = lines.of("runs", index, "schedule") if "schedule" in table else (
                    lines.of("settings", "schedule"))
                fail(where, f"unknown schedule {schedule!r}; schedules: {', '.join(SCHEDULES)}")
        name = table.get("name")
        if name is not None and (not isinstance(name, str) or not _NAME.fullmatch(name)):
            fail(lines.of("runs", index, "name"), f"name must be a folder name (letters, "
                 f"digits, '_', '.', '-'), got {name!r}")
        swept = [k for k, v in table.items() if isinstance(v, list) and k != "seeds"]
        for values in itertools.product(*(table[k] for k in swept)):
            chosen = dict(zip(swept, values, strict=True))
            policy = chosen.get("policy", table["policy"])
            schedule = chosen.get("schedule", table.get("schedule",
                                                        shared.get("schedule", "default")))
            own = {k: chosen.get(k, v) for k, v in table.items() if k not in RUN_KEYS}
            settings = {**SCHEDULES[schedule],
                        **{k: v for k, v in shared.items() if k != "schedule"},
                        **own, "policy": policy}
            variant = name or policy
            if name and "policy" in chosen:
                variant = f"{name}-{policy}"
            variant += "".join(f"-{k}={v}" for k, v in chosen.items() if k != "policy")
            for seed in seeds:
                entry = RunEntry(variant=variant, seed=seed, settings=settings,
                                 schedule=schedule, line=header, adopt=adopted.get(seed))
                try:
                    key = repr(sorted(entry.identity().items()))
                except ValueError as error:
                    fail(_line_of_error(str(error), table, shared, index, lines, header),
                         str(error))
                if key in seen:
                    fail(header, f"run {entry.run_id} duplicates the run of line {seen[key]} "
                         "(the same policy, settings and seed)")
                seen[key] = header
                if entry.run_id in folders and folders[entry.run_id] != key:
                    fail(header, f"two different runs would share the folder {entry.run_id!r}; "
                         "give the [[runs]] tables different names (`name = ...`)")
                folders[entry.run_id] = key
                runs.append(entry)
    return Sweep(path=source, runs=tuple(runs), evaluation=evaluation)


def _line_of_error(message: str, table: dict, shared: dict, index: int, lines: _Lines,
                   header: int) -> int:
    """The line of the setting a `TrainConfig` error names (the run's own, else the shared)."""
    for key in sorted(_FIELDS, key=len, reverse=True):
        if re.search(rf"\b{re.escape(key)}\b", message):
            if key in table:
                return lines.of("runs", index, key)
            if key in shared:
                return lines.of("settings", key)
    return header


def _check_setting(key: str, value, line: int, fail, many: bool = False) -> None:
    if key in MANAGED:
        hint = "give seeds as `seeds = [...]`" if key == "seed" else (
            "the sweep sets it from the CPUs of each run (--cpus-per-run)")
        fail(line, f"{key!r} is set by the sweep: {hint}")
    if key not in _FIELDS:
        fail(line, f"{key!r} is not a TrainConfig setting{_suggest(key, _FIELDS)}")
    values = value if many and isinstance(value, list) else [value]
    if many and isinstance(value, list) and not value:
        fail(line, f"{key} lists no value")
    for v in values:
        try:
            TrainConfig._checked(_FIELDS[key], v)  # the type, range or choices of the field
        except ValueError as error:
            fail(line, str(error))


def _seeds(value, line: int, fail) -> list[int]:
    if not isinstance(value, list) or not value:
        fail(line, f"seeds must be a non-empty list of ints, got {value!r}")
    for seed in value:
        if isinstance(seed, bool) or not isinstance(seed, int):
            fail(line, f"seed {seed!r} is not an int")
        if not SEEDS.contains(seed):
            fail(line, f"seed {seed} is out of range (a seed is {SEEDS.describe()})")
    twice = sorted({s for s in value if value.count(s) > 1})
    if twice:
        fail(line, f"seed(s) {twice} listed twice: that would be a duplicate run")
    return list(value)


def _adopt(table, seeds: list[int], line: int, fail, base: Path) -> dict[int, str]:
    """``adopt``'s {seed: "shipped" or a training folder's absolute path}."""
    if table is None:
        return {}
    if not isinstance(table, dict) or not table:
        fail(line, f'adopt must be a table of seeds, e.g. {{0 = "{SHIPPED}"}}, got {table!r}')
    out = {}
    for key, source in table.items():
        try:
            seed = int(key)
        except ValueError:
            seed = None
        if seed is None or str(seed) != key or seed not in seeds:
            fail(line, f"adopt names seed {key!r}, which is not one of the run's seeds {seeds}")
        if not isinstance(source, str) or not source:
            fail(line, f'adopt: seed {seed} must name "{SHIPPED}" or a training folder, got '
                 f"{source!r}")
        if source == SHIPPED:
            out[seed] = SHIPPED
            continue
        folder = (base / source).resolve()
        if not folder.is_dir():
            fail(line, f"adopt: seed {seed}'s folder {source!r} does not exist ({folder})")
        out[seed] = str(folder)
    return out


def _evaluation(table, lines: _Lines, fail, base: Path = Path(".")) -> Evaluation:
    if not isinstance(table, dict):
        fail(lines.of("evaluate"), "[evaluate] must be a table")
    for key in table:
        if key not in EVALUATE_KEYS:
            fail(lines.of("evaluate", key), f"unknown key {key!r} in [evaluate]"
                 f"{_suggest(key, EVALUATE_KEYS)}; it has {', '.join(EVALUATE_KEYS)}")
    episodes = table.get("episodes", 500)
    cases = scenes.CASE_COUNTS["test"]
    if isinstance(episodes, bool) or not isinstance(episodes, int) or not 1 <= episodes <= cases:
        fail(lines.of("evaluate", "episodes"), f"episodes must be an int in 1..{cases} (the test "
             f"scenes), got {episodes!r}")
    settings = table.get("settings", ["visible", "invisible"])
    if (not isinstance(settings, list) or not settings
            or any(s not in EVALUATION_SETTINGS for s in settings)
            or len(set(settings)) != len(settings)):
        fail(lines.of("evaluate", "settings"), f"settings must list some of "
             f"{list(EVALUATION_SETTINGS)} once each, got {settings!r}")
    weights = table.get("weights", "final")
    if weights not in WEIGHTS:
        fail(lines.of("evaluate", "weights"), f"weights must be one of {WEIGHTS}, got "
             f"{weights!r}")
    reuse = table.get("reuse", [])
    if not isinstance(reuse, list) or not all(isinstance(r, str) and r for r in reuse):
        fail(lines.of("evaluate", "reuse"), f"reuse must list folders of result files, got "
             f"{reuse!r}")
    folders = []
    for name in reuse:
        folder = (base / name).resolve()
        if not folder.is_dir():
            fail(lines.of("evaluate", "reuse"), f"reuse: folder {name!r} does not exist "
                 f"({folder})")
        folders.append(str(folder))
    return Evaluation(episodes=episodes, settings=tuple(settings), weights=weights,
                      reuse=tuple(folders))

