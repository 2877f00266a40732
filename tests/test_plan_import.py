"""``fvrs plan-import``: outside state sequences become validated plan files; bad ones give one-line errors."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from planning import Plan
from planning.handmade import straight_plan
from planning.importer import import_plan
from sim.layout import COMPARED, IDENTITY_QUAT_WXYZ, LAYOUTS, OBJ_QUAT
from sim.scene import make_scene


def _fvrs(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pipelines.cli", *args], capture_output=True, text=True)


@pytest.mark.parametrize("task", ["push", "pick-place"])
def test_imported_npy_round_trips_into_a_plan_file(tmp_path, task):
    scene = make_scene(task, "paper")
    states = straight_plan(scene).states
    np.save(tmp_path / "states.npy", states)
    out = tmp_path / "plan.npz"
    r = _fvrs(
        "plan-import", str(tmp_path / "states.npy"), "--task", task, "--example", "paper", "-o", str(out)
    )
    assert r.returncode == 0, r.stderr
    plan = Plan.load(out)
    np.testing.assert_array_equal(plan.states, states)
    assert plan.source == "import" and plan.task == task


def test_csv_with_only_the_compared_columns_gets_an_upright_object(tmp_path):
    scene = make_scene("pick-place", "paper")
    full = straight_plan(scene).states
    idx = [LAYOUTS["pick-place"].index(n) for n in COMPARED["pick-place"]]
    path = tmp_path / "demo.csv"
    header = ",".join(COMPARED["pick-place"])
    np.savetxt(path, full[:, idx], delimiter=",", header=header, comments="")
    plan = import_plan(path, scene)
    np.testing.assert_allclose(plan.states[:, idx], full[:, idx])
    np.testing.assert_array_equal(plan.states[:, OBJ_QUAT], np.tile(IDENTITY_QUAT_WXYZ, (len(plan), 1)))


@pytest.mark.parametrize(
    "make_bad,message",
    [
        (lambda s: s[:, :4], "columns"),
        (lambda s: np.where(np.arange(len(s))[:, None] == 3, np.nan, s), "non-finite"),
        (lambda s: s[::3], "more than the limit"),
        (lambda s: s[: len(s) // 2], "outside the goal region"),
    ],
)
def test_bad_state_sequences_give_one_line_errors(tmp_path, make_bad, message):
    states = straight_plan(make_scene("push", "paper")).states
    np.save(tmp_path / "bad.npy", make_bad(states))
    out = tmp_path / "plan.npz"
    r = _fvrs("plan-import", str(tmp_path / "bad.npy"), "--task", "push", "-o", str(out))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in r.stderr
    assert not out.exists() and not list(tmp_path.glob(".plan*"))


def test_states_for_another_start_do_not_import(tmp_path):
    states = straight_plan(make_scene("push", "paper")).states
    np.save(tmp_path / "s.npy", states)
    r = _fvrs(
        "plan-import",
        str(tmp_path / "s.npy"),
        "--task",
        "push",
        "--example",
        "easy",
        "-o",
        str(tmp_path / "p.npz"),
    )
    assert r.returncode == 2 and "start state" in r.stderr


def test_unsupported_file_type_is_named(tmp_path):
    (tmp_path / "s.txt").write_text("1 2 3")
    r = _fvrs("plan-import", str(tmp_path / "s.txt"), "--task", "push", "-o", str(tmp_path / "p.npz"))
    assert r.returncode == 2 and ".npy or .csv" in r.stderr
