"""SCR's learner: the value network's targets blend in the humans' empowerment (SPEC 5.2).

Each optimiser step on a batch of transitions (t -> t + 1):

1. the empowerment networks train on the humans of the batch: the source and the variational
   network ascend the single-sample MI estimate I(z_t) (summed over the two action dims); the
   transition network regresses onto the true next grids z_t+1 given the humans' actions (their
   velocities at t + 1). The grids are the occupancy maps of the value input (robot included);
2. the value target y (imitation return, or r + gamma V_target(s_t+1)) is blended with the
   mean estimate over the humans present, b = mean_i I(z_t,i) (detached), by `blend`:
   ``code`` (the SCR code at HEAD, default): y' = (1 - beta) y + beta b, beta = 0.1;
   ``additive``: y' = y + beta b; ``paper_eq7`` (Eq. 7 applied to the reward): the step reward
   r becomes (1 - beta) b + beta r, beta = 0.25, so y' = (1 - beta) b + beta r + gamma V' for
   bootstrapped transitions and (1 - beta) b + beta y for imitation returns;
3. the value network regresses onto y'.
"""

from __future__ import annotations

import numpy as np
import torch

from scr_mj import empowerment, state
from scr_mj.training.learner import ValueLearner

BLENDS = ("code", "additive", "paper_eq7")
DEFAULT_BETA = {"code": 0.1, "additive": 0.1, "paper_eq7": 0.25}


def blend_targets(y, bonus, reward, bootstrap, blend: str, beta: float) -> torch.Tensor:
    """Value targets with the empowerment bonus blended in (see the module docstring).

    Args:
        y: (B,) targets (imitation returns, or r + gamma V_target(s') where `bootstrap`).
        bonus: (B,) mean empowerment estimate of the humans at t.
        reward: (B,) step rewards.
        bootstrap: (B,) bool, which targets were bootstrapped.
    """
    if blend == "code":
        return (1.0 - beta) * y + beta * bonus
    if blend == "additive":
        return y + beta * bonus
    if blend == "paper_eq7":  # the reward r becomes (1 - beta) b + beta r
        return torch.where(bootstrap, y - (1.0 - beta) * reward, beta * y) + (1.0 - beta) * bonus
    raise ValueError(f"scr_blend must be one of {BLENDS}, got {blend!r}")


class ScrLearner(ValueLearner):
    """`ValueLearner` plus the empowerment networks' training and the blended targets.

    Args:
        empowerment_learner: the networks and optimisers of the humans' empowerment.
        blend: one of `BLENDS`.
        beta: blend weight (None: the blend's default).
    """

    def __init__(self, net, memory, rng, batch_size, empowerment_learner, blend: str = "code",
                 beta: float | None = None):
        super().__init__(net, memory, rng, batch_size)
        if blend not in BLENDS:
            raise ValueError(f"scr_blend must be one of {BLENDS}, got {blend!r}")
        self.beta = DEFAULT_BETA[blend] if beta is None else float(beta)
        if not 0.0 <= self.beta <= 1.0:
            raise ValueError(f"scr_beta must be in [0, 1], got {beta!r}")
        self.blend = blend
        self.empowerment = empowerment_learner
        self.last_stats: dict = {}

    def _grids(self, idx):
        m = self.memory
        start = state.ROTATED_FEATURES
        z = torch.from_numpy(m.features[idx][..., start:])
        z_next = torch.from_numpy(m.next_features[idx][..., start:])
        u = torch.from_numpy(m.next_humans[idx][..., 2:4])
        valid = torch.from_numpy(m.mask[idx] & m.next_mask[idx])
        return z, u, z_next, valid

    def targets(self, idx: np.ndarray) -> torch.Tensor:
        """Trains the empowerment networks on the batch's humans, then blends their estimate
        into the value targets (steps 1 and 2 of the module docstring)."""
        z, u, z_next, valid = self._grids(idx)
        stats = self.empowerment.step(z, u, z_next, valid)
        bonus = empowerment.mean_over_humans(stats["estimate"], valid)  # (B,), detached
        self.last_stats = {"mi": stats["mi"], "transition": stats["transition"],
                           "bonus": float(bonus.mean())}
        m = self.memory
        return blend_targets(super().targets(idx), bonus, torch.from_numpy(m.reward[idx]),
                             torch.from_numpy(m.bootstrap[idx]), self.blend, self.beta)

    def state_dict(self) -> dict:
        return {**super().state_dict(), "empowerment": self.empowerment.state_dict()}

    def load_state_dict(self, state_dict: dict) -> None:
        super().load_state_dict(state_dict)
        self.empowerment.load_state_dict(state_dict["empowerment"])
