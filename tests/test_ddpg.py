"""DDPG: it learns a small task, explores as configured and checkpoints exactly."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch
from point_env import PointReachEnv, train_and_act, train_point_reaching

from learning.ddpg import DDPG
from learning.ddpg_config import AUTHORS_ACTOR, DDPGConfig
from learning.training import collect_rollout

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


def _separate_tensors(obj):
    """``obj`` with every tensor copied into its own storage, as checkpoints were before the flat
    parameter layout (now a checkpoint's tensors are views of a few flat ones)."""
    if isinstance(obj, torch.Tensor):
        return obj.clone()
    if isinstance(obj, dict):
        return type(obj)((k, _separate_tensors(v)) for k, v in obj.items())
    if isinstance(obj, list | tuple):
        return type(obj)(_separate_tensors(v) for v in obj)
    return obj


@pytest.mark.parametrize(
    "normalize, separate, td3, prioritized, param_noise",
    [
        (False, False, False, False, 0.0),
        (True, False, False, False, 0.0),
        (False, True, False, False, 0.0),
        (False, False, True, False, 0.0),
        (False, False, False, True, 0.0),
        (False, False, True, True, 0.0),
        (True, False, False, False, 0.3),
    ],
)
def test_checkpoint_round_trip_continues_identically(
    tmp_path, normalize, separate, td3, prioritized, param_noise
):
    kw = dict(learning_starts=8, batch_size=8, normalize_obs=normalize, param_noise=param_noise)
    if td3:
        kw.update(twin_critics=True, target_noise=0.2, policy_delay=2)
    if prioritized:
        kw.update(prioritized_alpha=0.6)
    a, env = _agent(1, **kw), PointReachEnv()
    env.reset(seed=3)
    train_and_act(a, env, 2)
    state = a.state_dict()
    env_state = env.np_random.bit_generator.state
    torch.save(_separate_tensors(state) if separate else state, tmp_path / "ck.pt")
    ref = train_and_act(a, env, 2)

    b = _agent(99, **kw)  # other initial weights: everything must come from the checkpoint
    b.load_state_dict(torch.load(tmp_path / "ck.pt", weights_only=False))
    env.np_random.bit_generator.state = env_state
    np.testing.assert_array_equal(train_and_act(b, env, 2), ref)
    for opt_a, opt_b in zip(a.optimizers, b.optimizers, strict=True):
        for sa, sb in zip(
            opt_a.state_dict()["state"].values(), opt_b.state_dict()["state"].values(), strict=True
        ):
            assert sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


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
        {"critic_layernorm": True, "n_step": 3, "critic_hidden": (32, 16, 8)},
        # Partial minibatches through the LayerNorm critic; two learning rates: two Adam kernel calls.
        {"critic_layernorm": True, "buffer_epochs": 1.0, "critic_lr": 3e-3, "normalize_obs": True},
        {"scale_critic_action": True, "critic_layernorm": True},
        {"scale_critic_action": True, "normalize_obs": True},
        # A weight large enough that the penalty's gradient dominates the actor's.
        {"preact_penalty": 10.0},
        {"preact_penalty": 0.5, "critic_layernorm": True, "buffer_epochs": 1.0},
        {"prioritized_alpha": 0.6},
        {"prioritized_alpha": 1.0, "prioritized_beta": 1.0, "critic_layernorm": True, "normalize_obs": True},
    ],
)
def test_hand_written_update_matches_autograd(kw):
    """The explicit backward pass gives autograd's updates (up to float reassociation), full and partial batches."""
    kw = {"learning_starts": 10, "batch_size": 16, **kw}
    fast, ref, explorer = _agent(3, **kw), _agent(3, **kw), _agent(4, **kw)
    ref._gradient_step = ref._gradient_step_autograd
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


TD3 = dict(twin_critics=True, target_noise=0.2, policy_delay=2)


def test_td3_learns_point_reaching_to_consistent_success():
    result = train_point_reaching(_agent(0, **TD3))
    assert result.rollouts_to_success is not None, [h.d_a for h in result.history]


def _filled(agent: DDPG, rollouts: int = 2) -> DDPG:
    env = PointReachEnv()
    env.reset(seed=0)
    for _ in range(rollouts):
        agent.observe_rollout(collect_rollout(env, agent, 20))
    return agent


