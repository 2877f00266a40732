"""Inputs the CLI must not misread: a plan, task and example that disagree, bare state arrays, outputs
that cannot be written, a replay that fails, and the precedence of presets, config files and options.

Each runs the real entry point (``pipelines.cli.main``) and stops before any training.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import fvrs_in_process

from pipelines.cli import build_parser, main
from planning import Plan, plan_scene
from sim.layout import EE
from sim.scene import make_scene


@pytest.fixture(scope="module")
def plans(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("plans")
    out = {}
    for task, example in (("push", "easy"), ("push", "hard"), ("pick-place", "second")):
        out[f"{task}-{example}"] = plan_scene(make_scene(task, example), seed=0).save(
            d / f"{task}-{example}.npz"
        )
    return out


def _one_line(capsys, *args: str) -> str:
    code, _, err = fvrs_in_process(capsys, *args)
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("suffix", [".npy", ".csv"])
def test_a_bare_state_array_is_refused_with_a_pointer_to_plan_import(plans, tmp_path, capsys, suffix):
    states = Plan.load(plans["push-easy"]).states
    bare = tmp_path / f"states{suffix}"
    np.save(bare, states) if suffix == ".npy" else np.savetxt(bare, states, delimiter=",")
    for args in (["plan-check", str(bare)], ["train", "--plan", str(bare), "--out", str(tmp_path / "run")]):
        err = _one_line(capsys, *args)
        assert "a bare state array, not a plan file" in err and f"fvrs plan-import {bare}" in err
    assert not (tmp_path / "run").exists()
    renamed = tmp_path / "renamed.npz"  # a .npy under a plan file's name
    np.save(tmp_path / "x.npy", states)
    (tmp_path / "x.npy").rename(renamed)
    assert "fvrs plan-import" in _one_line(capsys, "plan-check", str(renamed))


def test_plan_output_that_is_a_directory_or_cannot_be_written_is_one_line(tmp_path, capsys):
    err = _one_line(capsys, "plan", "push", "--example", "easy", "-o", str(tmp_path))
    assert f"-o {tmp_path}: is a directory" in err
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    err = _one_line(capsys, "plan", "push", "--example", "easy", "-o", str(blocker / "p.npz"))
    assert f"cannot write it ({blocker} is not a directory)" in err
    err = _one_line(
        capsys, "plan", "push", "--example", "easy", "-o", str(tmp_path / "p.npz"), "--plot", str(tmp_path)
    )
    assert "--plot" in err and "is a directory" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]


def test_plan_check_replay_that_misses_the_goal_exits_non_zero(plans, tmp_path, capsys):
    plan = Plan.load(plans["push-easy"])
    idle = plan.states.copy()
    idle[:, EE] = idle[0, EE]  # the end effector never moves: the box stays at its start
    path = Plan(idle, plan.scene).save(tmp_path / "idle.npz")
    code, out, err = fvrs_in_process(capsys, "plan-check", str(path), "--replay")
    assert code == 1, (out, err)
    assert "success False" in out and "the open-loop replay misses the goal" in err
    code, out, _ = fvrs_in_process(capsys, "plan-check", str(plans["push-easy"]), "--replay")
    assert code == 0 and "success True" in out


def test_a_goal_at_the_object_start_is_refused(tmp_path, capsys):
    err = _one_line(capsys, "plan", "push", "--ee-start=-1,0,0.09", "--object-start", "0,0", "--goal", "0.05,0",
                    "-o", str(tmp_path / "p.npz"))  # fmt: skip
    assert "--goal 0.05,0: the object starts inside the goal region" in err
    assert "division" not in err and not (tmp_path / "p.npz").exists()


@pytest.mark.parametrize("command", ["train", "run", "bench"])
def test_eval_every_zero_names_the_option(plans, tmp_path, capsys, command):
    args = {
        "train": ["train", "--plan", str(plans["push-easy"])],
        "run": ["run", "push", "--example", "easy"],
        "bench": ["bench", "repro", "push", "--example", "easy"],
    }[command]
    err = _one_line(capsys, *args, "--eval-every", "0", "--out", str(tmp_path / "run"))
    assert "eval.every (--eval-every): expected an integer >= 1, got 0" in err
    assert not (tmp_path / "run").exists()


def test_out_naming_a_file_or_a_directory_of_other_files_is_refused(plans, tmp_path, capsys):
    blocker = tmp_path / "notes.txt"
    blocker.write_text("mine")
    err = _one_line(capsys, "train", "--plan", str(plans["push-easy"]), "--out", str(blocker))
    assert f"--out {blocker}: is a file, not a run directory" in err
    other = tmp_path / "photos"
    other.mkdir()
    (other / "cat.jpg").write_bytes(b"jpg")
    for args in (["train", "--plan", str(plans["push-easy"])], ["run", "push", "--example", "easy"]):
        err = _one_line(capsys, *args, "--out", str(other))
        assert f"--out {other}: holds other files (cat.jpg) but no run" in err
    assert sorted(p.name for p in other.iterdir()) == ["cat.jpg"]  # `fvrs run` did not plan into it


@pytest.mark.parametrize(
    ("args", "text"),
    [
        (["run", "pick-place", "--plan", "{push-easy}"], "the plan is for task 'push', not 'pick-place'"),
        (["run", "push", "--example", "easy", "--plan", "{push-hard}"], "the plan is for example 'hard', not 'easy'"),
        (["train", "--plan", "{push-hard}", "--example", "easy"], "the plan is for example 'hard', not 'easy'"),
        (["train", "--plan", "{pick-place-second}", "--task", "push"], "for task 'pick-place', not 'push'"),
        (["run", "push", "--goal", "0.5,0.5", "--plan", "{push-easy}"], "--goal and the plan"),
        (["run", "push", "--noise", "0", "--plan", "{push-easy}"], "--noise and the plan"),
    ],
)  # fmt: skip
def test_task_example_and_plan_must_agree(plans, tmp_path, capsys, args, text):
    args = [a.format(**{k: str(v) for k, v in plans.items()}) for a in args]
    err = _one_line(capsys, *args, "--out", str(tmp_path / "run"))
    assert text in err
    assert not (tmp_path / "run").exists()


def test_precedence_is_defaults_then_preset_then_config_file_then_options(tmp_path):
    from learning.agents.ddpg_config import DDPGConfig
    from pipelines.commands.train import config_from_args

    cfg_file = tmp_path / "exp.toml"
    cfg_file.write_text('plan = "p.npz"\nagents = 3\n[ddpg]\nepsilon = 0.3\n')

    def cfg(*extra: str):
        return config_from_args(build_parser().parse_args(["train", *extra]))

    authors = DDPGConfig.authors()
    c = cfg("--preset", "authors", "--config", str(cfg_file))
    assert c.ddpg.epsilon == 0.3  # the file beats the preset ...
    assert (
        c.ddpg.actor_hidden == authors.actor_hidden and c.ddpg.tau == authors.tau
    )  # ... which beats defaults
    assert c.agents == 3 and c.plan == str(tmp_path / "p.npz")  # a file's paths are relative to the file
    c = cfg("--preset", "authors", "--config", str(cfg_file), "--ddpg.epsilon", "0.5", "--agents", "2")
    assert c.ddpg.epsilon == 0.5 and c.agents == 2  # options beat the file
    assert cfg().ddpg == DDPGConfig.paper() and cfg("--preset", "paper").ddpg == DDPGConfig.paper()
    assert DDPGConfig.paper().heads == 3 and DDPGConfig.paper().bootstrap_p == 0.5
    assert DDPGConfig.paper().updates_per_transition == 2.0 and DDPGConfig().updates_per_transition == 1.0
    assert DDPGConfig.paper().goal_replay == 0.25 and DDPGConfig().goal_replay == 0.0
    assert cfg("--preset", "ddpg").ddpg == DDPGConfig() and DDPGConfig().heads == 1  # standard DDPG
    # A partial config file goes over the default learner; a run's config.json lacking a field is
    # older than the field: it ran with standard DDPG's value.
    assert cfg("--config", str(cfg_file)).ddpg == DDPGConfig.paper(epsilon=0.3)


def test_a_run_config_without_newer_ddpg_fields_reads_them_as_standard_ddpg(tmp_path):
    from learning.agents.ddpg_config import DDPGConfig
    from learning.runs.experiment_config import ExperimentConfig, read_run_config

    data = ExperimentConfig(ddpg=DDPGConfig(), out=".").to_dict()
    for name in ("heads", "bootstrap_p", "critic_layernorm", "preact_penalty"):
        del data["ddpg"][name]  # as in a config.json written before these fields existed
    (tmp_path / "config.json").write_text(json.dumps(data))
    assert read_run_config(tmp_path).ddpg == DDPGConfig()


@pytest.mark.slow
def test_config_json_records_the_example_really_run(plans, tmp_path):
    from learning.runs.experiment_config import read_run_config

    run = tmp_path / "run"
    code = main(["train", "--plan", str(plans["push-hard"]), "--strategies", "fv", "--agents", "1",
                 "--rollouts", "1", "--test-episodes", "1", "--test-steps", "5", "--train.max-rollout-steps", "5",
                 "--workers", "1", "--no-progress", "--out", str(run)])  # fmt: skip
    assert code == 0
    stored = json.loads((run / "config.json").read_text())
    assert stored["example"] == "hard" and stored["task"] == "push"
    assert stored["plan"] == "plan.npz" and stored["out"] == "."  # relative to the run directory
    assert Path(read_run_config(run).plan) == run / "plan.npz"
    custom = tmp_path / "custom"
    code = main(["run", "push", "--ee-start=-1,0.2,0.09", "--object-start=-0.5,0.2", "--goal", "0.1,0.2",
                 "--strategies", "fv", "--agents", "1", "--rollouts", "1", "--test-episodes", "1",
                 "--test-steps", "5", "--train.max-rollout-steps", "5", "--workers", "1", "--no-progress",
                 "--out", str(custom)])  # fmt: skip
    assert code == 0
    assert json.loads((custom / "config.json").read_text())["example"] == "custom"
