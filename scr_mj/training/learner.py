"""Value learning on replay batches: MSE between V(s_t) and targets (SPEC section 6).

Targets are the transitions' fixed targets (imitation returns, or TD targets frozen at
insertion) or, for transitions flagged `bootstrap`, r + discount * V_target(s_t+1) (0 after a
terminal step) computed with the target network when the batch is drawn. `ValueLearner` is
the extension point for SCR: its empowerment learner overrides `targets` (to blend in the
humans' empowerment) and `step` (to train its own networks on the same batch).
"""

from __future__ import annotations

import copy

import numpy as np
import torch
from torch import nn

from scr_mj.training.memory import ReplayMemory


class ValueLearner:
    """Optimises `net` on batches of `memory`.

    Args:
        net: the value network being trained (the policy's).
        memory: the replay memory.
        rng: generator of the batch draws.
        batch_size: transitions per step.
    """

    def __init__(self, net: nn.Module, memory: ReplayMemory, rng: np.random.Generator,
                 batch_size: int = 100):
        self.net = net
        self.target_net = copy.deepcopy(net)
        self.target_net.eval()
        for p in self.target_net.parameters():
            p.requires_grad_(False)
        self.memory = memory
        self.rng = rng
        self.batch_size = batch_size
        self.optimizer: torch.optim.Optimizer | None = None
        self.loss_fn = nn.MSELoss()

    def set_learning_rate(self, lr: float) -> None:
        """A new SGD optimiser (momentum 0.9), as CrowdNav makes one per phase."""
        self.optimizer = torch.optim.SGD(self.net.parameters(), lr=lr, momentum=0.9,
                                         foreach=True)

    def update_target(self) -> None:
        self.target_net.load_state_dict(self.net.state_dict())

    def tensors(self, idx: np.ndarray, next_state: bool = False):
        m = self.memory
        features = m.next_features if next_state else m.features
        mask = m.next_feature_mask if next_state else m.feature_mask
        return torch.from_numpy(features[idx]), torch.from_numpy(mask[idx])

    def targets(self, idx: np.ndarray) -> torch.Tensor:
        m = self.memory
        y = torch.from_numpy(m.target[idx].copy())
        boot = m.bootstrap[idx]
        if boot.any():
            sel = idx[boot]
            x, mask = self.tensors(sel, next_state=True)
            with torch.no_grad():
                v_next = self.target_net(x, mask)
            live = torch.from_numpy(~m.done[sel])
            y[torch.from_numpy(boot)] = (torch.from_numpy(m.reward[sel])
                                        + torch.from_numpy(m.discount[sel]) * v_next * live)
        return y

    def step(self, idx: np.ndarray) -> float:
        """One optimiser step on the transitions `idx`; returns the loss."""
        return self.value_step(idx, self.targets(idx))

    def value_step(self, idx: np.ndarray, y: torch.Tensor) -> float:
        """Regresses V(s_t) of the transitions `idx` onto `y`; returns the loss."""
        x, mask = self.tensors(idx)
        self.net.train()
        loss = self.loss_fn(self.net(x, mask), y)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        self.net.eval()
        return float(loss.detach())

    def optimize(self, num_batches: int) -> float:
        """`num_batches` steps on uniformly drawn batches; returns the mean loss."""
        losses = [self.step(self.memory.sample(self.batch_size, self.rng))
                  for _ in range(num_batches)]
        return float(np.mean(losses)) if losses else float("nan")

    def epoch(self) -> float:
        """One pass over the memory in a random order (imitation); returns the mean loss."""
        order = self.rng.permutation(len(self.memory))
        losses = [self.step(order[i:i + self.batch_size])
                  for i in range(0, len(order), self.batch_size)]
        return float(np.mean(losses)) if losses else float("nan")

    def state_dict(self) -> dict:
        return {"target": self.target_net.state_dict(),
                "optimizer": None if self.optimizer is None else self.optimizer.state_dict(),
                "lr": None if self.optimizer is None else self.optimizer.param_groups[0]["lr"]}

    def load_state_dict(self, state: dict) -> None:
        self.target_net.load_state_dict(state["target"])
        if state.get("lr") is not None:
            self.set_learning_rate(state["lr"])
            self.optimizer.load_state_dict(state["optimizer"])
