"""`scr-mj paper-tables`: every shipped policy on the 500 test scenes, beside the paper.

The paper's Table 1 mixes settings (docs/scr.md, "Which setting each paper row comes from"): its
ORCA and SCR rows correspond to humans that see the robot, its CADRL, LSTM-RL and SARL rows to
CrowdNav's invisible-robot setting. So every Table 1 policy is evaluated in both settings, and
each paper row is printed beside the setting it corresponds to. Table 2 compares IB (SARL
trained and tested with the robot invisible; also SARL trained visible and tested invisible, the
other reading of the paper's IB) with SARL, SARL reading the occupancy maps as the SCR code's
SARL does (`sarl_om`: SCR without the empowerment) and SCR (robot visible); the paper's claim is
tested against both SARLs. Result JSON files go next to the Markdown, one per run, so a rerun
after an interruption skips the runs already done (with the same weights, training record and
task version: new shipped weights, a result written before results recorded the training, or
one of another task version, are evaluated again). They are gzip-compressed
(``NAME_DYNAMICS_SETTING.json.gz``); `scr-mj compare` reads them as they are.
"""

from __future__ import annotations

from pathlib import Path

from scr_mj import atomic
from scr_mj.evaluation import report, run_episodes
from scr_mj.policies import make_policy, needs_weights
from scr_mj.policies.value import pretrained_path
from scr_mj.tasks import TASK_VERSION

TABLE1_POLICIES = ("orca", "cadrl", "lstm_rl", "sarl", "scr")
#: Table 2's rows: IB, then SARL (trained visible) also tested with the robot invisible, the
#: other reading of the paper's ambiguous IB (docs/scr.md), then SARL, SARL with the maps and
#: SCR as trained.
TABLE2_RUNS = (("ib", "invisible"), ("sarl", "invisible"), ("sarl", "visible"),
               ("sarl_om", "visible"), ("scr", "visible"))
#: The SARLs SCR's claim is tested against: (policy, its name in the claim's heading).
CLAIM_BASELINES = (("sarl", "SARL"), ("sarl_om", "SARL with maps"))
SETTINGS = {"visible": True, "invisible": False}
#: What a result must record as the shipped weights do to be reused: the weights' contents
#: (not the file's bytes, which change when the file is rewritten or compressed), the
#: settings that trained them and their RL episode.
REUSE_KEYS = ("weights_content_sha256", "training", "weights_rl_episode")


def _runs():
    """(policy, setting) pairs to evaluate, in table order."""
    runs = [(p, s) for p in TABLE1_POLICIES for s in SETTINGS]
    return runs + [run for run in TABLE2_RUNS if run not in runs]


