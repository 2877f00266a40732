"""Residual policy learning's two DDPG options: a zero actor output and a critic-only warm-up."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from learning_helpers import use_autograd

from learning.agents.ddpg import DDPG
from learning.agents.ddpg_config import DDPGConfig
from learning.agents.heads import HeadsDDPG
from sim.errors import ConfigError

torch.set_num_threads(1)

SMALL = {"actor_hidden": (16, 16), "critic_hidden": (16, 16), "learning_starts": 8, "batch_size": 16}


def _agent(seed: int = 0, **kw) -> DDPG:
    torch.manual_seed(seed)
    return DDPG(3, 3, 0.1, DDPGConfig(**{**SMALL, **kw}), rng=np.random.default_rng(seed))


def _fill(agent: DDPG | HeadsDDPG, n: int = 64, seed: int = 0) -> None:
    """``n`` random transitions in ``agent``'s buffer."""
    rng = np.random.default_rng(seed)
    obs, next_obs = rng.normal(size=(2, n, 3)).astype(np.float32)
    actions = rng.uniform(-0.1, 0.1, size=(n, 3)).astype(np.float32)
    rewards = rng.normal(size=n).astype(np.float32)
    agent.store(obs, actions, rewards, next_obs, np.full(n, 0.9, np.float32))


def _clone(params) -> list[torch.Tensor]:
    return [p.detach().clone() for p in params]


def _equal(params, before: list[torch.Tensor]) -> bool:
    return all(torch.equal(p, q) for p, q in zip(params, before, strict=True))


def _adam_steps(agent: DDPG) -> tuple[set[float], set[float]]:
    """The actor's and the critic's Adam step counts (one optimiser, two groups)."""
    (opt,) = agent.optimizers
    actor, critic = (
        {float(opt.state[p]["step"]) for p in g["params"] if p in opt.state} for g in opt.param_groups
    )
    return actor, critic


@pytest.mark.parametrize("kw", [{}, {"normalize_obs": True}, {"actor_hidden": ()}, {"preact_penalty": 1e-3}])
def test_zero_actor_output_starts_at_the_zero_action(kw):
    a = _agent(1, zero_actor_output=True, epsilon=0.0, **kw)
    obs = np.random.default_rng(2).normal(size=(20, 3)).astype(np.float32) * 5
    assert np.array_equal(a.act(obs), np.zeros((20, 3), np.float32))
    assert all(np.array_equal(a.explore(o), np.zeros(3, np.float32)) for o in obs[:5])
    with torch.no_grad():
        assert torch.equal(a.actor(torch.from_numpy(obs)), torch.zeros(20, 3))
    # The zeros are in the flat tensor the optimiser steps (the parameters are views of it), and the
    # actor target is a copy of the actor.
    last = a.actor.net.flat_params()[-2:]
    size = sum(p.numel() for p in last)
    assert all(p.untyped_storage().data_ptr() == a._params.untyped_storage().data_ptr() for p in last)
    assert torch.equal(a._params[a._actor_size - size : a._actor_size], torch.zeros(size))
    assert torch.equal(a._target_params[: a._actor_size], a._params[: a._actor_size])
    assert _equal(a.actor_target.parameters(), _clone(a.actor.parameters()))
    # Only the output layer is zeroed: the hidden layers and the critic are those of the default init.
    b = _agent(1, epsilon=0.0, **kw)
    assert not torch.equal(a._params[: a._actor_size], b._params[: b._actor_size])
    assert torch.equal(a._params[: a._actor_size - size], b._params[: b._actor_size - size])
    assert torch.equal(a._params[a._actor_size :], b._params[b._actor_size :])


def test_zero_actor_output_zeroes_every_head():
    heads = HeadsDDPG(
        3, 3, 0.1, DDPGConfig(**SMALL, heads=2, zero_actor_output=True), np.random.default_rng(0)
    )
    obs = np.random.default_rng(1).normal(size=(8, 3)).astype(np.float32)
    assert all(np.array_equal(h.act(obs), np.zeros((8, 3), np.float32)) for h in heads.heads)


@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"zero_actor_output": True},
        {"actor_lr": 3e-4},  # two learning rates: one Adam kernel call per group
        {"preact_penalty": 0.1, "normalize_obs": True},
        {"actor_optimizer": "adadelta"},
        {"actor_optimizer": "adadelta", "actor_output": "layernorm"},  # the authors' actor
        {"critic_layernorm": True, "buffer_epochs": 1.0},  # buffer passes, partial minibatches
    ],
)
def test_critic_warmup_trains_only_the_critic_then_both(kw):
    n = 8
    a = _agent(2, critic_warmup=n, **kw)
    _fill(a)
    actor0, critic0 = _clone(a.actor.parameters()), _clone(a.critic.parameters())
    target0 = _clone(a.actor_target.parameters())
    while a.gradient_steps < n:
        a._train(1 if kw.get("buffer_epochs", 0) == 0 else None)
    assert a.gradient_steps == n  # 64 rows in minibatches of 16: 4 per pass
    assert _equal(a.actor.parameters(), actor0)  # bit for bit
    assert _equal(a.actor_target.parameters(), target0)  # lerp towards an equal actor
    assert not _equal(a.critic.parameters(), critic0)
    if a.config.actor_optimizer == "adam":  # a fresh Adam for the actor, the critic's counting on
        assert _adam_steps(a) == ({0.0}, {float(n)})
    else:  # Adadelta's state is still zero
        state = a.optimizers[0].state
        assert all(float(state[p][k].abs().max()) == 0 for p in state for k in ("square_avg", "acc_delta"))
    a._train(1 if kw.get("buffer_epochs", 0) == 0 else None)
    assert not _equal(a.actor.parameters(), actor0)
    if a.config.actor_optimizer == "adam":
        steps = a.gradient_steps - n
        assert _adam_steps(a) == ({float(steps)}, {float(a.gradient_steps)})


