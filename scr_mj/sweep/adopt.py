"""Runs trained before joining a sweep as they are: the shipped seed-0 runs, say.

A sweep entry with ``adopt`` (`scr_mj.sweep.spec`) is not trained. Its run folder is filled
from the earlier training's folder instead (``scr_mj/pretrained/POLICY`` for ``"shipped"``,
else any `scr-mj train` folder): its ``config.json``, final weights, ``val.csv`` and
``curves.csv`` (and ``log.csv`` and ``validated/`` when it has them) are copied, and its
``status.json`` becomes the sweep's status of a trained run, recording where the run came
from and the status it had there. The earlier training is refused, before anything runs,
unless its config is the sweep entry's (a setting it lacks was added after it was trained
and counts as its default, as for a resumed training) and its weights are final.

An evaluation of the adopted weights that exists already is taken as the sweep's when it is
exactly the one the sweep would make: the same weights (their contents' hash), training
record, task version, test scenes, setting and human time (`reusable`). It is looked for in
the earlier folder and in the ``[evaluate] reuse`` folders; whatever is missing the sweep's
job evaluates, as for any trained run.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from scr_mj import atomic
from scr_mj import run_folder as layout
from scr_mj.evaluation import report
from scr_mj.evaluation.paper_tables import SETTINGS, current_result
from scr_mj.policies.value import pretrained_path
from scr_mj.sweep import folders
from scr_mj.sweep.spec import SHIPPED, Evaluation, RunEntry, identity

#: Files of an earlier training copied into the run folder when they are there.
COPIED = (layout.CONFIG_NAME, layout.POLICY_NAME, layout.VAL_NAME, layout.CURVES_NAME,
          layout.LOG_NAME)


def source_folder(entry: RunEntry) -> Path:
    """The folder of the training `entry` adopts."""
    if entry.adopt == SHIPPED:
        return pretrained_path(entry.policy).parent
    return Path(entry.adopt)


def _read(path: Path, what: str) -> dict:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise folders.RunFolderError(f"{path}: the {what} is unreadable ({error})") from None
    if not isinstance(data, dict):
        raise folders.RunFolderError(f"{path}: the {what} is not a JSON object")
    return data


def check_source(entry: RunEntry, evaluation: Evaluation) -> Path:
    """The folder of the training `entry` adopts, checked to be that training.

    Raises:
        folders.RunFolderError: naming the folder and the problem: no config or weights, a
            config that disagrees with the entry (the settings named), weights that are not
            final, or ``weights = "best"`` without the validations' weights.
    """
    source = source_folder(entry)
    where = f"{entry.run_id} adopts {source}"
    for name in (layout.CONFIG_NAME, layout.POLICY_NAME):
        if not (source / name).is_file():
            raise folders.RunFolderError(f"{where}, which has no {name}")
    config = _read(source / layout.CONFIG_NAME, "training config")
    differences = folders.setting_differences(identity(config), entry.identity())
    if differences:
        raise folders.RunFolderError(f"{where}, whose {layout.CONFIG_NAME} disagrees with the "
                                     f"sweep's entry ({'; '.join(differences)})")
    status = _read(source / folders.STATUS_FILE, "status") if (
        source / folders.STATUS_FILE).is_file() else {}
    if status.get("final") is not True:
        raise folders.RunFolderError(
            f"{where}, whose weights are not final ({folders.STATUS_FILE}: final = "
            f"{status.get('final')!r}, RL episode {status.get('rl_episodes_done')!r} of "
            f"{status.get('rl_episodes_scheduled')!r})")
    if evaluation.weights == "best" and layout.best_validation(source) is None:
        raise folders.RunFolderError(f"{where}: the sweep evaluates each run's best validation "
                                     f"(weights = \"best\"), and it has no validated weights")
    return source


def reusable(path, weights, setting: str, evaluation: Evaluation, dynamics: str) -> dict | None:
    """The result in `path` if it is the evaluation the sweep's job would make of `weights`
    in `setting` (`scr_mj.evaluation.paper_tables.evaluate_test`), else None."""
    try:
        result = current_result(path, weights, evaluation.episodes)
    except (OSError, ValueError):  # not a result file
        return None
    if result is None:
        return None
    config = result["config"]
    wanted = {"phase": "test", "dynamics": dynamics, "robot_visible": SETTINGS[setting]}
    same = (config.get("task") == "circle_crossing" and config.get("task_kwargs") == wanted
            and config.get("cases") == [0, evaluation.episodes]
            and config.get("human_time") is True)
    return result if same else None


def _candidates(source: Path, evaluation: Evaluation) -> list[Path]:
    return [p for folder in (source, *map(Path, evaluation.reuse))
            for p in sorted(folder.glob("*.json.gz")) + sorted(folder.glob("*.json"))
            if p.is_file() and p.name not in (layout.CONFIG_NAME, folders.STATUS_FILE,
                                              folders.RUN_FILE)]


def adopt(folder, entry: RunEntry, evaluation: Evaluation) -> dict:
    """Fills run folder `folder` from the training `entry` adopts (`check_source`), with
    the evaluations found for its weights; returns the run's status (``state``: ``done``
    when every evaluation was found, else ``trained``)."""
    source = check_source(entry, evaluation)
    folder = Path(folder)
    folders.write_run(folder, entry, evaluation)
    for name in COPIED:
        if (source / name).is_file():
            atomic.write_bytes(folder / name, (source / name).read_bytes())
    validated = source / layout.VALIDATED_DIR
    if validated.is_dir():
        shutil.copytree(validated, folder / layout.VALIDATED_DIR, dirs_exist_ok=True)
    earlier = _read(source / folders.STATUS_FILE, "status")
    config = entry.train_config(1)
    weights = folder / folders.WEIGHTS_FILE
    hours = earlier.get("training_wall_clock_h")
    status = folders.update_status(
        folder, state="trained", final=True, weights=folders.WEIGHTS_FILE,
        weights_sha256=folders.weights_hash(weights),
        weights_content_sha256=folders.weights_content_hash(weights),
        rl_episodes_done=earlier.get("rl_episodes_done", config.episodes),
        rl_episodes_scheduled=earlier.get("rl_episodes_scheduled", config.episodes),
        imitation_epochs_done=earlier.get("imitation_epochs_done", config.il_epochs),
        train_seconds=None if hours is None else float(hours) * 3600,
        adopted={"from": str(source), "as": entry.adopt, "status": earlier})
    evaluated = folders.evaluated_weights(folder, evaluation)
    found = {}
    for setting in evaluation.settings:
        for candidate in _candidates(source, evaluation):
            if reusable(candidate, evaluated, setting, evaluation, config.dynamics) is not None:
                target = folders.result_path(folder, setting)
                if candidate.suffix == ".gz":
                    atomic.write_bytes(target, candidate.read_bytes())
                else:
                    report.write_result(target, report.load_result(candidate))
                found[setting] = str(candidate)
                break
    status = folders.update_status(folder, adopted={**status["adopted"], "results": found})
    if len(found) == len(evaluation.settings):
        status = folders.update_status(
            folder, state="done", evaluated_weights=str(evaluated.relative_to(folder)),
            evaluated_weights_sha256=folders.weights_hash(evaluated))
    return status
