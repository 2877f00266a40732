"""pipelines.config and learning.config.files: dataclass fields -> options -> dataclass, config files, errors naming the field."""

from __future__ import annotations

import argparse
import json

import pytest

from learning.config.files import to_dict
from learning.runs.evaluation import EvalConfig
from learning.runs.experiment_config import ExperimentConfig, config_from_file, read_run_config
from learning.runs.run_setup import resumed_config
from learning.runs.strategies import ShapingConfig, parse_strategy
from pipelines.config import add_dataclass_arguments, dataclass_from_args
from sim.errors import ConfigError


def parse(argv, base=None):
    p = argparse.ArgumentParser()
    add_dataclass_arguments(p, ExperimentConfig)
    return dataclass_from_args(ExperimentConfig, p.parse_args(argv), base)


def test_options_override_only_what_is_given():
    cfg = parse(
        [
            "--agents",
            "3",
            "--rollouts",
            "7",
            "--ddpg.actor-hidden",
            "32,16",
            "--strategies",
            "fv,pb[K=5;sigma=0.4]",
        ]
    )
    assert cfg.agents == 3 and cfg.train.rollouts == 7
    assert cfg.ddpg.actor_hidden == (32, 16) and cfg.ddpg.critic_hidden == (64, 64)
    assert cfg.strategies == ("fv", "pb[K=5;sigma=0.4]")
    assert cfg.eval.episodes == 30 and cfg.ddpg.epsilon == 0.2  # paper defaults
    base = ExperimentConfig(agents=9, seed=4)
    assert parse(["--seed", "5"], base).agents == 9


def test_config_round_trips_through_json_and_toml(tmp_path):
    cfg = parse(["--agents", "3", "--no-train.tensorboard", "--shaping.K", "30"])
    (tmp_path / "c.json").write_text(json.dumps(to_dict(cfg)))
    assert config_from_file(tmp_path / "c.json") == cfg
    (tmp_path / "c.toml").write_text('agents = 5\nstrategies = ["fv"]\n[ddpg]\nepsilon = 0.8\n')
    c = config_from_file(tmp_path / "c.toml")
    assert (c.agents, c.strategies, c.ddpg.epsilon) == (5, ("fv",), 0.8)
    (tmp_path / "c.yaml").write_text("eval:\n  episodes: 4\n")
    assert config_from_file(tmp_path / "c.yaml").eval.episodes == 4


def test_bad_fields_name_the_file_and_field(tmp_path):
    with pytest.raises(ConfigError, match="unknown field.*agnets"):
        ExperimentConfig.from_dict({"agnets": 3}, "x.toml")
    with pytest.raises(ConfigError, match="ddpg: epsilon.*expected a number"):
        ExperimentConfig.from_dict({"ddpg": {"epsilon": "lots"}}, "x.toml")
    with pytest.raises(ConfigError, match="algo.*ddpg, ppo"):
        ExperimentConfig.from_dict({"algo": "sac"}, "x.toml")


def test_strategy_strings_parse_with_their_parameters():
    s = parse_strategy("pb[potential=dist;K=50]", ShapingConfig().for_task("push"))
    assert (s.mode, s.potential, s.K, s.sigma) == ("pb", "dist", 50.0, 0.2)
    assert parse_strategy("fv").sigma is None  # left to the task: the shaper takes the plan's task's
    with pytest.raises(ConfigError, match="expected fv, pb or none"):
        parse_strategy("rs")
    with pytest.raises(ConfigError, match="unknown parameter"):
        parse_strategy("fv[width=2]")


@pytest.mark.parametrize("task", ["push", "pick-place"])
def test_the_sphere_tasks_keep_the_papers_sigma_and_success_distance(task):
    cfg = ExperimentConfig().for_task(task)
    assert (cfg.shaping.sigma, cfg.eval.success_distance) == (0.2, 0.1)
    assert (cfg.ddpg.normalize_obs, cfg.ddpg.scale_critic_action) == (False, False)  # as the paper's study
    # an explicit value wins over the task's default, for every task
    given = ExperimentConfig(shaping=ShapingConfig(sigma=0.4), eval=EvalConfig(success_distance=0.05))
    for t in (task, f"panda-{task}"):
        assert (given.for_task(t).shaping.sigma, given.for_task(t).eval.success_distance) == (0.4, 0.05)


def test_the_options_help_names_the_task_defaults(capsys):
    from cli_helpers import fvrs_in_process

    code, out, _ = fvrs_in_process(capsys, "train", "--help")
    text = " ".join(out.split())
    assert code == 0
    assert "default: the task's, 0.2 for the sphere tasks as the paper, 0.05 for the Panda tasks" in text
    assert "default: the task's, 0.1 for the sphere tasks as the paper, 0.025 for the Panda tasks" in text


def test_an_old_run_with_the_papers_sigma_and_success_distance_resumes_unchanged(tmp_path):
    # config.json as runs wrote it before the task defaults: both values stored as numbers.
    from pipelines.cli import build_parser
    from pipelines.commands.train import config_from_args

    run = tmp_path / "run"
    run.mkdir()
    old = to_dict(ExperimentConfig(task="push", example="paper", plan="plan.npz", out=".", agents=2))
    old["shaping"]["sigma"], old["eval"]["success_distance"] = 0.2, 0.1
    (run / "config.json").write_text(json.dumps(old))
    stored = read_run_config(run)
    assert (stored.shaping.sigma, stored.eval.success_distance) == (0.2, 0.1)

    def resume(*extra: str) -> ExperimentConfig:
        args = build_parser().parse_args(["train", "--resume", "--out", str(run), *extra])
        return resumed_config(stored, config_from_args(args), run)

    cfg = resume("--workers", "1", "--rollouts", "3000")
    assert (cfg.shaping.sigma, cfg.eval.success_distance, cfg.train.rollouts) == (0.2, 0.1, 3000)
    with pytest.raises(ConfigError, match=r"refused: --shaping.sigma 0.05 \(the run has 0.2\)"):
        resume("--shaping.sigma", "0.05")
    # a config built in code (fvrs bench repro) leaves both to the task: as stored
    cfg = resumed_config(stored, ExperimentConfig(agents=2, resume=True, out=str(run)), run)
    assert (cfg.shaping.sigma, cfg.eval.success_distance) == (0.2, 0.1)
