"""A sweep's folders: each run's folder describes itself, and is checked against the sweep.

``OUT/runs/VARIANT/seedN/`` holds what `scr-mj train` writes (``config.json``,
``checkpoint.pt``, ``log.csv``, ``val.csv``, ``policy.pt``) and:

- ``run.json``: the sweep's entry for the run (policy, settings, seed, schedule), its resolved
  training settings (``identity``) and how it is evaluated;
- ``status.json``: where the run is (``state``: training, trained, evaluating, done, failed),
  the weights and their SHA-256, the RL episodes done and scheduled, the seconds spent
  training and evaluating, the host, the error of a failed attempt; its ``final`` and
  ``rl_episodes_*`` keys are those of the shipped weights' ``status.json``;
- ``test_visible.json.gz``, ``test_invisible.json.gz``: the evaluations (`report` result
  files, compressed);
- ``sweep.log``: the run's output.

A finished run is one whose status is ``done``, whose weights still have the recorded hash
and whose evaluations are those the sweep asks for, of these weights. Reading a folder needs
nothing but the folder, so runs trained anywhere combine.
"""

from __future__ import annotations

import dataclasses
import json
import secrets
import time
from pathlib import Path

from scr_mj import atomic
from scr_mj import run_folder as layout
from scr_mj.checkpoints import file_digest
from scr_mj.evaluation import report
from scr_mj.evaluation.paper_tables import current_result
from scr_mj.sweep.spec import Evaluation, RunEntry, identity
from scr_mj.training.config import TrainConfig

RUNS_DIR = "runs"
RUN_FILE = "run.json"
STATUS_FILE = layout.STATUS_NAME
LOG_FILE = "sweep.log"
WEIGHTS_FILE = layout.POLICY_NAME
RUN_FORMAT = "scr_mj.sweep.run"
#: A sweep folder's marker: its id, which tells a Ray worker whether it sees the same folder.
MARKER = ".scr_mj_sweep"
#: Files of a run folder that are the run's product (gathered from a Ray worker); the
#: checkpoint and replay memories stay where the run trained.
PRODUCT = (RUN_FILE, layout.CONFIG_NAME, layout.POLICY_NAME, STATUS_FILE, layout.LOG_NAME,
           layout.VAL_NAME, layout.CURVES_NAME, LOG_FILE, "test_*.json.gz",
           f"{layout.VALIDATED_DIR}/*.pt")


class RunFolderError(ValueError):
    """A run folder that does not belong to the sweep entry it would be used for."""


def run_folder(out, entry: RunEntry) -> Path:
    return Path(out) / RUNS_DIR / entry.run_id


def result_path(folder, setting: str) -> Path:
    """The evaluation of a run with the robot `setting` (visible, invisible)."""
    return Path(folder) / f"test_{setting}.json.gz"


def sweep_id(out) -> str:
    """The sweep folder's id (made on first use)."""
    marker = Path(out) / MARKER
    if marker.is_file():
        return marker.read_text().strip()
    token = secrets.token_hex(8)
    atomic.write_text(marker, token + "\n")
    return token


def _read_json(path: Path, what: str) -> dict:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        return {}
    except (OSError, ValueError) as error:
        raise RunFolderError(f"{path}: the {what} is unreadable ({error})") from None
    if not isinstance(data, dict):
        raise RunFolderError(f"{path}: the {what} is not a JSON object")
    return data


def read_status(folder) -> dict:
    """The run's ``status.json`` ({} before the run started)."""
    return _read_json(Path(folder) / STATUS_FILE, "run status")


def update_status(folder, **fields) -> dict:
    """Merges `fields` into the run's ``status.json`` (atomically) and returns it."""
    status = {**read_status(folder), **fields, "updated": time.time()}
    atomic.write_text(Path(folder) / STATUS_FILE, json.dumps(status, indent=1) + "\n")
    return status


def read_run(folder) -> tuple[RunEntry, Evaluation]:
    """The sweep entry and evaluation a run folder was made for (``run.json``).

    Raises:
        RunFolderError: no ``run.json``, or not one of a sweep.
    """
    path = Path(folder) / RUN_FILE
    data = _read_json(path, "sweep entry")
    if data.get("format") != RUN_FORMAT:
        raise RunFolderError(f"{path}: not a sweep run's {RUN_FILE}")
    evaluation = data["evaluation"]
    return RunEntry.from_dict(data["entry"]), Evaluation(
        episodes=evaluation["episodes"], settings=tuple(evaluation["settings"]),
        weights=evaluation["weights"])


