"""One run of a sweep, in a process of its own: train (or resume) it, then evaluate it.

``python -m scr_mj.sweep.job FOLDER --cpus N`` works in a run folder that holds the sweep's
``run.json`` (`scr_mj.sweep.folders`). Each step is skipped when its product is already
there: a trained run is not trained again, an evaluation of the same weights not redone. A
training killed at any moment resumes from its last checkpoint; one killed before its first
checkpoint starts over. Its status (``status.json``) says where it is; on an error it records
the error, prints the traceback (into the run's log) and exits with 1.
"""

from __future__ import annotations

import argparse
import shutil
import socket
import sys
import time
import traceback
from pathlib import Path

from scr_mj import run_folder as layout
from scr_mj.evaluation import report
from scr_mj.evaluation.paper_tables import current_result, evaluate_test
from scr_mj.sweep import folders

#: Files of a training that has no checkpoint yet, removed before it starts over.
_STALE = (layout.LOG_NAME, layout.VAL_NAME, layout.CURVES_NAME, layout.VALIDATED_DIR)


def run_job(folder, cpus: int = 2, progress: bool = False) -> dict:
    """Trains and evaluates the run in `folder`; returns its final status."""
    from scr_mj.training.run import train  # torch and the simulator: only in the job

    folder = Path(folder)
    entry, evaluation = folders.read_run(folder)
    config = entry.train_config(cpus)
    previous = folders.read_status(folder)
    folders.update_status(folder, host=socket.gethostname(), cpus=cpus, error=None,
                          started=previous.get("started", time.time()),
                          attempts=previous.get("attempts", 0) + 1)
    if not folders.is_trained(folder) and entry.adopt is not None:
        raise RuntimeError(f"{folder} adopts a run trained before ({entry.adopt}) but does not "
                           "hold it: run the sweep again to copy it in (it is never trained)")
    if not folders.is_trained(folder):
        folders.update_status(folder, state="training", final=False,
                              rl_episodes_scheduled=config.episodes)
        resume = (folder / layout.CHECKPOINT_NAME).is_file()
        if not resume:
            for name in _STALE:
                path = folder / name
                if path.is_dir():
                    shutil.rmtree(path)
                elif path.exists():
                    path.unlink()
        train(config, folder, resume=resume, progress=progress)
        weights = folder / folders.WEIGHTS_FILE
        log = layout.read_log(folder / layout.LOG_NAME)
        folders.update_status(
            folder, state="trained", final=True, weights=folders.WEIGHTS_FILE,
            weights_sha256=folders.weights_hash(weights),
            weights_content_sha256=folders.weights_content_hash(weights),
            rl_episodes_done=config.episodes,
            imitation_epochs_done=config.il_epochs,
            # the training's own clock, over every attempt (`TrainingRun` keeps it)
            train_seconds=float(log[-1]["elapsed_s"]) if log else None)
    weights = folders.evaluated_weights(folder, evaluation)
    for setting in evaluation.settings:
        path = folders.result_path(folder, setting)
        if current_result(path, weights, evaluation.episodes) is not None:
            continue
        status = folders.update_status(folder, state=f"evaluating {setting}")
        start = time.time()
        result = evaluate_test(entry.policy, weights, setting, evaluation.episodes,
                               workers=cpus, dynamics=config.dynamics, progress=progress)
        report.write_result(path, result)
        seconds = dict(status.get("eval_seconds") or {})
        seconds[setting] = round(time.time() - start, 2)
        folders.update_status(folder, eval_seconds=seconds)
    return folders.update_status(
        folder, state="done", evaluated_weights=str(weights.relative_to(folder)),
        evaluated_weights_sha256=folders.weights_hash(weights), finished=time.time())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m scr_mj.sweep.job", description=__doc__)
    parser.add_argument("folder")
    parser.add_argument("--cpus", type=int, default=2)
    parser.add_argument("--progress", action="store_true")
    args = parser.parse_args(argv)
    try:
        run_job(args.folder, cpus=args.cpus, progress=args.progress)
    except Exception as error:  # recorded and reported by the sweep; the others go on
        traceback.print_exc()
        message = f"{type(error).__name__}: {error}"
        try:
            folders.update_status(args.folder, state="failed", error=message)
        except OSError:
            pass
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
