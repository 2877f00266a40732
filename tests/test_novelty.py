"""Count-based novelty (``--ddpg.novelty``): visit counts of stored next states, a bonus for the
exploring heads, tests among the other heads."""

from __future__ import annotations

import typing

import numpy as np
import pytest
import torch
from point_env import PointReachEnv, train_and_act

from learning import checkpoint
from learning.ddpg_config import DDPGConfig
from learning.heads import HeadsDDPG
from learning.novelty import VisitCounts
from learning.training import collect_rollout
from sim.errors import ConfigError

torch.set_num_threads(1)


def _heads(seed: int = 0, **kw) -> HeadsDDPG:
    torch.manual_seed(seed)
    values = {"heads": 3, "novelty": 1.0, "novelty_of": "state", "learning_starts": 8, "batch_size": 16, **kw}
    return HeadsDDPG(3, 3, 0.1, DDPGConfig(**values), rng=np.random.default_rng(seed))


def test_visit_counts_count_cells_of_the_next_states_and_the_bonus_falls_with_visits():
    counts = VisitCounts(capacity=8, cell=0.1, columns=slice(1, 3))
    # Column 0 is not counted: rows 0 and 1 share a cell, row 2 is in another (y 0.25 -> cell 2).
    states = np.array([[5.0, 0.01, 0.02], [-3.0, 0.09, 0.05], [0.0, 0.25, 0.05]])
    counts.add(states, np.array([0, 1, 2]))
    assert len(counts) == 2
    np.testing.assert_allclose(counts.bonus(np.array([0, 1, 2, 3])), [2**-0.5, 2**-0.5, 1.0, 0.0])
    counts.add(states[2:], np.array([3]))  # the same cell again: both of its rows' bonus falls
    np.testing.assert_allclose(counts.bonus(np.array([2, 3])), [2**-0.5, 2**-0.5])
    # Negative coordinates have their own cells (floor, not truncation towards 0).
    counts.add(np.array([[0.0, -0.01, 0.02]]), np.array([4]))
    assert len(counts) == 3
    # State round trip.
    again = VisitCounts(capacity=8, cell=0.1, columns=slice(1, 3))
    again.load_state(counts.state())
    idx = np.arange(8)
    np.testing.assert_array_equal(again.bonus(idx), counts.bonus(idx))
    again.add(states[:1], np.array([5]))
    counts.add(states[:1], np.array([5]))
    np.testing.assert_array_equal(again.bonus(idx), counts.bonus(idx))
    with pytest.raises(ConfigError, match="cells of 0.1"):
        VisitCounts(capacity=8, cell=0.2).load_state(counts.state())


def test_only_the_novelty_heads_train_on_the_bonus_and_the_tests_never_use_them():
    a = _heads(1, novelty_heads=1)
    env = PointReachEnv()
    env.reset(seed=0)
    train_and_act(a, env, 3)
    assert a.novelty is not None and len(a.novelty) > 1
    assert a.heads[-1].novelty is a.novelty and a.heads[-1].novelty_scale == 1.0
    idx = np.arange(len(a.buffer))
    for h in a.heads[:-1]:
        assert h._novelty_bonus(idx) is None
    bonus = a.heads[-1]._novelty_bonus(idx)
    assert bonus is not None and bool((bonus > 0).all())
    np.testing.assert_allclose(bonus.numpy(), a.novelty.bonus(idx))
    # A novelty head whose critic values the start highest is still not the tested head.
    a.heads[-1].value = lambda obs: 1e9  # type: ignore[method-assign]
    r = collect_rollout(env, a, 15)
    a.observe_rollout(r)
    assert a.update(len(r["rewards"]))["head"] in (0.0, 1.0)
    assert a.tested != 2


def test_the_bonus_enters_the_td_target_in_the_fast_and_the_autograd_update():
    """One minibatch step of the novelty head equals a plain head's step on rewards plus the bonus."""
    a = _heads(2, heads=2)
    env = PointReachEnv()
    env.reset(seed=0)
    a.observe_rollout(collect_rollout(env, a, 20))
    head = a.heads[-1]
    idx = np.arange(16)
    for fast in (True, False):
        step = head._gradient_step if fast else head._gradient_step_autograd
        plain = _heads(2, heads=2, novelty=0.0)
        plain.heads[-1].load_state_dict(head.state_dict())
        plain_head = plain.heads[-1]
        plain_head.buffer.data[:] = head.buffer.data
        plain_head.buffer.size = head.buffer.size
        reward_col = 3 + 3  # [s | a | r | ...] with 3-D states and actions
        plain_head.buffer.data[idx, reward_col] += head.novelty_scale * a.novelty.bonus(idx)
        state = [p.clone() for p in head._online]
        step(idx, soft_update=True)
        (plain_head._gradient_step if fast else plain_head._gradient_step_autograd)(idx, soft_update=True)
        for p, q in zip(head._online, plain_head._online, strict=True):
            torch.testing.assert_close(p, q, rtol=1e-5, atol=1e-6)
        with torch.no_grad():  # back to where it was, for the other path
            for p, s in zip(head._online, state, strict=True):
                p.copy_(s)
    # The buffer itself keeps the reward: the bonus is added to the minibatch only.
    assert not np.allclose(a.buffer.data[idx, 6], plain_head.buffer.data[idx, 6])


