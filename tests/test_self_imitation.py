"""Self-imitation (``--ddpg.self-imitation w``): Monte-Carlo returns per stored row, minibatches of the
rows whose return beat the critic, and the two losses that learn from them."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from point_env import PointReachEnv, train_and_act

from learning import checkpoint
from learning.ddpg import DDPG, SIL_HORIZON, monte_carlo_returns
from learning.ddpg_config import DDPGConfig
from learning.heads import HeadsDDPG
from learning.training import collect_rollout

torch.set_num_threads(1)


def _agent(seed: int = 0, **kw) -> DDPG:
    torch.manual_seed(seed)
    cfg = DDPGConfig(**{"self_imitation": 1.0, "learning_starts": 8, "batch_size": 16, **kw})
    return DDPG(3, 3, 0.1, cfg, rng=np.random.default_rng(seed))


def _rollout(steps: int, terminal_at: int | None = None) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(steps)
    terminated = np.zeros(steps, dtype=bool)
    if terminal_at is not None:
        terminated[terminal_at] = True
    obs = rng.normal(size=(steps, 3)).astype(np.float32)
    return {
        "obs": obs,
        "actions": rng.uniform(-0.1, 0.1, size=(steps, 3)).astype(np.float32),
        "rewards": rng.uniform(0, 1, size=steps).astype(np.float32),
        "next_obs": obs + 0.01,
        "terminated": terminated,
    }


def test_monte_carlo_returns_are_the_discounted_sums_where_the_rollout_end_is_far_or_terminal():
    rew = np.arange(1.0, 81.0)
    mc = monte_carlo_returns(rew, np.zeros(80, dtype=bool), 0.9)
    for t in (0, 7, 80 - SIL_HORIZON - 1):
        assert mc[t] == pytest.approx(sum(0.9**k * rew[t + k] for k in range(80 - t)), rel=1e-5)
    assert np.isneginf(mc[80 - SIL_HORIZON :]).all()  # cut short: the rest of the return is unknown
    term = np.zeros(80, dtype=bool)
    term[39] = True  # an episode ended at step 39, the next began at 40
    mc = monte_carlo_returns(rew, term, 0.9)
    assert mc[39] == pytest.approx(40.0) and mc[38] == pytest.approx(39 + 0.9 * 40)
    assert np.isfinite(mc[:40]).all() and np.isneginf(mc[40:]).all()


def test_stored_rows_carry_their_returns_and_other_rows_none():
    a = _agent()
    r = _rollout(70)
    a.observe_rollout(r)
    assert a.mc_returns is not None
    np.testing.assert_allclose(a.mc_returns[:70], monte_carlo_returns(r["rewards"], r["terminated"], 0.9))
    a.store(r["obs"][:5], r["actions"][:5], r["rewards"][:5], r["next_obs"][:5], np.ones(5))
    assert np.isneginf(a.mc_returns[70:75]).all()  # rows stored without a rollout (HER's relabelled)


def test_self_imitation_draws_only_rows_whose_return_beats_the_critic_in_proportion_to_the_margin():
    a = _agent(1)
    a.observe_rollout(_rollout(120))
    assert a.mc_returns is not None
    with torch.no_grad():
        obs, act, *_ = a.buffer.split(torch.from_numpy(a.buffer.sample_rows(np.arange(120))))
        q = a.critic(obs, act).numpy()
    a.mc_returns[:120] = np.where(np.arange(120) < 60, q - 1.0, a.mc_returns[:120])  # below Q: never drawn
    a.mc_returns[60] = q[60] + 3.0
    a.mc_returns[61] = q[61] + 1.0
    a.mc_returns[62:120] = -np.inf
    rows = a._self_imitation_rows(None, 4000)
    assert rows is not None and set(np.unique(rows)) == {60, 61}
    assert (rows == 60).mean() == pytest.approx(0.75, abs=0.02)  # margins 3 : 1
    a.mc_returns[:120] = q - 0.5
    assert a._self_imitation_rows(None, 10) is None  # no row beats the critic


def test_self_imitation_losses_pull_q_up_to_the_return_and_the_actor_to_better_actions():
    a = _agent(2)
    a.observe_rollout(_rollout(80))
    assert a.mc_returns is not None
    obs, act, *_ = a.buffer.split(torch.from_numpy(a.buffer.sample_rows(np.arange(3))))
    with torch.no_grad():
        q, q_pi = a.critic(obs, act), a.critic(obs, a.actor(obs))
    # Row 0 beats Q(s, a) by 2, row 1 is below it, row 2 is below Q(s, actor(s)).
    a.mc_returns[:3] = torch.stack([q[0] + 2.0, q[1] - 1.0, q_pi[2] - 1e-3]).numpy()
    ret = torch.from_numpy(a.mc_returns[:3])
    critic_loss, actor_loss = a._self_imitation_losses(np.arange(3))
    assert float(critic_loss.detach()) == pytest.approx(
        float((ret - q).clamp_min(0).square().mean()), rel=1e-5
    )
    pi = a.actor(obs).detach()
    want = ((ret > q_pi).float() * ((pi - act) / 0.1).square().sum(-1)).mean()
    assert float(actor_loss.detach()) == pytest.approx(float(want), rel=1e-5)
    assert bool(ret[2] <= q_pi[2])  # so row 2 adds nothing to the actor's loss

    def sgd_step(loss):
        params = [*a.critic.parameters(), *a.actor.parameters()]
        for p in params:
            p.grad = None
        loss.backward()
        torch.optim.SGD(params, lr=1e-2).step()

    sgd_step(a._self_imitation_losses(np.array([0]))[0])  # the critic's term alone: Q(s0, a0) rises
    with torch.no_grad():
        assert float(a.critic(obs[:1], act[:1])) > float(q[0])
    a.mc_returns[0] = 1e6
    sgd_step(a._self_imitation_losses(np.array([0]))[1])  # a return above everything: imitate a0
    with torch.no_grad():
        assert float(((a.actor(obs[:1]) - act[:1]) ** 2).sum()) < float(((pi[:1] - act[:1]) ** 2).sum())


def test_self_imitation_changes_training_and_the_heads_share_one_table():
    env = PointReachEnv()
    runs = {}
    for w in (0.0, 1.0):
        env.reset(seed=5)
        runs[w] = train_and_act(_agent(3, self_imitation=w), env, 6, steps=60)
    assert not np.allclose(runs[0.0], runs[1.0])
    torch.manual_seed(0)
    heads = HeadsDDPG(
        3, 3, 0.1, DDPGConfig(heads=3, self_imitation=1.0, learning_starts=8), rng=np.random.default_rng(0)
    )
    assert all(h.mc_returns is heads.heads[0].mc_returns for h in heads.heads)
    env.reset(seed=0)
    r = collect_rollout(env, heads, 60)
    heads.observe_rollout(r)
    np.testing.assert_allclose(
        heads.heads[0].mc_returns[:60], monte_carlo_returns(r["rewards"], r["terminated"], 0.9)
    )


@pytest.mark.parametrize("heads", [1, 3])
def test_self_imitation_checkpoint_round_trip_continues_identically(tmp_path, heads):
    def make(seed):
        torch.manual_seed(seed)
        cfg = DDPGConfig(heads=heads, self_imitation=1.0, learning_starts=8, batch_size=16)
        return (HeadsDDPG if heads > 1 else DDPG)(3, 3, 0.1, cfg, rng=np.random.default_rng(seed))

    a, env = make(1), PointReachEnv()
    env.reset(seed=3)
    train_and_act(a, env, 2, steps=60)
    checkpoint.save(tmp_path / "ck.pt", {"algo": a.state_dict(), "loop": {}})
    env_state = env.np_random.bit_generator.state
    ref = train_and_act(a, env, 2, steps=60)
    b = make(99)
    b.load_state_dict(checkpoint.load(tmp_path / "ck.pt")["algo"])
    env.np_random.bit_generator.state = env_state
    np.testing.assert_array_equal(train_and_act(b, env, 2, steps=60), ref)


def test_self_imitation_refuses_what_it_does_not_work_with():
    from sim.errors import ConfigError

    for kw in ({"buffer_epochs": 1.0}, {"prioritized_alpha": 0.6}, {"twin_critics": True}):
        with pytest.raises(ConfigError, match="self-imitation.*uniform minibatches"):
            DDPGConfig(self_imitation=1.0, **kw).validate()
    with pytest.raises(ConfigError, match="without self-imitation"):
        _agent(0).load_state_dict(_agent(0, self_imitation=0.0).state_dict())