def write_run(folder, entry: RunEntry, evaluation: Evaluation) -> None:
    """Writes the run's ``run.json`` (creating the folder)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    data = {"format": RUN_FORMAT, "entry": entry.to_dict(), "identity": entry.identity(),
            "evaluation": evaluation.to_dict()}
    atomic.write_text(folder / RUN_FILE, json.dumps(data, indent=1) + "\n")


def setting_differences(recorded: dict, wanted: dict) -> list[str]:
    """The settings a folder's record and the sweep's entry disagree on. A setting the
    record lacks (made before the setting existed) agrees if the entry has its default."""
    defaults = {f.name: f.default for f in dataclasses.fields(TrainConfig)}
    return [f"{k}: {recorded.get(k)!r} here, {wanted.get(k)!r} in the sweep"
            for k in sorted(set(recorded) | set(wanted))
            if recorded.get(k) != wanted.get(k)
            and not (k not in recorded and k in defaults and wanted.get(k) == defaults[k])]


def check_folder(folder, entry: RunEntry) -> None:
    """Refuses a run folder that holds another training than `entry`'s.

    Raises:
        RunFolderError: the folder holds files but no ``run.json``, or its ``run.json`` or
            the ``config.json`` its training wrote disagrees with the entry (the differing
            settings named).
    """
    folder = Path(folder)
    if not folder.is_dir():
        if folder.exists():
            raise RunFolderError(f"{folder} is a file, not a run folder")
        return
    wanted = entry.identity()
    run_file = folder / RUN_FILE
    if not run_file.is_file():
        if any(folder.iterdir()):
            raise RunFolderError(f"{folder} holds files but no {RUN_FILE}: it was not made by "
                                 "a sweep; move it away or choose another --out")
        return
    recorded = _read_json(run_file, "sweep entry")
    if recorded.get("format") != RUN_FORMAT:
        raise RunFolderError(f"{run_file}: not a sweep run's {RUN_FILE}")
    differences = setting_differences(recorded.get("identity", {}), wanted)
    if differences:
        raise RunFolderError(f"{folder} was made for another run ({'; '.join(differences)}); "
                             "it is not reused: move it away or choose another --out")
    config = _read_json(folder / layout.CONFIG_NAME, "training config")
    if config:
        differences = setting_differences(identity(config), wanted)
        if differences:
            raise RunFolderError(f"{folder}/{layout.CONFIG_NAME} disagrees with the sweep's entry "
                                 f"({'; '.join(differences)}); it is not reused")


def weights_hash(path) -> str:
    """The SHA-256 of a weights file's bytes (`report.file_sha256`)."""
    return report.file_sha256(path)


def weights_content_hash(path) -> str:
    """The SHA-256 of a weights file's contents (`scr_mj.checkpoints.file_digest`: the same
    for the same weights, compressed or not)."""
    return file_digest(path)


def evaluated_weights(folder, evaluation: Evaluation) -> Path:
    """The weights a run is evaluated with: its final ``policy.pt``, or (``weights =
    "best"``) its best validation's, the final ones if it has none."""
    folder = Path(folder)
    if evaluation.weights == "best":
        best = layout.best_validation(folder)
        if best is not None:
            return best[2]
    return folder / WEIGHTS_FILE


def is_trained(folder) -> bool:
    """Whether the run's training finished and its weights are the ones it recorded."""
    folder = Path(folder)
    status = read_status(folder)
    weights = folder / WEIGHTS_FILE
    return (status.get("final") is True and weights.is_file()
            and status.get("weights_sha256") == weights_hash(weights))


def is_done(folder, evaluation: Evaluation) -> bool:
    """Whether the run is finished: trained (`is_trained`), with every evaluation
    `evaluation` asks for, of the weights it asks for, in place."""
    folder = Path(folder)
    if read_status(folder).get("state") != "done" or not is_trained(folder):
        return False
    weights = evaluated_weights(folder, evaluation)
    try:
        return all(current_result(result_path(folder, s), weights, evaluation.episodes)
                   is not None for s in evaluation.settings)
    except ValueError:  # an unreadable result file: evaluate again
        return False


def state(folder, evaluation: Evaluation) -> str:
    """``new``, ``started`` (training under way or killed), ``trained``, ``failed`` or
    ``done``."""
    folder = Path(folder)
    if not (folder / RUN_FILE).is_file():
        return "new"
    if is_done(folder, evaluation):
        return "done"
    status = read_status(folder)
    if status.get("state") == "failed":
        return "failed"
    return "trained" if is_trained(folder) else "started"


def progress(folder) -> str:
    """A short account of where a run is: its state and, in training, the stage and count
    (read from the status and the last row of ``log.csv``)."""
    folder = Path(folder)
    try:
        status = read_status(folder)
        entry, _ = read_run(folder)
    except RunFolderError:
        return "starting"
    now = status.get("state", "starting")
    if now != "training":
        return now
    config = entry.train_config(1)
    row = _last_log_row(folder / layout.LOG_NAME)
    if row is None:
        return "demonstrations" if config.il_episodes else "starting"
    stage, index = row[0], row[1]
    if stage == "il":
        return f"imitation epoch {int(index) + 1}/{config.il_epochs}"
    return f"RL episode {int(index) + 1}/{config.episodes}"


def _last_log_row(path: Path) -> list[str] | None:
    try:
        with open(path, "rb") as f:
            f.seek(0, 2)
            size = f.tell()
            f.seek(max(0, size - 4096))
            lines = f.read().decode("utf-8", "replace").strip().splitlines()
    except OSError:
        return None
    if len(lines) < 2 and size <= 4096:
        return None  # the header only
    row = lines[-1].split(",")
    return row if len(row) >= 2 and row[0] in ("il", "rl") and row[1].isdigit() else None


def log_tail(folder, lines: int = 20) -> str:
    """The last lines of the run's output (``sweep.log``)."""
    path = Path(folder) / LOG_FILE
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return "(no log)"
    return "\n".join(text.rstrip().splitlines()[-lines:])


def product_files(folder) -> dict[str, bytes]:
    """The run's product (`PRODUCT`) as {path relative to the folder: contents}."""
    folder = Path(folder)
    out = {}
    for pattern in PRODUCT:
        for path in sorted(folder.glob(pattern)):
            if path.is_file():
                out[str(path.relative_to(folder))] = path.read_bytes()
    return out


def write_product(folder, files: dict[str, bytes]) -> None:
    """Writes a run's product (`product_files`) into `folder`, each file atomically, the
    status last (so a folder never claims files it does not hold yet)."""
    folder = Path(folder)
    for name in sorted(files, key=lambda n: n == STATUS_FILE):
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if not path.is_file() or path.read_bytes() != files[name]:
            atomic.write_bytes(path, files[name])
