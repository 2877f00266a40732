"""Universal plan-conditioned agents: FV-RS of many plans at once agrees with the per-plan shaper, the
plan-conditioned envs follow Gymnasium's and SB3's rules and one seed, plan replay's relabelled rewards
are the per-state recomputation, and ``fvrs train --plans`` runs, resumes and refuses what it cannot use."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from cli_helpers import TINY_TRAIN_ARGS, fvrs_in_process

import sim  # noqa: F401  (registers the envs)
from learning.agents.ddpg_config import DDPGConfig
from learning.agents.plan_replay import PlanReplayDDPG, choose_plans, relabel_plans
from learning.runs import rundir
from learning.runs.experiment_config import ExperimentConfig
from planning.bank import PlanBank, make_bank
from shaping.plan_env import PushPlanEnv
from shaping.plan_set import PlanSet, encode_plan
from shaping.rewards import RewardShaper
from sim.errors import ConfigError


@pytest.fixture(scope="module")
def banks(tmp_path_factory):
    """A 6-configuration push training bank (seed 5) and a 3-configuration test bank (seed 6), saved."""
    d = tmp_path_factory.mktemp("banks")
    train, test = make_bank("push", 6, seed=5, workers=1), make_bank("push", 3, seed=6, workers=1)
    return train, train.save(d / "train.npz"), test, test.save(d / "test.npz")


@pytest.fixture(scope="module")
def pick_place_plans():
    return make_bank("pick-place", 3, seed=2, workers=1).plans


def _states_near(plans, ids, rng):
    """One state per id: a random point of that plan, moved by noise; the first few exactly in its goal."""
    x = np.stack([plans[i].states[rng.integers(len(plans[i]))] for i in ids])
    x = x + rng.normal(0.0, 0.05, x.shape)
    for j in range(5):
        x[j, 3:6] = plans[ids[j]].scene.goal_position
    return x


@pytest.mark.parametrize("which", ["push", "pick-place"])
def test_fv_reward_of_each_row_is_the_per_plan_shapers(which, banks, pick_place_plans):
    plans = banks[0].plans if which == "push" else pick_place_plans
    ps = PlanSet(plans)
    rng = np.random.default_rng(0)
    ids = rng.integers(len(plans), size=400)
    x = _states_near(plans, ids, rng)
    got = ps.fv_reward(ids, x)
    want = np.array([float(RewardShaper(plans[i], "fv").reward(None, None, x[j])) for j, i in enumerate(ids)])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=0)
    assert (got[:5] == 1.0).all() and (got < 1.0).sum() > 300


def test_a_shorter_plans_padding_is_never_its_nearest_point(banks):
    plans = banks[0].plans
    ps = PlanSet(plans)
    short = int(np.argmin(ps.lengths))
    # A state far beyond every plan: the nearest point of the shortest plan is still one of its own.
    far = np.tile(plans[short].states[-1], (1, 1))
    far[0, 0] += 50.0
    k = np.argmin(np.einsum("lc,lc->l", *(2 * [ps.points[short] - far[0, ps.compared_indices]])))
    assert k < ps.lengths[short]
    assert ps.fv_reward([short], far)[0] == pytest.approx(
        float(RewardShaper(plans[short], "fv").reward(None, None, far[0]))
    )


def test_plan_set_refuses_bad_ids_and_states(banks):
    ps = PlanSet(banks[0].plans)
    with pytest.raises(ValueError, match="plan ids must lie in 0..5"):
        ps.fv_reward([6], np.zeros((1, 10)))
    with pytest.raises(ValueError, match="one plan per state"):
        ps.fv_reward([0, 1], np.zeros((1, 10)))
    with pytest.raises(ValueError, match="NaN"):
        ps.fv_reward([0], np.full((1, 10), np.nan))
    with pytest.raises(ConfigError, match="one task"):
        PlanSet([*banks[0].plans[:1], *make_bank("pick-place", 1, seed=2, workers=1).plans])


def test_the_encoding_holds_the_plans_start_and_end_at_fixed_size(banks):
    for plan in banks[0].plans:
        enc = encode_plan(plan, 16).reshape(16, -1)
        comp = plan.states[:, plan.compared_indices].astype(np.float32)
        assert enc.shape == (16, 6)
        np.testing.assert_array_equal(enc[0], comp[0])
        np.testing.assert_array_equal(enc[-1], comp[-1])
    with pytest.raises(ConfigError, match="at least 2 points"):
        encode_plan(banks[0].plans[0], 1)


def test_plan_envs_pass_both_checkers_and_sb3_trains_on_them(banks):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3 import TD3
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make("fvrs/PushPlan-v0", bank=banks[1], max_episode_steps=20)
    check_env(env.unwrapped, skip_render_check=True)
    with pytest.warns(UserWarning, match="symmetric and normalized Box action space"):
        sb3_check_env(env.unwrapped)
    model = TD3("MlpPolicy", env, learning_starts=10, train_freq=5, seed=0, verbose=0)
    model.learn(30)
    assert model.num_timesteps == 30


def test_goal_family_env_is_her_s_view_of_the_same_configurations(banks):
    from gymnasium.utils.env_checker import check_env

    from learning.agents.her import GoalInObservation

    train, path = banks[0], banks[1]
    env = gym.make("fvrs/PushGoalFamily-v0", bank=path, max_episode_steps=20)
    check_env(env.unwrapped, skip_render_check=True)
    goals = {tuple(p.scene.goal_position) for p in train.plans}
    obs, info = env.reset(seed=4)
    assert tuple(obs["desired_goal"]) in goals and set(obs) == {
        "observation",
        "achieved_goal",
        "desired_goal",
    }
    assert tuple(env.reset(options={"config": 2})[0]["desired_goal"]) == tuple(
        train.plans[2].scene.goal_position
    )
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs, r, *_ = env.step(rng.uniform(-0.1, 0.1, 3).astype(np.float32))
        assert r == float(env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"]))
    at_goal = env.unwrapped.compute_reward(obs["desired_goal"], obs["desired_goal"])
    assert at_goal == 1.0
    flat = GoalInObservation(env)
    assert flat.reset(seed=1)[0].shape == (13,)


def test_the_reward_is_fv_rs_of_the_episodes_plan_and_one_seed_repeats_everything(banks):
    bank = banks[0]

    def episode(seed):
        env = gym.make("fvrs/PushPlan-v0", bank=bank, max_episode_steps=15)
        obs, info = env.reset(seed=seed)
        plan = env.unwrapped.plan
        shaper = RewardShaper(plan, "fv")
        rng = np.random.default_rng(1)
        out = [info["plan_index"], obs]
        for _ in range(15):
            obs, r, term, trunc, info = env.step(rng.uniform(-0.1, 0.1, 3).astype(np.float32))
            assert r == pytest.approx(
                float(shaper.reward(None, None, obs[: env.unwrapped.state_dim])), abs=1e-12
            )
            np.testing.assert_array_equal(obs[env.unwrapped.plan_columns], encode_plan(plan))
            out.append(obs)
            if term or trunc:
                break
        return out

    a, b = episode(3), episode(3)
    assert a[0] == b[0] and all(np.array_equal(x, y) for x, y in zip(a[1:], b[1:]))
    indices = {episode(s)[0] for s in range(8)}
    assert len(indices) > 1  # the seed draws the configuration


def test_reset_options_pick_a_configuration_or_run_a_new_plan(banks):
    bank, test = banks[0], banks[2]
    env = gym.make("fvrs/PushPlan-v0", bank=bank).unwrapped
    _, info = env.reset(seed=0, options={"config": 4})
    assert info["plan_index"] == 4 and env.plan is bank.plans[4]
    obs, info = env.reset(options={"plan": test.plans[1]})
    assert info["plan_index"] == -1 and env.desc == test.plans[1].scene
    np.testing.assert_allclose(obs[: env.state_dim][:3], test.plans[1].scene.example.ee_start, atol=1e-6)
    with pytest.raises(ValueError, match="expected an index in 0..5"):
        env.reset(options={"config": 6})
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"goal": (0, 0, 0)})
    cycle = gym.make("fvrs/PushPlan-v0", bank=bank, order="cycle").unwrapped
    assert [cycle.reset()[1]["plan_index"] for _ in range(7)] == [0, 1, 2, 3, 4, 5, 0]


def test_without_a_bank_the_env_plans_its_family_on_the_fly_as_plan_bank_would(banks):
    env = gym.make("fvrs/PushPlan-v0", configs=6, seed=5, order="cycle").unwrapped
    assert all(p is None for p in env.plans)
    for i in range(2):
        env.reset()
        np.testing.assert_array_equal(env.plan.states, banks[0].plans[i].states)
    assert sum(p is not None for p in env.plans) == 2


def test_plan_env_refuses_a_bank_of_another_task(banks, pick_place_plans):
    with pytest.raises(ConfigError, match="plans of pick-place, but this env is the push task"):
        gym.make("fvrs/PushPlan-v0", bank=pick_place_plans)
    with pytest.raises(ConfigError, match="order"):
        PushPlanEnv(banks[0], order="sorted")


def _rollout(env, steps, rng):
    obs, _ = env.reset()
    out = {"obs": [], "actions": [], "rewards": [], "next_obs": [], "terminated": []}
    for _ in range(steps):
        a = rng.uniform(-0.1, 0.1, 3).astype(np.float32)
        nxt, r, term, _, _ = env.step(a)
        for k, v in zip(out, (obs, a, r, nxt, term)):
            out[k].append(v)
        obs = nxt
    return {k: np.asarray(v, dtype=np.float32) for k, v in out.items()}


@pytest.mark.parametrize("replay", ["uniform", "reward"])
def test_relabelled_rewards_are_the_per_state_recomputation(replay, banks):
    bank = banks[0]
    env = gym.make("fvrs/PushPlan-v0", bank=bank).unwrapped
    env.reset(seed=0)
    ro = _rollout(env, 25, np.random.default_rng(0))
    ps = PlanSet(bank.plans)
    rel = relabel_plans(ro, ps, 4, replay, env.state_dim, np.random.default_rng(1), 0.9)
    assert len(rel["rewards"]) == 100 and (rel["step"] == np.repeat(np.arange(25), 4)).all()
    for row in range(100):
        t, pid = rel["step"][row], rel["plan_ids"][row]
        want = float(
            RewardShaper(bank.plans[pid], "fv").reward(None, None, ro["next_obs"][t][: env.state_dim])
        )
        assert rel["rewards"][row] == pytest.approx(want, rel=1e-6)
        np.testing.assert_array_equal(rel["obs"][row][: env.state_dim], ro["obs"][t][: env.state_dim])
        np.testing.assert_array_equal(rel["obs"][row][env.plan_columns], encode_plan(bank.plans[pid]))
        np.testing.assert_array_equal(rel["next_obs"][row][env.plan_columns], encode_plan(bank.plans[pid]))
    assert (rel["discount"] == np.float32(0.9)).all()


def test_reward_biased_replay_prefers_the_plans_that_reward_the_transition(banks):
    ps = PlanSet(banks[0].plans)
    # States on plan 2's path: under plan 2 they earn a potential near its weight, under most others ~0.
    states = np.repeat(banks[0].plans[2].states[5:6], 4000, axis=0)
    _, uniform = choose_plans(ps, states, 1, "uniform", np.random.default_rng(0))
    _, biased = choose_plans(ps, states, 1, "reward", np.random.default_rng(0))
    best = int(np.argmax(ps.fv_reward(np.arange(len(ps)), np.repeat(states[:1], len(ps), axis=0))))
    assert (biased == best).mean() > 2 * (uniform == best).mean()


def test_plan_replay_ddpg_stores_one_plus_k_rows_per_transition(banks):
    env = gym.make("fvrs/PushPlan-v0", bank=banks[0]).unwrapped
    env.reset(seed=0)
    ps = PlanSet(banks[0].plans)
    algo = PlanReplayDDPG(
        env.observation_space.shape[0], 3, 0.1, ps, env.state_dim, "uniform", 4, DDPGConfig(buffer_size=1000)
    )
    algo.observe_rollout(_rollout(env, 12, np.random.default_rng(0)))
    assert algo.buffer.size == 12 * 5 and algo.relabel_s > 0
    none = PlanReplayDDPG(env.observation_space.shape[0], 3, 0.1, ps, env.state_dim, "none")
    none.observe_rollout(_rollout(env, 12, np.random.default_rng(0)))
    assert none.buffer.size == 12
    with pytest.raises(ConfigError, match="observations of 10 numbers"):
        PlanReplayDDPG(10, 3, 0.1, ps, env.state_dim)
    # Columns after the encoding (a residual agent's tracker features) only without relabelling.
    wider = env.observation_space.shape[0] + 4
    assert PlanReplayDDPG(wider, 3, 0.1, ps, env.state_dim, "none").obs_dim == wider
    with pytest.raises(ConfigError, match="only replay none keeps further columns"):
        PlanReplayDDPG(wider, 3, 0.1, ps, env.state_dim, "uniform")


def test_experiment_config_keeps_plan_banks_and_single_plans_apart(banks):
    cfg = ExperimentConfig(plans="bank.npz")
    assert cfg.strategies == ("l2e",) and cfg.ddpg == DDPGConfig.universal()
    with pytest.raises(ConfigError, match="--plan and --plans"):
        ExperimentConfig(plan="p.npz", plans="bank.npz")
    with pytest.raises(ConfigError, match="l2e trains on a plan bank"):
        ExperimentConfig(plan="p.npz", strategies=("l2e",))
    assert ExperimentConfig(plans="bank.npz", strategies=("l2e", "her")).strategies == ("l2e", "her")
    with pytest.raises(ConfigError, match="fv trains on one plan"):
        ExperimentConfig(plans="bank.npz", strategies=("fv",))
    with pytest.raises(ConfigError, match="replay must be none, uniform or reward"):
        ExperimentConfig(plans="bank.npz", strategies=("l2e[replay=all]",))


def test_train_on_a_plan_bank_end_to_end_and_resume(banks, tmp_path, capsys):
    _, train_file, test, test_file = banks
    run = tmp_path / "run"
    strategies = (
        "l2e,l2e[replay=none],l2e[replay=none;residual=tracker],l2e[replay=none;residual=lift],"
        "l2e[replay=none;residual=replan],her"
    )
    args = ("train", "--plans", str(train_file), "--test-plans", str(test_file), "--agents", "1",
            "--strategies", strategies)  # fmt: skip
    code, out, err = fvrs_in_process(
        capsys, *args, "--rollouts", "2", "--eval-every", "1", "--workers", "1", "--out", str(run),
        "--ddpg.learning-starts", "5", "--no-report", "--no-progress", *TINY_TRAIN_ARGS,
    )  # fmt: skip
    assert code == 0, err
    cfg = json.loads((run / "config.json").read_text())
    assert (
        cfg["strategies"] == strategies.split(",")
        and cfg["plans"] == "plans.npz"
        and cfg["test_plans"] == "test_plans.npz"
    )
    assert cfg["eval"]["episodes"] == len(test.plans) and cfg["eval"]["halt_on_success"] is False
    assert PlanBank.load(run / "test_plans.npz").scenes == test.scenes
    for label in strategies.split(","):
        lines = (rundir.agent_dir(run, label, 0) / "metrics.jsonl").read_text().splitlines()
        evals = [e for e in map(json.loads, lines) if e["type"] == "eval"]
        assert [e["rollouts"] for e in evals] == [0, 1, 2]
        assert all(len(e["distances"]) == 3 and 0 <= e["success_any_rate"] <= 1 for e in evals)
    code, out, err = fvrs_in_process(
        capsys, "train", "--resume", "--out", str(run), "--rollouts", "3", "--no-progress"
    )
    assert code == 0, err
    summary = json.loads((run / "summary.json").read_text())
    assert summary["kind"] == "plan bank" and summary["test_configurations"] == len(test.plans)
    execution = summary["baselines"]["plan_execution"]
    assert set(execution) == {"closed", "open", "lift", "replan"}
    assert all(len(o["distances"]) == 3 for o in execution.values())
    # A run measured before the lifting tracker existed gets its row, the others kept as they were.
    from learning.runs.baselines import BASELINES_JSON, measure_plan_execution

    stored = json.loads((run / BASELINES_JSON).read_text())
    lift = stored["plan_execution"].pop("lift")
    (run / BASELINES_JSON).write_text(json.dumps(stored))
    assert measure_plan_execution(run) == {**stored["plan_execution"], "lift": lift}
    for label in strategies.split(","):
        s = summary["strategies"][label]
        assert s["curves"]["rollouts"] == [0, 1, 2, 3] and len(s["agents"]) == 1
        assert 0 <= s["final_success"]["median"] <= s["final_success_any"]["median"] <= 1
    md = (run / "report.md").read_text()
    assert "## Held-out success" in md and "heldout_success.png" in md
    assert "plan executed, closed loop (no" in md and "plan executed, closed loop, then lifted (no" in md
    assert (run / "heldout_success.png").stat().st_size > 10_000
    assert "the median agent succeeds on" in out and "No strategy made" not in out
    code, out, err = fvrs_in_process(
        capsys, "bench", "l2e", str(run), "--per-plan-configs", "1", "--per-plan-agents", "1",
        "--per-plan-rollouts", "2", "--workers", "1", "--no-progress",
    )  # fmt: skip
    assert code == 0, err
    summary = json.loads((run / "summary.json").read_text())
    paper = summary["baselines"]["paper_example"]
    assert paper["example"] == "paper" and len(paper["agents"]) == len(strategies.split(","))
    assert all(a["d_a"] > 0 and 0 <= a["success_rate"] <= 1 for a in paper["agents"])
    (per_plan,) = summary["per_plan"]
    assert per_plan["run"] == "config-000" and per_plan["agents"] == 1 and per_plan["transitions"][0] > 0
    assert PlanBank.load(run / "test_plans.npz").plans[0].scene == json_scene(run / "per-plan/config-000")
    md = (run / "report.md").read_text()
    assert "## The paper's example, never trained on" in md and "## What a new task costs" in md
    assert json.loads(out.strip().splitlines()[-1])["benchmark"] == "l2e"
    code, out, err = fvrs_in_process(
        capsys, "bench", "l2e", str(run), "--per-plan-configs", "1", "--no-progress"
    )
    assert code == 2 and "give --resume" in err
    code, out, err = fvrs_in_process(
        capsys, "bench", "l2e", str(run), "--per-plan-configs", "1", "--resume", "--no-progress"
    )
    assert code == 0, err
    assert json.loads((run / "summary.json").read_text())["per_plan"] == summary["per_plan"]
    for label in strategies.split(","):
        assert json.loads((rundir.agent_dir(run, label, 0) / "done.json").read_text())["rollouts"] == 3


def test_train_refuses_a_test_bank_drawn_with_the_training_seed(banks, tmp_path, capsys):
    _, train_file, _, _ = banks
    code, _, err = fvrs_in_process(
        capsys,
        "train",
        "--plans",
        str(train_file),
        "--test-plans",
        str(train_file),
        "--out",
        str(tmp_path / "r"),
    )
    assert code != 0 and "drawn with the training bank's seed 5" in err and "Traceback" not in err


def test_bench_plan_replay_times_relabelling_against_the_updates(capsys):
    code, out, err = fvrs_in_process(capsys, "bench", "plan-replay", "--configs", "4", "--transitions", "400")
    assert code == 0, err
    res = json.loads(out.strip().splitlines()[-1])
    assert res["benchmark"] == "plan-replay" and res["configs"] == 4
    for replay in ("uniform", "reward"):
        row = res[replay]
        assert row["relabel_ms_per_transition"] > 0 and row["update_ms_per_transition"] > 0
        assert row["ratio"] == pytest.approx(
            row["relabel_ms_per_transition"] / row["update_ms_per_transition"], rel=0.01
        )
    assert "of the update time" in out


def json_scene(run):
    """The scene of per-plan run ``run``'s plan."""
    from planning.plan import Plan

    return Plan.load(run / "plan.npz").scene


