"""Empowerment estimator: shapes, the summed MI, gradient isolation, clipping, the transition
target, checkpoints, config errors, and whether the estimate means anything."""

import copy
import io

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch.distributions import Normal

from scr_mj import empowerment as emp
from scr_mj.empowerment import (
    PRECISIONS,
    EmpowermentConfig,
    EmpowermentLearner,
    EmpowermentNetworks,
    human_grids,
    human_transitions,
    mean_over_humans,
    per_human_empowerment,
)
from scr_mj.state import occupancy_maps


@pytest.fixture(autouse=True)
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def batch(n=32, seed=0):
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(n, 48, generator=g), torch.rand(n, 2, generator=g) * 2 - 1,
            torch.rand(n, 48, generator=g) * 2 - 1)


def params(module):
    return [p.detach().clone() for p in module.parameters()]


def same(a, b):
    return all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


# -- networks -------------------------------------------------------------------------------
@pytest.mark.parametrize("preset", ["code", "paper", "scr_mj"])
def test_shapes(preset):
    torch.manual_seed(0)
    nets = EmpowermentNetworks(EmpowermentConfig.preset(preset))
    z = torch.rand(3, 5, 48)
    mu, sigma = nets.source(z)
    assert mu.shape == sigma.shape == (3, 5, 2)
    assert (mu.abs() < 1).all() and (sigma >= nets.config.sigma_eps).all()
    mean, z_sigma = nets.transition(torch.rand(3, 5, 2), z)
    assert mean.shape == (3, 5, 48) and (mean.abs() < 1).all()
    assert (z_sigma is None) == (nets.config.transition == "deterministic")
    if z_sigma is not None:
        assert z_sigma.shape == (3, 5, 48) and (z_sigma >= nets.config.sigma_eps).all()
    q_mu, q_sigma = nets.planning(z, mean)
    assert q_mu.shape == q_sigma.shape == (3, 5, 2)
    assert nets.empowerment(z).shape == (3, 5)
    assert nets.empowerment(z, samples=4).shape == (3, 5)
    assert nets.mi_loss(z).shape == ()


def test_default_sizes_are_the_codes():
    nets = EmpowermentNetworks()
    shapes = {name: tuple(p.shape) for name, p in nets.named_parameters() if "weight" in name}
    assert shapes == {
        "source.fc.weight": (400, 48), "source.mu.weight": (2, 400),
        "source.sigma.weight": (2, 400),
        "planning.fc_z.weight": (400, 48), "planning.fc_next.weight": (400, 48),
        "planning.fc1.weight": (300, 800), "planning.fc2.weight": (300, 300),
        "planning.mu.weight": (2, 300), "planning.sigma.weight": (2, 300),
        "transition.fc_u.weight": (400, 2), "transition.fc_z.weight": (300, 48),
        "transition.mu.weight": (48, 700)}
    c = EmpowermentConfig()
    assert (c.transition, c.optimizer, c.lr_source, c.lr_transition, c.momentum, c.clip,
            c.samples) == ("deterministic", "sgd", 1e-4, 1e-4, 0.9, 0.5, 1)


@pytest.mark.parametrize("preset", ["code", "paper", "scr_mj"])
def test_mi_is_summed_over_action_dims(preset):
    torch.manual_seed(1)
    nets = EmpowermentNetworks(EmpowermentConfig.preset(preset))
    z = torch.rand(16, 48)
    estimate = nets.empowerment(z, generator=torch.Generator().manual_seed(7))
    # The same draw by hand, with torch.distributions.
    g = torch.Generator().manual_seed(7)
    with torch.no_grad():
        mu, sigma = nets.source(z)
        source = Normal(mu, sigma)
        u = mu + sigma * torch.randn(mu.shape, generator=g)
        bound = nets.config.action_bound
        action = u if bound is None else bound * torch.tanh(u / bound)
        z_next, z_sigma = nets.transition(action, z)
        if z_sigma is not None:
            z_next = z_next + z_sigma * torch.randn(z_next.shape, generator=g)
        planning = Normal(*nets.planning(z, z_next))
        per_dim = planning.log_prob(u) - source.log_prob(u)
    torch.testing.assert_close(estimate.detach(), per_dim.sum(-1))
    assert not torch.allclose(estimate.detach(), per_dim.mean(-1))  # the code's mean


