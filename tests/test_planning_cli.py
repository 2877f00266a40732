"""``fvrs plan`` / ``fvrs plan-check`` / ``fvrs bench plan`` from the shell: files written, one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from planning import Plan
from sim.panda_robot import have_robot_files


def _fvrs(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pipelines.cli", *args], capture_output=True, text=True, timeout=120
    )


@pytest.mark.slow
def test_plan_writes_the_file_and_reports_length_timings_and_final_distance(tmp_path):
    out, png = tmp_path / "plan.npz", tmp_path / "plan.png"
    r = _fvrs("plan", "push", "--example", "hard", "-o", str(out), "--seed", "2", "--plot", str(png))
    assert r.returncode == 0, r.stderr
    plan = Plan.load(out)
    assert f"plan length L = {len(plan)}" in r.stdout
    assert "ompl" in r.stdout and "casadi" in r.stdout and "toppra" in r.stdout
    assert "final object distance to goal: 0.0000" in r.stdout
    assert plan.seed == 2
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.npz", "plan.png"]  # no temporary files left


@pytest.mark.slow
def test_plan_from_coordinates_then_plan_check_replays_it(tmp_path):
    out = tmp_path / "pp.npz"
    r = _fvrs(
        # "=" keeps argparse from reading a leading minus as an option
        "plan",
        "pick-place",
        "--ee-start=0,0,0.3",
        "--object-start=-0.5,0.5",
        "--goal=0.6,-0.4",
        "-o",
        str(out),
    )
    assert r.returncode == 0, r.stderr
    r = _fvrs("plan-check", str(out), "--replay")
    assert r.returncode == 0, r.stderr
    assert "valid plan" in r.stdout and "grasp at state" in r.stdout
    assert "open-loop replay (noise off): final object distance to goal" in r.stdout
    assert "success True" in r.stdout


@pytest.mark.slow
@pytest.mark.parametrize(
    ("args", "match"),
    [
        (("plan", "push", "--example", "nope", "-o", "x.npz"), "unknown push example"),
        (("plan", "push", "--goal", "1.4,0", "-o", "x.npz"), "off the table"),
        (("plan", "push", "--goal", "1,2,3", "-o", "x.npz"), "--goal must be 2"),
        (("plan-check", "missing.npz"), "no such plan file"),
    ],
)
def test_bad_input_gives_one_line_and_a_non_zero_exit(tmp_path, args, match):
    r = subprocess.run(
        [sys.executable, "-m", "pipelines.cli", *args],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and match in lines[0], r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "x.npz").exists()


def test_plan_check_rejects_a_corrupt_file_in_one_line(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"garbage")
    r = _fvrs("plan-check", str(bad))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "not a plan file" in r.stderr


@pytest.mark.slow
def test_bench_plan_ends_with_a_json_line_per_example():
    r = _fvrs("bench", "plan", "--seeds", "1")
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout.strip().splitlines()[-1])
    assert result["benchmark"] == "plan"
    sphere = {"push/paper", "push/easy", "push/hard", "pick-place/paper", "pick-place/second"}
    panda = {"panda-push/paper", "panda-push/easy", "panda-push/hard", "panda-pick-place/paper"}
    panda |= {"panda-pick-place/second"}
    assert set(result["examples"]) == (sphere | panda if have_robot_files() else sphere)
    assert {"ompl_median_s", "casadi_max_s", "toppra_median_s", "total_max_s"} <= set(
        result["examples"]["push/paper"]
    )
