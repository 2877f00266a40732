"""The ``fvrs`` CLI as a user meets it: every command's --help, one-line errors, --debug tracebacks."""

from __future__ import annotations

import argparse
import re
import subprocess
import sys

import pytest
from cli_helpers import fvrs_in_process

from pipelines.cli import build_parser


def _fvrs(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pipelines.cli", *args], capture_output=True, text=True, timeout=timeout
    )


def _commands() -> list[list[str]]:
    """Every command and subcommand path, e.g. ['plan'], ['bench', 'env']."""
    out: list[list[str]] = []

    def walk(parser: argparse.ArgumentParser, path: list[str]) -> None:
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if path:
            out.append(path)
        for action in subs:
            for name, child in action.choices.items():
                walk(child, [*path, name])

    walk(build_parser(), [])
    return out


COMMANDS = _commands()


def test_the_documented_commands_exist():
    names = {tuple(c) for c in COMMANDS}
    for expected in [("scripted-push",), ("plan-import",), ("bench",), ("bench", "env")]:
        assert expected in names


def _parser_for(path: list[str]) -> argparse.ArgumentParser:
    parser = build_parser()
    for name in path:
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        parser = sub.choices[name]
    return parser


@pytest.mark.parametrize("path", COMMANDS, ids=[" ".join(c) for c in COMMANDS])
def test_every_command_explains_itself_and_every_option(path, capsys):
    with pytest.raises(SystemExit) as e:
        build_parser().parse_args([*path, "--help"])
    assert e.value.code == 0
    shown = capsys.readouterr().out
    assert "usage: fvrs " + " ".join(path) in shown
    assert "``" not in shown  # help is plain text, not a docstring's reStructuredText
    parser = _parser_for(path)
    assert parser.description, f"fvrs {' '.join(path)} has no description"
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction) or action.dest == "help":
            continue
        assert action.help, (
            f"fvrs {' '.join(path)}: option {action.option_strings or action.dest} has no help"
        )


def test_no_command_prints_help_and_fails():
    r = _fvrs()
    assert r.returncode == 2 and "usage: fvrs" in r.stdout


def test_bad_option_value_is_one_line_and_nonzero():
    r = _fvrs("scripted-push", "--goal", "9,9")
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "off the table" in r.stderr and "Traceback" not in r.stderr


def test_malformed_coordinates_are_named():
    r = _fvrs("scripted-push", "--ee-start", "1,2")
    assert r.returncode == 2 and "--ee-start must be 3 comma-separated numbers" in r.stderr


def test_debug_shows_the_traceback():
    r = _fvrs("--debug", "scripted-push", "--example", "nope")
    assert r.returncode != 0 and "Traceback" in r.stderr and "ConfigError" in r.stderr


def test_scripted_push_pushes_the_box_to_the_goal():
    r = _fvrs("scripted-push", "--example", "paper", "--noise", "0")
    assert r.returncode == 0, r.stderr
    assert "success: True" in r.stdout and "box path" in r.stdout


def test_bench_env_ends_with_a_json_line():
    import json

    r = _fvrs("bench", "env", "--steps", "200", "--repeats", "1")
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout.strip().splitlines()[-1])
    assert result["benchmark"] == "env"
    for task in ("push", "pick-place"):
        assert result["envs"][task]["env_steps_per_s"] > 0 and 0 < result["envs"][task]["ratio"]


def test_negative_coordinates_need_no_equals_sign():
    r = _fvrs(
        "scripted-push",
        "--ee-start",
        "-1.0,0.0,0.09",
        "--object-start",
        "-0.5,0",
        "--goal",
        "0.6,0",
        "--noise",
        "0",
    )
    assert r.returncode == 0, r.stderr
    assert "success: True" in r.stdout


