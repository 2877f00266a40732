"""Shared run directories: checkpoints run no code, a damaged replay buffer is caught, one process per run."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from learning_helpers import short_push_plan, tiny_config

from learning import checkpoint, rundir
from learning.buffers import ReplayBuffer
from learning.experiment import AgentFailedError, run_experiment
from learning.training import TrainConfig

ROOT = Path(__file__).resolve().parents[1]
FVRS = [sys.executable, "-m", "pipelines.cli"]


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory) -> Path:
    return short_push_plan().save(tmp_path_factory.mktemp("plan") / "short.npz")


@pytest.fixture(scope="module")
def finished_run(plan_file, tmp_path_factory) -> Path:
    """Two finished fv agents; tests copy it before damaging it."""
    out = tmp_path_factory.mktemp("finished") / "run"
    return run_experiment(tiny_config(plan_file, out, strategies=("fv",), workers=1))


def _copy(run: Path, dest: Path) -> Path:
    import shutil

    shutil.copytree(run, dest)
    cfg = json.loads((dest / rundir.CONFIG).read_text())
    (dest / rundir.CONFIG).write_text(json.dumps(cfg | {"out": str(dest)}))
    return dest


def _resume(run: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*FVRS, "train", "--resume", "--out", str(run), "--no-progress", *extra],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )


def _history(adir: Path) -> list[tuple[int, float]]:
    done = rundir.read_json(adir / rundir.DONE)
    return [(h["rollouts"], h["d_a"]) for h in done["history"]]


class _CreatesFile:
    """Unpickling this object creates a file: what a crafted checkpoint could do instead."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self):
        return (open, (str(self.path), "w"))


@pytest.mark.slow
def test_a_crafted_checkpoint_is_refused_and_runs_no_code(finished_run, tmp_path):
    run = _copy(finished_run, tmp_path / "run")
    adir = rundir.agent_dir(run, "fv", 0)
    expected = _history(adir)
    marker = tmp_path / "pwned"
    torch.save({"algo": _CreatesFile(marker), "loop": {}}, adir / rundir.CHECKPOINT)
    (adir / rundir.DONE).unlink()

    r = _resume(run)
    assert not marker.exists()  # nothing in the file was executed
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0, r.stderr
    assert "agent fv #0" in r.stderr and "refused to load it" in r.stderr and "--restart-broken" in r.stderr

    with pytest.raises(checkpoint.CheckpointError, match="refused"):
        checkpoint.load(adir / rundir.CHECKPOINT)
    assert not marker.exists()

    # --restart-broken trains that agent again from scratch: the same seeds give the same agent
    other = rundir.agent_dir(run, "fv", 1) / rundir.DONE
    before = other.read_bytes()
    r = _resume(run, "--restart-broken")
    assert r.returncode == 0, r.stderr
    assert _history(adir) == expected
    assert other.read_bytes() == before  # the other agent was not touched


def test_checkpoints_hold_only_tensors_and_plain_values(finished_run, tmp_path):
    ck = torch.load(rundir.agent_dir(finished_run, "fv", 0) / rundir.CHECKPOINT, weights_only=True)
    assert ck["replay"]["size"] > 0 and ck["replay"]["checksums"]
    # numpy arrays (a normaliser, a buffer in memory, PPO's rollouts) come back as arrays
    state = {"mean": np.arange(3.0), "rows": np.ones((2, 4), np.float32), "pending": [{"obs": np.zeros(2)}]}
    checkpoint.save(tmp_path / "ck.pt", {"algo": state, "loop": {}})
    back = checkpoint.load(tmp_path / "ck.pt")["algo"]
    np.testing.assert_array_equal(back["mean"], state["mean"])
    assert back["rows"].dtype == np.float32 and isinstance(back["pending"][0]["obs"], np.ndarray)


@pytest.mark.slow
@pytest.mark.parametrize("damage", ["truncated", "zeroed", "missing"])
def test_a_damaged_replay_buffer_is_named_and_only_that_agent_restarts(finished_run, tmp_path, damage):
    run = _copy(finished_run, tmp_path / "run")
    adir = rundir.agent_dir(run, "fv", 1)
    expected = _history(adir)
    (adir / rundir.DONE).unlink()
    replay = adir / rundir.REPLAY
    if damage == "truncated":
        os.truncate(replay, 4096)
    elif damage == "zeroed":
        shape = np.load(replay, mmap_mode="r").shape
        np.save(replay, np.zeros(shape, dtype=np.float32))
    else:
        replay.unlink()

    r = _resume(run)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0, r.stderr
    assert "agent fv #1" in r.stderr and "replay.npy" in r.stderr, r.stderr
    assert not (adir / rundir.DONE).exists()  # nothing was trained on the damaged buffer

    first = rundir.agent_dir(run, "fv", 0) / rundir.CHECKPOINT
    mtime = first.stat().st_mtime_ns
    r = _resume(run, "--restart-broken")
    assert r.returncode == 0, r.stderr
    assert _history(adir) == expected
    assert first.stat().st_mtime_ns == mtime