def test_sigma_floor_keeps_log_probs_finite():
    nets = EmpowermentNetworks()
    with torch.no_grad():
        nets.source.sigma.bias.fill_(-200.0)  # softplus underflows to 0 without the floor
        nets.planning.sigma.bias.fill_(-200.0)
    z = torch.rand(8, 48)
    assert (nets.source(z)[1] == nets.config.sigma_eps).all()
    assert torch.isfinite(nets.empowerment(z)).all()


# -- training steps -------------------------------------------------------------------------
def test_mi_step_does_not_touch_the_transition_and_vice_versa():
    torch.manual_seed(2)
    learner = EmpowermentLearner(EmpowermentConfig(lr_source=1e-2, lr_transition=1e-2))
    nets = learner.nets
    z, u, z_next = batch()
    source, planning, transition = (params(nets.source), params(nets.planning),
                                    params(nets.transition))
    learner.mi_step(z)
    assert same(params(nets.transition), transition)
    assert all(p.grad is None for p in nets.transition.parameters())  # nothing leaked
    assert not same(params(nets.source), source) and not same(params(nets.planning), planning)
    source, planning = params(nets.source), params(nets.planning)
    learner.transition_step(z, u, z_next)
    assert same(params(nets.source), source) and same(params(nets.planning), planning)
    assert not same(params(nets.transition), transition)


def test_joint_step_equals_the_two_separate_steps():
    torch.manual_seed(3)
    joint = EmpowermentLearner(EmpowermentConfig(lr_source=1e-2, lr_transition=1e-2))
    separate = copy.deepcopy(joint)
    z, u, z_next = batch()
    for _ in range(3):
        torch.manual_seed(4)
        out = joint.step(z, u, z_next)
        torch.manual_seed(4)
        mi = separate.mi_step(z)
        tr = separate.transition_step(z, u, z_next)
    torch.testing.assert_close(params(joint.nets), params(separate.nets))
    assert out["mi"] == pytest.approx(mi["mi"]) and out["transition"] == pytest.approx(
        tr["transition"])
    torch.testing.assert_close(out["estimate"], mi["estimate"])
    assert not out["estimate"].requires_grad


@pytest.mark.parametrize("group", ["mi", "transition"])
def test_gradient_norm_is_clipped_at_0_5(group):
    # SGD's first step with momentum moves by -lr * grad: with lr 1 the step is the gradient.
    torch.manual_seed(5)
    learner = EmpowermentLearner(EmpowermentConfig(lr_source=1.0, lr_transition=1.0))
    module_params = learner.mi_params if group == "mi" else learner.transition_params
    before = [p.detach().clone() for p in module_params]
    z, u, _ = batch()
    out = learner.step(z, u, torch.ones(len(z), 48))  # targets far from the start
    assert out[f"{group}_grad_norm"] > 0.5  # so the clip acts
    moved = torch.cat([(p.detach() - b).flatten() for p, b in zip(module_params, before,
                                                                   strict=True)])
    assert moved.norm().item() == pytest.approx(0.5, rel=1e-4)


def test_bfloat16_products_keep_the_gradients_and_everything_else_float32():
    """The bfloat16 step's gradients point where the float32 step's do (cosine > 0.99 for
    each group, the estimate within 0.1 nats of it); parameters, gradients and the returned
    estimate stay float32."""
    torch.manual_seed(0)
    z, u, z_next = torch.rand(64, 48), torch.rand(64, 2) * 2 - 1, torch.rand(64, 48)
    config = EmpowermentConfig.preset("scr_mj")
    grads, estimates = {}, {}
    for precision in PRECISIONS:
        learner = EmpowermentLearner(config, precision=precision)
        torch.manual_seed(1)
        learner.nets.load_state_dict(EmpowermentNetworks(config).state_dict())
        torch.manual_seed(2)
        with learner.passes():
            estimate = learner.nets.empowerment(z)
            loss = learner.nets.transition_loss(z, u, z_next) - estimate.mean()
        loss.backward()
        assert estimate.dtype == torch.float32
        assert all(p.dtype == p.grad.dtype == torch.float32 for p in learner.nets.parameters())
        grads[precision] = [torch.cat([p.grad.flatten() for p in params])
                            for params in (learner.mi_params, learner.transition_params)]
        estimates[precision] = estimate.detach()
    for a, b in zip(grads["float32"], grads["bfloat16"], strict=True):
        assert float(F.cosine_similarity(a, b, dim=0)) > 0.99
    assert float((estimates["float32"] - estimates["bfloat16"]).abs().max()) < 0.1
    with pytest.raises(ValueError, match="'float16'"):
        EmpowermentLearner(config, precision="float16")


