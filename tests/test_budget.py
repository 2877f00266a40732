"""A new run estimated at over an hour prints its budget, and on a terminal asks before it starts."""

from __future__ import annotations

import json
import os
import pty
import select
import subprocess
import sys
import time
from pathlib import Path

from learning.runs.budget import CONFIRM_ABOVE_S, estimate
from learning.runs.evaluation import EvalConfig
from learning.runs.experiment_config import ExperimentConfig, read_run_config
from learning.runs.training import TrainConfig
from pipelines.commands.train import confirm_budget
from planning.handmade import straight_plan
from sim.scene import make_scene

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results" / "push-easy"


def test_the_estimate_of_an_unshaped_agent_matches_the_committed_run_it_was_calibrated_on():
    cfg = read_run_config(RESULTS)
    one = estimate(
        ExperimentConfig(strategies=("none",), agents=1, workers=1, train=cfg.train, eval=cfg.eval)
    )
    never = [
        w
        for w, r in zip(
            *(
                json.loads((RESULTS / "summary.json").read_text())["strategies"]["none"][k]
                for k in ("wall_s", "rollouts_to_success")
            ),
            strict=True,
        )
        if r is None
    ]
    assert len(never) == 6 and abs(one.seconds - sorted(never)[3]) < 0.1 * one.seconds


def test_the_paper_budget_is_over_an_hour_and_a_small_one_is_not():
    paper = estimate(ExperimentConfig(workers=2))
    assert paper.seconds > 10 * CONFIRM_ABOVE_S  # about 26 hours on 2 workers
    assert paper.line().startswith("3 strategies x 40 agents x up to 1500 rollouts on 2 worker(s)")
    demo = ExperimentConfig(
        workers=2, agents=2, train=TrainConfig(rollouts=30), eval=EvalConfig(every=10, episodes=5)
    )
    assert estimate(demo).seconds < CONFIRM_ABOVE_S / 6


def test_in_a_script_the_budget_is_printed_and_the_run_goes_on(capsys, monkeypatch):
    monkeypatch.setattr(sys.stdin, "isatty", lambda: False, raising=False)
    confirm_budget(ExperimentConfig(workers=2), "train")
    out = capsys.readouterr()
    assert out.out.startswith("fvrs train: 3 strategies x 40 agents") and "(estimate)" in out.out
    assert out.err == ""  # an error's one line on stderr stays the only one


def _on_a_terminal(args: list[str], answer: bytes, cwd: Path) -> tuple[int, str]:
    main, child = pty.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "pipelines.cli", *args],
        stdin=child, stdout=child, stderr=child, cwd=cwd, env={**os.environ, "PYTHONPATH": str(ROOT)},
    )  # fmt: skip
    os.close(child)
    out, deadline, answered = b"", time.time() + 120, False
    while proc.poll() is None and time.time() < deadline:
        if select.select([main], [], [], 0.2)[0]:
            try:
                out += os.read(main, 4096)
            except OSError:
                break
        if not answered and b"start it? [y/N]" in out:
            os.write(main, answer)
            answered = True
    proc.wait(timeout=30)
    try:
        while select.select([main], [], [], 0.2)[0]:
            out += os.read(main, 4096)
    except OSError:
        pass
    os.close(main)
    return proc.returncode, out.decode(errors="replace")


def test_on_a_terminal_the_paper_budget_asks_and_no_starts_nothing(tmp_path):
    plan = straight_plan(make_scene("push", "easy")).save(tmp_path / "plan.npz")
    out = tmp_path / "run"
    code, text = _on_a_terminal(
        ["train", "--plan", str(plan), "--out", str(out), "--no-progress"], b"n\n", tmp_path
    )
    assert code == 2, text
    assert "3 strategies x 40 agents x up to 1500 rollouts" in text and "start it? [y/N]" in text
    assert "not started: --agents and --rollouts choose a smaller budget" in text
    assert not out.exists()
