"""Value networks of CADRL, LSTM-RL and SARL (SPEC section 5), with masks for variable crowds.

Every network maps per-human inputs ``x`` of shape (B, H, F) (the rows of
`scr_mj.state.value_features`, whose first 6 values are the robot's self-state) and a bool
mask (B, H) of the humans that exist to values (B,).
"""

from __future__ import annotations

import torch
from torch import nn

from scr_mj.state import SELF_FEATURES


def mlp(input_dim: int, dims: list[int], last_relu: bool = False) -> nn.Sequential:
    """Linear layers with a ReLU after each but the last (and after the last if asked)."""
    layers: list[nn.Module] = []
    sizes = [input_dim, *dims]
    for i in range(len(dims)):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(dims) - 1 or last_relu:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class CadrlNet(nn.Module):
    """CADRL: one MLP 13 -> 150 -> 100 -> 100 -> 1 on a single human's row; with several
    humans the value is the minimum over them (CrowdNav's multi-human CADRL at test time)."""

    def __init__(self, input_dim: int = 13):
        super().__init__()
        self.value = mlp(input_dim, [150, 100, 100, 1])

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        values = self.value(x).squeeze(-1)  # (B, H)
        return values.masked_fill(~mask, float("inf")).min(dim=1).values


class LstmRlNet(nn.Module):
    """LSTM-RL: humans sorted by decreasing distance (closest last) through an LSTM(F -> 50)
    from zero state; then [self-state, h_n] -> 150 -> 100 -> 100 -> 1."""

    def __init__(self, input_dim: int = 13, hidden: int = 50):
        super().__init__()
        self.hidden = hidden
        self.cell = nn.LSTMCell(input_dim, hidden)
        self.value = mlp(SELF_FEATURES + hidden, [150, 100, 100, 1])

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        batch = x.shape[0]
        # Feature 11 is the centre distance da; absent humans sort first and are skipped.
        distance = x[..., 11].masked_fill(~mask, float("inf"))
        order = torch.argsort(distance, dim=1, descending=True, stable=True)
        xs = torch.gather(x, 1, order[..., None].expand_as(x))
        ms = torch.gather(mask, 1, order)
        h = x.new_zeros(batch, self.hidden)
        c = x.new_zeros(batch, self.hidden)
        for t in range(x.shape[1]):
            h_new, c_new = self.cell(xs[:, t], (h, c))
            keep = ms[:, t, None]
            h = torch.where(keep, h_new, h)
            c = torch.where(keep, c_new, c)
        return self.value(torch.cat([x[:, 0, :SELF_FEATURES], h], dim=1)).squeeze(-1)


class SarlNet(nn.Module):
    """SARL: e_i = mlp1(x_i) (F -> 150 -> 100, ReLU), h_i = mlp2(e_i) (-> 100 -> 50), scores
    from [e_i, mean_j e_j] (200 -> 100 -> 100 -> 1), softmax weights over the humans present,
    crowd feature c = sum_i w_i h_i, value mlp3([self-state, c]) (56 -> 150 -> 100 -> 100 -> 1).

    The softmax subtracts the maximum and masks absent humans (the fork masked scores that
    were exactly 0 and did not subtract the maximum, SPEC 12.14).

    Two exact rearrangements save a fifth of the arithmetic (the parameters are the same):
    the score network's first layer acts on [e_i, mean e] as W_e e_i + W_g mean_e, the second
    term computed once per sample; and the last (linear) layer of mlp2 commutes with the
    weighted sum: sum_i w_i (W h_i + b) = W (sum_i w_i h_i) + (sum_i w_i) b.
    """

    def __init__(self, input_dim: int = 13):
        super().__init__()
        self.mlp1 = mlp(input_dim, [150, 100], last_relu=True)
        self.mlp2 = mlp(100, [100, 50])
        self.attention = mlp(200, [100, 100, 1])
        self.mlp3 = mlp(SELF_FEATURES + 50, [150, 100, 100, 1])
        self.last_weights: torch.Tensor | None = None

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        e = self.mlp1(x)  # (B, H, 100)
        m = mask[..., None].to(e.dtype)
        count = m.sum(dim=1).clamp(min=1.0)
        global_e = (e * m).sum(dim=1) / count  # (B, 100)
        first = self.attention[0]
        w_e, w_g = first.weight[:, :100], first.weight[:, 100:]
        hidden = torch.relu(e @ w_e.T + (global_e @ w_g.T + first.bias)[:, None])
        scores = self.attention[2:](hidden).squeeze(-1)
        scores = scores.masked_fill(~mask, float("-inf"))
        weights = torch.softmax(scores, dim=1).nan_to_num(0.0)  # no human: all weights 0
        self.last_weights = weights.detach()
        h = self.mlp2[:-1](e)  # all of mlp2 but its last linear layer
        last = self.mlp2[-1]
        crowd = (torch.einsum("bh,bhf->bf", weights, h) @ last.weight.T
                 + weights.sum(dim=1, keepdim=True) * last.bias)
        return self.mlp3(torch.cat([x[:, 0, :SELF_FEATURES], crowd], dim=1)).squeeze(-1)


NETWORKS = {"cadrl": CadrlNet, "lstm_rl": LstmRlNet, "sarl": SarlNet}


def build_network(kind: str, input_dim: int) -> nn.Module:
    """The value network `kind` ('cadrl', 'lstm_rl' or 'sarl') for `input_dim` features."""
    if kind not in NETWORKS:
        raise ValueError(f"network kind must be one of {tuple(NETWORKS)}, got {kind!r}")
    return NETWORKS[kind](input_dim)
