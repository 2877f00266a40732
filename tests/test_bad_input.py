"""Bad input to fvrs train and fvrs run: one clear line and exit code 2, before any run directory is written."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import pytest
from learning_helpers import short_push_plan

from learning.agents.ddpg_config import DDPGConfig
from learning.runs.experiment import ExperimentConfig
from pipelines.cli import main
from sim.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory) -> Path:
    return short_push_plan().save(tmp_path_factory.mktemp("plan") / "short.npz")


def _train(plan_file: Path, out: Path, *extra: str) -> list[str]:
    # A run these options would start at once (one agent, one rollout) if nothing refused them.
    return [
        "train", "--plan", str(plan_file), "--out", str(out), "--strategies", "fv", "--agents", "1",
        "--rollouts", "1", "--test-episodes", "1", "--workers", "1", "--no-progress", *extra,
    ]  # fmt: skip


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize(
    ("option", "value", "named"),
    [
        ("--shaping.sigma", "0", "shaping.sigma"),
        ("--shaping.sigma", "-0.2", "shaping.sigma"),
        ("--shaping.sigma", "nan", "shaping.sigma"),
        ("--shaping.K", "inf", "shaping.K"),
        ("--shaping.gamma", "1.5", "shaping.gamma"),
        ("--ddpg.gamma", "0", "ddpg.gamma (--ddpg.gamma): expected a number in (0, 1], got 0.0"),
        ("--ddpg.gamma", "1.01", "ddpg.gamma"),
        ("--ddpg.epsilon", "-0.1", "ddpg.epsilon (--ddpg.epsilon): expected a number in [0, 1], got -0.1"),
        ("--ddpg.epsilon", "2", "ddpg.epsilon"),
        ("--ddpg.actor-lr", "-0.001", "ddpg.actor_lr"),
        ("--ddpg.critic-lr", "-1", "ddpg.critic_lr"),
        ("--ddpg.tau", "0", "ddpg.tau"),
        ("--ddpg.tau", "1.5", "ddpg.tau"),
        ("--ddpg.actor-hidden", "64,0", "ddpg.actor_hidden (--ddpg.actor-hidden): expected a list of integers >= 1"),
        ("--ddpg.critic-hidden", "-5", "ddpg.critic_hidden"),
        ("--ddpg.batch-size", "0", "ddpg.batch_size (--ddpg.batch-size): expected an integer >= 1, got 0"),
        ("--ddpg.buffer-size", "0", "ddpg.buffer_size"),
        ("--ppo.clip", "0", "ppo.clip"),
        ("--ppo.action-std", "0", "ppo.action_std"),
        ("--train.checkpoint-every", "0", "train.checkpoint_every (--train.checkpoint-every): expected an integer >= 1"),
        ("--train.min-rollout-steps", "400", "train.max_rollout_steps"),
        ("--test-steps", "0", "eval.max_steps (--test-steps): expected an integer >= 1, got 0"),
        ("--eval.success-distance", "0", "eval.success_distance"),
        ("--seed", "-1", "seed (--seed): expected an integer >= 0, got -1"),
        ("--workers", "-1", "workers (--workers): expected an integer >= 0, got -1"),
        ("--agents", "0", "agents (--agents)"),
        ("--rollouts", "0", "train.rollouts (--rollouts)"),
        ("--strategies", "fv[sigma=-1]", "strategy 'fv[sigma=-1]': sigma: expected a number in [1e-150, 1e+150]"),
        ("--strategies", "pb[gamma=0]", "strategy 'pb[gamma=0]': gamma"),
        ("--strategies", "fv,fv", "strategies (--strategies): expected distinct strategies"),
    ],
)  # fmt: skip
def test_a_bad_config_value_is_one_line_naming_the_field_and_writes_nothing(
    plan_file, tmp_path, capsys, option, value, named
):
    out = tmp_path / "run"
    assert main(_train(plan_file, out, f"{option}={value}")) == 2
    err = _one_line_error(capsys)
    assert named in err, err
    assert not out.exists()


@pytest.mark.parametrize(
    ("suffix", "text", "named"),
    [
        (".yaml", "strategies: 5\n", "strategies: expected a list"),
        (".yaml", "ddpg:\n  gamma: 2\n", "ddpg.gamma (--ddpg.gamma): expected a number in (0, 1], got 2.0"),
        (".toml", "[train]\ncheckpoint_every = 0\n", "train.checkpoint_every"),
        (".json", '{"eval": {"max_steps": 0}}', "eval.max_steps"),
        (".json", '{"workers": -1}', "workers"),
    ],
)
def test_a_bad_value_in_a_config_file_names_the_file_and_field(
    plan_file, tmp_path, capsys, suffix, text, named
):
    cfg = tmp_path / f"cfg{suffix}"
    cfg.write_text(text)
    out = tmp_path / "run"
    assert main(_train(plan_file, out, "--config", str(cfg))) == 2
    err = _one_line_error(capsys)
    assert str(cfg) in err and named in err, err
    assert not out.exists()


def test_configs_built_in_python_are_checked_too():
    with pytest.raises(ConfigError, match=r"ddpg.batch_size .*got 0"):
        ExperimentConfig(ddpg=DDPGConfig(batch_size=0))
    with pytest.raises(ConfigError, match=r"strategies .*got 'fv'"):
        dataclasses.replace(ExperimentConfig(), strategies="fv")
    with pytest.raises(ConfigError, match=r"algo \(--algo\): expected one of ddpg, ppo, got 'sac'"):
        ExperimentConfig(algo="sac")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="ddpg.gamma"):
        DDPGConfig(gamma=2.0).validate()


def test_a_malformed_config_json_on_resume_is_one_line(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text('{"agents": 2, "strategies": ["fv"')
    assert main(["train", "--resume", "--out", str(run), "--no-progress"]) == 2
    err = _one_line_error(capsys)
    assert "config.json" in err and "malformed JSON" in err, err
    (run / "config.json").write_text('{"agents": "many"}')
    assert main(["train", "--resume", "--out", str(run), "--no-progress"]) == 2
    assert "agents" in _one_line_error(capsys)
    (run / "config.json").write_text("[1, 2")
    assert main(["report", str(run)]) == 2  # the readers of finished runs too
    assert "config.json" in _one_line_error(capsys)


def test_an_out_that_cannot_be_a_directory_is_one_line(plan_file, tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    out = blocker / "run"
    assert main(_train(plan_file, out)) == 2
    err = _one_line_error(capsys)
    assert "cannot write the run directory" in err and str(out) in err, err


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only directories")
def test_a_read_only_out_is_one_line(plan_file, tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert main(_train(plan_file, ro / "run")) == 2
        assert "cannot write the run directory" in _one_line_error(capsys)
        assert main(_train(plan_file, ro)) == 2
        assert "cannot write the run directory" in _one_line_error(capsys)
    finally:
        ro.chmod(0o755)


def test_fvrs_run_into_an_unwritable_out_is_one_line(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    r = subprocess.run(
        [sys.executable, "-m", "pipelines.cli", "run", "push", "--example", "easy", "--agents", "1",
         "--rollouts", "1", "--out", str(blocker / "run"), "--no-progress"],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "cannot write the run directory" in r.stderr, r.stderr
