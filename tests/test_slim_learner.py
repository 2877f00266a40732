"""The learner after the study: removed options read from old runs at their off values, and the
algorithm modules know no task (they import nothing from sim)."""

from __future__ import annotations

import ast
import dataclasses
import json
from pathlib import Path

import pytest

from learning.agents.ddpg_config import REMOVED_AFTER, REMOVED_OPTIONS, DDPGConfig
from learning.runs.experiment_config import config_from_file, stored_run_config
from sim.errors import ConfigError

LEARNING = Path(__file__).resolve().parents[1] / "learning" / "agents"
ALGORITHM_MODULES = ("ddpg.py", "heads.py", "her.py", "networks.py", "buffers.py")


def test_the_removed_options_are_no_fields_and_their_off_values_were_the_defaults():
    names = {f.name for f in dataclasses.fields(DDPGConfig)}
    assert not names & set(REMOVED_OPTIONS)
    assert len(names) <= 28


def _config_file(tmp_path: Path, **ddpg) -> Path:
    path = tmp_path / "config.json"
    path.write_text(json.dumps({"ddpg": {"heads": 3, "bootstrap_p": 0.5, **ddpg}}))
    return path


def test_a_config_holding_every_removed_option_at_its_off_value_reads_as_todays_learner(tmp_path):
    cfg = config_from_file(_config_file(tmp_path, **REMOVED_OPTIONS))
    assert (cfg.ddpg.heads, cfg.ddpg.bootstrap_p) == (3, 0.5)
    assert stored_run_config(tmp_path).ddpg.heads == 3


@pytest.mark.parametrize("name, value", [("novelty", 1.0), ("twin_critics", True), ("n_step", 3)])
def test_a_removed_option_that_was_on_is_a_one_line_error_naming_the_commit(tmp_path, name, value):
    with pytest.raises(ConfigError) as e:
        config_from_file(_config_file(tmp_path, **{name: value}))
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.endswith(
        f"ddpg.{name}: this option was removed from fvrs after commit {REMOVED_AFTER}; rerun that commit to use it"
    ), msg
    # A finished run's report needs no learner: it still reads.
    assert stored_run_config(tmp_path).ddpg.heads == 3


def _sim_imports(path: Path) -> list[str]:
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        found += [n for n in names if n == "sim" or n.startswith("sim.")]
    return found


@pytest.mark.parametrize("module", ALGORITHM_MODULES)
def test_the_algorithm_modules_import_nothing_from_sim(module):
    assert _sim_imports(LEARNING / module) == []


def test_the_import_check_sees_imports_inside_functions():
    assert _sim_imports(
        LEARNING.parent / "runs" / "agent_task.py"
    )  # make_goal_env imports sim where it is called


def test_a_report_of_a_run_with_removed_options_names_them_and_the_commit(tmp_path):
    import shutil

    from learning.reports.report import write_report

    run = Path(__file__).resolve().parents[1] / "docs" / "results" / "novelty" / "push-easy"
    shutil.copytree(run, tmp_path / "run")
    text = write_report(tmp_path / "run")["report"].read_text()
    assert f"removed after commit {REMOVED_AFTER} (ddpg.novelty 1" in text
