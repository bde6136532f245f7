"""Names inside a training run's folder (`scr-mj train --out`) that other code reads back.

The run writes its resumable checkpoint as ``checkpoint.pt`` (tagged with
`TRAIN_CHECKPOINT_FORMAT`, holding the policy and the RL episode it reached), each validation's
row to ``val.csv`` and the weights it validated as ``validated/policy_EPISODE.pt``, all beside
its ``config.json``. An evaluation of either kind of weights finds the run's settings and the
RL episode of the weights (`scr_mj.evaluation.report.weights_provenance`); `best_validation`
picks the weights to ship. Importing this module costs nothing (torch only when a checkpoint
is read).
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

CHECKPOINT_NAME = "checkpoint.pt"
TRAIN_CHECKPOINT_FORMAT = "scr_mj.train"
VALIDATED_DIR = "validated"
_VALIDATED_NAME = re.compile(r"policy_(\d+)\.pt")


def checkpoint_episode(weights) -> int | None:
    """The RL episode a run's training checkpoint (``checkpoint.pt``) was written at (0 during
    imitation); None for any other file.

    Raises:
        ValueError: a file named like a checkpoint is missing or corrupt
            (`scr_mj.training.checkpoint.load_torch`).
    """
    path = Path(weights)
    if path.name != CHECKPOINT_NAME:
        return None
    from scr_mj.training.checkpoint import load_torch

    data = load_torch(path)
    if not isinstance(data, dict) or data.get("format") != TRAIN_CHECKPOINT_FORMAT:
        return None
    return int(data["episode"])


def validated_weights(out, episode: int) -> Path:
    """Where run folder `out` keeps the weights its validation at RL `episode` saw."""
    return Path(out) / VALIDATED_DIR / f"policy_{episode:05d}.pt"


def validated_episode(weights) -> int | None:
    """The RL episode of weights saved by a run's validation (`validated_weights`), else None."""
    path = Path(weights)
    match = _VALIDATED_NAME.fullmatch(path.name)
    if match is None or path.parent.name != VALIDATED_DIR:
        return None
    return int(match.group(1))


def best_validation(out) -> tuple[int, dict, Path] | None:
    """The run's best validation whose weights were kept: highest success rate, then lowest
    navigation time. Returns (RL episode, its ``val.csv`` row, the weights' path), or None when
    the run has no such validation yet."""
    path = Path(out) / "val.csv"
    if not path.is_file():
        return None
    with open(path, newline="") as f:
        rows = [row for row in csv.DictReader(f)
                if validated_weights(out, int(row["episode"])).is_file()]
    if not rows:
        return None

    def rank(row):
        time = float(row["nav_time"]) if row["nav_time"] else float("inf")
        return -float(row["success_rate"]), time

    best = min(rows, key=rank)
    episode = int(best["episode"])
    return episode, best, validated_weights(out, episode)