def test_policy_delay_steps_the_actor_and_targets_every_nth_critic_step():
    a = _filled(_agent(2, learning_starts=8, batch_size=8, policy_delay=3))
    actor = [p.clone() for p in a.actor.parameters()]
    critic = [p.clone() for p in a.critic.parameters()]
    targets = a._target_params.clone()
    idx = np.arange(8)
    for step in range(1, 7):
        a._gradient_step_td3(idx, soft_update=True)
        moved = not all(torch.equal(p, q) for p, q in zip(actor, a.actor.parameters(), strict=True))
        assert moved == (step % 3 == 0), step  # the actor moves on steps 3 and 6 only
        assert not all(torch.equal(p, q) for p, q in zip(critic, a.critic.parameters(), strict=True))
        assert torch.equal(targets, a._target_params) != (step % 3 == 0)
        actor = [p.clone() for p in a.actor.parameters()]
        critic = [p.clone() for p in a.critic.parameters()]
        targets = a._target_params.clone()


def test_twin_critics_regress_both_critics_towards_the_smaller_target_value():
    a = _filled(_agent(3, learning_starts=8, batch_size=8, twin_critics=True))
    assert a.critic2 is not None and a.critic2_target is not None
    idx = np.arange(len(a.buffer))
    rows = torch.from_numpy(a.buffer.sample_rows(idx))
    obs, act, rew, next_obs, discount = a.buffer.split(rows)
    with torch.no_grad():
        next_act = a.actor_target(next_obs)
        q1, q2 = a.critic_target(next_obs, next_act), a.critic2_target(next_obs, next_act)
        a.critic2_target.net.layers[-1].bias += q1.median() - q2.median()  # make the twins cross
        q2 = a.critic2_target(next_obs, next_act)
        assert (q1 < q2).any() and (q2 < q1).any()  # differently initialised twins

        def loss(q_next):
            target = rew + discount * q_next
            return sum(((net(obs, act) - target) ** 2).mean() for net in (a.critic, a.critic2))

        expected = loss(torch.minimum(q1, q2))
    assert not torch.isclose(expected, loss(q1)) and not torch.isclose(expected, loss(q2))
    critic_loss, _ = a._gradient_step_td3(idx, soft_update=False)
    torch.testing.assert_close(critic_loss, expected)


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


def _rms_action_distance(a: DDPG, obs: np.ndarray) -> float:
    """RMS distance, as a fraction of the bound, of the coming rollout's perturbed actor from the actor."""
    assert a._np_explorer is not None
    return float(
        np.sqrt(np.mean(np.square(a._np_forward(a._np_explorer, obs) - a._np_forward(a._numpy_actor(), obs))))
        / a.act_limit
    )


@pytest.mark.parametrize("target", [0.05, 0.3])
def test_param_noise_explores_with_one_perturbed_actor_per_rollout_at_the_target_distance(target):
    a = _agent(3, epsilon=0.0, param_noise=target, learning_starts=8, batch_size=64)
    env = PointReachEnv()
    env.reset(seed=0)
    for _ in range(3):  # a buffer of states to measure the distance on, and a trained actor
        r = collect_rollout(env, a, 30)
        a.observe_rollout(r)
        a.update(len(r["rewards"]))
    states = a.buffer.split(a.buffer.sample_rows(np.arange(len(a.buffer))))[0]
    o = states[0]
    first = a.explore(o)
    np.testing.assert_array_equal(a.explore(o), first)  # one perturbed policy for the whole rollout
    assert np.abs(first - a.act(o)).max() > 1e-4  # not the actor's own action
    np.testing.assert_allclose(a.explore(states[:5]), a._np_forward(a._np_explorer, states[:5]))
    assert _rms_action_distance(a, states) == pytest.approx(target, rel=0.35)
    a.update(0)  # the actor may change in an update: the next rollout draws a new perturbation
    assert a._np_explorer is None
    assert np.abs(a.explore(o) - first).max() > 1e-4
    assert _rms_action_distance(a, states) == pytest.approx(target, rel=0.35)


def test_param_noise_keeps_the_random_actions_of_epsilon():
    a = _agent(4, epsilon=1.0, param_noise=0.2, random_action_scale=0.5)
    acts = np.array([a.explore(np.zeros(3, np.float32)) for _ in range(300)])
    assert np.abs(acts).max() <= 0.05 + 1e-7 and acts.std(axis=0).min() > 0.02
    assert a._np_explorer is None  # every action was random: no perturbation drawn


def _random_runs(acts: np.ndarray, greedy: np.ndarray) -> list[int]:
    """Lengths of the runs of one repeated non-greedy action in a sequence of exploring actions."""
    runs: list[int] = []
    for i, a in enumerate(acts):
        if np.allclose(a, greedy, atol=1e-7):
            continue
        if i and runs and np.array_equal(a, acts[i - 1]):
            runs[-1] += 1
        else:
            runs.append(1)
    return runs


