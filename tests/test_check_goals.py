"""tools/check_goals.py reads final runs' summary.json files and says which of the study's goals hold."""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("check_goals", ROOT / "tools" / "check_goals.py")
assert _spec and _spec.loader
check_goals = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(check_goals)


def test_on_the_committed_runs_goal_one_is_missed_and_the_others_hold_as_the_study_says():
    rows = check_goals.check(check_goals.RESULTS)
    assert len(rows) == 8
    assert [ok for _, _, ok in rows] == [False] + [True] * 7
    assert rows[0][1] == "2 of 8"


def test_a_results_folder_without_an_example_says_not_run(tmp_path):
    shutil.copytree(check_goals.RESULTS / "push-easy", tmp_path / "push-easy")
    rows = check_goals.check(tmp_path)
    held = {goal.split(":")[0]: ok for goal, _, ok in rows}
    assert held["push-easy"] is True
    assert {name for name, ok in held.items() if ok is None} == {
        "push-paper",
        "pick-place-paper",
        "push-hard",
        "pick-place-second",
    }


def test_a_test_where_fv_falls_below_pb_breaks_the_fraction_goal(tmp_path):
    summary = json.loads((check_goals.RESULTS / "pick-place-paper" / "summary.json").read_text())
    fv, pb = summary["strategies"]["fv"], summary["strategies"]["pb"]
    rollouts = int(pb["success_curve"][1][0])
    fv["success_curve"][1] = [rollouts, 0.0]
    pb["success_curve"][1] = [rollouts, 0.5]
    (tmp_path / "pick-place-paper").mkdir()
    (tmp_path / "pick-place-paper" / "summary.json").write_text(json.dumps(summary))
    row = next(r for r in check_goals.check(tmp_path) if r[0].startswith("pick-place-paper: FV-RS's success"))
    assert row[2] is False and f"pb 0.500 > 0.000 at {rollouts}" in row[1]


def test_the_script_prints_a_markdown_table():
    out = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "check_goals.py")], capture_output=True, text=True, check=True
    ).stdout.splitlines()
    assert out[0] == "| goal | measured | holds |" and len(out) == 10
    assert out[2].endswith("| 2 of 8 | no |")
