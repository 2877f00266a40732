"""Bootstrapped DDPG (``--ddpg.heads K``): heads share one buffer, explore one per rollout, checkpoint exactly."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from cli_helpers import TINY_TRAIN_ARGS, fvrs_in_process
from learning_helpers import short_push_plan
from point_env import PointReachEnv, train_and_act, train_point_reaching

from learning import checkpoint, rundir
from learning.ddpg import DDPG
from learning.ddpg_config import DDPGConfig
from learning.heads import HeadsDDPG
from learning.her import HindsightDDPG, make_goal_env
from learning.training import collect_rollout

torch.set_num_threads(1)


def _heads(seed: int = 0, heads: int = 3, **kw) -> HeadsDDPG:
    torch.manual_seed(seed)
    cfg = DDPGConfig(heads=heads, **{"learning_starts": 10, "batch_size": 16, **kw})
    return HeadsDDPG(3, 3, 0.1, cfg, rng=np.random.default_rng(seed))


def test_heads_share_one_buffer_and_each_head_learns_from_every_rollout():
    a = _heads(7)
    torch.manual_seed(7)
    single = DDPG(3, 3, 0.1, DDPGConfig(learning_starts=10, batch_size=16))
    # Head 0 is built first: a single-head agent of the same seed has its initial weights.
    for p, q in zip(a.heads[0].actor.parameters(), single.actor.parameters(), strict=True):
        assert torch.equal(p, q)
    assert not torch.equal(a.heads[0].actor.net.layers[0].weight, a.heads[1].actor.net.layers[0].weight)
    with pytest.raises(ValueError, match="one actor-critic; heads=2 is learning.heads.HeadsDDPG"):
        DDPG(3, 3, 0.1, DDPGConfig(heads=2))
    before = [[p.clone() for p in h.actor.parameters()] for h in a.heads]
    env = PointReachEnv()
    env.reset(seed=0)
    train_and_act(a, env, 4)
    assert all(h.buffer is a.buffer for h in a.heads) and len(a.buffer) == 60
    steps = [h.gradient_steps for h in a.heads]
    assert steps[0] > 0 and len(set(steps)) == 1 and a.gradient_steps == 3 * steps[0]
    for h, b in zip(a.heads, before, strict=True):
        assert not all(torch.equal(p, q) for p, q in zip(h.actor.parameters(), b, strict=True))


def test_each_rollout_explores_with_one_head_and_the_tests_use_the_highest_valued_head():
    a = _heads(1, epsilon=0.0)
    env = PointReachEnv()
    env.reset(seed=0)
    explorers = []
    for _ in range(30):
        o = np.array([0.05, -0.1, 0.2], np.float32)
        # epsilon 0: the exploring head's own action
        np.testing.assert_array_equal(a.explore(o), a.heads[a.explorer].act(o))
        explorer = a.explorer
        r = collect_rollout(env, a, 12)
        a.observe_rollout(r)
        stats = a.update(len(r["rewards"]))
        assert stats["explorer"] == explorer  # the head that explored the rollout, logged with it
        explorers.append(a.explorer)
        start = r["obs"][0]
        values = [h.value(start) for h in a.heads]
        assert a.tested == int(np.argmax(values)) and stats["head"] == a.tested
        np.testing.assert_array_equal(a.act(o), a.heads[a.tested].act(o))
    assert set(explorers) == {0, 1, 2}  # drawn uniformly per rollout


@pytest.mark.parametrize(
    "kw",
    [{}, {"prioritized_alpha": 0.6}, {"buffer_epochs": 1.0}],
    ids=["uniform", "prioritized", "buffer-passes"],
)
def test_bootstrap_masks_keep_each_head_to_its_own_rows(kw):
    a = _heads(5, bootstrap_p=0.5, **kw)
    drawn: list[set[int]] = [set() for _ in a.heads]
    for h, seen in zip(a.heads, drawn, strict=True):
        for name in ("_gradient_step", "_gradient_step_autograd"):
            step = getattr(h, name)

            def record(idx, *args, _step=step, _seen=seen, **kwargs):
                _seen.update(int(i) for i in idx)
                return _step(idx, *args, **kwargs)

            setattr(h, name, record)
    env = PointReachEnv()
    env.reset(seed=0)
    train_and_act(a, env, 5)
    n = len(a.buffer)
    masks = [h.sample_mask[:n] for h in a.heads]
    for m, seen in zip(masks, drawn, strict=True):
        assert 0.3 < m.mean() < 0.7  # each transition kept with probability 0.5
        assert seen and seen <= set(np.flatnonzero(m).tolist())  # only the head's own rows
    assert not np.array_equal(masks[0], masks[1]) and not np.array_equal(masks[1], masks[2])
    if "buffer_epochs" in kw:  # a pass covers exactly the head's rows
        assert drawn[0] == set(np.flatnonzero(masks[0]).tolist())


def test_bootstrap_masks_need_heads():
    from sim.errors import ConfigError

    with pytest.raises(ConfigError, match="bootstrap-p.*needs heads > 1"):
        DDPGConfig(bootstrap_p=0.5).validate()
    DDPGConfig(bootstrap_p=0.5, heads=2).validate()
    assert all(h.sample_mask is None for h in _heads(0).heads)  # p = 1: every head trains on every row


def test_optimistic_exploration_takes_the_heads_action_with_the_highest_mean_plus_spread():
    from sim.errors import ConfigError

    with pytest.raises(ConfigError, match="ucb.*needs heads > 1"):
        DDPGConfig(ucb=1.0).validate()
    a = _heads(4, epsilon=0.0, ucb=2.0)
    env = PointReachEnv()
    env.reset(seed=0)
    train_and_act(a, env, 3)  # trained critics, so that they disagree
    chosen = set()
    for o in np.random.default_rng(0).uniform(-0.3, 0.3, size=(40, 3)).astype(np.float32):
        actions = np.stack([h.act(o) for h in a.heads])
        x = torch.as_tensor(o)[None]
        with torch.no_grad():
            q = np.array(
                [[float(h.critic(x, torch.as_tensor(act)[None])) for act in actions] for h in a.heads]
            )
        best = int(np.argmax(q.mean(0) + 2.0 * q.std(0)))
        for explorer in range(3):  # whichever head explores the rollout
            a.explorer = explorer
            np.testing.assert_array_equal(a.explore(o), actions[best])
        chosen.add(tuple(actions[best]))
    assert len(chosen) > 1
    a = _heads(4, epsilon=1.0, ucb=2.0)
    o = np.zeros(3, np.float32)
    actions = [h.act(o) for h in a.heads]
    for _ in range(5):  # epsilon 1: the random branch, never a head's action
        e = a.explore(o)
        assert np.abs(e).max() <= 0.1 and not any(np.array_equal(e, act) for act in actions)


def test_optimistic_actor_ascends_the_heads_mean_plus_spread_and_leaves_the_critics_alone():
    from sim.errors import ConfigError

    with pytest.raises(ConfigError, match="actor-ucb.*needs heads > 1"):
        DDPGConfig(actor_ucb=1.0).validate()
    with pytest.raises(ConfigError, match="actor-ucb"):
        DDPGConfig(heads=3, actor_ucb=-1.0).validate()
    a = _heads(5, actor_ucb=2.0, preact_penalty=1e-3)
    env = PointReachEnv()
    env.reset(seed=0)
    train_and_act(a, env, 3)  # trained critics, so that they disagree
    obs = torch.as_tensor(np.random.default_rng(1).uniform(-0.3, 0.3, size=(32, 3)).astype(np.float32))
    h = a.heads[1]
    loss = h._actor_loss_autograd(obs)
    # The same objective written out: -(mean + 2 std) over the three critics, plus the penalty.
    z = h.actor.net(obs)
    q = torch.stack([g.critic(obs, h.actor.squash(z)) for g in a.heads])
    expected = -(q.mean(0) + 2.0 * q.std(0, correction=0)).mean() + 1e-3 * z.square().mean()
    own = -h.critic(obs, h.actor.squash(z)).mean() + 1e-3 * z.square().mean()
    assert float(loss.detach()) == pytest.approx(float(expected.detach()), rel=1e-5)
    assert abs(float(loss.detach()) - float(own.detach())) > 1e-4  # not the head's own critic
    grads = torch.autograd.grad(loss, list(h.actor.parameters()), retain_graph=True)
    want = torch.autograd.grad(expected, list(h.actor.parameters()))
    for g, w in zip(grads, want, strict=True):
        torch.testing.assert_close(g, w, rtol=1e-4, atol=1e-7)
    for g in a.heads:
        g._grads.zero_()  # the parameters' .grad are views of it
    loss.backward()
    assert all(not p.grad.any() for g in a.heads for p in g.critic.parameters())  # detached critics
    assert any(p.grad.any() for p in h.actor.parameters())
    # The optimistic actor trains through autograd, with finite losses, and changes every actor.
    before = [[p.clone() for p in g.actor.parameters()] for g in a.heads]
    train_and_act(a, env, 2)
    for g, b in zip(a.heads, before, strict=True):
        assert any(not torch.equal(p, q) for p, q in zip(g.actor.parameters(), b, strict=True))
        assert all(torch.isfinite(p).all() for p in g.actor.parameters())


def test_randomized_priors_are_fixed_per_head_and_added_to_every_critic_value():
    from sim.errors import ConfigError

    with pytest.raises(ConfigError, match="prior-scale"):
        DDPGConfig(prior_scale=-1.0).validate()
    a = _heads(6, prior_scale=2.0)
    c = a.heads[0].critic
    names = [n for n, _ in c.named_buffers()]
    assert names == [f"prior_{k}" for k in range(6)]  # 3 layers: weight and bias each
    assert not any(n.startswith("prior") for n, _ in c.named_parameters())
    assert all(k in c.state_dict() for k in names)  # checkpointed
    priors = [[b.clone() for b in h.critic.buffers()] for h in a.heads]
    assert not torch.equal(priors[0][0], priors[1][0])  # each head its own prior
    for h in a.heads:  # the target critic starts from, and keeps, its online critic's prior
        for x, y in zip(h.critic.buffers(), h.critic_target.buffers(), strict=True):
            assert torch.equal(x, y)
    obs = torch.as_tensor(np.random.default_rng(2).uniform(-0.3, 0.3, size=(8, 3)).astype(np.float32))
    act = torch.as_tensor(np.random.default_rng(3).uniform(-0.1, 0.1, size=(8, 3)).astype(np.float32))
    with torch.no_grad():
        trained = c.net(torch.cat([obs, act], -1)).squeeze(-1)
        prior = c.net(torch.cat([obs, act / 0.1], -1), list(c.buffers())).squeeze(-1)
        torch.testing.assert_close(c(obs, act), trained + 2.0 * prior)
        assert float(prior.std()) > 0.01
    env = PointReachEnv()
    env.reset(seed=0)
    before = [p.clone() for p in c.parameters()]
    train_and_act(a, env, 3)  # the autograd update: the trained nets learn, the priors stay
    assert any(not torch.equal(p, q) for p, q in zip(c.parameters(), before, strict=True))
    for h, ps in zip(a.heads, priors, strict=True):
        assert all(torch.equal(b, p) for b, p in zip(h.critic.buffers(), ps, strict=True))
        assert all(torch.equal(b, p) for b, p in zip(h.critic_target.buffers(), ps, strict=True))
    torch.manual_seed(6)
    single = DDPG(3, 3, 0.1, DDPGConfig(prior_scale=1.0, learning_starts=10, batch_size=16))
    assert single._work is None and len(list(single.critic.buffers())) == 6  # one head may have a prior too


@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"prioritized_alpha": 0.6},
        {"bootstrap_p": 0.5},
        {"ucb": 1.0},
        {"actor_ucb": 1.0},
        {"prior_scale": 1.0},
        {"param_noise": 0.2, "bootstrap_p": 0.5},
    ],
    ids=["uniform", "prioritized", "bootstrap", "ucb", "actor_ucb", "prior", "param_noise"],
)
def test_heads_checkpoint_round_trip_continues_identically(tmp_path, kw):
    a, env = _heads(2, **kw), PointReachEnv()
    env.reset(seed=3)
    train_and_act(a, env, 3)
    checkpoint.save(tmp_path / "ck.pt", {"algo": a.state_dict(), "loop": {}})
    env_state = env.np_random.bit_generator.state
    ref = train_and_act(a, env, 3)

    b = _heads(99, **kw)  # other initial weights: everything must come from the checkpoint
    b.load_state_dict(checkpoint.load(tmp_path / "ck.pt")["algo"])
    env.np_random.bit_generator.state = env_state
    np.testing.assert_array_equal(train_and_act(b, env, 3), ref)
    assert (b.explorer, b.tested) == (a.explorer, a.tested)
    for ha, hb in zip(a.heads, b.heads, strict=True):
        assert (ha.sample_mask is None) == (hb.sample_mask is None)
        if ha.sample_mask is not None:
            np.testing.assert_array_equal(ha.sample_mask, hb.sample_mask)


def test_heads_learn_point_reaching_to_consistent_success():
    result = train_point_reaching(_heads(0, heads=2, batch_size=256, learning_starts=256))
    assert result.rollouts_to_success is not None, [h.d_a for h in result.history]
    assert result.history[0].d_a > 0.3


def test_heads_with_her_store_each_rollout_relabelled_as_hindsight_ddpg_does():
    env = make_goal_env(short_push_plan().scene)
    obs_dim = int(env.observation_space.shape[0])
    cfg = DDPGConfig(heads=2, learning_starts=5)
    heads = HeadsDDPG(obs_dim, 3, 0.1, cfg, rng=np.random.default_rng(4), her=(env.columns, 2))
    single = HindsightDDPG(
        obs_dim, 3, 0.1, env.columns, 2, DDPGConfig(learning_starts=5), rng=np.random.default_rng(4)
    )
    env.reset(seed=0)
    rollout = collect_rollout(env, single, 6)
    heads.observe_rollout(rollout)
    single.observe_rollout(rollout)
    assert heads.rows_per_transition == 3 and len(heads.buffer) == 18
    assert heads.buffer.capacity == single.buffer.capacity and heads.config.learning_starts == 15
    np.testing.assert_array_equal(heads.buffer.data[:18], single.buffer.data[:18])
    env.close()


def test_fvrs_train_with_heads_resumes_with_every_strategy(tmp_path, capsys):
    plan = short_push_plan().save(tmp_path / "short.npz")
    out = tmp_path / "run"
    code, _, err = fvrs_in_process(
        capsys, "train", "--plan", str(plan), "--strategies", "fv,her", "--agents", "1", "--workers", "1",
        "--rollouts", "2", "--eval-every", "1", "--ddpg.heads", "2", "--out", str(out), "--no-progress",
        *TINY_TRAIN_ARGS,
    )  # fmt: skip
    assert code == 0, err
    assert json.loads((out / "config.json").read_text())["ddpg"]["heads"] == 2
    code, _, err = fvrs_in_process(
        capsys, "train", "--resume", "--out", str(out), "--rollouts", "4", "--no-progress"
    )
    assert code == 0, err
    for strategy in ("fv", "her"):
        adir = rundir.agent_dir(out, strategy, 0)
        assert rundir.read_json(adir / rundir.DONE)["rollouts"] == 4
        lines = [json.loads(x) for x in (adir / rundir.METRICS).read_text().splitlines()]
        assert [r["rollouts"] for r in lines if r["type"] == "rollout"] == [1, 2, 3, 4]


def test_heads_end_every_heads_run_of_repeated_random_actions_with_the_rollout():
    a = _heads(5, epsilon=1.0, random_repeat=1.1, random_repeat_max=300)
    env = PointReachEnv()
    env.reset(seed=0)
    rollout = collect_rollout(env, a, 3)
    explorer = a.heads[a.explorer]
    assert explorer._repeat_left > 0  # this seed's first run outlasts the rollout
    np.testing.assert_array_equal(explorer._repeat_action, rollout["actions"][-1])
    a.observe_rollout(rollout)
    assert all(h._repeat_left == 0 for h in a.heads)