@pytest.mark.parametrize("residual", ["tracker", "lift"])
def test_a_residual_agent_s_zero_action_executes_the_plan_closed_loop(banks, residual):
    from learning.runs.agent_task import make_bank_env
    from learning.runs.strategies import parse_strategy
    from planning.execution import LiftingTracker, PlanTracker

    cfg = ExperimentConfig(plans="bank.npz", task="push")
    kwargs = {"terminate_on_success": False}
    residual_env = make_bank_env(
        cfg, parse_strategy(f"l2e[replay=none;residual={residual}]"), banks[0], 200, **kwargs
    )
    plain = make_bank_env(cfg, parse_strategy("l2e[replay=none]"), banks[0], 200, **kwargs)
    obs_r, _ = residual_env.reset(seed=7, options={"config": 1})
    obs_p, _ = plain.reset(seed=7, options={"config": 1})
    tracker = (PlanTracker if residual == "tracker" else LiftingTracker)(plain.unwrapped.plan)
    last = len(tracker.plan) - 1
    assert residual_env.observation_space.shape == (plain.observation_space.shape[0] + 4,)
    assert residual_env.observation_space.contains(obs_r)
    zero = np.zeros(3, dtype=np.float32)
    for t in range(last + 8):  # past the plan's end, where the lifting tracker rises
        # what the tracker will do at step t: its progress along the plan and its action over the step limit
        assert obs_r[-4] == pytest.approx(min(t, last) / last)
        action = tracker(obs_p)
        np.testing.assert_allclose(obs_r[-3:], action / tracker.max_step, rtol=1e-6)
        obs_r, r_r, *_, info = residual_env.step(zero)
        obs_p, r_p, *_ = plain.step(action)
        np.testing.assert_array_equal(obs_r[:-4], obs_p)
        assert residual_env.observation_space.contains(obs_r)
        np.testing.assert_array_equal(info["tracker_action"], action)
        assert r_r == r_p and np.abs(info["tracker_action"]).max() <= 0.1 + 1e-6
    rose = obs_p[2] - tracker.plan.states[-1, 2]  # the end effector's height above the plan's last waypoint
    assert rose > 0.3 if residual == "lift" else abs(rose) < 0.05
    obs_r, _ = residual_env.reset(seed=7, options={"config": 1})
    big = np.full(3, 0.1, dtype=np.float32)
    assert np.all(
        np.abs(residual_env.step(big)[0][:3] - obs_r[:3]) <= 0.1 + 1e-4
    )  # the sum stays in the bounds
    with pytest.raises(ConfigError, match="give replay=none"):
        parse_strategy(f"l2e[residual={residual}]")
    with pytest.raises(ConfigError, match="residual must be one of none, tracker, lift, replan"):
        parse_strategy("l2e[replay=none;residual=open]")