@pytest.mark.slow
def test_bench_repro_reports_every_strategy_in_its_json_line_with_the_learner_asked_for(tmp_path):
    import json

    args = ["bench", "repro", "push", "--example", "easy", "--agents", "1", "--rollouts", "2", "--eval-every", "1",
            "--test-episodes", "1", "--strategies", "fv,none", "--workers", "1", "--out", str(tmp_path / "r")]  # fmt: skip
    r = _fvrs(*args, "--preset", "ddpg", "--ddpg.tau", "0.01")
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout.strip().splitlines()[-1])
    assert set(result["strategies"]) == {"fv", "none"}
    # stdout is a pipe here: progress lines, as fvrs train prints them to a log, before the JSON line.
    assert re.search(r"^\[elapsed \d+:\d\d:\d\d.*\] fv: [01]/1 done", r.stdout, flags=re.M), r.stdout
    assert all(t["agents"] == 1 for t in result["strategies"].values())
    assert (tmp_path / "r" / "report.md").exists()
    ddpg = json.loads((tmp_path / "r" / "config.json").read_text())["ddpg"]
    assert ddpg["heads"] == 1 and ddpg["tau"] == 0.01  # standard DDPG (--preset ddpg) with the option on top
    assert _fvrs(*args, "--resume").returncode == 0  # a resume keeps the run's own learner
    # --resume --out alone continues the run as its config.json has it: the options left out are the
    # run's (1 agent, pick-place nowhere), not a new run's defaults (4 agents, push paper)
    bare = _fvrs("bench", "repro", "--resume", "--out", str(tmp_path / "r"))
    assert bare.returncode == 0, bare.stderr
    again = json.loads(bare.stdout.strip().splitlines()[-1])
    assert (again["task"], again["example"], again["agents"]) == ("push", "easy", 1)
    assert again["strategies"] == result["strategies"]  # every agent was done: nothing retrained
    wrong = _fvrs("bench", "repro", "pick-place", "--resume", "--out", str(tmp_path / "r"))
    assert wrong.returncode != 0 and "--task pick-place (the run has push)" in wrong.stderr
    refused = _fvrs(*args, "--resume", "--ddpg.tau", "0.02")
    assert refused.returncode != 0 and "refused: --ddpg.tau 0.02 (the run has 0.01)" in refused.stderr
    assert "Traceback" not in refused.stderr
    other = _fvrs(*args, "--resume", "--preset", "paper")  # another learner is refused, not ignored
    assert other.returncode != 0 and "--ddpg.heads 3 (the run has 1)" in other.stderr


@pytest.mark.slow
def test_bench_repro_all_runs_every_example_resumes_and_publishes_results(tmp_path):
    import json
    import shutil

    out, results = tmp_path / "all", tmp_path / "docs"
    args = ["bench", "repro", "--all", "--agents", "1", "--rollouts", "2", "--eval-every", "1", "--test-episodes", "1",
            "--strategies", "fv", "--workers", "1", "--out", str(out), "--results", str(results)]  # fmt: skip
    r = _fvrs(*args)
    assert r.returncode == 0, r.stderr
    names = {"push-paper", "push-easy", "push-hard", "pick-place-paper", "pick-place-second"}
    assert {p.name for p in out.iterdir()} == names == {p.name for p in results.iterdir()}
    for name in names:
        published = {p.name for p in (results / name).iterdir()}
        assert {"report.md", "summary.json", "config.json", "success_fraction.png", "plan.png"} <= published
        assert not any(n.endswith((".pt", ".npy")) for n in published)  # never checkpoints or buffers
        summary = json.loads((results / name / "summary.json").read_text())
        assert len(summary["strategies"]["fv"]["rollouts_to_success"]) == 1
    first = json.loads(r.stdout.strip().splitlines()[-1])
    assert [(x["task"], x["example"]) for x in first["runs"]][:2] == [
        ("push", "paper"),
        ("pick-place", "paper"),
    ]

    again = _fvrs(*args, "--resume")  # every agent is done: nothing is retrained, the wall time adds up
    assert again.returncode == 0, again.stderr
    second = json.loads(again.stdout.strip().splitlines()[-1])
    for a, b in zip(first["runs"], second["runs"], strict=True):
        assert a["strategies"] == b["strategies"] and b["wall_s"] >= a["wall_s"]

    # A training invocation ended before the last example started: a bare resume starts it with its siblings'
    # settings (1 agent of fv, 2 rollouts), not a new run's defaults (4 agents of 3 strategies).
    shutil.rmtree(out / "pick-place-second")
    bare = _fvrs("bench", "repro", "--all", "--resume", "--out", str(out))
    assert bare.returncode == 0, bare.stderr
    started = json.loads((out / "pick-place-second" / "config.json").read_text())
    assert (started["agents"], started["strategies"], started["train"]["rollouts"]) == (1, ["fv"], 2)
    assert started["ddpg"] == json.loads((out / "push-paper" / "config.json").read_text())["ddpg"]


