"""pipelines.config and learning.config_file: dataclass fields -> options -> dataclass, config files, errors naming the field."""

from __future__ import annotations

import argparse
import json

import pytest

from learning.config_file import to_dict
from learning.experiment_config import ExperimentConfig, config_from_file
from learning.strategies import parse_strategy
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
    s = parse_strategy("pb[potential=dist;K=50]")
    assert (s.mode, s.potential, s.K, s.sigma) == ("pb", "dist", 50.0, 0.2)
    with pytest.raises(ConfigError, match="expected fv, pb or none"):
        parse_strategy("rs")
    with pytest.raises(ConfigError, match="unknown parameter"):
        parse_strategy("fv[width=2]")