def test_a_replanning_residual_agent_s_env_follows_each_new_plan(banks):
    from learning.runs.agent_task import make_bank_env
    from learning.runs.strategies import parse_strategy
    from shaping.plan_set import encode_plan

    cfg = ExperimentConfig(plans="bank.npz", task="push")
    env = make_bank_env(cfg, parse_strategy("l2e[replay=none;residual=replan]"), banks[0], 300, noise_p=0.5)
    inner = env.unwrapped
    zero = np.zeros(3, dtype=np.float32)
    followed = 0
    for config in range(3):
        obs, _ = env.reset(seed=config, options={"config": config})
        first = inner.plan
        for _ in range(300):
            obs, reward, terminated, truncated, info = env.step(zero)
            tracker = env._tracker
            assert inner.plan is tracker.plan  # the env follows the tracker's plan, its reward and encoding
            np.testing.assert_allclose(
                obs[inner.plan_columns], encode_plan(tracker.plan, inner.points), rtol=1e-6
            )
            if terminated or truncated:
                break
        followed += inner.plan is not first
        assert tracker.replans > 0 or inner.plan is first
    assert followed > 0  # half the steps noisy: some box strays and is planned for again
    plan = banks[0].plans[0]
    obs, _ = env.reset(seed=0, options={"config": 1})
    again = inner.follow(plan, obs)
    assert inner.plan is plan and again.shape == inner.observation_space.shape
    np.testing.assert_allclose(again[inner.plan_columns], encode_plan(plan, inner.points), rtol=1e-6)
    with pytest.raises(ConfigError, match="follow: expected a plan of the push task"):
        inner.follow("plan.npz", obs)