def test_invalid_rows_do_not_matter():
    torch.manual_seed(6)
    a = EmpowermentLearner(EmpowermentConfig(lr_source=1e-2, lr_transition=1e-2))
    b = copy.deepcopy(a)
    z, u, z_next = batch(20)
    valid = torch.arange(20) % 3 != 0
    z2, u2, z_next2 = z.clone(), u.clone(), z_next.clone()
    z2[~valid], u2[~valid], z_next2[~valid] = 50.0, -30.0, 9.0  # garbage (finite)
    torch.manual_seed(7)
    out_a = a.step(z, u, z_next, valid)
    torch.manual_seed(7)
    out_b = b.step(z2, u2, z_next2, valid)
    torch.testing.assert_close(params(a.nets), params(b.nets))
    assert out_a["mi"] == pytest.approx(out_b["mi"])
    assert out_a["estimate"].shape == (20,)


def test_mean_over_humans():
    estimate = torch.tensor([[1.0, 2.0, 30.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]])
    valid = np.array([[True, True, False], [True, True, True], [False, False, False]])
    torch.testing.assert_close(mean_over_humans(estimate, valid),
                               torch.tensor([1.5, 5.0, 0.0]))


# -- grids and the transition target --------------------------------------------------------
def robot_row(px, py, vx, vy):
    return np.array([px, py, vx, vy, 0.3, 0.0, 4.0, 1.0, 0.0])


def test_transition_target_is_the_grid_at_t_plus_1():
    # One human and the robot; a second human slot is empty.
    humans_t = np.array([[[0.0, 0.0, 1.0, 0.0, 0.3], [0.0, 0.0, 0.0, 0.0, 0.0]]])
    humans_t1 = np.array([[[0.25, 0.0, 0.0, 1.0, 0.3], [0.0, 0.0, 0.0, 0.0, 0.0]]])
    mask = np.array([[True, False]])
    robot_t = robot_row(1.0, 0.5, 0.6, 0.0)[None]
    robot_t1 = robot_row(0.25 - 1.5, 0.5, 0.6, 0.0)[None]
    z_t, u_t, z_t1, valid = human_transitions(robot_t, humans_t, mask, robot_t1, humans_t1,
                                              mask)
    assert z_t.shape == z_t1.shape == (1, 2, 48) and u_t.shape == (1, 2, 2)
    assert z_t.dtype == z_t1.dtype == u_t.dtype == np.float32
    np.testing.assert_array_equal(valid, [[True, False]])
    np.testing.assert_array_equal(u_t[0, 0], [0.0, 1.0])  # the velocity at t + 1
    # t: heading 0, robot at (1, 0.5): cell ix 3, iy 2 -> 11, velocity (0.6, 0).
    expected_t = np.zeros(48)
    expected_t[[11, 16 + 11]] = [1.0, 0.6]
    np.testing.assert_allclose(z_t[0, 0], expected_t, atol=1e-6)
    # t + 1: heading 90 degrees (from v_t+1 = (0, 1)), robot at (-1.5, 0.5) from the human,
    # i.e. (0.5, 1.5) in its frame: cell ix 2, iy 3 -> 14; velocity (0.6, 0) -> (0, -0.6).
    # (The code's heading from the position, atan2(0, 0.25) = 0, would put it in cell 8.)
    expected_t1 = np.zeros(48)
    expected_t1[[14, 32 + 14]] = [1.0, -0.6]
    np.testing.assert_allclose(z_t1[0, 0], expected_t1, atol=1e-6)
    np.testing.assert_array_equal(z_t1[0, 1], np.zeros(48))  # the absent human
    np.testing.assert_array_equal(
        z_t1, occupancy_maps(humans_t1, mask, robot_t1, include_robot=True).astype(np.float32))
    np.testing.assert_array_equal(human_grids(robot_t, humans_t, mask), z_t)


def test_per_human_empowerment():
    torch.manual_seed(8)
    nets = EmpowermentNetworks()
    rng = np.random.default_rng(0)
    humans = np.concatenate([rng.uniform(-2, 2, (4, 4)), np.full((4, 1), 0.3)], axis=1)
    mask = np.array([True, True, False, True])
    robot = robot_row(0.5, 0.5, 0.0, 0.5)
    values = per_human_empowerment(nets, robot, humans, mask)
    assert values.shape == (4,) and np.isnan(values[2]) and np.isfinite(values[mask]).all()
    np.testing.assert_array_equal(per_human_empowerment(nets, robot, humans, mask), values)
    batched = per_human_empowerment(nets, np.stack([robot] * 2), np.stack([humans] * 2),
                                    np.stack([mask] * 2))
    assert batched.shape == (2, 4)


