"""Value networks of CADRL, LSTM-RL and SARL (docs/policies.md), with masks for variable crowds.

Every network maps per-human inputs ``x`` of shape (B, H, F) (the rows of
`scr_mj.state.value_features`, whose first 6 values are the robot's self-state) and a bool
mask (B, H) of the humans that exist to values (B,).

`ValueNet.infer_blocks` evaluates many such inputs (the candidates of many scenes) at once and
gives each block, bit for bit, what `ValueNet.infer` gives it alone: a batched value policy then
decides exactly as the single one (docs/batch.md, "Evaluation on the batch"). Matrix products
with more than one output column compute each row the same way whatever the other rows (checked
by the tests at the sizes of a decision); matrix-vector products (layers with one output) do
not, so those run block by block on a fresh copy of the block, as `infer` runs them.
"""

from __future__ import annotations

import torch
from torch import nn

from scr_mj.state import SELF_FEATURES


def _relu_back(grad: torch.Tensor, relu_out: torch.Tensor) -> torch.Tensor:
    """The gradient through a ReLU, given the ReLU's output (one fused kernel)."""
    return torch.ops.aten.threshold_backward(grad, relu_out, 0.0)


#: Rows (humans x candidates) of one pass of `ValueNet.infer_blocks`: blocks are grouped into
#: passes of about this many rows, which keep the activations within a core's caches.
BLOCK_PASS_ROWS = 2048


def check_blocks(x: torch.Tensor, mask: torch.Tensor, blocks) -> int:
    """`blocks` as an int after checking that it splits `x` (B, H, F) and `mask` (B, H) into
    equal blocks along B.

    Raises:
        ValueError: naming a bad `blocks` or shapes that do not fit it.
    """
    if isinstance(blocks, bool) or not isinstance(blocks, int) or blocks < 1:
        raise ValueError(f"blocks must be an int >= 1, got {blocks!r}")
    if x.ndim != 3 or mask.shape != x.shape[:2]:
        raise ValueError(f"x must be (B, H, F) and mask (B, H), got {tuple(x.shape)} and "
                         f"{tuple(mask.shape)}")
    if x.shape[0] % blocks:
        raise ValueError(f"blocks={blocks} does not divide the {x.shape[0]} rows of x")
    return blocks


def blockwise(op, t: torch.Tensor, blocks: int) -> torch.Tensor:
    """`op` applied to each of `blocks` equal row blocks of `t` on its own (a fresh copy, laid
    out as a tensor of that block's size is), the results concatenated: for operations whose
    value for a row depends on the rows around it (matrix-vector products)."""
    if blocks == 1:
        return op(t)
    return torch.cat([op(block.clone()) for block in t.view(blocks, -1, *t.shape[1:])])


