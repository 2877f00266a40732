"""Experiments: run directories, resume after kill -9, Ray, and fvrs train's errors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from learning_helpers import pool_workers, short_push_plan, tiny_config

from learning.runs import provenance, rundir
from learning.runs.agent_task import agent_seed
from learning.runs.experiment import run_experiment
from learning.runs.progress import read_progress
from sim.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
FVRS = [sys.executable, "-m", "pipelines.cli"]


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory) -> Path:
    return short_push_plan().save(tmp_path_factory.mktemp("plan") / "short.npz")


def _done(run: Path, strategies, agents) -> list[dict]:
    return [
        rundir.read_json(rundir.agent_dir(run, s, i) / rundir.DONE) for s in strategies for i in range(agents)
    ]


@pytest.mark.slow
def test_run_directory_holds_config_plan_metrics_checkpoints_and_done_markers(plan_file, tmp_path):
    run = run_experiment(tiny_config(plan_file, tmp_path / "run"))
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["strategies"] == ["fv", "none"] and cfg["agents"] == 2 and cfg["task"] == "push"
    assert (run / "plan.npz").is_file()
    for d in _done(run, ("fv", "none"), 2):
        assert [h["rollouts"] for h in d["history"]][0] == 0
        assert d["rollouts"] <= 6
    adir = rundir.agent_dir(run, "fv", 0)
    for name in ("metrics.jsonl", "checkpoint.pt", "replay.npy", "status.json"):
        assert (adir / name).is_file(), name
    lines = rundir.read_jsonl(adir / "metrics.jsonl")
    assert [x["rollouts"] for x in lines if x["type"] == "rollout"] == list(
        range(1, lines[-1]["rollouts"] + 1)
    )
    progress = read_progress(run)
    assert progress["fv"].done == 2 and progress["none"].done == 2
    # a second run into the same directory is refused; resuming a finished run trains nothing
    with pytest.raises(ConfigError, match="already holds a run"):
        run_experiment(tiny_config(plan_file, run))
    before = (adir / "done.json").read_bytes()
    run_experiment(tiny_config(plan_file, run, resume=True))
    assert (adir / "done.json").read_bytes() == before


def test_a_killed_invocations_wall_time_runs_to_its_last_heartbeat_and_the_report_says_so(
    tmp_path, monkeypatch
):
    from learning.reports.report import _invocation_lines

    clock = [1000.0]
    monkeypatch.setattr(provenance.time, "time", lambda: clock[0])
    killed = provenance.start_invocation(tmp_path)
    clock[0] = 1100.0
    provenance.heartbeat(tmp_path, killed)
    clock[0] = 1500.0  # killed here: no end_invocation
    ended = provenance.start_invocation(tmp_path)
    clock[0] = 1560.0
    provenance.end_invocation(tmp_path, ended)
    records = provenance.read_invocations(tmp_path)
    assert [provenance.invocation_wall_s(s) for s in records] == [100.0, 60.0]
    assert provenance.wall_time_s(records) == 160.0
    line = _invocation_lines(records, {})[2]
    assert line.startswith(
        "Wall time 160 s over 2 invocation(s) (1 killed, counted to its last heartbeat)"
    ), line
    del records[0]["seen_unix"]  # a run from before heartbeats
    assert provenance.wall_time_s(records) == 60.0
    assert "1 without one, its time unknown" in _invocation_lines(records, {})[2]


@pytest.mark.parametrize("end", ["clean", "error", "ctrl-c"])
def test_a_recorded_invocation_beats_from_a_thread_and_ends_however_the_work_ends(tmp_path, monkeypatch, end):
    monkeypatch.setattr(provenance, "HEARTBEAT_S", 0.01)
    try:
        with provenance.recorded_invocation(tmp_path) as index:
            deadline = time.monotonic() + 10
            while "seen_unix" not in provenance.read_invocations(tmp_path)[index]:  # the thread's heartbeat
                assert time.monotonic() < deadline, "no heartbeat within 10 s"
                time.sleep(0.01)
            if end == "error":
                raise ValueError("boom")
            if end == "ctrl-c":
                raise KeyboardInterrupt
    except (ValueError, KeyboardInterrupt):
        assert end != "clean"
    (record,) = provenance.read_invocations(tmp_path)
    assert record["ended"] is not None and record["wall_s"] >= 0
    assert record["interrupted"] is (end == "ctrl-c")
    assert provenance.invocations_note([record]) == "over 1 invocation(s)"
    assert not [t for t in threading.enumerate() if t.name == "fvrs-heartbeat"]


def test_agent_seeds_derive_from_the_experiment_seed():
    a, b = agent_seed(0, 0).generate_state(2), agent_seed(0, 1).generate_state(2)
    assert not np.array_equal(a, b)
    np.testing.assert_array_equal(a, agent_seed(0, 0).generate_state(2))
    assert not np.array_equal(a, agent_seed(1, 0).generate_state(2))


def _train_cmd(plan_file: Path, out: Path, *extra: str) -> list[str]:
    return [
        *FVRS, "train", "--plan", str(plan_file), "--strategies", "fv", "--agents", "2", "--workers", "1",
        "--rollouts", "14", "--eval-every", "4", "--test-episodes", "2", "--test-steps", "30",
        "--train.max-rollout-steps", "60", "--no-eval.halt-on-success", "--no-train.tensorboard",
        "--out", str(out), "--no-progress", *extra,
    ]  # fmt: skip


@pytest.mark.slow
def test_resume_after_kill_9_loses_no_finished_agent_and_matches_an_uninterrupted_run(plan_file, tmp_path):
    killed, ref = tmp_path / "killed", tmp_path / "ref"
    proc = subprocess.Popen(_train_cmd(plan_file, killed), cwd=ROOT, start_new_session=True)
    status = rundir.agent_dir(killed, "fv", 1) / rundir.STATUS
    deadline = time.time() + 120
    while time.time() < deadline:
        try:
            if json.loads(status.read_text())["rollouts"] >= 3:
                break
        except (OSError, ValueError):
            pass
        time.sleep(0.05)
    else:
        proc.kill()
        pytest.fail("the run never reached agent 1's third rollout")
    os.killpg(proc.pid, signal.SIGKILL)  # the whole run: driver and pool workers
    proc.wait()
    first = rundir.agent_dir(killed, "fv", 0) / rundir.DONE
    assert first.exists() and not (rundir.agent_dir(killed, "fv", 1) / rundir.DONE).exists()
    first_bytes = first.read_bytes()

    (record,) = provenance.read_invocations(killed)  # killed: no end, but its time to the last heartbeat
    assert record["ended"] is None and record["wall_s"] is None
    assert 0 < provenance.wall_time_s([record]) <= time.time() - record["started_unix"]

    subprocess.run([*FVRS, "train", "--resume", "--out", str(killed), "--no-progress"], cwd=ROOT, check=True)
    subprocess.run(_train_cmd(plan_file, ref), cwd=ROOT, check=True)
    records = provenance.read_invocations(killed)
    assert len(records) == 2 and records[1]["wall_s"] > 0
    assert provenance.wall_time_s(records) == pytest.approx(
        provenance.invocation_wall_s(record) + records[1]["wall_s"]
    )
    assert first.read_bytes() == first_bytes  # the finished agent was not touched
    for i in range(2):
        a = rundir.read_json(rundir.agent_dir(killed, "fv", i) / rundir.DONE)
        b = rundir.read_json(rundir.agent_dir(ref, "fv", i) / rundir.DONE)
        assert a["rollouts"] == b["rollouts"] == 14
        # restored weights, replay buffer, RNGs and env noise streams: the same d_a as without the kill
        assert [h["d_a"] for h in a["history"]] == [h["d_a"] for h in b["history"]]
        lines = rundir.read_jsonl(rundir.agent_dir(killed, "fv", i) / rundir.METRICS)
        assert [x["rollouts"] for x in lines if x["type"] == "rollout"] == list(range(1, 15))


@pytest.mark.slow
def test_ray_executor_trains_every_agent_on_a_local_ray(plan_file, tmp_path):
    pytest.importorskip("ray", reason="the ray extra is not installed")
    run = run_experiment(tiny_config(plan_file, tmp_path / "ray", executor="ray", workers=2))
    done = _done(run, ("fv", "none"), 2)
    assert len(done) == 4 and all(d["history"] for d in done)


def _cli(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([*FVRS, *args], cwd=cwd, capture_output=True, text=True)


@pytest.mark.slow
def test_train_on_a_file_that_is_not_a_plan_is_a_one_line_error(tmp_path):
    bad = tmp_path / "notes.npz"
    np.savez(bad, x=np.zeros(3))
    r = _cli("train", "--plan", str(bad), "--out", str(tmp_path / "r"))
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "not a plan file" in r.stderr, r.stderr
    r = _cli("train", "--plan", str(tmp_path / "missing.npz"))
    assert r.returncode == 2 and "no such plan file" in r.stderr


def test_train_with_a_plan_for_another_task_is_a_one_line_error(plan_file, tmp_path):
    r = _cli("train", "--plan", str(plan_file), "--task", "pick-place", "--out", str(tmp_path / "r"))
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0
    assert "for task 'push', not 'pick-place'" in r.stderr


@pytest.mark.slow
def test_bad_strategy_and_resume_without_run_are_one_line_errors(plan_file, tmp_path):
    r = _cli("train", "--plan", str(plan_file), "--strategies", "fv,magic", "--out", str(tmp_path / "r"))
    assert r.returncode == 2 and "expected fv, pb or none" in r.stderr
    r = _cli("train", "--resume", "--out", str(tmp_path / "nothing"))
    assert r.returncode == 2 and "not a run directory" in r.stderr


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="finds the pool's worker through /proc")
def test_a_killed_pool_worker_is_restarted_and_its_agent_continues(plan_file, tmp_path):
    out = tmp_path / "retry"
    proc = subprocess.Popen(_train_cmd(plan_file, out), cwd=ROOT, start_new_session=True)
    status = rundir.agent_dir(out, "fv", 0) / rundir.STATUS
    deadline = time.time() + 120
    try:
        while time.time() < deadline:
            try:
                if json.loads(status.read_text())["rollouts"] >= 2 and pool_workers(proc.pid):
                    break
            except (OSError, ValueError):
                pass
            time.sleep(0.05)
        else:
            pytest.fail("agent 0 never reached its second rollout")
        for pid in pool_workers(proc.pid):
            os.kill(pid, signal.SIGKILL)
        assert proc.wait(timeout=180) == 0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    for i in range(2):
        d = rundir.read_json(rundir.agent_dir(out, "fv", i) / rundir.DONE)
        assert d["rollouts"] == 14
        lines = rundir.read_jsonl(rundir.agent_dir(out, "fv", i) / rundir.METRICS)
        assert [x["rollouts"] for x in lines if x["type"] == "rollout"] == list(range(1, 15))
