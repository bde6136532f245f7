"""Carrying a sweep's runs to another machine in a few small files (e.g. through git).

A training of the paper's schedule takes longer than one working period, so it may have to
go on elsewhere. `export_runs` writes, for each run of a sweep that has started, the files it
needs to go on, each at most `LIMIT` bytes, into a folder with one ``VARIANT/seedN`` folder a
run and a manifest (``carried.json``) of every file's SHA-256:

- a run in training: ``run.json``, ``status.json``, ``config.json``, ``log.csv``, ``val.csv``
  and its last checkpoint (weights, target network, optimiser, generators, counters),
  xz-compressed; not its replay memory, which the training then starts again empty
  (`scr_mj.training.run`), nor the weights its validations kept (``validated/``);
- a trained or finished run: its product: ``run.json``, ``status.json``, ``config.json``,
  ``val.csv``, ``curves.csv``, the final weights (xz-compressed, their status's file hashes
  updated: the contents' hash, which the evaluations record, stays) and its evaluations.

A file larger than `LIMIT` is cut into ``NAME.partNNN`` pieces. `restore_runs` puts the
files back into a sweep folder (each piece joined, each file's hash checked); `scr-mj sweep`
on it then resumes each training from its checkpoint, with its counters, logs and clock, and
evaluates the trained runs that lack an evaluation. A run already in the sweep folder is kept
as it is, not overwritten.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from scr_mj import atomic
from scr_mj import run_folder as layout
from scr_mj.checkpoints import compressed
from scr_mj.sweep import folders
from scr_mj.sweep.driver import plan
from scr_mj.sweep.spec import Sweep

#: The largest file written (bytes): under the repository's limit of 2 MiB a file.
LIMIT = 2_000_000
MANIFEST = "carried.json"
FORMAT = "scr_mj.sweep.carried"
#: A run in training: what it needs to go on (and its checkpoint).
TRAINING = (folders.RUN_FILE, folders.STATUS_FILE, layout.CONFIG_NAME, layout.LOG_NAME,
            layout.VAL_NAME)
#: A trained run: its product (and its final weights).
TRAINED = (folders.RUN_FILE, folders.STATUS_FILE, layout.CONFIG_NAME, layout.VAL_NAME,
           layout.CURVES_NAME)
#: Files stored xz-compressed.
COMPRESSED = (layout.CHECKPOINT_NAME, layout.POLICY_NAME)


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def carried_files(folder) -> dict[str, bytes] | None:
    """The files run folder `folder` is carried with ({name: contents}; see the module
    docstring), None for a run with nothing to carry on (not started, or killed before its
    first checkpoint: it starts over)."""
    folder = Path(folder)
    if not (folder / folders.RUN_FILE).is_file():
        return None
    if folders.is_trained(folder):
        names = [*TRAINED, *(p.name for p in sorted(folder.glob("test_*.json.gz")))]
        files = {n: (folder / n).read_bytes() for n in names if (folder / n).is_file()}
        weights = compressed((folder / folders.WEIGHTS_FILE).read_bytes())
        files[folders.WEIGHTS_FILE] = weights
        status = json.loads(files[folders.STATUS_FILE])
        status["weights_sha256"] = _sha256(weights)
        if status.get("evaluated_weights") == folders.WEIGHTS_FILE:
            status["evaluated_weights_sha256"] = _sha256(weights)
        files[folders.STATUS_FILE] = (json.dumps(status, indent=1) + "\n").encode()
        return files
    checkpoint = folder / layout.CHECKPOINT_NAME
    if not checkpoint.is_file():
        return None
    # The checkpoint first: the logs read after it hold every row it follows.
    files = {layout.CHECKPOINT_NAME: compressed(checkpoint.read_bytes())}
    files.update({n: (folder / n).read_bytes() for n in TRAINING if (folder / n).is_file()})
    return files


def export_runs(sweep: Sweep, out, dest, limit: int = LIMIT) -> dict:
    """Writes the carried files of each run of `sweep` in sweep folder `out` into folder
    `dest` (replacing what an earlier export wrote there for the run) and the manifest;
    returns the manifest.

    Raises:
        folders.RunFolderError: run folders that disagree with the sweep (`driver.plan`).
        ValueError: a `limit` below 1 KiB.
    """
    if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1024:
        raise ValueError(f"the largest file must be an int >= 1024 bytes, got {limit!r}")
    dest = Path(dest)
    runs = {}
    for planned in plan(sweep, out):
        files = carried_files(planned.folder)
        if files is None:
            continue
        target = dest / planned.entry.run_id
        target.mkdir(parents=True, exist_ok=True)
        for stale in target.iterdir():
            if stale.is_file():
                stale.unlink()
        written = {}
        for name, data in files.items():
            pieces = [data[i:i + limit] for i in range(0, len(data), limit)] or [b""]
            names = [name] if len(pieces) == 1 else [f"{name}.part{i:03d}"
                                                     for i in range(len(pieces))]
            for piece_name, piece in zip(names, pieces, strict=True):
                atomic.write_bytes(target / piece_name, piece)
            written[name] = {"sha256": _sha256(data), "bytes": len(data), "pieces": names}
        status = json.loads(files[folders.STATUS_FILE]) if folders.STATUS_FILE in files else {}
        runs[planned.entry.run_id] = {"state": planned.state, "status": status.get("state"),
                                      "files": written}
    manifest = {"format": FORMAT, "sweep_file": sweep.path, "limit": limit, "runs": runs}
    atomic.write_text(dest / MANIFEST, json.dumps(manifest, indent=1) + "\n")
    return manifest


def restore_runs(src, out) -> dict[str, str]:
    """Puts the runs `export_runs` wrote into folder `src` back into sweep folder `out`;
    returns {run id: "restored", or "kept" for a run already in `out`}.

    Raises:
        ValueError: `src` holds no manifest, or a file is missing or not the one exported
            (its SHA-256), naming it; nothing of that run is written.
    """
    src, out = Path(src), Path(out)
    path = src / MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise ValueError(f"{path}: no manifest of carried runs ({error})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise ValueError(f"{path}: not a manifest of carried runs")
    outcome = {}
    for run_id, run in manifest["runs"].items():
        target = out / folders.RUNS_DIR / run_id
        if target.is_dir() and any(target.iterdir()):
            outcome[run_id] = "kept"
            continue
        files = {}
        for name, info in run["files"].items():
            try:
                data = b"".join((src / run_id / piece).read_bytes() for piece in info["pieces"])
            except OSError as error:
                raise ValueError(f"{src / run_id}: {name} is missing ({error})") from None
            if _sha256(data) != info["sha256"]:
                raise ValueError(f"{src / run_id / name}: not the file exported (its SHA-256 "
                                 "differs): damaged or from another export")
            files[name] = data
        target.mkdir(parents=True, exist_ok=True)
        folders.write_product(target, files)  # the status last
        outcome[run_id] = "restored"
    return outcome
