"""Names inside a training run's folder (`scr-mj train --out`) that other code reads back.

The run writes each validation's weights as ``validated/policy_EPISODE.pt`` beside its
``config.json``; an evaluation of such weights finds the run's settings and the RL episode
from the path (`scr_mj.evaluation.report.weights_provenance`). Importing this module costs
nothing (no torch).
"""

from __future__ import annotations

import re
from pathlib import Path

VALIDATED_DIR = "validated"
_VALIDATED_NAME = re.compile(r"policy_(\d+)\.pt")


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
