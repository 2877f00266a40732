"""The README as a new user follows it: its commands exist and parse, training examples say their
budget and what they cost, its config-file example is a valid configuration and its Python examples
run as written."""

from __future__ import annotations

import ast
import re
import shlex
import tomllib
from pathlib import Path

import pytest

from learning.config_file import from_dict
from learning.experiment import ExperimentConfig
from pipelines.cli import _join_negative_vectors, build_parser

README = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")


def _blocks(language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", README, flags=re.S)


def _commands() -> list[tuple[list[str], str]]:
    """Every `.venv/bin/fvrs ...` command of the README's bash blocks: (arguments, trailing comment)."""
    out = []
    for block in _blocks("bash"):
        for line in block.replace("\\\n", " ").splitlines():
            code, _, comment = line.partition("#")
            if ".venv/bin/fvrs " in code:
                out.append((shlex.split(code.split(".venv/bin/fvrs ", 1)[1]), comment.strip()))
    return out


COMMANDS = _commands()


@pytest.mark.parametrize(("args", "comment"), COMMANDS, ids=[" ".join(a[:2]) for a, _ in COMMANDS])
def test_every_readme_command_parses(args, comment):
    parser = build_parser()
    parsed, unknown = parser.parse_known_args(_join_negative_vectors(args))
    assert not unknown, f"fvrs {' '.join(args)}: unknown {unknown}"
    assert getattr(parsed, "func", None)


@pytest.mark.parametrize(("args", "comment"), COMMANDS, ids=[" ".join(a[:2]) for a, _ in COMMANDS])
def test_every_readme_training_example_gives_its_budget_and_cost(args, comment):
    if args[0] not in ("run", "train") or "--resume" in args:
        return
    assert "--agents" in args and "--rollouts" in args, f"fvrs {' '.join(args)}: no budget"
    assert re.search(r"minute|hour|\bh\b", comment), f"fvrs {' '.join(args)}: no cost in {comment!r}"


def test_every_command_the_readme_names_exists():
    commands = set(build_parser()._subparsers._group_actions[0].choices)  # type: ignore[union-attr]
    named = re.findall(r"(formerly )?`fvrs ([a-z][a-z-]*)", README)
    assert named
    for formerly, name in named:
        assert formerly or name in commands, f"README names `fvrs {name}`, which is no command"
    assert "`fvrs demo`" not in README.replace("formerly `fvrs demo`", "")


def test_the_readme_config_file_example_is_a_valid_configuration():
    (toml,) = _blocks("toml")
    cfg = from_dict(ExperimentConfig, tomllib.loads(toml), where="README")
    assert cfg.example == "hard" and cfg.train.rollouts == 800


PYTHON = _blocks("python")


@pytest.mark.slow
@pytest.mark.parametrize("code", PYTHON, ids=[f"python block {i}" for i in range(len(PYTHON))])
def test_every_readme_python_example_runs_as_written(code, tmp_path, monkeypatch):
    """Each block on its own, in a folder holding the plan.npz that the README's commands write
    (the SB3 examples train for their 2,000 steps: about 15-30 s each)."""
    from planning import plan_scene
    from sim import make_scene

    monkeypatch.chdir(tmp_path)
    plan_scene(make_scene("push", "easy"), seed=0).save(tmp_path / "plan.npz")
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    assigned = {t.id for node in ast.parse(code).body if isinstance(node, ast.Assign) for t in ast.walk(node)
                if isinstance(t, ast.Name) and isinstance(t.ctx, ast.Store)}  # fmt: skip
    assert assigned and assigned <= set(namespace), "the example did not run to its end"
