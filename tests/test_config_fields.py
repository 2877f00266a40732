"""Each config field says its help once (its docstring) and is checked once (its config's rule)."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import pytest
from cli_helpers import fvrs_in_process

from learning.config.files import field_types, is_dataclass_type, strip_optional
from learning.runs.experiment_config import ExperimentConfig
from pipelines.config import field_docs, field_help


def _config_classes(cls: type = ExperimentConfig) -> list[type]:
    out = [cls]
    for f in dataclasses.fields(cls):
        tp, _ = strip_optional(field_types(cls)[f.name])
        if is_dataclass_type(tp):
            out += _config_classes(tp)
    return out


@pytest.mark.parametrize("cls", _config_classes(), ids=lambda c: c.__name__)
def test_every_field_has_a_docstring_and_no_help_metadata(cls):
    docs = field_docs(cls)
    for f in dataclasses.fields(cls):
        assert "help" not in f.metadata, f"{cls.__name__}.{f.name}: help in metadata, not a docstring"
        tp, _ = strip_optional(field_types(cls)[f.name])
        if not is_dataclass_type(tp):
            assert docs.get(f.name), f"{cls.__name__}.{f.name} has no docstring"


def test_docstrings_are_read_from_the_source_without_torch():
    script = (
        "import sys\n"
        "from learning.runs.experiment_config import ExperimentConfig\n"
        "from pipelines.config import field_help\n"
        "from learning.agents.ddpg_config import DDPGConfig\n"
        "assert field_help(DDPGConfig, 'gamma') == 'discount factor (paper: 0.9)'\n"
        "print('torch' in sys.modules)\n"
    )
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "False"


def test_the_help_states_the_task_defaults_the_code_has():
    from learning.runs.evaluation import EvalConfig, default_success_distance
    from learning.runs.strategies import ShapingConfig
    from shaping.rewards import default_sigma

    sigma, distance = field_help(ShapingConfig, "sigma"), field_help(EvalConfig, "success_distance")
    for task, kind in (("push", "sphere"), ("panda-push", "Panda")):
        assert f"{default_sigma(task):g} for the {kind} tasks" in sigma
        assert f"{default_success_distance(task):g} for the {kind} tasks" in distance


@pytest.fixture
def plan_file(tmp_path_factory):
    from planning import plan_scene
    from sim.scene import make_scene

    return plan_scene(make_scene("push", "easy"), seed=0).save(tmp_path_factory.mktemp("plan") / "p.npz")


def test_a_bad_sigma_is_refused_by_one_rule_wherever_it_is_given(plan_file, tmp_path, capsys):
    """Option, config file (alone or over a preset), strategy string and `fvrs plot-shaping --sigma`:
    the same check (``SHAPING_RULES["sigma"]``), one line each, before anything is written."""
    from learning.runs.strategies import SHAPING_RULES

    expected = f"expected {dataclasses.replace(SHAPING_RULES['sigma'], optional=False).describe()}"
    bad = tmp_path / "bad.toml"
    bad.write_text("[shaping]\nsigma = -1\n")
    out = tmp_path / "run"
    train = ["train", "--plan", str(plan_file), "--out", str(out)]
    for args, where in [
        ([*train, "--shaping.sigma", "-1"], "shaping.sigma (--shaping.sigma)"),
        ([*train, "--config", str(bad)], f"{bad}: shaping.sigma (--shaping.sigma)"),
        ([*train, "--preset", "authors", "--config", str(bad)], f"{bad}: shaping.sigma (--shaping.sigma)"),
        ([*train, "--strategies", "fv[sigma=-1]"], "strategy 'fv[sigma=-1]': sigma"),
        (
            ["plot-shaping", str(plan_file), "-o", str(tmp_path / "s.png"), "--sigma", "-1"],
            "argument --sigma",
        ),
    ]:
        code, _, err = fvrs_in_process(capsys, *args)
        assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
        assert f"{where}: {expected}" in err and "got -1.0" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]
