"""The learner's options have bounds: what the machine can hold, one rule for hidden layers, finite
learning rates, and a divergence that stops the agent with one line instead of a resume hint."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from learning_helpers import short_push_plan
from point_env import PointReachEnv

from learning.agents.ddpg import DDPG
from learning.agents.ddpg_config import DDPGConfig
from learning.agents.heads import HeadsDDPG
from learning.agents.ppo import PPO
from learning.agents.ppo_config import PPOConfig
from learning.runs.experiment_config import ExperimentConfig
from learning.runs.training import TrainConfig, collect_rollout
from sim.errors import ConfigError, FvrsError

# learning.runs.resources and learning.config.validation's DivergedError are imported in the tests that use them:
# each test then fails on its own on code without them.
MAX_LAYER_WIDTH = 1_000_000

ROOT = Path(__file__).resolve().parents[1]
TINY = (
    "--strategies", "fv", "--agents", "1", "--rollouts", "1", "--workers", "1", "--no-progress",
    "--test-episodes", "1", "--test-steps", "5", "--train.max-rollout-steps", "5", "--no-train.tensorboard",
)  # fmt: skip


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory) -> Path:
    return short_push_plan().save(tmp_path_factory.mktemp("plan") / "plan.npz")


def _fvrs(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pipelines.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


def _one_line_error(r: subprocess.CompletedProcess) -> str:
    assert r.returncode == 2, (r.stdout, r.stderr)
    err = r.stderr.strip()
    assert err.count("\n") == 0 and "Traceback" not in err, err
    return err


# -- 1. what a run needs of the machine, checked before the run directory is written ----------------


@pytest.mark.parametrize(
    ("option", "value", "named"),
    [
        # 1e12 rows x 25 floats: 100 TB of replay buffer per agent
        ("--ddpg.buffer-size", "1000000000000", "--ddpg.buffer-size 1000000000000: the replay buffer needs"),
        # two layers of a million units: 1e12 weights, 20 TB per head with targets, gradients and Adam
        ("--ddpg.actor-hidden", "1000000,1000000", "--ddpg.actor-hidden 1000000,1000000: the networks need"),
    ],
)
@pytest.mark.parametrize("command", ["train", "run"])
def test_a_run_too_big_for_the_machine_is_one_line_with_its_figures_and_writes_nothing(
    plan_file, tmp_path, command, option, value, named
):
    out = tmp_path / "run"
    where = ["--plan", str(plan_file)] if command == "train" else ["push", "--example", "easy"]
    err = _one_line_error(_fvrs(command, *where, "--out", str(out), *TINY, option, value))
    assert named in err and " TB per agent" in err and "of memory" in err, err
    assert "this machine has" in err and "lower " + option in err, err
    assert not out.exists()


def _cfg(tmp_path: Path, **kw) -> ExperimentConfig:
    cfg = ExperimentConfig(
        task="push",
        strategies=("fv",),
        agents=1,
        workers=2,
        out=str(tmp_path / "run"),
        ddpg=DDPGConfig(),
        train=TrainConfig(rollouts=1, max_rollout_steps=5, tensorboard=False),
    )
    return dataclasses.replace(cfg, **kw)


def _machine(monkeypatch, memory: float, disk: float) -> Any:
    """learning.runs.resources on a machine of ``memory`` bytes and ``disk`` free bytes."""
    from learning.runs import resources

    monkeypatch.setattr(resources, "machine_memory", lambda: int(memory))
    monkeypatch.setattr(resources, "free_disk", lambda path: int(disk))
    return resources


def test_the_replay_buffer_counts_rows_times_row_width_times_4_bytes_per_worker(tmp_path, monkeypatch):
    resources = _machine(monkeypatch, memory=3e9, disk=1e12)
    # push: 10 observation numbers, 3 action numbers: rows of 2 * 10 + 3 + 2 = 25 floats, 100 bytes
    needs = resources.ddpg_needs(DDPGConfig(buffer_size=1000), 10, 3)
    assert needs[0].memory == needs[0].disk == 1000 * 25 * 4
    # HER: the goal widens the row to 31 floats, and k = 4 relabelled rows per transition
    assert resources.ddpg_needs(DDPGConfig(buffer_size=1000), 10, 3, her_k=4)[0].disk == 5 * 1000 * 31 * 4
    cfg = _cfg(tmp_path, agents=4, ddpg=DDPGConfig(buffer_size=10_000_000))  # 1 GB per agent
    with pytest.raises(ConfigError) as e:  # 2 workers x 1 GB fit 3 GB; 4 do not
        resources.check_resources(dataclasses.replace(cfg, workers=4))
    assert str(e.value).startswith("--ddpg.buffer-size 10000000: the replay buffer needs 1.0 GB per agent")
    assert "(x4 workers: 4.0 GB), this machine has 3.0 GB of memory" in str(e.value)
    resources.check_resources(cfg)
    resources.check_resources(dataclasses.replace(cfg, workers=8, agents=2))  # no more workers than agents


def test_the_networks_count_weights_gradients_target_and_two_moments(tmp_path, monkeypatch):
    resources = _machine(monkeypatch, memory=8e9, disk=1e12)
    c = DDPGConfig(actor_hidden=(64, 64), critic_hidden=(32,))
    actor = (10 * 64 + 64) + (64 * 64 + 64) + (64 * 3 + 3)
    critic = (13 * 32 + 32) + (32 + 1)
    assert resources.ddpg_needs(c, 10, 3)[1].memory == (actor + critic) * 4 * 5
    three = resources.ddpg_needs(dataclasses.replace(c, heads=3, bootstrap_p=0.5), 10, 3)
    assert three[1].memory == 3 * (actor + critic) * 4 * 5
    assert three[0].memory == 100_000 * 25 * 4 + 2 * 3 * 100_000  # + a mask byte per head and row, twice
    policy, value = (10 * 64 + 64) + (64 * 3 + 3), (10 * 64 + 64) + (64 + 1)
    ppo = resources.ppo_needs(PPOConfig(hidden=(64,)), 10, 3, 300)
    assert ppo[0].memory == (policy + value) * 4 * 4
    with pytest.raises(
        ConfigError, match=r"^--ppo.hidden 100000,100000: the networks need 320.\d GB per agent"
    ):
        resources.check_resources(_cfg(tmp_path, algo="ppo", ppo=PPOConfig(hidden=(100_000, 100_000))))
    with pytest.raises(ConfigError, match=r"^--ppo.steps-per-update 10000000000: the collected rollouts"):
        resources.check_resources(_cfg(tmp_path, algo="ppo", ppo=PPOConfig(steps_per_update=10**10)))


def test_the_disk_bound_counts_every_agents_replay_file_less_what_a_resume_has_written(tmp_path, monkeypatch):
    resources = _machine(monkeypatch, memory=1e12, disk=90e6)
    cfg = _cfg(tmp_path, agents=10, ddpg=DDPGConfig(buffer_size=100_000))  # 10 MB each, 100 MB in all
    with pytest.raises(ConfigError) as e:
        resources.check_resources(cfg)
    msg = str(e.value)
    assert msg.startswith("--ddpg.buffer-size 100000: the replay buffer needs 10.0 MB of disk per agent")
    # per agent also its checkpoints (64 x 64 networks without gradients, twice: 0.3 MB)
    assert msg.endswith(
        f"(10.3 MB with the rest; x10 agents: 103.3 MB), {tmp_path} has 90.0 MB free; lower "
        "--ddpg.buffer-size or --agents"
    ), msg  # the run directory's nearest existing parent
    # On --resume the files already written are part of the need and no longer free.
    replay = tmp_path / "run" / "agents" / "fv" / "000" / "replay.npy"
    replay.parent.mkdir(parents=True)
    replay.write_bytes(b"\1" * 20_000_000)
    resources.check_resources(dataclasses.replace(cfg, resume=True))


def test_resume_is_checked_too_with_the_workers_it_asks_for(tmp_path, monkeypatch):
    import json

    from pipelines.cli import build_parser
    from pipelines.commands.train import config_from_args

    run = tmp_path / "run"
    run.mkdir()
    stored = _cfg(tmp_path, agents=4, workers=1, ddpg=DDPGConfig(buffer_size=10_000_000))  # 1 GB per agent
    (run / "config.json").write_text(json.dumps(stored.to_dict() | {"plan": "plan.npz", "out": "."}))
    _machine(monkeypatch, memory=3e9, disk=1e12)
    config_from_args(build_parser().parse_args(["train", "--resume", "--out", str(run)]))
    with pytest.raises(
        ConfigError, match=r"^--ddpg.buffer-size 10000000: .* \(x4 workers: 4.0 GB\), this machine"
    ):
        config_from_args(
            build_parser().parse_args(["train", "--resume", "--out", str(run), "--workers", "4"])
        )


# -- 2. one rule for hidden layer lists ---------------------------------------------------------------


@pytest.mark.parametrize(
    ("config", "field"),
    [(DDPGConfig, "actor_hidden"), (DDPGConfig, "critic_hidden"), (PPOConfig, "hidden")],
)
def test_hidden_layers_are_widths_in_1_to_a_million_or_none_for_a_linear_network(config, field):
    section = "ppo" if config is PPOConfig else "ddpg"
    config(**{field: ()}).validate()  # a linear network
    config(**{field: (MAX_LAYER_WIDTH, 1)}).validate()
    for bad in [(0, 0), (64, 0), (-5,), (MAX_LAYER_WIDTH + 1,), (64,) * 101, (64.0,)]:
        with pytest.raises(ConfigError) as e:
            config(**{field: bad}).validate()
        option = f"--{section}.{field.replace('_', '-')}"
        assert str(e.value) == (
            f"{section}.{field} ({option}): expected a list of integers >= 1, each <= 1000000, at most 100 of "
            f"them (empty: a linear network), got {bad!r}"
        )


def test_linear_networks_train():
    env = PointReachEnv()
    ddpg = DDPG(3, 3, 0.1, DDPGConfig(actor_hidden=(), critic_hidden=(), learning_starts=8, batch_size=8))
    ddpg.observe_rollout(collect_rollout(env, ddpg, 20))
    assert set(ddpg.update(20)) == {"critic_loss", "actor_loss"}
    ppo = PPO(3, 3, 0.1, PPOConfig(hidden=(), steps_per_update=16, minibatch_size=8))
    ppo.observe_rollout(collect_rollout(env, ppo, 20))
    assert np.isfinite(list(ppo.update(20).values())).all()


# -- 3. learning rates in range, and divergence as one line ---------------------------------------------


@pytest.mark.parametrize("lr", [1e308, float("inf"), float("nan"), 0.0, -1e-3, 1.5])
@pytest.mark.parametrize(("config", "section"), [(DDPGConfig, "ddpg"), (PPOConfig, "ppo")])
def test_learning_rates_are_finite_in_0_to_1(config, section, lr):
    config(actor_lr=1.0, critic_lr=1e-6).validate()
    for name in ("actor_lr", "critic_lr"):
        with pytest.raises(ConfigError, match=rf"^{section}.{name} \(--{section}.{name.replace('_', '-')}\): "
                           r"expected a number in \(0, 1\]"):  # fmt: skip
            config(**{name: lr}).validate()


def test_a_huge_learning_rate_is_one_line_and_writes_nothing(plan_file, tmp_path):
    out = tmp_path / "run"
    err = _one_line_error(
        _fvrs("train", "--plan", str(plan_file), "--out", str(out), *TINY, "--ddpg.actor-lr", "1e308")
    )
    assert "ddpg.actor_lr (--ddpg.actor-lr): expected a number in (0, 1], got 1e+308" in err
    assert not out.exists()


def _filled(agent, env, rollouts: int = 3) -> None:
    for _ in range(rollouts):
        agent.observe_rollout(collect_rollout(env, agent, 20))


@pytest.mark.parametrize(
    "kw",
    [{}, {"actor_output": "layernorm"}, {"heads": 3, "bootstrap_p": 0.5}],
    ids=["tanh", "layernorm-actor", "heads"],
)
def test_a_diverging_ddpg_update_raises_diverged_error_naming_the_rollout_and_the_learning_rates(kw):
    from learning.config.validation import DivergedError

    # Direct construction skips the config's check: what --ddpg.actor-lr 1e308 did before it.
    c = DDPGConfig(actor_lr=1e308, learning_starts=8, batch_size=8, **kw)
    agent = HeadsDDPG(3, 3, 0.1, c) if c.heads > 1 else DDPG(3, 3, 0.1, c)
    env = PointReachEnv()
    _filled(agent, env, 1)
    with pytest.raises(DivergedError) as e:
        agent.update(20)
    msg = str(e.value)
    assert isinstance(e.value, FvrsError) and "\n" not in msg
    assert " at rollout 1 (gradient steps 1-" in msg, msg
    assert msg.endswith("; lower --ddpg.critic-lr / --ddpg.actor-lr in a new run"), msg
    assert msg.startswith("head 0: the ") == (c.heads > 1), msg


def test_a_default_update_is_not_a_divergence():
    agent = DDPG(3, 3, 0.1, DDPGConfig.paper(heads=1, bootstrap_p=1.0, learning_starts=8, batch_size=8))
    _filled(agent, PointReachEnv())
    assert np.isfinite(list(agent.update(20).values())).all()


def test_a_diverging_ppo_update_raises_diverged_error():
    from learning.config.validation import DivergedError

    agent = PPO(3, 3, 0.1, PPOConfig(actor_lr=1e30, critic_lr=1e30, steps_per_update=16, minibatch_size=8))
    _filled(agent, PointReachEnv(), 1)
    with pytest.raises(DivergedError, match=r"at PPO update 1 .*; lower --ppo.critic-lr / --ppo.actor-lr"):
        agent.update(20)


class _Policy:
    """An algorithm whose exploring action turns non-finite at step 2."""

    config = DDPGConfig()

    def __init__(self) -> None:
        self.calls = 0

    def explore(self, obs):
        self.calls += 1
        return np.full(3, np.nan if self.calls == 3 else 0.01, dtype=np.float32)


class _CountingEnv(PointReachEnv):
    def __init__(self, reward: float = 0.0) -> None:
        super().__init__(noise_p=0.0)
        self.steps, self.reward = 0, reward

    def step(self, action):
        self.steps += 1
        obs, _, term, trunc, info = super().step(action)
        return obs, self.reward, term, trunc, info


def test_a_non_finite_action_stops_the_rollout_before_the_env_steps_with_it():
    from learning.config.validation import DivergedError

    env = _CountingEnv()
    with pytest.raises(
        DivergedError, match=r"^the exploring action became \[nan, nan, nan\] at step 2 of a "
    ):
        collect_rollout(env, _Policy(), 10)
    assert env.steps == 2


def test_a_reward_beyond_float32_is_a_divergence_of_the_reward_scale():
    from learning.config.validation import DivergedError

    with pytest.raises(
        DivergedError, match=r"training reward 1e\+300 at step 0 .* lower the strategy's reward"
    ):
        collect_rollout(_CountingEnv(reward=1e300), _Policy(), 2)


def test_a_diverging_agent_is_one_line_without_resume_and_is_not_retried(plan_file, tmp_path):
    # pb with K = 1e30: rewards of ~1e28, whose squared TD errors overflow the critic's float32 loss
    # at the first update (before this check the agent trained on, its critic loss inf).
    out = tmp_path / "run"
    t0 = time.monotonic()
    r = _fvrs(
        "train", "--plan", str(plan_file), "--out", str(out), *TINY, "--strategies", "pb[K=1e30]",
        "--preset", "ddpg", "--rollouts", "5", "--ddpg.learning-starts", "5", "--ddpg.batch-size", "8",
        "--max-retries", "3",
    )  # fmt: skip
    wall = time.monotonic() - t0
    err = _one_line_error(r)
    assert err.startswith("fvrs train: error: agent pb[K=1e30] #0: the critic loss became inf at rollout "), (
        err
    )
    assert "lower the strategy's reward scale (e.g. pb's K)" in err and "--resume" not in err, err
    assert "died" not in r.stderr and wall < 90, (wall, r.stderr)
    adir = out / "agents"
    assert len(list(adir.glob("*/*/error.txt"))) == 1  # one agent, one failure, recorded once
    assert "DivergedError" in next(adir.glob("*/*/error.txt")).read_text()


def test_divergences_alone_raise_beside_other_failures_they_are_listed():
    from learning.config.validation import DivergedError
    from learning.runs.executors import _with_divergences

    with pytest.raises(
        DivergedError, match=r"^agent fv #1: the critic loss became nan \(and 1 more agent\(s\) diverged\)$"
    ):
        _with_divergences({}, {("fv", 1): "the critic loss became nan", ("pb", 0): "x"})
    assert _with_divergences({("none", 0): "ValueError: bad"}, {("fv", 1): "boom"}) == {
        ("none", 0): "ValueError: bad",
        ("fv", 1): "DivergedError: boom",
    }
    assert _with_divergences({}, {}) == {}