# -- checkpoints and config -----------------------------------------------------------------
@pytest.mark.parametrize("preset", ["code", "paper"])
def test_checkpoint_round_trip(preset):
    torch.manual_seed(9)
    learner = EmpowermentLearner(EmpowermentConfig.preset(preset, lr_source=1e-2))
    z, u, z_next = batch()
    for _ in range(2):
        learner.step(z, u, z_next)
    buffer = io.BytesIO()
    torch.save(learner.state_dict(), buffer)
    buffer.seek(0)
    restored = EmpowermentLearner.from_state_dict(torch.load(buffer))
    assert restored.config == learner.config
    torch.testing.assert_close(params(restored.nets), params(learner.nets))
    # The optimisers' state (momentum, Adam moments) came back too: the next steps agree.
    for each in (learner, restored):
        torch.manual_seed(10)
        each.step(z, u, z_next)
    torch.testing.assert_close(params(restored.nets), params(learner.nets))
    other = EmpowermentLearner(EmpowermentConfig.preset(preset, lr_source=2e-2))
    with pytest.raises(ValueError, match="lr_source"):
        other.load_state_dict(learner.state_dict())


@pytest.mark.parametrize("field, value", [
    ("transition", "stochastic"), ("optimizer", "rmsprop"), ("lr_source", 0.0),
    ("lr_transition", -1e-3), ("clip", 0.0), ("clip", float("inf")), ("sigma_eps", -1.0),
    ("samples", 0), ("samples", 1.5), ("momentum", 1.0), ("source_hidden", 0),
    ("planning_hidden", (400,)), ("transition_hidden", (400, -3)),
    ("transition_trunk", (0,)), ("action_bound", 0.0)])
def test_bad_config_values_raise(field, value):
    with pytest.raises(ValueError, match=field) as error:
        EmpowermentConfig(**{field: value})
    assert repr(value) in str(error.value)


def test_bad_names_raise():
    with pytest.raises(ValueError, match="'nope'"):
        EmpowermentConfig.preset("nope")
    with pytest.raises(ValueError, match="lr"):
        EmpowermentConfig.from_dict({"lr": 1e-3})
    assert EmpowermentConfig.from_dict(EmpowermentConfig.preset("scr_mj").to_dict()) == \
        EmpowermentConfig.preset("scr_mj")
    with pytest.raises(ValueError, match="-1"):
        EmpowermentNetworks().empowerment(torch.rand(2, 48), samples=-1)


# -- does the estimate mean anything? -------------------------------------------------------
DT = 1.0  # seconds per step of the synthetic scenes


def free_scenes(rng, n):
    """A human at the origin walking along +x in a loose flow of 3 people (1.2-1.9 m away,
    walking at 1 m/s roughly along +x); it takes a uniform action u in [-1, 1]^2 and moves by
    u * DT. Its next grid is seen in the frame of its new velocity u: it reveals u."""
    humans = np.zeros((n, 4, 5))
    humans[..., 4] = 0.3
    humans[:, 0, 2] = rng.uniform(0.3, 1.0, n)
    angle, dist = rng.uniform(0, 2 * np.pi, (n, 3)), rng.uniform(1.2, 1.9, (n, 3))
    humans[:, 1:, 0], humans[:, 1:, 1] = dist * np.cos(angle), dist * np.sin(angle)
    heading = rng.uniform(-0.15, 0.15, (n, 3))
    humans[:, 1:, 2], humans[:, 1:, 3] = np.cos(heading), np.sin(heading)
    u = rng.uniform(-1, 1, (n, 2))
    after = humans.copy()
    after[:, 1:, :2] += DT * humans[:, 1:, 2:4]
    after[:, 0, :2] += DT * u
    after[:, 0, 2:4] = u
    return humans, after, u


def boxed_scenes(rng, n):
    """A still human packed in by 8 still people 0.65 m around it: whatever it tries (u
    uniform in [-1, 1]^2) it cannot move, so its next grid is its grid now."""
    humans = np.zeros((n, 9, 5))
    humans[..., 4] = 0.3
    angle = rng.uniform(0, 2 * np.pi, (n, 1)) + np.arange(8) * np.pi / 4
    humans[:, 1:, 0], humans[:, 1:, 1] = 0.65 * np.cos(angle), 0.65 * np.sin(angle)
    return humans, humans.copy(), rng.uniform(-1, 1, (n, 2))