def test_random_repeat_repeats_random_actions_in_zeta_runs_at_epsilon_random_steps():
    from learning.ddpg import zeta_run_lengths

    cdf, mean = zeta_run_lengths(2.0, 20)
    n = np.arange(1, 21)
    assert cdf[-1] == 1.0 and mean == pytest.approx((n**-1.0).sum() / (n**-2.0).sum())
    a = _agent(3, random_repeat=2.0, random_repeat_max=20)
    o = np.zeros(3, np.float32)
    acts = np.array([a.explore(o) for _ in range(20000)])
    greedy = a.act(o)
    runs = _random_runs(acts, greedy)
    assert sum(runs) / len(acts) == pytest.approx(0.2, abs=0.015)  # epsilon: the fraction of random steps
    assert max(runs) == 20 and np.mean(runs) == pytest.approx(mean, rel=0.1)
    assert np.mean(np.array(runs) == 1) == pytest.approx(1 / (n**-2.0).sum(), abs=0.05)  # P(1) = 0.63
    b = _agent(3)
    plain = _random_runs(np.array([b.explore(o) for _ in range(5000)]), b.act(o))
    assert np.mean(plain) == 1.0  # without it, each random step is drawn on its own


def test_a_run_of_repeated_random_actions_ends_with_its_rollout():
    a = _agent(4, epsilon=1.0, random_repeat=1.5, random_repeat_max=300)
    o = np.zeros(3, np.float32)
    first = a.explore(o)
    while a._repeat_left == 0:  # draw until a run outlasts its first step
        first = a.explore(o)
    np.testing.assert_array_equal(a.explore(o), first)
    rollout = {
        "obs": o[None],
        "actions": first[None],
        "rewards": np.zeros(1, np.float32),
        "next_obs": o[None],
        "terminated": np.zeros(1, np.float32),
    }
    a.observe_rollout(rollout)
    assert a._repeat_left == 0 and not np.array_equal(a.explore(o), first)


def test_random_repeat_refuses_an_exponent_that_is_no_zeta_distribution():
    from sim.errors import ConfigError

    with pytest.raises(
        ConfigError, match=r"random-repeat\): a zeta exponent must be > 1 \(or 0: off\), got 0.5"
    ):
        DDPGConfig(random_repeat=0.5).validate()
    with pytest.raises(ConfigError, match=r"random-repeat-max\): expected an integer >= 1, got 0"):
        DDPGConfig(random_repeat=2.0, random_repeat_max=0).validate()


def test_param_noise_needs_the_tanh_actor():
    from sim.errors import ConfigError

    with pytest.raises(ConfigError, match="param-noise.*needs actor_output tanh"):
        DDPGConfig(param_noise=0.2, actor_output="layernorm").validate()


def test_prioritized_replay_draws_by_td_error_and_weights_the_critic_loss():
    a = _filled(_agent(5, learning_starts=8, batch_size=64, prioritized_alpha=1.0, prioritized_beta=1.0))
    assert a.priorities is not None
    size = len(a.buffer)
    np.testing.assert_array_equal(a.priorities[:size], 1.0)  # new transitions: the largest priority so far
    a.priorities[:size] = 1e-3
    a.priorities[5] = 1.0  # one row ~25x as likely as all the others together
    drawn: list[np.ndarray] = []
    seen: list[torch.Tensor] = []
    step = a._gradient_step

    def spy(idx, soft_update, weights=None):
        drawn.append(idx.copy())
        seen.append(weights.clone())
        return step(idx, soft_update, weights=weights)

    a._gradient_step = spy
    a.update(3)
    idx = np.concatenate(drawn)
    assert (idx == 5).mean() > 0.9
    w = torch.cat(seen).numpy()
    # (min P / P(i))^beta: 1e-3 for the favoured row, 1 for the others.
    np.testing.assert_allclose(w[idx == 5], 1e-3, rtol=1e-5)
    np.testing.assert_allclose(w[idx != 5], 1.0, rtol=1e-5)
    # Each step wrote its rows' |TD error| (+ the floor) as their new priority.
    assert np.all(a.priorities[drawn[-1]] != 1e-3) and np.all(a.priorities[drawn[-1]] > 0)
    assert a.priorities[5] != 1.0
    # A later rollout's transitions enter at the largest priority seen.
    a.priorities[7] = 50.0
    a._max_priority = 50.0
    env = PointReachEnv()
    env.reset(seed=1)
    a.observe_rollout(collect_rollout(env, a, 4))
    np.testing.assert_array_equal(a.priorities[size : size + 4], 50.0)


def test_prioritized_replay_refuses_buffer_passes():
    from sim.errors import ConfigError

    with pytest.raises(ConfigError, match="prioritized-alpha.*buffer_epochs"):
        DDPGConfig(prioritized_alpha=0.6, buffer_epochs=1.0).validate()