def test_a_residual_agent_with_reward_goal_earns_the_sparse_reward_alone(banks):
    from learning.runs.agent_task import make_bank_env
    from learning.runs.strategies import parse_strategy

    cfg = ExperimentConfig(plans="bank.npz", task="push")
    envs = [
        make_bank_env(cfg, parse_strategy(f"l2e[replay=none;residual=tracker;reward={r}]"), banks[0], 200)
        for r in ("fv", "goal")
    ]
    for env in envs:
        env.reset(seed=3, options={"config": 0})
    zero = np.zeros(3, dtype=np.float32)
    goal_rewards, shaped = [], 0
    for _ in range(200):
        (obs_f, r_f, *_, info_f), (obs_g, r_g, *_, info_g) = (env.step(zero) for env in envs)
        np.testing.assert_array_equal(obs_f, obs_g)  # the same seed: the same episode, another reward
        assert r_f == (1.0 if info_f["sparse_reward"] else info_f["potential"])
        assert r_g == float(info_g["sparse_reward"])
        goal_rewards.append(r_g)
        shaped += 0.0 < r_f < 1.0
    assert shaped > 0 and set(goal_rewards) <= {0.0, 1.0}
    with pytest.raises(ConfigError, match="reward=goal rewards a residual agent's corrections"):
        parse_strategy("l2e[replay=none;reward=goal]")
    with pytest.raises(ConfigError, match="reward must be one of fv, goal, got 'sparse'"):
        parse_strategy("l2e[replay=none;residual=replan;reward=sparse]")