ROBOT_FAR = robot_row(10.0, 10.0, 0.0, 0.0)  # a neighbour of everyone, outside every grid


def rows(scenes):
    """(z, u, z') of human 0 through `human_transitions`, with the intended action u (a
    blocked human's recorded velocity would be 0)."""
    before, after, u = scenes
    n, h = before.shape[:2]
    robot = np.broadcast_to(ROBOT_FAR, (n, 9))
    mask = np.ones((n, h), bool)
    z, _, z_next, _ = human_transitions(robot, before, mask, robot, after, mask)
    return z[:, 0], u.astype(np.float32), z_next[:, 0]


SMALL = dict(source_hidden=128, planning_hidden=(128, 128), transition_hidden=(128, 128),
             optimizer="adam", lr_source=1e-3, lr_transition=1e-3)


def free_minus_boxed(config, steps=400, seed=0, precision="float32"):
    """Trains on 512 free and 512 boxed rows; mean estimates on fresh scenes."""
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    data = [np.concatenate(parts) for parts in zip(rows(free_scenes(rng, 512)),
                                                   rows(boxed_scenes(rng, 512)), strict=True)]
    z, u, z_next = (torch.from_numpy(a) for a in data)
    learner = EmpowermentLearner(config, precision=precision)
    for _ in range(steps):
        idx = torch.randint(0, len(z), (256,))
        learner.step(z[idx], u[idx], z_next[idx])
    mask = np.zeros(9, bool)
    mask[:4] = True
    free = free_scenes(rng, 256)[0]
    free = np.concatenate([free, np.zeros((256, 5, 5))], axis=1)  # padded to 9 rows
    scenes = np.concatenate([free, boxed_scenes(rng, 256)[0]])
    masks = np.concatenate([np.broadcast_to(mask, (256, 9)), np.ones((256, 9), bool)])
    values = per_human_empowerment(learner.nets, ROBOT_FAR, scenes, masks, samples=8)[:, 0]
    return values[:256].mean(), values[256:].mean()


@pytest.mark.parametrize("transition,precision", [("gaussian", "float32"),
                                                  ("deterministic", "float32"),
                                                  ("gaussian", "bfloat16")])
def test_free_humans_are_more_empowered_than_boxed_in_ones(transition, precision):
    """The scr_mj transition (bounded actions, an interaction layer), at smaller widths and
    with Adam 1e-3 for speed (SGD at 1e-4 would need far more steps). Seeds 0-3 give
    Gaussian: free 0.4-1.1 nats, boxed 0.00 +- 0.02; deterministic: free 2.4-3.6, boxed
    0.3-1.3 (a deterministic prediction leaks u). Trained with bfloat16 products, the
    Gaussian one separates as clearly."""
    config = EmpowermentConfig.preset("scr_mj", transition=transition, **SMALL)
    free, boxed = free_minus_boxed(config, precision=precision)
    if transition == "gaussian":
        assert free - boxed > 0.5 and abs(boxed) < 0.1, (free, boxed)
    else:
        assert free - boxed > 1.0, (free, boxed)


def test_the_separation_needs_a_transition_that_uses_u(monkeypatch):
    """The deterministic run above with a transition blind to u (z' then predicts nothing
    about u): both estimates collapse to about 0 and the acceptance test would fail."""
    forward = emp.Transition.forward
    monkeypatch.setattr(emp.Transition, "forward",
                        lambda self, u, z, frozen=False: forward(self, u * 0, z, frozen))
    config = EmpowermentConfig.preset("scr_mj", transition="deterministic", **SMALL)
    free, boxed = free_minus_boxed(config)
    assert free - boxed < 0.5 and free < 0.5, (free, boxed)


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["code", "paper"])
def test_code_and_paper_transitions_do_not_separate(preset):
    """A finding, not a wish (see the empowerment module docstring): with the transition of
    the code or of the paper, boxed-in humans get more than half a nat (code 0.8-1.8, paper
    about 2.0) and free humans at most 1 nat more (code +0.6 to +0.8, paper -0.4)."""
    free, boxed = free_minus_boxed(EmpowermentConfig.preset(preset, **SMALL))
    assert boxed > 0.5 and free - boxed < 1.0, (free, boxed)