@pytest.mark.parametrize(
    "args,text",
    [
        (["run", "push", "--agents", "many"], "expected an integer"),
        (["plan", "push", "-o", "p.npz", "--seed", "x"], "invalid int value"),
        (["plan", "push"], "required"),
        (["bench", "nope"], "invalid choice"),
        (["run", "juggle"], "invalid choice"),
    ],
)
def test_usage_errors_are_one_line(args, text):
    r = _fvrs(*args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and text in lines[0]


def test_help_and_usage_errors_load_no_torch_ray_or_sb3():
    """Every command's --help and a usage error answer in about a second: the heavy libraries wait."""
    script = (
        "import sys\n"
        "from pipelines.cli import main\n"
        f"for args in {[[*c, '--help'] for c in COMMANDS] + [['run', 'push', '--agents', 'many']]!r}:\n"
        "    try:\n"
        "        main(args)\n"
        "    except SystemExit:\n"
        "        pass\n"
        "print(sorted(m for m in ('torch', 'ray', 'stable_baselines3') if m in sys.modules))\n"
    )
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "[]"


def _main(capsys, *args: str) -> tuple[int, str]:
    """Run the real CLI entry point in this process: (exit code, stderr)."""
    from pipelines.cli import main

    try:
        code = main(list(args))
    except SystemExit as e:  # usage errors exit from argparse
        code = int(e.code or 0)
    return code, capsys.readouterr().err


def test_abbreviated_options_are_refused_and_point_to_the_commands_help(capsys):
    code, err = _main(capsys, "train", "--agent", "1", "--plan", "p.npz")
    assert code == 2 and err.count("\n") == 1
    assert "unrecognized arguments: --agent 1" in err and "(see fvrs train --help)" in err
    code, err = _main(capsys, "bench", "env", "--step", "3")
    assert (
        code == 2
        and "unrecognized arguments: --step 3; did you mean --steps? (see fvrs bench env --help)" in err
    )


def _seeded_commands() -> list[list[str]]:
    return [c for c in COMMANDS if any("--seed" in a.option_strings for a in _parser_for(c)._actions)]


# What each command with a --seed needs besides it (a plan file that does not exist: the seed is
# checked before the file is read).
_REQUIRED = {"plan": ["push", "-o", "p.npz"], "run": ["push"], "train": ["--plan", "p.npz"]}


@pytest.mark.parametrize("path", _seeded_commands(), ids=lambda c: " ".join(c))
def test_every_seed_option_refuses_a_negative_seed_in_one_line(path, capsys, tmp_path, monkeypatch):
    """numpy, Gymnasium and OMPL take seeds >= 0 (OMPL ignores 0, what seed -1 would become): a
    negative seed is a usage error, not a traceback or a plan that does not repeat."""
    monkeypatch.chdir(tmp_path)
    extra = _REQUIRED.get(path[-1], ["push"] if path[:1] == ["bench"] and path[-1] != "shaping" else [])
    code, err = _main(capsys, *path, *extra, "--seed", "-1")
    assert code != 0 and err.count("\n") == 1, err
    assert "--seed" in err and "expected an integer >= 0, got -1" in err
    assert not any(tmp_path.iterdir()), "a refused command wrote a file"


@pytest.mark.parametrize(
    "args",
    [
        ["bench", "env", "--steps", "0"],
        ["bench", "env", "--repeats", "-1"],
        ["bench", "panda-env", "--steps", "0"],
        ["bench", "learn", "--batch-size", "0"],
        ["bench", "learn", "--transitions", "0"],
        ["bench", "learn", "--updates", "-1"],
        ["bench", "plan", "--seeds", "0"],
        ["bench", "shaping", "--plan-length", "32", "1"],
        ["bench", "shaping", "--batch", "0"],
        ["bench", "shaping", "--repeats", "0"],
        ["scripted-push", "--steps", "0"],
        ["video", "--max-steps", "0"],
        ["video", "--fps", "0"],
        ["plot-shaping", "p.npz", "-o", "s.png", "--resolution", "1"],
        ["train", "--plan", "p.npz", "--progress-every", "nan"],
        ["run", "push", "--progress-every", "0"],
    ],
    ids=" ".join,
)
def test_counts_and_intervals_out_of_range_are_one_line_usage_errors(args, capsys, tmp_path, monkeypatch):
    """A zero count or a negative one ended in a traceback (a division by zero, an empty min()) or ran
    without end; it is refused before anything runs."""
    monkeypatch.chdir(tmp_path)
    option = next(a for a in reversed(args) if a.startswith("--"))
    code, err = _main(capsys, *args)
    assert code == 2 and err.count("\n") == 1, err
    assert f"argument {option}: expected " in err
    assert not any(tmp_path.iterdir())


def test_bench_repro_resume_of_a_directory_without_a_run_starts_nothing(capsys, tmp_path):
    """As ``fvrs train --resume``: a mistyped --out is an error, not a new run of an hour or two."""
    out = tmp_path / "typo"
    code, err = _main(capsys, "bench", "repro", "push", "--resume", "--out", str(out))
    assert code != 0 and err.count("\n") == 1
    assert f"{out}: not a run directory to resume (no config.json)" in err
    assert not out.exists()


def test_ompl_seed_must_be_a_non_negative_integer():
    from planning.motion import seed_ompl
    from sim.errors import ConfigError

    for bad in (-1, 1.5, True):
        with pytest.raises(ConfigError, match="seed: expected an integer >= 0"):
            seed_ompl(bad)  # type: ignore[arg-type]
    seed_ompl(0)


@pytest.mark.slow
def test_debug_and_verbose_work_after_the_command_too(tmp_path):
    r = _fvrs("scripted-push", "--example", "nope", "--debug")
    assert r.returncode != 0 and "Traceback" in r.stderr and "ConfigError" in r.stderr
    r = _fvrs("plan", "push", "--example", "easy", "-o", str(tmp_path / "p.npz"), "-v")
    assert r.returncode == 0 and "INFO" in r.stderr


def _help_texts(path: list[str]) -> dict[str, str]:
    parser = _parser_for(path)
    formatter = parser._get_formatter()
    return {
        name: formatter._expand_help(a)
        for a in parser._actions
        if a.help and a.help != argparse.SUPPRESS
        for name in (a.option_strings or [a.dest])
    }


@pytest.mark.parametrize("path", COMMANDS, ids=[" ".join(c) for c in COMMANDS])
def test_help_shows_each_default_once(path):
    for option, text in _help_texts(path).items():
        assert text.count("default") <= 1, f"fvrs {' '.join(path)} {option}: {text}"


def test_help_shows_defaults_of_options_that_have_one():
    train = _help_texts(["train"])
    assert train["--out"].endswith("(default: runs/<task>-<time>)")
    assert train["--agents"].endswith("(default: 40)") and train["--rollouts"].endswith("(default: 1500)")
    assert _help_texts(["scripted-push"])["--steps"].endswith("(default: 300)")
    assert "default" not in train["--config"]


def test_example_help_lists_the_names_of_each_task():
    assert "push: paper, easy, hard; pick-place: paper, second" in _help_texts(["plan"])["--example"]
    push_only = _help_texts(["scripted-push"])["--example"]
    assert "push: paper, easy, hard" in push_only and "second" not in push_only


@pytest.mark.parametrize(
    ("argv", "suggestion"),
    [
        (["trian"], "did you mean train?"),
        (["train", "--agnets", "2"], "did you mean --agents?"),
        (["train", "--ddpg.buffer-szie=3"], "did you mean --ddpg.buffer-size?"),
        (["train", "--algo", "dpg"], "did you mean ddpg?"),
    ],
)
def test_a_mistyped_command_option_or_choice_gets_a_did_you_mean(capsys, argv, suggestion):
    code, _, err = fvrs_in_process(capsys, *argv)
    assert code == 2 and err.strip().count("\n") == 0 and suggestion in err, err


def test_an_option_like_no_other_gets_no_suggestion(capsys):
    code, _, err = fvrs_in_process(capsys, "train", "--zzzz")
    assert code == 2 and "did you mean" not in err and "unrecognized arguments: --zzzz" in err
