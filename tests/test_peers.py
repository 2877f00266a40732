"""SB3 peers under the paper's protocol (learning.runs.peers) and ``fvrs bench peers``: real SB3, real envs, tiny budgets."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from learning_helpers import record_sb3_models  # noqa: E402

import sim  # noqa: E402
from learning.runs.evaluation import EvalConfig  # noqa: E402
from learning.runs.peers import (  # noqa: E402
    PeerSettings,
    ProtocolCallback,
    RolloutLengthWrapper,
    peer_seeds,
    train_peer,
)
from learning.runs.training import TrainConfig, TrainingInterrupted  # noqa: E402
from planning.handmade import straight_plan  # noqa: E402
from sim.scene import make_scene  # noqa: E402
from tests.cli_helpers import fvrs_in_process  # noqa: E402

SMALL = PeerSettings(
    td3_kwargs={"policy_kwargs": {"net_arch": [16, 16]}, "learning_starts": 20, "batch_size": 32}
)
SHORT = TrainConfig(rollouts=6, max_rollout_steps=20)  # rollouts of 1..20 steps


def _eval(**kw) -> EvalConfig:
    return EvalConfig(**{"every": 2, "episodes": 1, "max_steps": 10, **kw})


@pytest.fixture(scope="module")
def plan():
    return straight_plan(make_scene("push", "easy"))


def test_rollout_lengths_are_uniform_on_1_to_300_and_reproducible_from_the_seed(plan):
    def lengths(seed: int, n: int) -> list[int]:
        env = RolloutLengthWrapper(sim.make_env(plan.scene), seed=seed)
        for _ in range(n):
            env.reset()
        env.close()
        return env.lengths

    drawn = lengths(7, 400)
    assert lengths(7, 400) == drawn
    assert lengths(8, 400) != drawn
    assert min(drawn) >= 1 and max(drawn) <= 300
    assert min(drawn) < 15 and max(drawn) > 285  # the whole range, not a part of it
    assert abs(np.mean(drawn) - 150.5) < 15


def test_an_episode_ends_truncated_after_its_drawn_length(plan):
    env = RolloutLengthWrapper(sim.make_env(plan.scene), seed=3)
    for _ in range(3):
        env.reset()
        steps, truncated, terminated = 0, False, False
        while not (truncated or terminated):
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            steps += 1
        assert (steps, truncated, terminated) == (env.lengths[-1], True, False)
    env.close()


@pytest.mark.slow
def test_the_callback_counts_rollouts_tests_every_e_and_stops_at_the_budget(plan):
    from stable_baselines3 import TD3

    train_env = RolloutLengthWrapper(sim.make_env(plan.scene), 1, 20, seed=1)
    test_env = sim.make_env(plan.scene, terminate_on_success=True)
    test_env.reset(seed=2)
    model = TD3("MlpPolicy", train_env, seed=0, device="cpu", **SMALL.td3_kwargs)
    never = _eval(success_distance=1e-9)
    callback = ProtocolCallback(test_env, TrainConfig(rollouts=5, max_rollout_steps=20), never)
    model.learn(10_000, callback=callback)
    assert callback.rollouts == 5
    assert callback.transitions == sum(train_env.lengths[:5]) == model.num_timesteps
    assert [h.rollouts for h in callback.history] == [0, 2, 4, 5]  # at the start, every E, at the budget
    assert [h.transitions for h in callback.history][-1] == callback.transitions
    assert callback.rollouts_to_success is None


@pytest.mark.parametrize("method", ["td3-her", "td3-fv"])
def test_training_halts_once_consistently_successful(plan, method):
    # d_a < 100 always holds: the first test after training starts is a success.
    always = _eval(success_distance=100.0, at_start=False)
    r = train_peer(method, plan, seed=0, train=SHORT, evaluation=always, settings=SMALL).result
    assert (r.rollouts, r.rollouts_to_success, len(r.history)) == (2, 2, 1)
    assert r.transitions_to_success == r.transitions > 0
    at_start = train_peer(
        method, plan, seed=0, train=SHORT, evaluation=_eval(success_distance=100.0), settings=SMALL
    )
    assert (at_start.result.rollouts, at_start.result.rollouts_to_success) == (0, 0)


@pytest.mark.slow
def test_one_seed_reproduces_a_peer_and_another_seed_differs(plan):
    def run(seed: int):
        r = train_peer("td3-fv", plan, seed=seed, train=SHORT, evaluation=_eval(), settings=SMALL).result
        return r.transitions, [h.d_a for h in r.history]

    first = run(0)
    assert run(0) == first
    assert run(1) != first


class _Stop(Exception):
    pass


@pytest.mark.parametrize("method", ["td3-fv", "td3-her", "tqc-her-zoo"])
def test_a_stopped_peer_continues_from_its_checkpoint_as_if_never_stopped(
    plan, method, tmp_path, monkeypatch
):
    import torch

    from learning.runs import peers

    models = record_sb3_models(monkeypatch)
    train, evaluation = TrainConfig(rollouts=8, max_rollout_steps=20), _eval(every=2, episodes=2)
    whole = train_peer(method, plan, seed=3, train=train, evaluation=evaluation, settings=SMALL).result

    ckpt = tmp_path / "ckpt"

    def stop_at_6(record) -> None:
        if record.rollouts == 6:
            raise _Stop  # as a kill would, between the checkpoints after the tests at 4 and at 6

    with pytest.raises(_Stop):
        train_peer(
            method, plan, seed=3, train=train, evaluation=evaluation, settings=SMALL, on_test=stop_at_6,
            checkpoint_dir=ckpt,
        )  # fmt: skip
    pointer = json.loads((ckpt / "current.json").read_text())
    assert pointer == {"folder": "ckpt-000004"} and sorted(p.name for p in ckpt.iterdir()) == [
        "ckpt-000004",
        "current.json",
    ]
    assert [r.rollouts for r in peers.checkpointed_tests(ckpt)] == [0, 2, 4]  # what resuming shows
    assert peers.checkpointed_tests(tmp_path / "none") == []
    seen = []
    resumed = train_peer(
        method, plan, seed=3, train=train, evaluation=evaluation, settings=SMALL, checkpoint_dir=ckpt,
        on_test=lambda r: seen.append(r.rollouts),
    ).result  # fmt: skip
    assert seen == [6, 8]  # the tests after the checkpoint's, not those before it
    assert [h.rollouts for h in resumed.history] == [h.rollouts for h in whole.history] == [0, 2, 4, 6, 8]
    assert resumed.transitions == whole.transitions
    assert [h.distances for h in resumed.history] == [h.distances for h in whole.history]
    assert not ckpt.exists()  # removed once the agent finished
    # The same networks, optimiser steps and replay buffer as the uninterrupted agent's.
    first, last = models[0], models[-1]
    assert first.num_timesteps == last.num_timesteps and first._n_updates == last._n_updates > 0
    for name, p in first.policy.state_dict().items():
        assert torch.equal(p, last.policy.state_dict()[name]), name
    if method.startswith("tqc"):  # TQC's learnt entropy coefficient, which the policy does not hold
        assert torch.equal(first.log_ent_coef, last.log_ent_coef)
        assert not torch.equal(first.log_ent_coef, torch.zeros(1))  # it did learn
    buf_a, buf_b = first.replay_buffer, last.replay_buffer
    assert buf_a.pos == buf_b.pos
    obs_a, obs_b = buf_a.observations, buf_b.observations
    if isinstance(obs_a, dict):
        obs_a, obs_b = obs_a["observation"], obs_b["observation"]
    np.testing.assert_array_equal(obs_a[: buf_a.pos], obs_b[: buf_b.pos])


def _seed_with_a_short_first_rollout(plan) -> int:
    """A seed whose agent 0 first rolls out at most 100 steps: SB3 (learning_starts 100) then takes no
    gradient step with its 400 x 300 networks, which keeps the end-to-end test to seconds."""
    for seed in range(100):
        env = RolloutLengthWrapper(sim.make_env(plan.scene), seed=peer_seeds(seed, 0)["lengths"])
        env.reset()
        env.close()
        if env.lengths[0] <= 100:
            return seed
    raise AssertionError("no seed below 100 draws a first rollout of at most 100 steps")


@pytest.fixture(scope="module")
def comparison(tmp_path_factory, plan):
    """`fvrs bench peers` end to end on the smallest budget (1 agent per method, 1 rollout): its output
    directory and parsed JSON line."""
    from pipelines.cli import main

    out = tmp_path_factory.mktemp("peers") / "cmp"
    seed = _seed_with_a_short_first_rollout(plan)
    args = ["bench", "peers", "push", "--example", "easy", "--agents", "1", "--rollouts", "1", "--eval-every", "1",
            "--test-episodes", "1", "--workers", "1", "--seed", str(seed), "--out", str(out)]  # fmt: skip
    with contextlib.redirect_stdout(io.StringIO()) as stdout:
        assert main(args) == 0
    return out, json.loads(stdout.getvalue().strip().splitlines()[-1]), stdout.getvalue()


@pytest.mark.slow
def test_bench_peers_runs_end_to_end_and_writes_the_table_figure_and_json(comparison):
    out, line, printed = comparison
    # Every test of an SB3 agent prints a progress line: the untrained policy's, then after the rollout.
    her = [x.strip() for x in printed.splitlines() if x.strip().startswith("SB3 TD3+HER #0: rollout")]
    assert [x.split(",")[0] for x in her] == ["SB3 TD3+HER #0: rollout 0/1", "SB3 TD3+HER #0: rollout 1/1"]
    assert all(" d_a " in x and "(best " in x for x in her)
    assert line["benchmark"] == "peers" and (line["task"], line["example"]) == ("push", "easy")
    methods = line["methods"]
    assert set(methods) == {"fvrs DDPG fv", "SB3 TD3+HER", "SB3 TD3 fv"}
    for row in methods.values():
        assert (row["agents"], row["rollout_budget"]) == (1, 1)
        assert row["median_transitions"] >= 1 and row["best_d_a"] > 0
    report = (out / "report.md").read_text()
    for name in methods:
        assert f"| {name} | 1 | 1 |" in report  # one table row per method
    assert (out / "top_quartile.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "success_fraction.png").read_bytes()[:4] == b"\x89PNG"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["methods"]["SB3 TD3+HER"]["settings"]["net_arch"] == [400, 300]  # SB3's default networks
    assert summary["methods"]["SB3 TD3+HER"]["settings"]["replay_buffer"] == "HerReplayBuffer"
    assert summary["methods"]["SB3 TD3 fv"]["settings"]["replay_buffer"] == "ReplayBuffer"
    assert summary["protocol"]["max_rollout_steps"] == 300
    assert (out / "fvrs" / "report.md").is_file()  # fvrs's own run, with its own report
    assert json.loads((out / "peers" / "td3-her" / "000.json").read_text())["rollouts"] == 1
    # Atomic writes leave no temporary files (sim.atomic_file names them ".<stem>.<random><suffix>").
    assert not [p for p in out.rglob(".*") if p.suffix in (".json", ".png", ".md")]


@pytest.mark.slow
def test_fvrs_report_writes_a_stopped_comparison_with_its_unfinished_agent(comparison, tmp_path, capsys):
    import shutil

    from planning.plan import Plan

    out, _, _ = comparison
    stopped = tmp_path / "stopped"
    shutil.copytree(out, stopped)
    options = json.loads((stopped / "peers" / "options.json").read_text())
    options["options"]["rollouts"] = 3  # as if started with --rollouts 3 and stopped during the second
    (stopped / "peers" / "options.json").write_text(json.dumps(options))
    (stopped / "peers" / "td3-fv" / "000.json").unlink()
    ckpt = stopped / "peers" / "td3-fv" / "000.ckpt"
    seed = options["options"]["seed"]
    with pytest.raises(TrainingInterrupted):  # stopped right after its checkpoint after the first rollout
        train_peer(
            "td3-fv", Plan.load(stopped / "plan.npz"), seed=seed, train=TrainConfig(rollouts=3),
            evaluation=EvalConfig(every=1, episodes=1), checkpoint_dir=ckpt,
            should_stop=lambda: (ckpt / "current.json").is_file(),
        )  # fmt: skip
    for p in ("report.md", "summary.json"):
        (stopped / p).unlink()

    code, stdout, err = fvrs_in_process(capsys, "report", str(stopped))
    assert code == 0, err
    assert f"report: {stopped / 'report.md'}" in stdout
    report = (stopped / "report.md").read_text()
    assert "**Not finished**: SB3 TD3 fv #0 after 1 rollouts." in report
    assert "| SB3 TD3 fv | 1 | 3 | 0 |" in report  # its table row: 1 agent, budget 3, not successful
    summary = json.loads((stopped / "summary.json").read_text())
    assert set(summary["methods"]) == {"fvrs DDPG fv", "SB3 TD3+HER", "SB3 TD3 fv"}
    fv = summary["methods"]["SB3 TD3 fv"]
    assert fv["settings"]["replay_buffer"] == "ReplayBuffer" and fv["median_transitions"] >= 1
    assert summary["methods"]["SB3 TD3+HER"]["agents"] == 1  # finished, kept

    code, _, err = fvrs_in_process(
        capsys, "report", str(stopped), "--finished-only", "-o", str(tmp_path / "f")
    )
    assert code == 0, err
    assert set(json.loads((tmp_path / "f" / "summary.json").read_text())["methods"]) == {
        "fvrs DDPG fv",
        "SB3 TD3+HER",
    }
    assert "Not finished" not in (tmp_path / "f" / "report.md").read_text()

    (stopped / "peers" / "options.json").write_text("{not json")
    code, _, err = fvrs_in_process(capsys, "report", str(stopped))
    assert (
        code == 2
        and "options.json: unreadable or malformed JSON" in err
        and len(err.strip().splitlines()) == 1
    )


@pytest.mark.slow
def test_fvrs_run_supplies_fvrs_agents_plan_and_protocol_and_contradicting_it_is_refused(
    comparison, tmp_path, capsys
):
    out, first, _ = comparison
    again = tmp_path / "again"
    code, stdout, err = fvrs_in_process(
        capsys, "bench", "peers", "--fvrs-run", str(out / "fvrs"), "--peers", "td3-her", "--workers", "1",
        "--out", str(again),
    )  # fmt: skip
    assert code == 0, err
    line = json.loads(stdout.strip().splitlines()[-1])
    assert set(line["methods"]) == {"fvrs DDPG fv", "SB3 TD3+HER"}
    assert line["methods"]["fvrs DDPG fv"] == first["methods"]["fvrs DDPG fv"]
    assert (line["agents"], line["rollouts"]) == (1, 1)  # the run's
    assert (again / "plan.npz").read_bytes() == (out / "plan.npz").read_bytes()
    code, _, err = fvrs_in_process(
        capsys,
        "bench",
        "peers",
        "--fvrs-run",
        str(out / "fvrs"),
        "--eval-every",
        "5",
        "--out",
        str(tmp_path / "x"),
    )
    assert code == 2 and "--eval-every 5 contradicts the eval.every 1" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "x").exists()

    # --resume --fvrs-run: another finished run of the same plan and protocol takes the first's place,
    # the SB3 agents stay.
    import shutil

    other = tmp_path / "other"
    shutil.copytree(out / "fvrs", other)
    kept = (again / "peers" / "td3-her" / "000.json").read_bytes()
    code, stdout, err = fvrs_in_process(
        capsys, "bench", "peers", "--resume", "--out", str(again), "--fvrs-run", str(other), "--workers", "1"
    )
    assert code == 0, err
    assert "1 peer agent(s) already finished, kept" in stdout
    assert (again / "peers" / "td3-her" / "000.json").read_bytes() == kept
    assert json.loads((again / "peers" / "options.json").read_text())["fvrs_run"] == str(other)
    # ... but not one of another protocol, nor in a comparison that trained its own fvrs agents.
    config = json.loads((other / "config.json").read_text())
    config["eval"]["every"] = 5
    (other / "config.json").write_text(json.dumps(config))
    code, _, err = fvrs_in_process(
        capsys, "bench", "peers", "--resume", "--out", str(again), "--fvrs-run", str(other)
    )
    assert code == 2 and "contradicts the eval.every 5" in err and len(err.strip().splitlines()) == 1
    from planning.plan import Plan

    config["eval"]["every"] = 1
    (other / "config.json").write_text(json.dumps(config))
    moved = Plan.load(other / "plan.npz")
    states = moved.states.copy()
    states[1:] += 0.01  # the same start, another path
    Plan(states, moved.scene).save(other / "plan.npz")
    code, _, err = fvrs_in_process(
        capsys, "bench", "peers", "--resume", "--out", str(again), "--fvrs-run", str(other)
    )
    assert code == 2 and "its plan differs from the one the peers" in err
    code, _, err = fvrs_in_process(
        capsys, "bench", "peers", "--resume", "--out", str(out), "--fvrs-run", str(out / "fvrs")
    )
    assert code == 2 and "trained its own fvrs agents" in err


@pytest.mark.parametrize(
    "options, message",
    [
        (["--agents", "0"], "--agents: expected 1 or more, got 0"),
        (["--rollouts", "-3"], "--rollouts: expected 1 or more"),
        (["--eval-every", "x"], "--eval-every: invalid int value"),
        (["--peers", "td3-sac"], "--peers: unknown peer 'td3-sac'"),
        (["--peers", "td3-her,td3-her"], "--peers: expected distinct peers"),
        (["--strategies", "fvx"], "strategy 'fvx'"),
        (["--example", "nope"], "unknown push example 'nope'"),
        (["--workers", "-1"], "--workers"),
        (["--max-retries", "-1"], "--max-retries: expected 0 or more, got -1"),
        (["--threads", "0"], "--threads: expected 1 or more, got 0"),
        (["--executor", "dask"], "--executor: invalid choice: 'dask'"),
        (
            ["--address", "10.0.0.1:6379"],
            "--address 10.0.0.1:6379: a Ray cluster's address; it needs --executor ray",
        ),
        (["--fvrs-run", "/nonexistent/run"], "no fvrs run there"),
        (["--agent=2"], "unrecognized arguments: --agent=2"),
    ],
)
def test_bad_options_give_one_line_and_exit_2(tmp_path, capsys, options, message):
    out = tmp_path / "out"
    code, _, err = fvrs_in_process(capsys, "bench", "peers", *options, "--out", str(out))
    assert code == 2
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()  # refused before anything was written


def test_a_non_empty_out_is_refused(tmp_path, capsys):
    (tmp_path / "other.txt").write_text("x")
    code, _, err = fvrs_in_process(capsys, "bench", "peers", "--out", str(tmp_path))
    assert code == 2 and "not an empty directory" in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_resume_keeps_finished_peers_retrains_the_others_and_refuses_new_options(tmp_path, capsys, plan):
    out = tmp_path / "cmp"
    seed = _seed_with_a_short_first_rollout(plan)
    args = ["bench", "peers", "push", "--example", "easy", "--agents", "1", "--rollouts", "1", "--eval-every", "1",
            "--test-episodes", "1", "--workers", "1", "--seed", str(seed), "--out", str(out)]  # fmt: skip
    code, stdout, err = fvrs_in_process(capsys, *args)
    assert code == 0, err
    first = json.loads(stdout.strip().splitlines()[-1])
    kept = (out / "peers" / "td3-her" / "000.json").read_bytes()
    (out / "peers" / "td3-fv" / "000.json").unlink()  # as if stopped while this agent trained

    code, stdout, err = fvrs_in_process(
        capsys, "bench", "peers", "--resume", "--out", str(out), "--workers", "1"
    )
    assert code == 0, err
    assert "1 peer agent(s) already finished, kept" in stdout
    again = json.loads(stdout.strip().splitlines()[-1])
    assert (out / "peers" / "td3-her" / "000.json").read_bytes() == kept
    for name, row in first["methods"].items():  # the same seeds give the same results (wall times aside)
        assert {k: v for k, v in again["methods"][name].items() if "wall" not in k} == {
            k: v for k, v in row.items() if "wall" not in k
        }, name

    # the comparison's wall time sums its two calls (each a record of peers/invocations.json)
    records = json.loads((out / "peers" / "invocations.json").read_text())
    assert len(records) == 2 and all(s["ended"] and not s["interrupted"] for s in records)
    assert again["wall_s"] >= sum(s["wall_s"] for s in records) - 0.2 > 0
    assert (
        f"{again['wall_s']:.0f} s wall time over 2 invocation(s); the SB3 agents' training time summed"
        in (out / "report.md").read_text()
    )
    (out / "peers" / "invocations.json").unlink()  # a comparison from before fvrs recorded its calls
    code, stdout, err = fvrs_in_process(
        capsys, "bench", "peers", "--resume", "--out", str(out), "--workers", "1"
    )
    assert code == 0, err
    assert "over 1 invocation(s); earlier calls not recorded, not counted" in (out / "report.md").read_text()

    code, _, err = fvrs_in_process(capsys, "bench", "peers", "--resume", "--out", str(out), "--agents", "2")
    assert code == 2 and "leave out --agents" in err and len(err.strip().splitlines()) == 1
    code, _, err = fvrs_in_process(capsys, "bench", "peers", "--resume", "--out", str(tmp_path / "none"))
    assert code == 2 and "no comparison to resume there" in err


@pytest.mark.parametrize("stop", ["interrupt", "failure"])
def test_a_stopped_comparison_names_its_own_resume_command(tmp_path, capsys, monkeypatch, stop):
    from learning.runs.experiment import AgentFailedError
    from pipelines.benchmarks import peers as bench_peers

    def stopped(cfg, args):  # the signature of _train_fvrs
        if stop == "interrupt":
            raise KeyboardInterrupt
        raise AgentFailedError("1 agent(s) failed, e.g. fv #0: boom", f"rerun with --resume --out {cfg.out}")

    monkeypatch.setattr(bench_peers, "_train_fvrs", stopped)
    out = tmp_path / "cmp"
    args = ["bench", "peers", "push", "--example", "easy", "--agents", "1", "--rollouts", "1",
            "--workers", "1", "--out", str(out)]  # fmt: skip
    code, _, err = fvrs_in_process(capsys, *args)
    assert code == (130 if stop == "interrupt" else 2), err
    assert f"fvrs bench peers --resume --out {out} continues the comparison" in err
    assert "/fvrs" not in err and len(err.strip().splitlines()) == 1
    (record,) = json.loads((out / "peers" / "invocations.json").read_text())  # the stopped call counts
    assert record["ended"] and record["interrupted"] is (stop == "interrupt")
    if stop == "failure":
        assert "fv #0: boom" in err
