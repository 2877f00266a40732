"""DDPG: it learns a small task, explores as configured, and its hand-written update is autograd's."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch
from learning_helpers import use_autograd
from point_env import PointReachEnv, train_point_reaching

from learning.agents.ddpg import DDPG
from learning.agents.ddpg_config import AUTHORS_ACTOR, DDPGConfig
from learning.runs.training import collect_rollout

torch.set_num_threads(1)


def _agent(seed: int = 0, **kw) -> DDPG:
    torch.manual_seed(seed)
    return DDPG(3, 3, 0.1, DDPGConfig(**kw), rng=np.random.default_rng(seed))


def test_ddpg_learns_point_reaching_to_consistent_success():
    result = train_point_reaching(_agent(0))
    assert result.rollouts_to_success is not None, [h.d_a for h in result.history]
    assert result.history[-1].d_a < 0.1
    assert result.rollouts == result.rollouts_to_success  # training halted at success
    assert result.history[0].d_a > 0.3  # the untrained agent does not reach the goal


def test_epsilon_one_acts_uniformly_within_the_scaled_bounds():
    a = _agent(epsilon=1.0, random_action_scale=0.5)
    acts = np.array([a.explore(np.zeros(3, np.float32)) for _ in range(500)])
    assert np.abs(acts).max() <= 0.05 + 1e-7
    assert acts.std(axis=0).min() > 0.02  # uniform on [-0.05, 0.05]: std 0.029


def test_epsilon_zero_explores_with_the_actor():
    a = _agent(epsilon=0.0)
    o = np.array([0.1, -0.2, 0.3], np.float32)
    np.testing.assert_allclose(a.explore(o), a.act(o), atol=1e-7)
    with torch.no_grad():
        np.testing.assert_allclose(a.act(o), a.actor(torch.as_tensor(o)).numpy(), atol=1e-6)


def test_updates_per_transition_sets_the_gradient_steps():
    a = _agent(updates_per_transition=2.0, learning_starts=10, batch_size=8)
    env = PointReachEnv()
    env.reset(seed=0)
    r = collect_rollout(env, a, 20)
    a.observe_rollout(r)
    a.update(len(r["rewards"]))
    assert a.gradient_steps == 2 * len(r["rewards"])


def test_authors_preset_is_reachable():
    c = DDPGConfig.authors()
    assert (c.epsilon, c.tau, c.buffer_size, c.batch_size, c.buffer_epochs) == (0.8, 0.1, 30000, 32, 10.0)
    a = DDPG(10, 3, 0.1, c, rng=np.random.default_rng(0))
    assert len(a.actor.net.layers) == len(AUTHORS_ACTOR) + 1
    env_obs = np.zeros(10, np.float32)
    assert np.abs(a.act(env_obs)).max() <= 0.1 + 1e-7


def test_optimiser_state_is_torch_adams_of_plain_tensors():
    """The flat parameter layout keeps torch's per-parameter Adam state: tensors only, readable with
    weights_only=True, one entry per parameter, its moments shaped like the parameter."""
    a, env = _agent(1, learning_starts=8, batch_size=8), PointReachEnv()
    env.reset(seed=0)
    r = collect_rollout(env, a, 15)
    a.observe_rollout(r)
    a.update(len(r["rewards"]))
    assert all(f.fast for f in a._flat_adams)  # the one-kernel step, not Adam.step()
    buf = io.BytesIO()
    torch.save(a.state_dict()["optimizers"], buf)
    buf.seek(0)
    (adam,) = torch.load(buf, weights_only=True)
    params = [p for g in a.optimizers[0].param_groups for p in g["params"]]
    assert len(adam["state"]) == len(params) == len(a._online)
    for p, st in zip(params, adam["state"].values(), strict=True):
        assert st["exp_avg"].shape == st["exp_avg_sq"].shape == p.shape
        assert float(st["step"]) == a.gradient_steps


@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"normalize_obs": True, "actor_hidden": (16, 8, 4)},
        {"actor_optimizer": "adadelta", "buffer_epochs": 1.0},
        {"critic_layernorm": True, "critic_hidden": (32, 16, 8)},
        # Partial minibatches through the LayerNorm critic; two learning rates: two Adam kernel calls.
        {"critic_layernorm": True, "buffer_epochs": 1.0, "critic_lr": 3e-3, "normalize_obs": True},
        {"scale_critic_action": True, "critic_layernorm": True},
        {"scale_critic_action": True, "normalize_obs": True},
        # A weight large enough that the penalty's gradient dominates the actor's.
        {"preact_penalty": 10.0},
        {"preact_penalty": 0.5, "critic_layernorm": True, "buffer_epochs": 1.0},
        # The authors' actor (LayerNorm, then clip) and its optimisers, and with a scaled critic input.
        {"actor_output": "layernorm", "actor_optimizer": "adadelta", "buffer_epochs": 1.0},
        {"actor_output": "layernorm", "scale_critic_action": True, "normalize_obs": True},
    ],
)
def test_hand_written_update_matches_autograd(kw):
    """The explicit backward pass gives autograd's updates (up to float reassociation), full and partial batches."""
    kw = {"learning_starts": 10, "batch_size": 16, **kw}
    fast, ref, explorer = _agent(3, **kw), _agent(3, **kw), _agent(4, **kw)
    use_autograd(ref)
    env = PointReachEnv()
    env.reset(seed=0)
    for _ in range(3):
        r = collect_rollout(env, explorer, 25)  # 25 transitions: buffer passes end in a partial batch
        fast.observe_rollout(r)
        ref.observe_rollout(r)
        lf, lr = fast.update(len(r["rewards"])), ref.update(len(r["rewards"]))
        for k in lf:
            assert lf[k] == pytest.approx(lr[k], rel=1e-4, abs=1e-6)
    assert fast.gradient_steps == ref.gradient_steps > 0
    for p, q in zip([*fast._online, *fast._target], [*ref._online, *ref._target], strict=True):
        torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-5)


def _max_preactivation(agent: DDPG, obs: np.ndarray) -> float:
    with torch.no_grad():
        return float(agent.actor.net(torch.as_tensor(obs, dtype=torch.float32)).abs().max())


def test_preact_penalty_keeps_the_actor_out_of_tanh_saturation():
    """A critic that always wants a larger action drives a plain tanh actor into saturation (where its
    gradient vanishes); the pre-activation penalty holds the actor where tanh still has a slope."""
    env = PointReachEnv()
    env.reset(seed=0)
    explorer = _agent(1, epsilon=1.0)
    rollouts = [collect_rollout(env, explorer, 40) for _ in range(3)]
    for r in rollouts:  # reward: the action's first coordinate, so Q grows with it everywhere
        r["rewards"] = (r["actions"][:, 0] * 10.0).astype(r["rewards"].dtype)
    obs = np.concatenate([r["obs"] for r in rollouts])
    peak = {}
    for penalty in (0.0, 0.05):
        a = _agent(2, preact_penalty=penalty, learning_starts=10, batch_size=32, actor_lr=1e-2)
        for r in rollouts:
            a.observe_rollout(r)
        for _ in range(30):
            a.update(40)
        peak[penalty] = _max_preactivation(a, obs)
    assert peak[0.0] > 5.0, peak  # saturated: tanh'(5) < 2e-4
    assert peak[0.05] < 3.0, peak  # tanh'(3) ~ 0.01


def test_preact_penalty_needs_the_tanh_actor():
    from sim.errors import ConfigError

    with pytest.raises(ConfigError, match="preact-penalty.*needs actor_output tanh"):
        DDPGConfig(preact_penalty=0.1, actor_output="layernorm").validate()
