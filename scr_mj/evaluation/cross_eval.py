"""`scr-mj cross-eval`: the shipped policies under every human model and reaction to the robot.

Each (policy, human model, reaction) cell is one evaluation of the policy on the first
`episodes` test scenes of ``circle_crossing``, with the humans of that model reacting so
(`scr_mj.reactions`), written to its own result file (``cells/POLICY_MODEL_REACTION_DYNAMICS.
json.gz``, `scr_mj.evaluation.report.build_result`). A rerun reuses a cell whose file holds the
same evaluation: the same full task config and task version, the same policy config and
shipped weights (`scr_mj.evaluation.paper_tables.REUSE_KEYS`), the same episode count and the
same human-time setting; any other cell is evaluated again. The table (``cross_eval.md`` and
``cross_eval.json``, both written atomically) has one row per policy and one column group per
human model, a column per reaction; each cell holds the figures of `TABLE_FIGURES`, each with
its 95% interval (`scr_mj.evaluation.metrics`: Wilson for the rates, bootstrap for the rest).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from scr_mj import atomic, reactions, scenes
from scr_mj import tasks as _tasks
from scr_mj.evaluation import report, run_episodes
from scr_mj.evaluation.metrics import FIGURES
from scr_mj.evaluation.paper_tables import REUSE_KEYS, TABLE1_POLICIES, TABLE2_RUNS
from scr_mj.policies import make_policy, needs_weights, policy_names
from scr_mj.policies.value import pretrained_path

TASK = "circle_crossing"
#: The policies evaluated by default: those of the paper's tables, scripted or shipped.
DEFAULT_POLICIES = tuple(dict.fromkeys(TABLE1_POLICIES + tuple(p for p, _ in TABLE2_RUNS)))
#: The figures of the table, with their digits: how often the robot gets through, and how
#: politely (discomfort: steps closer than 0.2 m; separation: the closest approach).
TABLE_FIGURES = {"success_rate": 3, "collision_rate": 3, "discomfort_freq": 3,
                 "separation_distance": 3}
_LABELS = {"success_rate": "S", "collision_rate": "C", "discomfort_freq": "D",
           "separation_distance": "sep"}
TABLE_NAME = "cross_eval"


def human_models() -> tuple[str, ...]:
    """The human models the tasks accept (`scr_mj.tasks.HUMAN_MODELS`)."""
    return tuple(_tasks.HUMAN_MODELS)


@dataclasses.dataclass(frozen=True)
class CrossEvalConfig:
    """What a cross-evaluation evaluates (each field checked when the config is made).

    Attributes:
        policies: registered policy names (rows); learned ones need shipped weights.
        human_models: names of `human_models` (column groups).
        reactions: names of `scr_mj.reactions.REACTIONS` (columns of each group).
        episodes: test scenes per cell, the first ones (1 to 500).
        dynamics: the physics mode.
        human_time: run the humans on after successes (for the human-time figure).
    """

    policies: tuple[str, ...] = DEFAULT_POLICIES
    human_models: tuple[str, ...] | None = None
    reactions: tuple[str, ...] = reactions.REACTIONS
    episodes: int = scenes.CASE_COUNTS["test"]
    dynamics: str = "dynamic"
    human_time: bool = False

    def __post_init__(self):
        models = human_models() if self.human_models is None else self.human_models
        object.__setattr__(self, "policies", _names("policy", self.policies, policy_names()))
        object.__setattr__(self, "human_models", _names("human model", models,
                                                        human_models()))
        object.__setattr__(self, "reactions", _names("reaction", self.reactions,
                                                     reactions.REACTIONS))
        for name in self.policies:
            if needs_weights(name) and not pretrained_path(name).is_file():
                raise ValueError(f"policy {name!r} has no shipped weights "
                                 f"({pretrained_path(name)})")
        size = scenes.CASE_COUNTS["test"]
        if (isinstance(self.episodes, bool) or not isinstance(self.episodes, int)
                or not 1 <= self.episodes <= size):
            raise ValueError(f"episodes must be an int from 1 to {size}, got "
                             f"{self.episodes!r}")
        for model in self.human_models:  # every cell's task arguments, checked up front
            for reaction in self.reactions:
                _tasks.task_config(TASK, **self.task_kwargs(model, reaction))

    def task_kwargs(self, model: str, reaction: str) -> dict:
        """The task arguments of a cell."""
        return {"phase": "test", "dynamics": self.dynamics, "human_reaction": reaction,
                "human_model": model}


def _names(kind: str, values, known) -> tuple[str, ...]:
    if isinstance(values, str):
        values = (values,)
    values = tuple(values)
    if not values:
        raise ValueError(f"no {kind} given; known: {', '.join(known)}")
    for value in values:
        if value not in known:
            raise ValueError(f"unknown {kind} {value!r}; known: {', '.join(known)}")
    if len(set(values)) != len(values):
        raise ValueError(f"a {kind} is given twice: {list(values)}")
    return values


def cell_path(out_dir, policy: str, model: str, reaction: str, dynamics: str) -> Path:
    """The result file of one cell."""
    return Path(out_dir) / "cells" / f"{policy}_{model}_{reaction}_{dynamics}.json.gz"


def _expected(config: CrossEvalConfig, policy, model, reaction) -> dict:
    """What a cell's result must record to be reused."""
    weights = pretrained_path(policy) if needs_weights(policy) else None
    provenance = report.weights_provenance(weights)
    task = _tasks.task_config(TASK, **config.task_kwargs(model, reaction)).to_dict()
    return {"task_config": task, "task_version": _tasks.TASK_VERSION,
            "policy": make_policy(policy).config(), "human_time": config.human_time,
            "cases": [0, config.episodes], **{k: provenance.get(k) for k in REUSE_KEYS}}