def _passes(x: torch.Tensor, mask: torch.Tensor, blocks: int):
    """(x, mask, blocks) of the groups of whole blocks that `infer_blocks` evaluates in one
    pass each (about `BLOCK_PASS_ROWS` rows)."""
    per_block = x.shape[0] // blocks
    group = max(1, BLOCK_PASS_ROWS // max(1, per_block * x.shape[1]))
    for start in range(0, blocks, group):
        count = min(group, blocks - start)
        rows = slice(start * per_block, (start + count) * per_block)
        yield x[rows], mask[rows], count


class ValueNet(nn.Module):
    """A value network: `forward` is the autograd definition; `infer` (values without
    gradients) and `mse_grad` (the loss of a regression batch and its gradients) are the fast
    paths decisions and training use. Networks may override them with hand-derived versions
    that give the same numbers (to float rounding). `infer_blocks` evaluates many inputs at
    once, each exactly as `infer` would."""

    def infer(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        with torch.inference_mode():
            return self(x, mask)

    def infer_blocks(self, x: torch.Tensor, mask: torch.Tensor, blocks: int) -> torch.Tensor:
        """V of `blocks` equal blocks of inputs, stacked along B: `x` (blocks * B, H, F),
        `mask` (blocks * B, H) -> (blocks * B,), each block's values bit for bit those of
        `infer` on that block alone (e.g. the K candidates of each of N scenes). This default
        runs `infer` block by block; networks override it with one pass over many blocks.

        Raises:
            ValueError: if `blocks` is not an int >= 1 dividing B.
        """
        blocks = check_blocks(x, mask, blocks)
        return torch.cat([self.infer(xb, mb) for xb, mb in
                          zip(x.view(blocks, -1, *x.shape[1:]),
                              mask.view(blocks, -1, mask.shape[1]), strict=True)])

    def mse_grad(self, x: torch.Tensor, mask: torch.Tensor, y: torch.Tensor) -> float:
        """Sets each parameter's ``.grad`` to d/dp mean((V(x) - y)^2); returns that loss."""
        loss = nn.functional.mse_loss(self(x, mask), y)
        for p in self.parameters():
            p.grad = None
        loss.backward()
        return float(loss.detach())


def mlp(input_dim: int, dims: list[int], last_relu: bool = False) -> nn.Sequential:
    """Linear layers with a ReLU after each but the last (and after the last if asked)."""
    layers: list[nn.Module] = []
    sizes = [input_dim, *dims]
    for i in range(len(dims)):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(dims) - 1 or last_relu:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class CadrlNet(ValueNet):
    """CADRL: one MLP 13 -> 150 -> 100 -> 100 -> 1 on a single human's row; with several
    humans the value is the minimum over them (CrowdNav's multi-human CADRL at test time)."""

    def __init__(self, input_dim: int = 13):
        super().__init__()
        self.value = mlp(input_dim, [150, 100, 100, 1])

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        values = self.value(x).squeeze(-1)  # (B, H)
        return values.masked_fill(~mask, float("inf")).min(dim=1).values

    def infer_blocks(self, x: torch.Tensor, mask: torch.Tensor, blocks: int) -> torch.Tensor:
        blocks = check_blocks(x, mask, blocks)
        *hidden, last = self.value
        out = []
        with torch.inference_mode():
            for xs, ms, count in _passes(x, mask, blocks):
                h = xs.reshape(-1, xs.shape[-1])  # as nn.Linear folds (B, H, F) into rows
                for layer in hidden:
                    h = layer(h)
                values = blockwise(last, h, count).view(ms.shape)
                out.append(values.masked_fill(~ms, float("inf")).min(dim=1).values)
        return torch.cat(out)


class LstmRlNet(ValueNet):
    """LSTM-RL: humans sorted by decreasing distance (closest last) through an LSTM(F -> 50)
    from zero state; then [self-state, h_n] -> 150 -> 100 -> 100 -> 1.

    Absent humans are left out of the sequence (packed sequences; when every human is present,
    as in training, one plain LSTM call)."""

    def __init__(self, input_dim: int = 13, hidden: int = 50):
        super().__init__()
        self.hidden = hidden
        self.lstm = nn.LSTM(input_dim, hidden, batch_first=True)
        self.value = mlp(SELF_FEATURES + hidden, [150, 100, 100, 1])

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return self.value(self._joint(x, mask)).squeeze(-1)

    def _joint(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """[self-state, h_n] (B, 6 + hidden) of the crowd's LSTM summary."""
        # Feature 11 is the centre distance da. Present humans first, farthest first; the
        # absent ones after them (the packed sequence ends before them).
        distance = x[..., 11].masked_fill(~mask, float("-inf"))
        order = torch.argsort(distance, dim=1, descending=True, stable=True)
        xs = torch.gather(x, 1, order[..., None].expand_as(x))
        if bool(mask.all()):
            _, (h, _) = self.lstm(xs)
            h = h[0]
        else:
            lengths = mask.sum(dim=1)
            packed = nn.utils.rnn.pack_padded_sequence(xs, lengths.clamp(min=1).cpu(),
                                                       batch_first=True, enforce_sorted=False)
            _, (h, _) = self.lstm(packed)
            h = torch.where((lengths > 0)[:, None], h[0], 0.0)  # no human: the zero state
        return torch.cat([x[:, 0, :SELF_FEATURES], h], dim=1)

    def infer_blocks(self, x: torch.Tensor, mask: torch.Tensor, blocks: int) -> torch.Tensor:
        """As `ValueNet.infer_blocks`. Blocks whose humans are all present share one LSTM
        call (the plain one `infer` makes for them); the others, whose packed sequences would
        be computed differently together, run their LSTM block by block."""
        blocks = check_blocks(x, mask, blocks)
        *hidden, last = self.value
        out = []
        with torch.inference_mode():
            for xs, ms, count in _passes(x, mask, blocks):
                xb, mb = xs.view(count, -1, *xs.shape[1:]), ms.view(count, -1, ms.shape[1])
                full = mb.flatten(1).all(dim=1).tolist()
                if all(full):
                    z = self._joint(xs, ms)
                else:
                    z = torch.cat([self._joint(xi, mi) for xi, mi in zip(xb, mb, strict=True)])
                for layer in hidden:
                    z = layer(z)
                out.append(blockwise(last, z, count)[:, 0])
        return torch.cat(out)


class SarlNet(ValueNet):
    """SARL: e_i = mlp1(x_i) (F -> 150 -> 100, ReLU), h_i = mlp2(e_i) (-> 100 -> 50), scores
    from [e_i, mean_j e_j] (200 -> 100 -> 100 -> 1), softmax weights over the humans present,
    crowd feature c = sum_i w_i h_i, value mlp3([self-state, c]) (56 -> 150 -> 100 -> 100 -> 1).

    The softmax subtracts the maximum and masks absent humans (the fork masked scores that
    were exactly 0 and did not subtract the maximum).

    Two exact rearrangements save a fifth of the arithmetic (the parameters are the same):
    the score network's first layer acts on [e_i, mean e] as W_e e_i + W_g mean_e, the second
    term computed once per sample; and the last (linear) layer of mlp2 commutes with the
    weighted sum: sum_i w_i (W h_i + b) = W (sum_i w_i h_i) + (sum_i w_i) b.

    `infer` and `mse_grad` are this forward pass and its backward pass written out by hand
    (tests check them against autograd), for the sizes of a decision (81 x 5 rows) and of a
    training batch (100 x 5), where per-operation overhead rivals the matrix products
    (docs/speed.md).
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


    # -- hand-derived passes --------------------------------------------------------------------
    def _layers(self):
        """The linear layers in the order the passes use them (looked up once: indexing the
        Sequentials costs 0.1 ms a decision)."""
        layers = self.__dict__.get("_linear_layers")
        if layers is None:
            layers = (self.mlp1[0], self.mlp1[2], self.attention[0], self.attention[2],
                      self.attention[4], self.mlp2[0], self.mlp2[2], self.mlp3[0],
                      self.mlp3[2], self.mlp3[4], self.mlp3[6])
            self.__dict__["_linear_layers"] = layers  # a plain attribute, not a submodule
        return layers

    def _forward_cache(self, x: torch.Tensor, mask: torch.Tensor, blocks: int = 1) -> dict:
        """The forward pass of `forward`, keeping what the backward pass needs (call it
        without autograd); its two one-output layers run on each of `blocks` equal blocks of
        the batch alone (`blockwise`)."""
        (l11, l12, a0, a1, a2, l21, l22, l31, l32, l33, l34) = self._layers()
        batch, humans, features = x.shape
        n = batch * humans
        rows = x.reshape(n, features)
        r1 = torch.addmm(l11.bias, rows, l11.weight.t()).relu_()
        e = torch.addmm(l12.bias, r1, l12.weight.t()).relu_()  # (N, 100)
        m = mask.to(x.dtype)
        mean_w = m / m.sum(dim=1, keepdim=True).clamp_(min=1.0)  # (B, H)
        global_e = torch.bmm(mean_w[:, None], e.view(batch, humans, -1))[:, 0]
        w_e, w_g = a0.weight[:, :100], a0.weight[:, 100:]
        g_term = torch.addmm(a0.bias, global_e, w_g.t())  # (B, 100)
        t0 = torch.mm(e, w_e.t()).view(batch, humans, -1).add_(g_term[:, None]).relu_()
        t0 = t0.view(n, -1)
        t1 = torch.addmm(a1.bias, t0, a1.weight.t()).relu_()
        scores = blockwise(lambda t: torch.addmm(a2.bias, t, a2.weight.t()), t1,
                           blocks).view(batch, humans)
        scores = scores.masked_fill_(~mask, float("-inf"))
        weights = torch.softmax(scores, dim=1).nan_to_num_(0.0)
        h1 = torch.addmm(l21.bias, e, l21.weight.t()).relu_()  # (N, 100)
        crowd_h = torch.bmm(weights[:, None], h1.view(batch, humans, -1))[:, 0]  # (B, 100)
        weight_sum = weights.sum(dim=1, keepdim=True)
        crowd = torch.addmm(weight_sum * l22.bias, crowd_h, l22.weight.t())
        z = torch.cat([x[:, 0, :SELF_FEATURES], crowd], dim=1)
        u1 = torch.addmm(l31.bias, z, l31.weight.t()).relu_()
        u2 = torch.addmm(l32.bias, u1, l32.weight.t()).relu_()
        u3 = torch.addmm(l33.bias, u2, l33.weight.t()).relu_()
        v = blockwise(lambda t: torch.addmm(l34.bias, t, l34.weight.t()), u3, blocks)[:, 0]
        self.last_weights = weights
        return dict(rows=rows, r1=r1, e=e, mean_w=mean_w, global_e=global_e, t0=t0, t1=t1,
                    weights=weights, h1=h1, crowd_h=crowd_h, weight_sum=weight_sum, z=z,
                    u1=u1, u2=u2, u3=u3, v=v, shape=(batch, humans))

    def infer(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        with torch.inference_mode():
            return self._forward_cache(x, mask)["v"]

    def infer_blocks(self, x: torch.Tensor, mask: torch.Tensor, blocks: int) -> torch.Tensor:
        blocks = check_blocks(x, mask, blocks)
        values, weights = [], []
        with torch.inference_mode():
            for xs, ms, count in _passes(x, mask, blocks):
                values.append(self._forward_cache(xs, ms, count)["v"])
                weights.append(self.last_weights)
        self.last_weights = torch.cat(weights)
        return torch.cat(values)

    @torch.no_grad()
    def mse_grad(self, x: torch.Tensor, mask: torch.Tensor, y: torch.Tensor) -> float:
        (l11, l12, a0, a1, a2, l21, l22, l31, l32, l33, l34) = self._layers()
        c = self._forward_cache(x, mask)
        batch, humans = c["shape"]
        diff = c["v"] - y
        loss = float(torch.dot(diff, diff)) / batch
        grads = {}

        def linear_back(layer, d_out, inp, relu_out=None, need_input=True):
            """Weight and bias grads of `layer` for output grad `d_out` and input `inp`;
            returns the input's grad, through the ReLU whose output `relu_out` was `inp`."""
            grads[layer] = (torch.mm(d_out.t(), inp), d_out.sum(dim=0))
            if not need_input:
                return None
            d_in = torch.mm(d_out, layer.weight)
            return d_in if relu_out is None else _relu_back(d_in, relu_out)

        dv = (diff * (2.0 / batch))[:, None]
        du3 = linear_back(l34, dv, c["u3"], c["u3"])
        du2 = linear_back(l33, du3, c["u2"], c["u2"])
        du1 = linear_back(l32, du2, c["u1"], c["u1"])
        grads[l31] = (torch.mm(du1.t(), c["z"]), du1.sum(dim=0))
        d_crowd = torch.mm(du1, l31.weight[:, SELF_FEATURES:])  # (B, 50)
        grads[l22] = (torch.mm(d_crowd.t(), c["crowd_h"]), (d_crowd * c["weight_sum"]).sum(0))
        d_crowd_h = torch.mm(d_crowd, l22.weight)  # (B, 100)
        d_weight_sum = torch.mv(d_crowd, l22.bias)  # (B,)
        weights, h1 = c["weights"], c["h1"]
        h1_3 = h1.view(batch, humans, -1)
        d_weights = torch.bmm(h1_3, d_crowd_h[:, :, None])[:, :, 0] + d_weight_sum[:, None]
        d_scores = weights * (d_weights - (weights * d_weights).sum(dim=1, keepdim=True))
        d_h1 = (weights[:, :, None] * d_crowd_h[:, None]).view(-1, h1.shape[1])
        d_h1 = _relu_back(d_h1, h1)
        dt1 = linear_back(a2, d_scores.reshape(-1, 1), c["t1"], c["t1"])
        dt0 = linear_back(a1, dt1, c["t0"], c["t0"])
        e = c["e"]
        w_e, w_g = a0.weight[:, :100], a0.weight[:, 100:]
        d_g_term = dt0.view(batch, humans, -1).sum(dim=1)  # (B, 100)
        grads[a0] = (torch.cat([torch.mm(dt0.t(), e), torch.mm(d_g_term.t(), c["global_e"])],
                               dim=1), d_g_term.sum(dim=0))
        d_global = torch.mm(d_g_term, w_g)  # (B, 100)
        de = torch.mm(dt0, w_e)
        de.addmm_(d_h1, l21.weight)
        grads[l21] = (torch.mm(d_h1.t(), e), d_h1.sum(dim=0))
        de.view(batch, humans, -1).add_(c["mean_w"][:, :, None] * d_global[:, None])
        de = _relu_back(de, e)
        dr1 = linear_back(l12, de, c["r1"], c["r1"])
        linear_back(l11, dr1, c["rows"], need_input=False)
        for layer, (dw, db) in grads.items():
            layer.weight.grad, layer.bias.grad = dw, db
        return loss


NETWORKS = {"cadrl": CadrlNet, "lstm_rl": LstmRlNet, "sarl": SarlNet}


def build_network(kind: str, input_dim: int) -> nn.Module:
    """The value network `kind` ('cadrl', 'lstm_rl' or 'sarl') for `input_dim` features."""
    if kind not in NETWORKS:
        raise ValueError(f"network kind must be one of {tuple(NETWORKS)}, got {kind!r}")
    return NETWORKS[kind](input_dim)