def test_critic_warmup_restarts_the_actor_where_adam_steps_itself():
    """Where FlatAdam's kernel does not apply (e.g. on MPS) torch's Adam.step() steps: the warm-up
    drops the actor's state, which Adam then starts afresh."""
    a = _agent(8, critic_warmup=4)
    a._flat_adams[0].fast = False
    _fill(a)
    actor0 = _clone(a.actor.parameters())
    a._train(4)
    assert _equal(a.actor.parameters(), actor0) and _adam_steps(a) == (set(), {4.0})
    a._train(2)
    assert not _equal(a.actor.parameters(), actor0) and _adam_steps(a) == ({2.0}, {6.0})


def test_after_the_warmup_adam_steps_each_net_with_its_own_count():
    """After the warm-up the actor's and the critic's Adam step counts differ: the one-kernel step of
    both nets (equal learning rates) must not take the actor's count for the critic. Reference: torch's
    Adam.step() through autograd from the same checkpoint, which counts per parameter."""
    a = _agent(3, critic_warmup=20)
    _fill(a)
    a._train(25)
    assert _adam_steps(a) == ({5.0}, {25.0})
    ref = use_autograd(_agent(4, critic_warmup=20))
    ref.load_state_dict(a.state_dict())
    for _ in range(3):
        a._train(4)
        ref._train(4)
    assert a.gradient_steps == ref.gradient_steps == 37
    for p, q in zip([*a._online, *a._target], [*ref._online, *ref._target], strict=True):
        torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-6)


def test_a_checkpoint_inside_the_warmup_continues_it():
    a = _agent(5, critic_warmup=10)
    _fill(a)
    actor0 = _clone(a.actor.parameters())
    a._train(4)
    st = a.state_dict()
    assert st["gradient_steps"] == 4
    b = _agent(6, critic_warmup=10)
    b.load_state_dict(st)
    assert b.gradient_steps == 4
    for agent in (a, b):
        agent._train(6)
        assert agent.gradient_steps == 10 and _equal(agent.actor.parameters(), actor0)
        agent._train(3)
        assert not _equal(agent.actor.parameters(), actor0)
    assert torch.equal(b._params, a._params) and torch.equal(b._target_params, a._target_params)


def test_critic_warmup_counts_each_heads_own_steps():
    heads = HeadsDDPG(3, 3, 0.1, DDPGConfig(**SMALL, heads=2, critic_warmup=6), np.random.default_rng(0))
    _fill(heads)
    actors0 = [_clone(h.actor.parameters()) for h in heads.heads]
    heads.update(6)  # updates_per_transition 1: 6 steps per head
    assert [h.gradient_steps for h in heads.heads] == [6, 6]
    assert all(_equal(h.actor.parameters(), a0) for h, a0 in zip(heads.heads, actors0, strict=True))
    heads.update(1)
    assert not any(_equal(h.actor.parameters(), a0) for h, a0 in zip(heads.heads, actors0, strict=True))


@pytest.mark.parametrize("bad", [-1, 2.5, True])
def test_validation_refuses_a_bad_critic_warmup(bad):
    with pytest.raises(
        ConfigError, match=r"ddpg\.critic_warmup \(--ddpg\.critic-warmup\): expected an integer"
    ):
        DDPGConfig(critic_warmup=bad).validate()


def test_validation_refuses_a_zero_layernorm_actor_output():
    with pytest.raises(ConfigError, match=r"ddpg\.zero_actor_output .*needs actor_output tanh"):
        DDPGConfig(zero_actor_output=True, actor_output="layernorm").validate()
    DDPGConfig(zero_actor_output=True, critic_warmup=100).validate()
    DDPGConfig.authors(critic_warmup=100).validate()  # Adadelta keeps a zero-gradient actor still


def test_defaults_leave_the_update_as_it_was():
    c = DDPGConfig()
    assert (c.zero_actor_output, c.critic_warmup) == (False, 0)
    for preset in (DDPGConfig.paper(), DDPGConfig.universal(), DDPGConfig.authors()):
        assert (preset.zero_actor_output, preset.critic_warmup) == (False, 0)
    a = _agent(7)
    assert float(a.actor.net.flat_params()[-1].detach().abs().sum()) > 0  # the default initialisation
    _fill(a)
    actor0 = _clone(a.actor.parameters())
    a._train(1)
    assert a.gradient_steps == 1 and not _equal(a.actor.parameters(), actor0)
    assert _adam_steps(a) == ({1.0}, {1.0}) and a._flat_adams[0]._steps_agree  # still one Adam kernel call
