"""A sweep's tables over seeds, read from run folders (`scr_mj.sweep.folders`).

Only the folders are read, so runs trained anywhere combine: copy their folders under one
sweep folder, or name several folders. Each finished run's evaluations are grouped into
table rows (a policy in one setting with one set of training settings, over its seeds), and
`scr_mj.evaluation.statistics` gives each row's figures over seeds and tests the paper's
claim (SCR against SARL and SARL with the maps, on the same scenes, over seeds).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path

from scr_mj import atomic
from scr_mj.evaluation import paper, report, statistics
from scr_mj.evaluation.paper_tables import CLAIM_BASELINES, CLAIM_FIGURES
from scr_mj.sweep import folders
from scr_mj.training.config import TrainConfig

TABLES = "tables.md"
SUMMARY = "summary.json"
FIGURES = {"table1.png": paper.TABLE1_COLUMNS, "table2.png": paper.TABLE2_COLUMNS}


def with_defaults(result: dict) -> dict:
    """`result` with the training settings it records completed by the defaults of those it
    lacks (settings added to `TrainConfig` after the run was trained, which trained as their
    defaults do: the rule of a resumed training and of `folders.setting_differences`), so
    that a run trained before a setting existed shares its table row with the runs trained
    since (the shipped seed 0 with the sweep's seeds 1 and 2, say). The file is not
    changed."""
    training = result["config"].get("training")
    if not isinstance(training, dict) or "policy" not in training:
        return result
    missing = {f.name: f.default for f in dataclasses.fields(TrainConfig)
               if f.name not in training}
    if not missing:
        return result
    return {**result, "config": {**result["config"], "training": {**training, **missing}}}


def collect(paths: Sequence) -> tuple[list[dict], list[Path]]:
    """The evaluations of the finished runs under `paths` (sweep or run folders; result
    files are taken as they are) and the run folders left out as unfinished. Each
    result's training settings are completed by their defaults (`with_defaults`).

    Raises:
        ValueError: a path that does not exist, or an unreadable result file.
    """
    results, unfinished = [], []
    for path in map(Path, paths):
        if path.is_file():
            results.append(with_defaults(report.load_result(path)))
            continue
        if not path.is_dir():
            raise ValueError(f"{path} does not exist")
        for run_file in sorted(path.rglob(folders.RUN_FILE)):
            folder = run_file.parent
            try:
                _, evaluation = folders.read_run(folder)
            except folders.RunFolderError:
                continue  # a run.json of something else
            if not folders.is_done(folder, evaluation):
                unfinished.append(folder)
                continue
            results += [with_defaults(report.load_result(folders.result_path(folder, setting)))
                        for setting in evaluation.settings]
    return results, unfinished


def run_seconds(status: dict) -> float | None:
    """A finished run's own time: its training clock plus its evaluations (s)."""
    train = status.get("train_seconds")
    if train is None:
        return None
    return float(train) + sum((status.get("eval_seconds") or {}).values())


def projected_wall(seconds: Sequence[float], slots: int) -> float:
    """The wall clock of runs of these durations, in this order, on `slots` places that each
    take the next run as soon as they are free (what Ray does with tasks of equal CPU
    requests): the time the last one ends."""
    free = [0.0] * max(1, slots)
    for duration in seconds:
        free[free.index(min(free))] += duration
    return max(free)


def timing(paths: Sequence, slots_per_machine: int = 1,
           machines: Sequence[int] = (1, 2, 4, 8)) -> dict | None:
    """The cost of the finished runs under `paths` from their status files: the sum and
    longest of their own times, the measured wall clock from the first start to the last
    finish (it includes any pause between attempts), and the projected wall clock on each
    number of `machines` with `slots_per_machine` runs at a time each (`projected_wall`,
    assuming each run takes as long there as it did here). Adopted runs (trained before,
    not by the sweep) are counted apart (``adopted_runs``). None without such runs."""
    seconds, starts, ends = [], [], []
    adopted = 0
    for path in map(Path, paths):
        for run_file in sorted(path.rglob(folders.RUN_FILE)) if path.is_dir() else ():
            status = folders.read_status(run_file.parent)
            if status.get("adopted"):
                adopted += status.get("state") == "done"
                continue
            own = run_seconds(status) if status.get("state") == "done" else None
            if own is None:
                continue
            seconds.append(own)
            starts.append(status.get("started"))
            ends.append(status.get("finished"))
    if not seconds:
        return None
    measured = (max(ends) - min(starts)) if None not in starts + ends else None
    return {"runs": len(seconds), "adopted_runs": adopted, "run_seconds_sum": sum(seconds),
            "longest_run_seconds": max(seconds), "measured_wall_seconds": measured,
            "slots_per_machine": slots_per_machine,
            "projected_wall_seconds": {m: projected_wall(seconds, m * slots_per_machine)
                                       for m in machines}}


def timing_markdown(cost: dict) -> str:
    """One paragraph of `timing`."""
    def hours(s):
        return f"{s / 3600:.2f} h"

    text = (f"**Cost.** {cost['runs']} finished runs; their own times (training clock and "
            f"evaluations) sum to {hours(cost['run_seconds_sum'])}, the longest "
            f"{hours(cost['longest_run_seconds'])}.")
    if cost.get("adopted_runs"):
        text += (f" Besides them, {cost['adopted_runs']} adopted run(s), trained before the "
                 "sweep, are not counted.")
    if cost["measured_wall_seconds"] is not None:
        text += (f" Measured wall clock, first start to last finish: "
                 f"{hours(cost['measured_wall_seconds'])}.")
    projected = ", ".join(f"{m}: {hours(s)}" for m, s in cost["projected_wall_seconds"].items())
    return text + (f" Projected wall clock on M machines running "
                   f"{cost['slots_per_machine']} run(s) at a time each, each run as long as "
                   f"here, in the file's order: {projected}.")


def _setting(result: dict) -> tuple:
    task = result["config"].get("task_kwargs", {})
    return task.get("dynamics", "dynamic"), task.get("robot_visible", True)


def claims(groups: dict[str, list[dict]]) -> list[tuple[str, str]]:
    """(SCR row, SARL row) pairs to test the paper's claim on: each SCR row against each
    row of a `CLAIM_BASELINES` policy in the same setting."""
    policy = {label: rs[0]["config"]["policy"]["name"] for label, rs in groups.items()}
    baselines = dict(CLAIM_BASELINES)
    return [(a, b) for a in groups if policy[a] == "scr" for b in groups
            if policy[b] in baselines and _setting(groups[a][0]) == _setting(groups[b][0])]


def over_seeds(results: Sequence[dict], unfinished: Sequence = (), n_boot: int = 2000,
               seed: int = 0) -> tuple[str, dict]:
    """The Markdown of `results`' tables over seeds (Tables 1 and 2 with the seed count, each
    seed's values, the paper's claim for each SCR row against each SARL row of its setting)
    and every number in them ({"rows": ..., "claims": ...})."""
    groups = statistics.group_results(results)
    aggregates = {label: statistics.over_seeds(rs, n_boot=n_boot, seed=seed)
                  for label, rs in groups.items()}
    meanings = dict(CLAIM_FIGURES)

    def verdict(field, d):
        text = statistics.lower_verdict(d)
        return f"{text} ({meanings[field]})" if text == "holds" else text

    lines = ["# Results over training seeds", "",
             f"{len(results)} evaluations of {len(groups)} table rows; intervals over seeds "
             "and scenes (docs/seeds.md).", "",
             statistics.markdown_over_seeds(groups, n_boot=n_boot, seed=seed,
                                            aggregates=aggregates)]
    paired = {}
    for a, b in claims(groups):
        differences = {field: statistics.paired_over_seeds(groups[a], groups[b], field,
                                                           n_boot=n_boot, seed=seed)
                       for field in meanings}
        paired[f"{a} - {b}"] = differences
        lines += [f"**The paper's claim over seeds: {a} against {b}** (the scenes both "
                  "succeeded in; seeds paired by number)", "",
                  *statistics.paired_markdown_over_seeds(groups[a], groups[b],
                                                         tuple(meanings), ("A", "B"),
                                                         verdict=verdict,
                                                         differences=differences),
                  "", f"A = {a}, B = {b}.", ""]
    if unfinished:
        lines.append(f"Unfinished runs left out: {', '.join(str(f) for f in unfinished)}.")
    return "\n".join(lines).rstrip() + "\n", {"rows": aggregates, "claims": paired}


def aggregate(paths: Sequence, out, n_boot: int = 2000, seed: int = 0,
              slots_per_machine: int = 1) -> dict:
    """Writes the tables over seeds of the finished runs under `paths` into folder `out`
    (`write_tables`), with their cost (`timing`; `slots_per_machine`: the runs a machine
    runs at a time, for the projection).

    Raises:
        ValueError: no finished run under `paths`.
    """
    results, unfinished = collect(paths)
    if not results:
        raise ValueError(f"no finished run under {', '.join(map(str, paths))}")
    return write_tables(results, out, unfinished, n_boot=n_boot, seed=seed,
                        cost=timing(paths, slots_per_machine))


def write_tables(results: Sequence[dict], out, unfinished: Sequence = (), n_boot: int = 2000,
                 seed: int = 0, cost: dict | None = None) -> dict:
    """Writes ``tables.md`` (`over_seeds`, then the `cost` paragraph if given), ``table1.png``
    and ``table2.png`` (each row's seeds and interval) and ``summary.json`` (every number of
    the tables, and the cost) into folder `out`. Returns {"results": count, "unfinished":
    [...], "files": [...]}."""
    out = Path(out)
    text, numbers = over_seeds(results, unfinished, n_boot=n_boot, seed=seed)
    if cost is not None:
        text += "\n" + timing_markdown(cost) + "\n"
        numbers = {**numbers, "cost": cost}
    out.mkdir(parents=True, exist_ok=True)
    atomic.write_text(out / TABLES, text)
    for name, columns in FIGURES.items():
        statistics.plot_over_seeds(numbers["rows"], out / name, columns,
                                   title=f"{name[:-4].replace('table', 'Table ')} over seeds")
    summary = {**numbers, "unfinished": [str(f) for f in unfinished]}
    atomic.write_text(out / SUMMARY, json.dumps(report._clean(summary), indent=1) + "\n")
    return {"results": len(results), "unfinished": list(unfinished),
            "files": [out / TABLES, out / SUMMARY, *(out / name for name in FIGURES)]}


def not_covered(results: Sequence[dict], others: Sequence[dict]) -> list[dict]:
    """The results of `others` whose policy and setting no result of `results` has (e.g.
    the shipped ORCA beside a sweep of learned policies)."""
    def key(result):
        return result["config"]["policy"]["name"], _setting(result)

    covered = {key(r) for r in results}
    return [r for r in others if key(r) not in covered]
