"""Result files of an evaluation (JSON, plain or gzip-compressed) and the paper-style tables
built from them.

A result file named ``*.json.gz`` is written gzip-compressed (its per-episode rows make up
most of a result), and every reader (`load_result`: `scr-mj compare`, `scr-mj paper-tables`)
reads either kind.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np

import scr_mj
from scr_mj import atomic, files, provenance, run_folder, tasks
from scr_mj.checkpoints import file_digest
from scr_mj.evaluation import metrics, paper
from scr_mj.evaluation.records import EpisodeRecord

RESULT_FORMAT = 1


def file_sha256(path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def weights_provenance(weights) -> dict:
    """What a results file records about the weights it evaluated: their path (inside the
    package for shipped weights, e.g. ``scr_mj/pretrained/sarl/policy.pt``), the file's
    SHA-256 (``weights_sha256``), the SHA-256 of its contents (``weights_content_sha256``,
    `scr_mj.checkpoints.file_digest`: the same for the same weights in a compressed or plain
    file, so a result stays tied to its weights when the file is rewritten) and the
    settings that trained them (``training``: the run's ``config.json`` in the weights' folder,
    as `scr-mj train` and the shipped weights have it; None without one). The training
    settings name the variant (e.g. SCR's blend and schedule) a result belongs to. Weights
    saved at a given RL episode of their run also record that episode
    (``weights_rl_episode``): a validation's weights (``RUN/validated/policy_EPISODE.pt``,
    whose settings are the run's ``RUN/config.json``), a run's training checkpoint
    (``RUN/checkpoint.pt``, which holds its episode), or weights with a ``status.json`` beside
    them that gives ``weights_rl_episode`` (the shipped ones)."""
    if weights is None:
        return {"weights": None, "weights_sha256": None, "weights_content_sha256": None,
                "training": None}
    path = Path(weights)
    package = Path(scr_mj.__file__).resolve().parent
    shown = str(path)
    if path.resolve().is_relative_to(package):  # shipped weights: named inside the package
        shown = str(Path("scr_mj") / path.resolve().relative_to(package))
    folder, episode = path.parent, run_folder.validated_episode(path)
    if episode is not None:
        folder = folder.parent  # the run folder
    else:
        episode = run_folder.checkpoint_episode(path)
    if episode is None:
        episode = run_folder.read_status(folder).get("weights_rl_episode")
    config = folder / run_folder.CONFIG_NAME
    data = files.read_json(config, "training settings") if config.is_file() else {}
    # A config.json of something else (not a training run's) records no training.
    training = data if isinstance(data, dict) and "policy" in data and "episodes" in data \
        else None
    provenance = {"weights": shown, "weights_sha256": file_sha256(path),
                  "weights_content_sha256": _content_sha256(path), "training": training}
    if episode is not None:
        provenance["weights_rl_episode"] = episode
    return provenance


def _content_sha256(path: Path) -> str | None:
    """`file_digest` of a torch weights file; None for weights in another format (a plug-in
    policy's own, e.g. a Stable-Baselines3 zip), which that policy has read and checked."""
    try:
        return file_digest(path)
    except ValueError:
        return None


def _clean(value):
    """JSON-safe: NaN/inf become None, numpy scalars plain numbers."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def per_episode_rows(records: list[EpisodeRecord], time_window=None) -> list[dict]:
    return [
        {
            "case": r.case,
            "outcome": metrics.outcome(r, time_window),
            "nav_time": r.nav_time,
            "return": metrics.discounted_return(r),
            "separation_distance": metrics.separation_distance(r),
            "obstacle_clearance": metrics.obstacle_clearance(r),
            "travel_distance": metrics.travel_distance(r),
            "human_time": metrics.human_time(r),
            "jerk": metrics.mean_abs_jerk(r),
            "discomfort_steps": metrics.discomfort_steps(r, 0.2),
            "steps": r.num_steps,
        }
        for r in records
    ]


def task_record(config: dict) -> dict:
    """What a result records about its task: the full config of ``config["task"]`` with
    ``config["task_kwargs"]`` (``task_config``: every argument, defaults included) and
    ``task_version``; only the version when the config names no task."""
    record = {"task_version": tasks.TASK_VERSION}
    if "task" in config:
        kwargs = {k: v for k, v in config.get("task_kwargs", {}).items() if k != "random"}
        record["task_config"] = tasks.task_config(config["task"], **kwargs).to_dict()
    return record


#: The task version of result files written before results recorded one (the first).
BACKFILLED_TASK_VERSION = 1


def backfill_task_config(result: dict, source: str) -> dict:
    """`result` with the task record of a file written before results kept one: the full
    ``task_config`` made from its recorded ``config["task"]`` and ``config["task_kwargs"]``
    as `build_result` makes it (`task_record`), ``task_version``
    `BACKFILLED_TASK_VERSION` (1: the only version before results recorded it) and
    ``task_config_source``, `source`, saying how they were obtained. The code's provenance
    (``package_version``, ``git_commit``, ...) is not filled in. A result that already has a
    ``task_config``, or whose config names no task, is returned unchanged; `result` itself is
    never modified.

    Only valid while the task's behaviour for those arguments is what it was when the file
    was written (task version 1)."""
    config = result["config"]
    if "task_config" in config or "task" not in config:
        return result
    record = task_record(config)
    record["task_version"] = BACKFILLED_TASK_VERSION
    return {**result, "config": {**config, **record, "task_config_source": source}}


def build_result(records: list[EpisodeRecord], config: dict, time_window=None) -> dict:
    """The JSON document of an evaluation: every figure, the episodes, and the configuration."""
    summary = metrics.summarize(records, time_window=time_window)
    result = {name: summary[name] for name in metrics.FIGURES}
    result.update(
        episodes=len(records),
        successes=summary["successes"],
        obstacle_collisions=summary["obstacle_collisions"],
        humans_unfinished=summary["humans_unfinished"],
        per_episode=per_episode_rows(records, time_window),
        config={
            **config,
            **task_record(config),
            **provenance.provenance(),
            "result_format": RESULT_FORMAT,
            "success_time_window": time_window,
            "metric_notes": metrics.__doc__.split("Confidence intervals:")[1].strip(),
        },
    )
    return _clean(result)


def write_result(path, result: dict) -> None:
    """Writes a result file atomically, gzip-compressed when `path` ends in ``.gz``."""
    atomic.write_bytes(path, files.encode_json(result, path))


def load_result(path) -> dict:
    """Reads a result file (plain or gzip-compressed JSON).

    Raises:
        ValueError: naming the file, when it is missing, truncated, not UTF-8, not JSON or
            not an scr-mj result.
    """
    result = files.read_json_object(path, "result file")
    missing = [k for k in ("success_rate", "config", "episodes", "per_episode")
               if k not in result]
    if missing:
        raise ValueError(f"result file {str(path)!r} lacks {missing}: not an scr-mj result")
    if not isinstance(result["config"], dict) or not isinstance(result["per_episode"], list):
        raise ValueError(f"result file {str(path)!r} is malformed: its config or per_episode "
                         "has the wrong type")
    return result


def _fmt(figure: dict | None, digits: int, ci: bool = True) -> str:
    if not figure or figure.get("mean") is None:
        return "-"
    text = f"{figure['mean']:.{digits}f}"
    lo, hi = figure.get("ci95") or (None, None)
    if ci and lo is not None and hi is not None:
        text += f" [{lo:.{digits}f}, {hi:.{digits}f}]"
    return text


_DIGITS = {"success_rate": 3, "collision_rate": 3, "nav_time": 2, "discomfort_freq": 3,
           "avg_return": 3, "travel_distance": 2, "human_time": 2, "separation_distance": 3,
           "jerk": 3}


def row_label(result: dict) -> str:
    """e.g. ``orca (kinematic, visible, safety_space=0.15)``, or ``sarl (dynamic, visible,
    humans yield)`` for humans that react to the robot other than by avoiding or ignoring it."""
    config = result["config"]
    task = config.get("task_kwargs", {})
    reaction = task.get("human_reaction")
    visible = "visible" if task.get("robot_visible", True) else "invisible"
    if config.get("task", "").endswith("_invisible") or reaction == "ignore":
        visible = "invisible"
    parts = [task.get("dynamics", "dynamic"), visible]
    if reaction not in (None, "avoid", "ignore"):
        parts.append(f"humans {reaction}")
    policy = config["policy"]
    if "safety_space" in policy:
        parts.append(f"safety_space={policy['safety_space']:g}")
    return f"{policy['name']} ({', '.join(parts)})"


def markdown_tables(results: list[dict], with_paper: bool = True) -> str:
    """Table 1 and Table 2 of the paper for our results, each figure with its 95% CI, and the
    paper's row for the same method beside it."""
    lines = []
    for title, columns, table in (("Table 1", paper.TABLE1_COLUMNS, paper.TABLE1),
                                  ("Table 2", paper.TABLE2_COLUMNS, paper.TABLE2)):
        lines += [f"**{title}**", "", "| method | " + " | ".join(columns.values()) + " |",
                  "|---|" + "---|" * len(columns)]
        shown = []
        for result in results:
            cells = [_fmt(result.get(k), _DIGITS[k]) for k in columns]
            lines.append(f"| {row_label(result)} | " + " | ".join(cells) + " |")
            row = paper.PAPER_ROWS.get(result["config"]["policy"]["name"])
            if row in table and row not in shown:
                shown.append(row)
        for row in shown if with_paper else ():
            cells = [f"{table[row][k]:g}" if k in table[row] else "-" for k in columns]
            lines.append(f"| *paper: {row}* ({paper.PAPER_SETTINGS[row]}) | "
                         + " | ".join(cells) + " |")
        lines.append("")
    episodes = sorted({r["episodes"] for r in results})
    lines.append(f"Episodes per row: {', '.join(map(str, episodes))}; time limit 25 s "
                 "(CrowdNav's effective limit was 24 s). Brackets: 95% confidence intervals.")
    return "\n".join(lines) + "\n"


#: Per-episode figures a paired comparison reports, with their digits.
PAIRED_FIGURES = {"nav_time": 2, "travel_distance": 2, "human_time": 3,
                  "separation_distance": 3, "jerk": 3, "return": 4}


def paired_markdown(a: dict, b: dict, fields=tuple(PAIRED_FIGURES), verdict=None,
                    names: tuple[str, str] = ("A", "B")) -> list[str]:
    """Markdown table of the paired differences a - b (`metrics.paired_difference`) of two
    results evaluated on the same cases: for each field its mean over the scenes both
    succeeded in, 95% bootstrap interval, sign-flip p-value, scene count and the share of
    scenes where a is lower. `verdict(field, difference)`, if given, fills a last column."""
    name_a, name_b = names
    unknown = [f for f in fields if f not in PAIRED_FIGURES]
    if unknown:
        raise ValueError(f"unknown paired figure(s) {unknown}; known: {list(PAIRED_FIGURES)}")
    head = f"| figure | {name_a} - {name_b} | 95% CI | p | scenes | {name_a} lower in |"
    rule = "|---|---|---|---|---|---|"
    if verdict is not None:
        head, rule = head + " claim |", rule + "---|"
    lines = [head, rule]
    for field in fields:
        d = metrics.paired_difference(a["per_episode"], b["per_episode"], field)
        digits = PAIRED_FIGURES[field]
        if d["n"] == 0:
            cells = ["-", "-", "-", "0", "-"]
        else:
            p_value = f"{d['p_value']:.3f}" if d["p_value"] >= 0.001 else "< 0.001"
            cells = [f"{d['mean']:+.{digits}f}",
                     f"[{d['ci95'][0]:+.{digits}f}, {d['ci95'][1]:+.{digits}f}]",
                     p_value, str(d["n"]), f"{d['a_lower']:.0%}"]
        if verdict is not None:
            cells.append(verdict(field, d))
        lines.append(f"| {field} | " + " | ".join(cells) + " |")
    return lines
