"""Goal replay (``--ddpg.goal-replay``): a fixed share of every minibatch from the rows of training
rollouts that reached the goal region."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from learning.agents.ddpg import DDPG
from learning.agents.ddpg_config import DDPGConfig
from learning.agents.heads import HeadsDDPG
from learning.runs import checkpoint
from sim.errors import ConfigError

torch.set_num_threads(1)


def _rollout(n: int, start: float, reached: bool) -> dict:
    """A made-up rollout of ``n`` 3-D steps whose observations start at ``start`` (to tell rows apart)."""
    obs = (start + np.arange(n, dtype=np.float32))[:, None].repeat(3, axis=1) / 100
    return {
        "obs": obs,
        "actions": np.zeros((n, 3), dtype=np.float32),
        "rewards": np.full(n, 0.1, dtype=np.float32),
        "next_obs": obs + 0.01,
        "terminated": np.zeros(n, dtype=np.float32),
        "sparse_return": 2.0 if reached else 0.0,
    }


def _config(**kw) -> DDPGConfig:
    values = {"goal_replay": 0.25, "learning_starts": 4, "batch_size": 8, "buffer_size": 30, **kw}
    return DDPGConfig(**values)


def test_goal_rows_are_the_rows_of_goal_rollouts_until_overwritten():
    a = DDPG(3, 3, 0.1, _config(), rng=np.random.default_rng(0))
    a.observe_rollout(_rollout(10, 0, reached=False))
    a.observe_rollout(_rollout(10, 10, reached=True))
    assert a.goal_rows is not None
    np.testing.assert_array_equal(np.flatnonzero(a.goal_rows), np.arange(10, 20))
    # The ring buffer wraps: the next 15 rows overwrite 20-29 and 0-4, and rows 0-4 are not goal rows.
    a.observe_rollout(_rollout(15, 20, reached=False))
    np.testing.assert_array_equal(np.flatnonzero(a.goal_rows), np.arange(10, 20))
    a.observe_rollout(_rollout(8, 35, reached=False))  # rows 5-12: goal rows 10-12 are gone
    np.testing.assert_array_equal(np.flatnonzero(a.goal_rows), np.arange(13, 20))


def test_every_minibatch_starts_with_its_share_of_goal_rows_and_is_uniform_without_them():
    a = DDPG(3, 3, 0.1, _config(buffer_size=100), rng=np.random.default_rng(1))
    a.observe_rollout(_rollout(40, 0, reached=False))
    idx = np.random.default_rng(0).integers(0, 40, size=(50, 8))
    before = idx.copy()
    a._mix_goal_rows(idx)  # no goal rows yet: nothing changes
    np.testing.assert_array_equal(idx, before)
    a.observe_rollout(_rollout(5, 40, reached=True))
    a._mix_goal_rows(idx)
    assert ((idx[:, :2] >= 40) & (idx[:, :2] < 45)).all()  # 0.25 x 8 = 2 goal rows per minibatch
    np.testing.assert_array_equal(idx[:, 2:], before[:, 2:])
    assert len(np.unique(idx[:, :2])) > 1
    # An update trains on them.
    stats = a.update(5)
    assert np.isfinite(stats["critic_loss"])


def test_heads_share_the_goal_rows_draw_them_within_their_masks_and_checkpoint_them(tmp_path):
    cfg = _config(heads=3, bootstrap_p=0.5, buffer_size=100)
    a = HeadsDDPG(3, 3, 0.1, cfg, rng=np.random.default_rng(2))
    a.observe_rollout(_rollout(20, 0, reached=False))
    a.observe_rollout(_rollout(20, 20, reached=True))
    assert all(h.goal_rows is a.heads[0].goal_rows for h in a.heads)
    for h in a.heads:
        assert h.sample_mask is not None
        idx = np.zeros((30, 8), dtype=np.int64)
        h._mix_goal_rows(idx)
        mine = np.flatnonzero(h.sample_mask[20:40]) + 20
        assert np.isin(idx[:, :2], mine).all()
    path = checkpoint.save(tmp_path / "agent.pt", {"algo": a.state_dict(), "loop": {}})
    b = HeadsDDPG(3, 3, 0.1, cfg, rng=np.random.default_rng(3))
    b.load_state_dict(checkpoint.load(path)["algo"])
    assert b.heads[0].goal_rows is not None and a.heads[0].goal_rows is not None
    np.testing.assert_array_equal(b.heads[0].goal_rows, a.heads[0].goal_rows)
    assert all(h.goal_rows is b.heads[0].goal_rows for h in b.heads)
    st = a.state_dict()
    del st["goal_rows"]
    with pytest.raises(ConfigError, match="without goal replay"):
        HeadsDDPG(3, 3, 0.1, cfg, rng=np.random.default_rng(3)).load_state_dict(st)


def test_goal_replay_is_validated():
    with pytest.raises(ConfigError, match="goal_replay"):
        DDPGConfig(goal_replay=1.5).validate()
    with pytest.raises(ConfigError, match="set buffer_epochs to 0"):
        DDPGConfig(goal_replay=0.25, buffer_epochs=2.0).validate()
    DDPGConfig(goal_replay=0.25).validate()