def test_residual_lift_is_refused_for_pick_and_place_in_one_line(banks, tmp_path):
    from learning.runs.experiment_config import ExperimentConfig as Config

    with pytest.raises(ConfigError, match="residual=lift is for push, panda-push") as e:
        Config(plans="bank.npz", task="pick-place", strategies=["l2e[replay=none;residual=lift]"]).validate()
    assert "\n" not in str(e.value)


def test_run_trains_universal_agents_on_a_bank_and_refuses_scene_options(banks, tmp_path, capsys):
    _, train_file, _, test_file = banks
    run = tmp_path / "run"
    code, out, err = fvrs_in_process(
        capsys, "run", "push", "--plans", str(train_file), "--test-plans", str(test_file), "--agents", "1",
        "--rollouts", "1", "--eval-every", "1", "--workers", "1", "--out", str(run), "--no-progress",
        "--ddpg.learning-starts", "5", *TINY_TRAIN_ARGS,
    )  # fmt: skip
    assert code == 0, err
    assert "planned" not in out and (run / "report.md").is_file() and not (run / "plan.npz").exists()
    assert json.loads((run / "summary.json").read_text())["kind"] == "plan bank"
    code, _, err = fvrs_in_process(
        capsys, "run", "push", "--plans", str(train_file), "--goal", "0.5,0.5", "--out", str(tmp_path / "r2")
    )
    assert code == 2 and "the plan bank" in err and "Traceback" not in err


