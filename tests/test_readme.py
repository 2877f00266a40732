"""The README and the pages under docs/ as a new user follows them.

Every page's commands and Python examples run as written, in the page's order, in a folder of
their own: each `fvrs` command through the real entry point, each Python block as a script, each
`python docs/...` line from the repository root. Only the budgets change, by the substitution
tables below (a long budget becomes a small one; nothing else is added or left out). Blocks whose
first line is a `# long jobs` comment (hours-long training, a Ray cluster, system set-up, the
whole test suite) run nothing: their `fvrs` lines must parse with every option known, their other
lines must name what exists (a Makefile target or recipe line, a pyproject extra, a Ray option,
a script). Every `fvrs ...` code span in the prose parses too, every `--option` span names an
option fvrs has, every relative link and anchor resolves, and every training example states its
budget and what it costs.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pytest
from cli_helpers import fvrs_in_process

from learning.config.files import from_dict
from learning.runs.experiment_config import ExperimentConfig
from pipelines.cli import _join_negative_vectors, build_parser

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
# The reports under docs/results are generated (fvrs report, fvrs bench peers): their links are checked.
LINKED = [*PAGES, *sorted((ROOT / "docs" / "results").rglob("*.md"))]
# The study records each row's options at the commit that ran it, not at this one.
OPTIONS_AT_THEIR_COMMIT = {ROOT / "docs" / "learner-study.md"}

# A command's budget option -> the value the test runs it with.
BUDGET = {"--agents": "1", "--rollouts": "1", "--eval-every": "1", "--test-episodes": "1", "--workers": "1"}
# The same for config files (TOML keys) and Python examples (exact text).
TOML_BUDGET = {"agents": "1", "rollouts": "1", "every": "1", "episodes": "1"}
PYTHON_BUDGET = {
    "agents=2": "agents=1",
    "rollouts=100": "rollouts=1",
    "every=20": "every=1",
    "episodes=30": "episodes=1",
    "learn(2_000)": "learn(400)",
}
# Placeholders of the prose's command spans -> a value that parses.
PLACEHOLDERS = {"TASK": "push", "EXAMPLE": "paper", "EX": "paper", "NAME": "env"}
# Files a page assumes its reader has (made before the page's commands run).
GIVEN = {"demo.csv": "the push `hard` plan's states, one per row, with a header naming the columns"}
# Options in prose spans that belong to other tools.
OTHER_TOOLS_OPTIONS = {"--dist"}  # pytest-xdist's


@dataclass
class Block:
    language: str
    code: str

    @property
    def long(self) -> bool:
        return self.code.lstrip().startswith("# long jobs")

    @property
    def header(self) -> str:
        return self.code.lstrip().splitlines()[0] if self.long else ""


@dataclass
class Command:
    words: list[str]
    comment: str


def _blocks(text: str) -> list[Block]:
    return [Block(lang, code) for lang, code in re.findall(r"^```(\w*)\n(.*?)^```", text, flags=re.S | re.M)]


def _split_comment(line: str) -> tuple[str, str]:
    """The code and the trailing comment of a shell line (a # outside quotes)."""
    quote = ""
    for i, ch in enumerate(line):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i], line[i + 1 :].strip()
    return line, ""


def _commands(block: Block) -> list[Command]:
    out = []
    for line in block.code.replace("\\\n", " ").splitlines():
        code, comment = _split_comment(line)
        if code.strip():
            out.append(Command(shlex.split(code), comment))
    return out


def _fvrs_args(words: list[str]) -> list[str] | None:
    """The arguments of an `fvrs` command (`fvrs` or `.venv/bin/fvrs`), or None for another program."""
    return words[1:] if words and words[0] in ("fvrs", ".venv/bin/fvrs") else None


def _with_budget(args: list[str]) -> list[str]:
    out = list(args)
    for i, word in enumerate(out[:-1]):
        if word in BUDGET:
            out[i + 1] = BUDGET[word]
    return out