def reusable(path, expected: dict) -> dict | None:
    """The result in `path` if it records every value of `expected` (`_expected`), else
    None (also when there is no file).

    Raises:
        ValueError: naming the file, if it is there but not an scr-mj result.
    """
    path = Path(path)
    if not path.is_file():
        return None
    result = report.load_result(path)
    recorded = json.loads(json.dumps(result["config"]))
    if all(recorded.get(k) == json.loads(json.dumps(v)) for k, v in expected.items()):
        return result
    return None


def evaluate_cell(config: CrossEvalConfig, policy: str, model: str, reaction: str,
                  workers: int = 2, batch: int | None = None, progress: bool = False) -> dict:
    """The result (`report.build_result`) of one cell."""
    robot_policy = make_policy(policy)
    weights = pretrained_path(policy) if needs_weights(policy) else None
    task_kwargs = config.task_kwargs(model, reaction)
    records = run_episodes(TASK, robot_policy, range(config.episodes), task_kwargs=task_kwargs,
                           workers=workers, human_time=config.human_time, progress=progress,
                           batch=batch)
    run = {"task": TASK, "task_kwargs": task_kwargs, "cases": [0, config.episodes],
           "policy": robot_policy.config(), **report.weights_provenance(weights),
           "human_time": config.human_time}
    return report.build_result(records, run)


def cross_eval(out_dir, config: CrossEvalConfig, workers: int = 2, batch: int | None = None,
               progress: bool = True, say=print) -> dict:
    """Evaluates every cell of `config` that `out_dir` does not hold yet, then writes the
    table; returns ``{"markdown": path, "json": path, "evaluated": n, "reused": n}``."""
    out_dir = Path(out_dir)
    (out_dir / "cells").mkdir(parents=True, exist_ok=True)
    targets = [out_dir / f"{TABLE_NAME}.md", out_dir / f"{TABLE_NAME}.json"]
    for target in targets:
        atomic.check_writable(target)
    cells, evaluated, reused = {}, 0, 0
    for policy in config.policies:
        for model in config.human_models:
            for reaction in config.reactions:
                path = cell_path(out_dir, policy, model, reaction, config.dynamics)
                result = reusable(path, _expected(config, policy, model, reaction))
                if result is None:
                    say(f"{policy} x {model} x {reaction}: {config.episodes} episodes")
                    result = evaluate_cell(config, policy, model, reaction, workers, batch,
                                           progress)
                    report.write_result(path, result)
                    evaluated += 1
                else:
                    reused += 1
                cells[policy, model, reaction] = result
    table = table_json(config, cells, out_dir)
    atomic.write_text(targets[1], json.dumps(table, indent=1) + "\n")
    atomic.write_text(targets[0], markdown(config, cells))
    return {"markdown": targets[0], "json": targets[1], "evaluated": evaluated,
            "reused": reused}


def table_json(config: CrossEvalConfig, cells: dict, out_dir) -> dict:
    """The table as JSON: the config, then per policy, model and reaction every figure of
    the result (mean and ci95) and its cell file."""
    rows = {}
    for (policy, model, reaction), result in cells.items():
        path = cell_path(out_dir, policy, model, reaction, config.dynamics)
        figures = {name: result[name] for name in FIGURES}
        rows.setdefault(policy, {}).setdefault(model, {})[reaction] = {
            **figures, "episodes": result["episodes"],
            "file": str(path.relative_to(out_dir))}
    return {"config": {**dataclasses.asdict(config), "task": TASK,
                       "task_version": _tasks.TASK_VERSION},
            "table_figures": list(TABLE_FIGURES), "cells": rows}


def _cell_text(result: dict) -> str:
    parts = []
    for name, digits in TABLE_FIGURES.items():
        figure = result.get(name) or {}
        if figure.get("mean") is None:
            parts.append(f"{_LABELS[name]} -")
            continue
        text = f"{_LABELS[name]} {figure['mean']:.{digits}f}"
        lo, hi = figure.get("ci95") or (None, None)
        if lo is not None and hi is not None:
            text += f" [{lo:.{digits}f}, {hi:.{digits}f}]"
        parts.append(text)
    return "<br>".join(parts)


def markdown(config: CrossEvalConfig, cells: dict) -> str:
    """The table as Markdown: a row per policy, a column group per human model."""
    columns = [(m, r) for m in config.human_models for r in config.reactions]
    lines = [f"# Cross-evaluation: policies x human models x reactions ({config.dynamics} "
             f"physics, {config.episodes} test scenes per cell)", "",
             "Generated by `scr-mj cross-eval`. Each cell: S success rate, C collision rate, "
             "D discomfort frequency (steps closer than 0.2 m), sep separation distance (m, "
             "closest approach over successful episodes), each with its 95% interval "
             "(Wilson for the rates, bootstrap otherwise).", "",
             "| policy | " + " | ".join(f"{m}: {r}" for m, r in columns) + " |",
             "|---|" + "---|" * len(columns)]
    for policy in config.policies:
        row = [_cell_text(cells[policy, m, r]) for m, r in columns]
        lines.append(f"| {policy} | " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"
