"""SCR's policy and learner: blended targets, four networks in a checkpoint, a training run."""

import numpy as np
import pytest
import torch

from scr_mj.policies import make_policy
from scr_mj.policies.scr import ScrPolicy
from scr_mj.policies.value import ValueConfig, ValuePolicy
from scr_mj.training.config import TrainConfig
from scr_mj.training.run import train
from scr_mj.training.scr import blend_targets


def test_blends_follow_their_equations():
    y = torch.tensor([0.5, 0.2])  # an imitation return, then r + gamma V'
    bonus = torch.tensor([2.0, 4.0])
    reward = torch.tensor([0.0, 0.1])
    boot = torch.tensor([False, True])
    torch.testing.assert_close(blend_targets(y, bonus, reward, boot, "code", 0.1),
                               0.9 * y + 0.1 * bonus)
    torch.testing.assert_close(blend_targets(y, bonus, reward, boot, "additive", 0.1),
                               y + 0.1 * bonus)
    torch.testing.assert_close(blend_targets(y, bonus, reward, boot, "additive_centered", 0.1),
                               y + 0.1 * (bonus - 3.0))
    eq7 = blend_targets(y, bonus, reward, boot, "paper_eq7", 0.25)
    # Bootstrapped: (1 - b) I + b r + gamma V' with gamma V' = y - r.
    assert float(eq7[1]) == pytest.approx(0.75 * 4.0 + 0.25 * 0.1 + (0.2 - 0.1))
    assert float(eq7[0]) == pytest.approx(0.75 * 2.0 + 0.25 * 0.5)
    with pytest.raises(ValueError, match="sum"):
        blend_targets(y, bonus, reward, boot, "sum", 0.1)


def test_scr_checkpoint_holds_all_four_networks(tmp_path):
    policy = ScrPolicy("scr", ValueConfig("sarl", with_om=True))
    path = tmp_path / "scr.pt"
    policy.save(path)
    loaded = make_policy("scr", weights=str(path))
    assert isinstance(loaded, ScrPolicy)
    for a, b in zip(policy.empowerment.state_dict().values(),
                    loaded.empowerment.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    # A plain SARL file is not an SCR policy.
    sarl = tmp_path / "sarl.pt"
    ValuePolicy("scr", ValueConfig("sarl", with_om=True)).save(sarl)
    with pytest.raises(ValueError, match="empowerment"):
        make_policy("scr", weights=str(sarl))
    with pytest.raises(ValueError, match="with_om"):
        ScrPolicy("scr", ValueConfig("sarl"))


def test_scr_trains_resumes_and_estimates_every_human(tmp_path):
    tiny = dict(policy="scr", il_episodes=4, il_epochs=1, episodes=3, batches_per_episode=2,
                batch_size=8, val_every=0, checkpoint_every=2, workers=1, capacity=500,
                torch_threads=1)
    train(TrainConfig(**dict(tiny, episodes=2)), tmp_path / "r", progress=False)
    policy = train(TrainConfig(**tiny), tmp_path / "r", resume=True, progress=False)
    assert isinstance(policy, ScrPolicy)
    from scr_mj.tasks import load

    env = load("circle_crossing", task_kwargs={"phase": "test", "case": 0})
    obs = env.reset().observation
    estimates = policy.human_empowerment(obs)
    assert estimates.shape == (5,) and np.all(np.isfinite(estimates))
    with pytest.raises(ValueError, match="scr_blend"):
        TrainConfig(policy="scr", scr_blend="mean")


def test_empowerment_overlay_grid_follows_the_humans_heading():
    from scr_mj.policies.scr import _world_grid

    presence = np.zeros(16)
    presence[3] = 1.0  # cell ix 3, iy 0: ahead (+x) and to the right (-y) in the human frame
    still = _world_grid(presence, np.array([0, 0, 0, 0, 0.3]), resolution=4)
    expected = np.zeros((4, 4))
    expected[0, 3] = 1.0  # heading 0: world frame = human frame (row 0 = lowest y)
    np.testing.assert_array_equal(still, expected)
    north = _world_grid(presence, np.array([0, 0, 0, 1.0, 0.3]), resolution=4)
    expected = np.zeros((4, 4))
    expected[3, 3] = 1.0  # walking north: ahead is +y, right is +x
    np.testing.assert_array_equal(north, expected)


def test_render_overlay_choice_is_checked(tmp_path, capsys):
    from scr_mj.cli import main

    code = main(["render", "--policy", "orca", "--overlay", "empowerment",
                 "--out", str(tmp_path / "x.mp4"), "--quiet"])
    assert code == 2
    assert "no 'empowerment' overlay" in capsys.readouterr().err


SNAPSHOT = dict(policy="scr", il_episodes=4, il_epochs=1, episodes=4, batches_per_episode=3,
                batch_size=8, val_every=0, checkpoint_every=2, workers=1, capacity=500,
                torch_threads=1, scr_bonus="snapshot", empowerment_every=2, bonus_refresh=4)


@pytest.mark.parametrize("precision", ["float32", "bfloat16"])
def test_faster_schedule_resumes_to_the_same_weights(tmp_path, precision):
    settings = dict(SNAPSHOT, empowerment_precision=precision)
    whole = train(TrainConfig(**settings), tmp_path / "whole", progress=False)
    train(TrainConfig(**dict(settings, episodes=2)), tmp_path / "parts", progress=False)
    parts = train(TrainConfig(**settings), tmp_path / "parts", resume=True, progress=False)
    for a, b in zip([*whole.net.parameters(), *whole.empowerment.parameters()],
                    [*parts.net.parameters(), *parts.empowerment.parameters()], strict=True):
        assert torch.equal(a, b)


def test_faster_schedule_steps_empowerment_every_k_and_caches_the_snapshot_bonus(tmp_path):
    from scr_mj.training.run import TrainingRun

    run = TrainingRun(TrainConfig(**dict(SNAPSHOT, episodes=0, il_epochs=0)), tmp_path,
                      progress=False)
    run._demonstrations()
    learner = run.learner
    learner.set_learning_rate(1e-3)
    changed = []
    for _ in range(5):
        before = [p.clone() for p in learner.empowerment.nets.parameters()]
        learner.step(learner.memory.sample(8, learner.rng))
        changed.append(not all(torch.equal(a, b) for a, b in
                               zip(before, learner.empowerment.nets.parameters(),
                                   strict=True)))
    assert changed == [True, False, True, False, True]
    # Steps 0 and 4 took snapshots: the snapshot holds the networks as they were at step 4.
    assert learner.snapshot_version == 2
    idx = np.arange(len(learner.memory))
    cached = learner._bonus.get(idx)
    assert np.array_equal(cached, learner._bonus.get(idx))  # served from the cache
    learner._bonus.invalidate()
    assert np.array_equal(cached, learner._bonus.get(idx))  # same draws when recomputed
    learner.take_snapshot()  # new networks, new values
    assert not np.array_equal(cached, learner._bonus.get(idx))
    with pytest.raises(ValueError, match="scr_bonus"):
        TrainConfig(policy="scr", scr_bonus="fresh")
    with pytest.raises(ValueError, match="empowerment_every"):
        TrainConfig(policy="scr", empowerment_every=0)
    with pytest.raises(ValueError, match="'half'"):
        TrainConfig(policy="scr", empowerment_precision="half")