def test_rows_the_next_rollouts_may_overwrite_before_a_kill_are_exempt(tmp_path):
    path = tmp_path / "replay.npy"
    buf = ReplayBuffer(3000, 2, 1, path=path)
    rng = np.random.default_rng(0)

    def add(n: int) -> None:
        buf.add(
            rng.normal(size=(n, 2)),
            rng.normal(size=(n, 1)),
            rng.normal(size=n),
            rng.normal(size=(n, 2)),
            np.ones(n),
        )

    add(3500)  # full, wrapped: the write position is inside the data
    buf.flush()
    record = checkpoint.replay_record(buf)
    checkpoint.check_replay(path, record, slack_rows=300)
    add(250)  # the next rollout, written before a kill and before its checkpoint
    buf.flush()
    checkpoint.check_replay(path, record, slack_rows=300)
    with pytest.raises(checkpoint.CheckpointError, match="differ from those the checkpoint recorded"):
        checkpoint.check_replay(path, record, slack_rows=0)
    buf.data[2900] = 0.0  # outside what the next rollouts could have written
    buf.flush()
    with pytest.raises(checkpoint.CheckpointError, match=r"transitions 2048\.\.2999"):
        checkpoint.check_replay(path, record, slack_rows=300)


def test_the_run_lock_names_the_process_holding_it(tmp_path):
    with rundir.locked(tmp_path):
        with pytest.raises(
            rundir.RunLockedError, match=f"in use by another fvrs process \\(pid {os.getpid()}\\)"
        ):
            with rundir.locked(tmp_path):
                pass
    with rundir.locked(tmp_path):  # released with the block
        pass


@pytest.mark.slow
def test_a_second_resume_of_a_running_run_is_refused_with_the_holders_pid(plan_file, tmp_path):
    out = tmp_path / "run"
    cmd = [
        *FVRS, "train", "--plan", str(plan_file), "--strategies", "fv", "--agents", "1", "--workers", "1",
        "--rollouts", "400", "--eval-every", "50", "--test-episodes", "1", "--no-eval.halt-on-success",
        "--no-train.tensorboard", "--out", str(out), "--no-progress",
    ]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=ROOT, start_new_session=True)
    try:
        status = rundir.agent_dir(out, "fv", 0) / rundir.STATUS
        deadline = time.time() + 120
        while not status.exists() and time.time() < deadline:
            time.sleep(0.1)
        assert status.exists(), "the first run never started training"
        r = _resume(out)
        assert r.returncode == 2 and r.stderr.strip().count("\n") == 0, r.stderr
        assert f"pid {proc.pid}" in r.stderr and "in use by another fvrs process" in r.stderr
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    metrics = rundir.read_jsonl(rundir.agent_dir(out, "fv", 0) / rundir.METRICS)
    rollouts = [x["rollouts"] for x in metrics if x["type"] == "rollout"]
    assert rollouts == list(range(1, len(rollouts) + 1))  # one writer: no duplicated records


def test_an_agent_error_is_reported_even_when_its_error_file_cannot_be_written(finished_run, tmp_path):
    run = _copy(finished_run, tmp_path / "run")
    adir = rundir.agent_dir(run, "fv", 0)
    (adir / rundir.DONE).unlink()
    (run / rundir.PLAN).write_bytes(b"not a plan any more")
    (adir / "error.txt").mkdir()  # the error file cannot be written
    cfg = dataclasses.replace(tiny_config(Path(""), run, strategies=("fv",), workers=1), resume=True, plan="")
    with pytest.raises(AgentFailedError, match="PlanError") as e:
        run_experiment(cfg)
    assert "error.txt" not in str(e.value) and "IsADirectoryError" not in str(e.value)
    from learning import provenance

    last = provenance.read_sessions(run)[-1]  # the failed call still ended its session
    assert last["ended"] is not None and last["wall_s"] >= 0 and last["interrupted"] is False


def test_train_config_is_checked_by_train_agent_too():
    from learning.training import train_agent

    with pytest.raises(ValueError, match="train.checkpoint_every"):
        train_agent(None, None, None, TrainConfig(checkpoint_every=0))  # type: ignore[arg-type]
