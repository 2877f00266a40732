"""Resets (``--ddpg.reset-every N``): fresh weights on the kept buffer, one head at a time with heads."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from point_env import PointReachEnv, train_and_act

from learning import checkpoint
from learning.ddpg import DDPG
from learning.ddpg_config import DDPGConfig
from learning.heads import HeadsDDPG
from sim.errors import ConfigError

torch.set_num_threads(1)


def _make(seed: int = 0, heads: int = 1, **kw) -> DDPG | HeadsDDPG:
    torch.manual_seed(seed)
    cfg = DDPGConfig(heads=heads, **{"learning_starts": 8, "batch_size": 16, **kw})
    return (HeadsDDPG if heads > 1 else DDPG)(3, 3, 0.1, cfg, rng=np.random.default_rng(seed))


def _weights(agent: DDPG) -> list[torch.Tensor]:
    nets = [agent.actor, agent.critic, agent.actor_target, agent.critic_target]
    return [p.detach().clone() for net in nets for p in net.parameters()]


def _trained(seed: int, **kw) -> DDPG:
    agent = _make(seed, **kw)
    assert isinstance(agent, DDPG)
    env = PointReachEnv()
    env.reset(seed=seed)
    train_and_act(agent, env, 3)
    return agent


def test_a_reset_gives_fresh_weights_fresh_optimiser_state_and_keeps_the_buffer():
    a = _trained(1)
    rows, trained = len(a.buffer), _weights(a)
    a.reset()
    fresh = _weights(a)
    n = len(fresh) // 4
    assert all(not torch.equal(p, q) for p, q in zip(fresh[:n], trained[:n], strict=True))
    # The targets are the new online networks.
    for p, q in zip(fresh[: 2 * n], fresh[2 * n :], strict=True):
        assert torch.equal(p, q)
    # Fresh weights are initial weights: as large as a new agent's, not the trained ones moved a little.
    new = _make(5)
    assert isinstance(new, DDPG)
    w0, w_new = a.actor.net.layers[0].weight.detach(), new.actor.net.layers[0].weight.detach()
    assert abs(float(w0.abs().max()) - float(w_new.abs().max())) < 0.1 * float(w_new.abs().max())
    assert len(a.buffer) == rows  # the data stays
    for fa in a._flat_adams:  # the optimiser starts again: no moments, no steps
        assert not fa._exp_avg.any() and not fa._exp_avg_sq.any() and not fa._steps.any()
    # The weights come from the agent's generator: the same agent state gives the same reset.
    b = _trained(1)
    b.reset()
    for p, q in zip(_weights(b), fresh, strict=True):
        assert torch.equal(p, q)
    # ... and the global torch generator is left as it was.
    state = torch.get_rng_state()
    a.reset()
    assert torch.equal(torch.get_rng_state(), state)
    # The fast update still trains the reset networks: they remain views of its flat tensors.
    assert a._work is not None
    w = a.actor.net.layers[0].weight
    assert w.untyped_storage().data_ptr() == a._params.untyped_storage().data_ptr()
    before = w.detach().clone()
    assert a.train_steps(20) and not torch.equal(w.detach(), before)


def test_reset_every_resets_on_schedule_and_retrains_on_the_buffer():
    a = _make(2, reset_every=2, reset_updates=40)
    plain = _make(2)
    env_a, env_p = PointReachEnv(), PointReachEnv()
    env_a.reset(seed=0)
    env_p.reset(seed=0)
    train_and_act(a, env_a, 1)
    train_and_act(plain, env_p, 1)
    assert a.gradient_steps == plain.gradient_steps  # no reset after the first update
    from learning.training import collect_rollout

    r = collect_rollout(env_a, a, 15)
    a.observe_rollout(r)
    stats = a.update(len(r["rewards"]))
    assert stats["reset"] == 1.0
    assert a.gradient_steps == plain.gradient_steps + 15 + 40  # the update's steps, then the reset's
    r = collect_rollout(env_a, a, 15)
    a.observe_rollout(r)
    assert "reset" not in a.update(len(r["rewards"]))


def test_heads_reset_one_head_at_a_time_never_the_tested_one():
    a = _make(3, heads=3, reset_every=1, reset_updates=20)
    assert isinstance(a, HeadsDDPG)
    env = PointReachEnv()
    env.reset(seed=0)
    from learning.training import collect_rollout

    for k in range(9):
        r = collect_rollout(env, a, 15)
        a.observe_rollout(r)
        tested = a.tested
        before = [h.gradient_steps for h in a.heads]
        stats = a.update(len(r["rewards"]))
        head = int(stats["reset"])
        turn = k % 3  # the heads in turn, skipping the tested one
        assert head == (turn if turn != tested else (turn + 1) % 3) and head != tested
        steps = [h.gradient_steps - b for h, b in zip(a.heads, before, strict=True)]
        assert steps == [15 + (20 if i == head else 0) for i in range(3)]


@pytest.mark.parametrize("heads", [1, 3])
def test_reset_checkpoint_round_trip_continues_identically(tmp_path, heads):
    a, env = _make(1, heads=heads, reset_every=3, reset_updates=30), PointReachEnv()
    env.reset(seed=3)
    train_and_act(a, env, 2)
    checkpoint.save(tmp_path / "ck.pt", {"algo": a.state_dict(), "loop": {}})
    env_state = env.np_random.bit_generator.state
    ref = train_and_act(a, env, 4)  # a reset at the third update, after the checkpoint
    b = _make(99, heads=heads, reset_every=3, reset_updates=30)
    b.load_state_dict(checkpoint.load(tmp_path / "ck.pt")["algo"])
    env.np_random.bit_generator.state = env_state
    np.testing.assert_array_equal(train_and_act(b, env, 4), ref)


def test_reset_options_are_checked():
    with pytest.raises(ConfigError, match=r"reset_every \(--ddpg.reset-every\): a reset's gradient steps"):
        DDPGConfig(reset_every=10, buffer_epochs=1.0).validate()
    with pytest.raises(ConfigError, match="reset_updates"):
        DDPGConfig(reset_every=10, reset_updates=-1).validate()
    with pytest.raises(ConfigError, match="reset_every"):
        DDPGConfig(reset_every=-2).validate()


def test_shrink_and_perturb_mixes_the_old_weights_with_fresh_ones():
    a, b = _trained(4), _trained(4, reset_shrink=0.75)
    old = b._params.clone()
    a.reset()  # a full reset draws the same fresh weights from the same generator state
    b.reset()  # the config's shrink
    torch.testing.assert_close(b._params, 0.75 * old + 0.25 * a._params)
    for p, q in zip(b.actor.parameters(), b.actor_target.parameters(), strict=True):
        assert torch.equal(p, q)