def test_novelty_checkpoints_resume_the_counts_and_refuse_a_mismatch(tmp_path):
    a = _heads(3)
    env = PointReachEnv()
    env.reset(seed=0)
    train_and_act(a, env, 2)
    path = checkpoint.save(tmp_path / "agent.pt", {"algo": a.state_dict(), "loop": {}})
    b = _heads(3)
    b.load_state_dict(checkpoint.load(path)["algo"])
    assert b.novelty is not None and a.novelty is not None
    idx = np.arange(len(a.buffer))
    np.testing.assert_array_equal(b.novelty.bonus(idx), a.novelty.bonus(idx))
    with pytest.raises(ConfigError, match="without novelty"):
        c = _heads(3)
        st = a.state_dict()
        del st["novelty"]
        c.load_state_dict(st)


def test_novelty_options_are_validated():
    with pytest.raises(ConfigError, match="novelty_heads 1 needs heads > 1"):
        DDPGConfig(novelty=1.0).validate()
    with pytest.raises(ConfigError, match="needs heads > 3"):
        DDPGConfig(heads=3, novelty=1.0, novelty_heads=3).validate()
    with pytest.raises(ConfigError, match="novelty"):
        DDPGConfig(heads=3, novelty=-1.0).validate()
    DDPGConfig(heads=3, novelty=1.0, novelty_heads=2).validate()
    # The object's position is not in a 3-D point observation.
    with pytest.raises(ConfigError, match="use novelty_of state"):
        _heads(0, novelty_of="object")
    with pytest.raises(ConfigError, match="novelty_of positions counts columns 0-5"):
        _heads(0, novelty_of="positions")


def test_novelty_of_names_the_counted_columns_of_the_state_layout():
    from learning.heads import NOVELTY_COLUMNS
    from sim.layout import PUSH_LAYOUT

    names = {k: PUSH_LAYOUT if v is None else PUSH_LAYOUT[v] for k, v in NOVELTY_COLUMNS.items()}
    assert names["object"] == ("obj_x", "obj_y", "obj_z")
    assert names["positions"] == ("ee_x", "ee_y", "ee_z", "obj_x", "obj_y", "obj_z")
    assert names["state"] == PUSH_LAYOUT
    # Every choice of the option has its columns.
    choices = typing.get_args(typing.get_type_hints(DDPGConfig)["novelty_of"])
    assert set(NOVELTY_COLUMNS) == set(choices)


def test_a_handoff_rollout_returns_with_the_tested_head_then_explores_with_the_novelty_head():
    """novelty_handoff: a novelty head's rollout follows the tested head up to its handoff step."""
    a = _heads(4, novelty_handoff=5, epsilon=0.0)
    env = PointReachEnv()
    env.reset(seed=0)
    handoffs = []
    for _ in range(12):  # enough rollouts for the novelty head to explore some of them
        r = collect_rollout(env, a, 10)
        a.observe_rollout(r)
        stats = a.update(len(r["rewards"]))
        if stats:
            handoffs.append(stats["handoff"])
        assert (a.handoff is None) == (a.explorer < a.exploiting)
        if a.handoff is not None:
            assert 0 <= a.handoff <= 5
    assert -1.0 in handoffs and any(h >= 0 for h in handoffs)
    # Force a novelty rollout with its handoff at step 3: greedy (epsilon 0) actions of the tested head
    # for steps 0-2, of the novelty head from step 3 on, and the count starts again with each rollout.
    a.explorer, a.handoff = a.exploiting, 3
    obs = np.array([0.05, -0.02, 0.01], dtype=np.float32)
    tested, novel = a.heads[a.tested].act(obs), a.heads[a.exploiting].act(obs)
    assert not np.allclose(tested, novel)
    for step in range(6):
        np.testing.assert_allclose(a.explore(obs), tested if step < 3 else novel)
    a.observe_rollout(collect_rollout(env, a, 4))
    np.testing.assert_allclose(a.explore(obs), tested)
    # A checkpoint keeps the next rollout's handoff.
    b = _heads(4, novelty_handoff=5, epsilon=0.0)
    b.load_state_dict(a.state_dict())
    assert b.handoff == 3


def test_the_novelty_heads_take_their_own_gradient_steps_per_transition():
    a = _heads(5, updates_per_transition=2.0, novelty_updates_per_transition=0.5)
    assert [h.config.updates_per_transition for h in a.heads] == [2.0, 2.0, 0.5]
    env = PointReachEnv()
    env.reset(seed=0)
    a.observe_rollout(collect_rollout(env, a, 20))
    a.update(20)
    assert [h.gradient_steps for h in a.heads] == [40, 40, 10]
    # Without the option every head takes updates_per_transition.
    assert {h.config.updates_per_transition for h in _heads(5, updates_per_transition=2.0).heads} == {2.0}


def test_the_novelty_heads_options_need_novelty():
    with pytest.raises(ConfigError, match="novelty_handoff 10 needs novelty > 0"):
        DDPGConfig(heads=3, novelty_handoff=10).validate()
    with pytest.raises(ConfigError, match="novelty_updates_per_transition 1.0 needs novelty > 0"):
        DDPGConfig(heads=3, novelty_updates_per_transition=1.0).validate()
    with pytest.raises(ConfigError, match="novelty_handoff"):
        DDPGConfig(heads=3, novelty=1.0, novelty_handoff=-1).validate()
    DDPGConfig(heads=3, novelty=1.0, novelty_handoff=10, novelty_updates_per_transition=1.0).validate()