@pytest.mark.slow
def test_a_plan_bank_run_trains_on_a_local_ray(banks, tmp_path, capsys):
    pytest.importorskip("ray", reason="the ray extra is not installed")
    _, train_file, test, test_file = banks
    run = tmp_path / "ray"
    code, _, err = fvrs_in_process(
        capsys, "train", "--plans", str(train_file), "--test-plans", str(test_file), "--strategies", "l2e,her",
        "--agents", "1", "--rollouts", "2", "--eval-every", "1", "--executor", "ray", "--workers", "2",
        "--out", str(run), "--ddpg.learning-starts", "5", "--no-report", "--no-progress", *TINY_TRAIN_ARGS,
    )  # fmt: skip
    assert code == 0, err
    for label in ("l2e", "her"):
        done = json.loads((rundir.agent_dir(run, label, 0) / "done.json").read_text())
        assert done["rollouts"] == 2 and all(len(h["distances"]) == len(test.plans) for h in done["history"])


def test_tracker_demonstrations_store_the_tracker_s_actions_in_a_share_of_the_rollouts(banks):
    from learning.runs.agent_task import make_bank_env
    from learning.runs.strategies import parse_strategy
    from learning.runs.training import collect_rollout
    from planning.execution import PlanTracker
    from shaping.plan_env import TrackerDemonstrations

    cfg = ExperimentConfig(plans="bank.npz", task="push")
    strategy = parse_strategy("l2e[demos=1]")
    assert strategy.demos == 1.0
    env = TrackerDemonstrations(make_bank_env(cfg, strategy, banks[0], 30), 1.0)
    agent = PlanReplayDDPG(
        env.observation_space.shape[0], 3, 0.1, PlanSet(banks[0].plans), env.unwrapped.state_dim,
        "none", config=DDPGConfig.universal(learning_starts=10), rng=np.random.default_rng(0),
    )  # fmt: skip
    env.reset(seed=3)
    rollout = collect_rollout(env, agent, 30)
    tracker = PlanTracker(env.unwrapped.plan)
    expected = [tracker(o) for o in rollout["obs"]]
    np.testing.assert_allclose(rollout["actions"], np.array(expected), atol=1e-7)
    share = TrackerDemonstrations(make_bank_env(cfg, strategy, banks[0], 5), 0.3)
    demos = [share.reset(seed=s)[1]["demonstration"] for s in range(40)]
    assert 4 <= sum(demos) <= 20  # about 0.3 of 40
    with pytest.raises(ConfigError, match="must lie in"):
        parse_strategy("l2e[demos=2]")
    with pytest.raises(ConfigError, match="demos need residual=none"):
        parse_strategy("l2e[replay=none;residual=tracker;demos=0.5]")


def test_the_named_example_runs_at_the_noise_of_the_run_s_held_out_bank(tmp_path):
    from learning.runs.baselines import example_scene
    from sim import make_scene

    quiet, noisy = tmp_path / "quiet", tmp_path / "noisy"
    for run, noise in ((quiet, None), (noisy, 0.3)):
        run.mkdir()
        make_bank("push", 1, seed=3, workers=1, noise_p=noise).save(run / "test_plans.npz")
    assert example_scene(quiet, "push", "paper") == make_scene("push", "paper")
    scene = example_scene(noisy, "push", "paper")
    assert scene.noise_p == 0.3 and scene.example == make_scene("push", "paper").example