def paper_tables(out_dir="results", episodes: int = 500, workers: int = 2,
                 dynamics: str = "dynamic", progress: bool = True,
                 batch: int | None = None) -> Path:
    """Evaluates what is shipped and writes ``paper_tables.md``; returns its path.

    `batch`: scenes played at once per worker process (``run_episodes(..., batch=)``; the
    results do not depend on it); None: one env per process."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    done, missing = {}, []
    for name, setting in _runs():
        if needs_weights(name) and not pretrained_path(name).is_file():
            if name not in missing:
                missing.append(name)
            continue
        path = out_dir / f"{name}_{dynamics}_{setting}.json.gz"
        weights = pretrained_path(name) if needs_weights(name) else None
        # Done before (also by a version that wrote plain JSON), with these weights, their
        # record and task: kept.
        earlier = next((p for p in (path, path.with_suffix("")) if p.is_file()), None)
        result = None if earlier is None else current_result(earlier, weights, episodes)
        if result is None:
            result = evaluate_test(name, None, setting, episodes, workers, dynamics, progress,
                                   batch=batch)
            report.write_result(path, result)
        done[name, setting] = result
    text = _markdown(done, missing, episodes, dynamics)
    target = out_dir / "paper_tables.md"
    atomic.write_text(target, text)
    return target


def table_results(out_dir="results", dynamics: str = "dynamic") -> list[dict]:
    """The result files `paper_tables` wrote into `out_dir`, in table order (those present;
    compressed, or plain JSON as earlier versions wrote)."""
    results = []
    for name, setting in _runs():
        path = Path(out_dir) / f"{name}_{dynamics}_{setting}.json.gz"
        found = next((p for p in (path, path.with_suffix("")) if p.is_file()), None)
        if found is not None:
            results.append(report.load_result(found))
    return results


def current_result(path, weights, episodes: int) -> dict | None:
    """The result in `path` if it evaluated these `weights` (`REUSE_KEYS`; None for a
    scripted policy) on `episodes` scenes of the current task version, else None (also when
    there is no such file)."""
    path = Path(path)
    if not path.is_file():
        return None
    provenance = report.weights_provenance(weights)
    result = report.load_result(path)
    # Results from before task versions were recorded are version 1's.
    same_task = result["config"].get("task_version", 1) == TASK_VERSION
    if same_task and result["episodes"] == episodes and all(
            result["config"].get(key) == provenance.get(key) for key in REUSE_KEYS):
        return result
    return None


def evaluate_test(name: str, weights, setting: str, episodes: int = 500, workers: int = 2,
                  dynamics: str = "dynamic", progress: bool = False,
                  batch: int | None = None) -> dict:
    """The result (`report.build_result`) of policy `name` with `weights` (None: a scripted
    policy, or the shipped weights) on the first `episodes` test scenes of
    ``circle_crossing``, with the robot visible or invisible (`setting`), with human time,
    `batch` scenes at once per process (None: one env per process; the same result)."""
    policy = make_policy(name) if weights is None else make_policy(name, weights=str(weights))
    if weights is None and needs_weights(name):
        weights = pretrained_path(name)
    task_kwargs = {"phase": "test", "dynamics": dynamics, "robot_visible": SETTINGS[setting]}
    records = run_episodes("circle_crossing", policy, range(episodes),
                           task_kwargs=task_kwargs, workers=workers, progress=progress,
                           batch=batch)
    config = {"task": "circle_crossing", "task_kwargs": task_kwargs,
              "cases": [0, episodes], "policy": policy.config(),
              **report.weights_provenance(weights), "human_time": True}
    return report.build_result(records, config)


def _markdown(done: dict, missing: list, episodes: int, dynamics: str) -> str:
    lines = [f"# The paper's tables on scr_mj ({dynamics} physics, {episodes} test scenes)", ""]
    lines.append("Generated by `scr-mj paper-tables`. Brackets: 95% confidence intervals. Paper "
                 "rows in italics, with the setting they most likely come from (docs/scr.md, "
                 "\"Which setting each paper row comes from\").")
    lines.append("")
    table1 = [done[p, s] for p in TABLE1_POLICIES for s in SETTINGS if (p, s) in done]
    table2 = [done[key] for key in TABLE2_RUNS if key in done]
    body = report.markdown_tables(table1) if table1 else ""
    lines.append(body.split("**Table 2**")[0].strip())
    lines.append("")
    if table2:
        lines.append("**Table 2**" + report.markdown_tables(table2).split("**Table 2**")[1])
    scr = done.get(("scr", "visible"))
    for baseline, label in CLAIM_BASELINES:
        if scr is not None and (baseline, "visible") in done:
            lines += ["", *_claim(scr, done[baseline, "visible"], label)]
    if missing:
        lines.append(f"Not shipped yet (no weights in scr_mj/pretrained): {', '.join(missing)}.")
    return "\n".join(lines) + "\n"


#: The paper's claim for SCR against SARL: (figure, what it says).
CLAIM_FIGURES = (("human_time", "humans reach their goals sooner"),
                 ("jerk", "the robot moves more smoothly"))


def _claim(scr: dict, baseline: dict, label: str) -> list[str]:
    """Markdown lines testing the paper's claim against one SARL (`baseline`, named `label`)
    on the same scenes (paired)."""
    meanings = dict(CLAIM_FIGURES)

    def verdict(field, d):
        holds = d["n"] > 0 and d["ci95"][1] < 0
        return f"holds ({meanings[field]})" if holds else "not shown"

    return [f"**The paper's claim, SCR against {label} on the same scenes** (robot visible; "
            f"scenes both succeeded in; difference SCR - {label}, 95% bootstrap interval, "
            "sign-flip permutation p-value)", "",
            *report.paired_markdown(scr, baseline, tuple(meanings), verdict, ("SCR", label))]