def _parses(args: list[str], where: str) -> argparse.Namespace:
    """The namespace of `fvrs ARGS`; fails on an unknown option or a usage error."""
    parser = build_parser()
    try:
        parsed, unknown = parser.parse_known_args(_join_negative_vectors(args))
    except SystemExit as e:
        raise AssertionError(f"{where}: `fvrs {shlex.join(args)}` does not parse") from e
    assert not unknown, f"{where}: `fvrs {shlex.join(args)}`: unknown {unknown}"
    assert getattr(parsed, "func", None), f"{where}: `fvrs {shlex.join(args)}` names no command"
    return parsed


def _makefile() -> str:
    return (ROOT / "Makefile").read_text(encoding="utf-8")


def _make_target(name: str) -> list[str]:
    """The recipe lines of a Makefile target (fails if there is none)."""
    match = re.search(rf"^{re.escape(name)}:.*\n((?:\t.*\n)*)", _makefile(), flags=re.M)
    assert match, f"the docs name `make {name}`, which the Makefile does not have"
    return [line.strip() for line in match.group(1).splitlines()]


def _extras() -> set[str]:
    return set(tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"])


def _check_training_example(args: list[str], comment: str, where: str) -> None:
    """`fvrs run`/`fvrs train` examples say their budget and what they cost."""
    if args[:1] not in (["run"], ["train"]) or "--resume" in args:
        return
    assert "--config" in args or ("--agents" in args and "--rollouts" in args), f"{where}: no budget"
    assert re.search(r"minute|hour|\bh\b", comment), (
        f"{where}: `fvrs {shlex.join(args)}`: no cost in {comment!r}"
    )


def _check_long_job(command: Command, block: Block, where: str) -> None:
    """A line of a long-jobs block: its options exist; nothing runs."""
    words = command.words
    if (args := _fvrs_args(words)) is not None:
        _parses(args, where)
        _check_training_example(args, f"{command.comment} {block.header}", where)
    elif words[0] == "make":
        _make_target(words[1])
    elif words[:2] == ["bash", ".ci/run"]:
        assert os.access(ROOT / ".ci" / "run", os.X_OK), f"{where}: .ci/run is missing"
    elif words[:3] == ["pip", "install", "-e"]:
        extras = set(re.fullmatch(r"\.\[(.*)\]", words[3]).group(1).split(","))  # type: ignore[union-attr]
        assert extras <= _extras(), f"{where}: no such extra: {extras - _extras()}"
    elif words[0] == "ray":
        from ray.scripts.scripts import cli

        command_ = cli.commands[words[1]]
        command_.make_context(words[1], words[2:])  # click parses the options, runs nothing
    else:  # system set-up: the docs show what a make target runs
        line = shlex.join(words)
        recipes = [shlex.join(shlex.split(r)) for r in _makefile().splitlines() if r.startswith("\t")]
        assert line in recipes, (
            f"{where}: `{line}` is no Makefile recipe line; teach tests/test_readme.py to check it"
        )


def _make_given(folder: Path) -> None:
    from planning import plan_scene
    from sim import make_scene
    from sim.layout import PUSH_LAYOUT

    plan = plan_scene(make_scene("push", "hard"), seed=0)
    rows = [",".join(PUSH_LAYOUT)] + [",".join(f"{x:.9g}" for x in state) for state in plan.states]
    (folder / "demo.csv").write_text("\n".join(rows) + "\n")
    assert set(GIVEN) == {p.name for p in folder.iterdir()}


def _run(command: Command, folder: Path, capsys, where: str) -> None:
    words = command.words
    if (args := _fvrs_args(words)) is not None:
        _check_training_example(args, command.comment, where)
        code, out, err = fvrs_in_process(capsys, *_with_budget(args))
        assert code == 0, f"{where}: `fvrs {shlex.join(args)}` exited {code}:\n{out[-2000:]}\n{err[-2000:]}"
    elif words[0] == "make":
        recipe = _make_target(words[1])
        if words[1] == "demo":  # make demo's job, as the README says it is, with the test's budget
            (line,) = [r for r in recipe if r.startswith("$(BIN)/fvrs ")]
            readme = " ".join((ROOT / "README.md").read_text(encoding="utf-8").split())
            says = re.search(r"`make demo`[^`]*`(fvrs run [^`]*)`", readme)
            assert says and line.removeprefix("$(BIN)/") == says.group(1), "the README says another demo"
            _run(Command(shlex.split(line.replace("$(BIN)/", "")), "a few minutes"), folder, capsys, where)
        # other targets (make test) would run this very test: their existence is what is checked
    elif words[0] == "python" and words[1].startswith(("docs/", "tools/")):
        r = subprocess.run(
            [sys.executable, *words[1:]], cwd=ROOT, capture_output=True, text=True, timeout=300
        )
        assert r.returncode == 0, f"{where}: `{shlex.join(words)}`:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
    else:
        raise AssertionError(
            f"{where}: `{shlex.join(words)}`: tests/test_readme.py does not know how to run it"
        )


def _run_python(code: str, folder: Path, where: str) -> None:
    """The block as a plain script (spawned workers import it again, as they would a user's)."""
    for long, short in PYTHON_BUDGET.items():
        code = code.replace(long, short)
    script = folder / "example.py"
    script.write_text(code, encoding="utf-8")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    r = subprocess.run(
        [sys.executable, script.name], cwd=folder, capture_output=True, text=True, env=env, timeout=600
    )
    assert r.returncode == 0, f"{where}:\n{code}\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}"


def _write_toml(code: str, folder: Path, where: str) -> None:
    """A config-file example: a valid configuration; written under the name its first line gives."""
    from_dict(ExperimentConfig, tomllib.loads(code), where=where)
    name = re.match(r"# (\S+\.toml)\n", code)
    if name:
        for key, small in TOML_BUDGET.items():
            code = re.sub(rf"^{key} = \d+$", f"{key} = {small}", code, flags=re.M)
        (folder / name.group(1)).write_text(code, encoding="utf-8")


@pytest.mark.slow
@pytest.mark.parametrize("page", PAGES, ids=[p.relative_to(ROOT).as_posix() for p in PAGES])
def test_every_command_and_example_of_the_page_runs_as_written(page, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    _make_given(tmp_path)
    blocks = _blocks(page.read_text(encoding="utf-8"))
    for i, block in enumerate(blocks):
        where = f"{page.relative_to(ROOT)}, block {i + 1} ({block.language})"
        if block.language == "bash":
            for command in _commands(block):
                if block.long:
                    _check_long_job(command, block, where)
                else:
                    _run(command, tmp_path, capsys, where)
        elif block.language == "python":
            _run_python(block.code, tmp_path, where)
        elif block.language == "toml":
            _write_toml(block.code, tmp_path, where)
        else:
            assert block.language == "", f"{where}: a {block.language} block the test does not check"


def _prose(text: str) -> str:
    return re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)


def _spans(text: str) -> list[str]:
    return [" ".join(s.split()) for s in re.findall(r"`([^`]+)`", _prose(text))]


def _subcommand(words: list[str]) -> tuple[argparse.ArgumentParser, list[str]]:
    """The parser of the (sub)command that ``words`` name, and the words after its name."""
    parser: argparse.ArgumentParser = build_parser()
    while words:
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not subs or words[0] not in subs[0].choices:
            break
        parser, words = subs[0].choices[words[0]], words[1:]
    return parser, words


@pytest.mark.parametrize("page", PAGES, ids=[p.relative_to(ROOT).as_posix() for p in PAGES])
def test_every_command_the_prose_names_has_its_options(page):
    """`fvrs ...` spans in the prose are often partial (`fvrs plan-check --replay`): the command must
    exist and have every option the span gives it."""
    text = page.read_text(encoding="utf-8")
    for span in _spans(text.replace("formerly `fvrs demo`", "")):
        if not span.startswith("fvrs "):
            continue
        words = [PLACEHOLDERS.get(w, w) for w in shlex.split(span)[1:]]
        parser, rest = _subcommand(words)
        group = any(isinstance(a, argparse._SubParsersAction) for a in parser._actions)
        assert parser.prog != "fvrs" and not (group and rest), (
            f"{page.name} names `{span}`, which is no command"
        )
        options = {o for a in parser._actions for o in a.option_strings}
        for word in rest:
            if word.startswith("-") and not re.fullmatch(r"-\d.*", word):
                assert word.split("=")[0] in options, f"{page.name}: `{span}`: {parser.prog} has no {word}"


def _all_options() -> set[str]:
    out: set[str] = set()

    def walk(parser: argparse.ArgumentParser) -> None:
        for action in parser._actions:
            out.update(action.option_strings)
            if isinstance(action, argparse._SubParsersAction):
                for child in action.choices.values():
                    walk(child)

    walk(build_parser())
    return out


CURRENT = [p for p in PAGES if p not in OPTIONS_AT_THEIR_COMMIT]  # the study's commands are checked above


@pytest.mark.parametrize("page", CURRENT, ids=[p.relative_to(ROOT).as_posix() for p in CURRENT])
def test_every_option_the_page_names_exists(page):
    from learning.agents import ddpg_config

    text = page.read_text(encoding="utf-8")
    known = _all_options() | OTHER_TOOLS_OPTIONS
    # A learner option removed from fvrs may be named where the page names the commit that runs it.
    removed = getattr(ddpg_config, "REMOVED_OPTIONS", {})
    if removed and ddpg_config.REMOVED_AFTER in text:
        known |= {"--ddpg." + name.replace("_", "-") for name in removed}
    for span in _spans(text):
        if not span.startswith("--"):
            continue  # `fvrs ...` spans are checked above; others are other tools' command lines
        for word in re.findall(r"(?:^|\s)(--[\[\]a-zA-Z0-9.*-]+)", span):
            for option in {word.replace("[no-]", ""), word.replace("[no-]", "no-")}:
                if option.endswith(".*"):  # a family: `--ddpg.*`
                    assert any(k.startswith(option[:-1]) for k in known), f"{page.name}: no {option} options"
                else:
                    assert option in known, f"{page.name} names `{option}`, which no fvrs command has"


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower().replace("`", ""))
    return text.replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    for heading in re.findall(r"^#{1,6} (.+)$", _prose(path.read_text(encoding="utf-8")), flags=re.M):
        slug = _slug(heading)
        out.add(slug if slug not in seen else f"{slug}-{seen[slug]}")
        seen[slug] = seen.get(slug, 0) + 1
    return out


@pytest.mark.parametrize("page", LINKED, ids=[p.relative_to(ROOT).as_posix() for p in LINKED])
def test_every_relative_link_resolves(page):
    prose = re.sub(r"`[^`]*`", "", _prose(page.read_text(encoding="utf-8")))
    for target in re.findall(r"\]\(([^)\s]+)\)", prose):
        if re.match(r"[a-z]+:", target):
            continue
        path, _, anchor = target.partition("#")
        resolved = (page.parent / path).resolve() if path else page
        assert resolved.exists(), f"{page.relative_to(ROOT)}: link to {target}, which does not exist"
        if anchor and resolved.suffix == ".md":
            assert anchor in _anchors(resolved), (
                f"{page.relative_to(ROOT)}: no heading for #{anchor} in {path}"
            )


def test_the_readme_keeps_its_set_up_first():
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 350, f"README.md has {len(lines)} lines"
    assert any("make demo" in line for line in lines[:40]) and any("make test" in line for line in lines[:40])
