"""`fvrs train --help` and `fvrs run --help` fit a screenful or two; --help-all shows the rest, all accepted."""

from __future__ import annotations

import argparse
import re

import pytest
from cli_helpers import fvrs_in_process

from pipelines.cli import build_parser
from pipelines.config import rare_options

HELP_LINES = 150  # at most, at 80 columns


def _parser(name: str) -> argparse.ArgumentParser:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]


def _help(capsys, monkeypatch, *args: str) -> str:
    monkeypatch.setenv("COLUMNS", "80")
    code, out, err = fvrs_in_process(capsys, *args)
    assert code == 0 and not err, err
    return out


def _listed(shown: str) -> set[str]:
    """The options a help text lists (each option's entry starts a line: ``  --rollouts INT, --train.rollouts INT``)."""
    entries = re.findall(r"^  (-.*?)(?:  |$)", shown, flags=re.M)
    return {name for entry in entries for name in re.findall(r"(?:^|, )(-[-\w.]+)", entry)}


@pytest.mark.parametrize("command", ["train", "run"])
def test_help_is_short_and_points_to_the_rarely_used_options(command, capsys, monkeypatch):
    shown = _help(capsys, monkeypatch, command, "--help")
    assert shown.count("\n") < HELP_LINES, shown
    rare = rare_options(_parser(command))
    assert len(rare) > 30 and "--ddpg.tau" in rare and "--ppo.clip" in rare and "--executor" in rare
    listed = _listed(shown)
    assert not listed & set(rare), listed & set(rare)
    assert f"fvrs {command} --help-all lists {len(rare)} more options" in " ".join(shown.split())
    for common in ("--agents", "--rollouts", "--eval-every", "--test-episodes", "--strategies", "--preset"):
        assert common in listed


@pytest.mark.parametrize("command", ["train", "run"])
def test_help_all_lists_every_option(command, capsys, monkeypatch):
    shown = _help(capsys, monkeypatch, command, "--help-all")
    listed = _listed(shown)
    every = {o for a in _parser(command)._actions for o in a.option_strings}
    assert every <= listed, every - listed
    assert "DDPG hyper-parameters" in shown  # the hidden groups' descriptions come back too
    assert "--help-all lists" not in shown  # no pointer to itself
    assert not re.search(r"\w-\n", shown)  # no word broken at a hyphen (--max-retries)


def test_rarely_used_options_are_still_accepted():
    from pipelines.commands.train import config_from_args

    args = build_parser().parse_args(
        ["train", "--ddpg.tau", "0.01", "--ppo.clip", "0.2", "--train.min-rollout-steps", "5",
         "--no-eval.at-start", "--executor", "local", "--max-retries", "1"]
    )  # fmt: skip
    cfg = config_from_args(args)
    assert (cfg.ddpg.tau, cfg.ppo.clip, cfg.train.min_rollout_steps, cfg.eval.at_start) == (
        0.01,
        0.2,
        5,
        False,
    )
    assert cfg.max_retries == 1


def test_an_option_value_error_suggests_no_other_option(capsys):
    code, _, err = fvrs_in_process(capsys, "bench", "env", "--steps", "0")
    assert code == 2 and "argument --steps: expected an integer >= 1, got 0" in err
    assert "did you mean" not in err


def _subcommands() -> list[str]:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return sorted(sub.choices)


@pytest.mark.parametrize("command", _subcommands())
def test_a_numbers_placeholder_names_its_type(command, capsys, monkeypatch):
    """``--noise FLOAT`` beside ``--agents INT``: no option that takes a number shows its own name instead."""
    args = [command, "--help-all"] if command in ("train", "run") else [command, "--help"]
    shown = _help(capsys, monkeypatch, *args)
    numeric = {
        a.option_strings[-1]
        for a in _parser(command)._actions
        if a.option_strings
        and (a.type in (int, float) or getattr(a.type, "metavar", None) in ("INT", "FLOAT", "S"))
    }
    for option in numeric:
        placeholder = re.search(rf"{re.escape(option)} (\S+)", shown)
        assert placeholder and placeholder.group(1).rstrip(",]") in ("INT", "FLOAT", "S"), (
            option,
            placeholder,
        )
