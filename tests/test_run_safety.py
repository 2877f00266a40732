"""Shared run directories: checkpoints run no code, a damaged replay buffer is caught, one process per run."""

from __future__ import annotations

import dataclasses
import hashlib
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

from learning.agents.buffers import ReplayBuffer
from learning.runs import checkpoint, rundir
from learning.runs.experiment import AgentFailedError, run_experiment
from learning.runs.training import TrainConfig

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
    cfg_json = json.loads((run / rundir.CONFIG).read_text())  # the file the run records: the agent reads it
    cfg_json["plan_sha256"] = hashlib.sha256(b"not a plan any more").hexdigest()
    (run / rundir.CONFIG).write_text(json.dumps(cfg_json))
    (adir / "error.txt").mkdir()  # the error file cannot be written
    cfg = dataclasses.replace(tiny_config(Path(""), run, strategies=("fv",), workers=1), resume=True, plan="")
    with pytest.raises(AgentFailedError, match="PlanError") as e:
        run_experiment(cfg)
    assert "error.txt" not in str(e.value) and "IsADirectoryError" not in str(e.value)
    from learning.runs import provenance

    last = provenance.read_invocations(run)[-1]  # the failed call still ended its record
    assert last["ended"] is not None and last["wall_s"] >= 0 and last["interrupted"] is False


def test_train_config_is_checked_by_train_agent_too():
    from learning.runs.training import train_agent

    with pytest.raises(ValueError, match="train.checkpoint_every"):
        train_agent(None, None, None, TrainConfig(checkpoint_every=0))  # type: ignore[arg-type]


# -- a shared run directory: links, torn and swapped files, values read from files ---------------------
def _one_line_error(r: subprocess.CompletedProcess, *words: str) -> None:
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0, r.stderr
    assert "Traceback" not in r.stderr
    for w in words:
        assert w in r.stderr, r.stderr


def _report(run: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*FVRS, "report", str(run), *extra], cwd=ROOT, capture_output=True, text=True, timeout=300
    )


@pytest.mark.slow
@pytest.mark.parametrize(
    "name",
    [
        rundir.LOCK,
        *(f"{rundir.AGENTS}/fv/000/{f}" for f in (rundir.METRICS, rundir.REPLAY)),
        f"{rundir.AGENTS}/fv/000",
    ],
)
def test_a_link_in_a_run_directory_is_refused_and_its_target_is_untouched(finished_run, tmp_path, name):
    import shutil

    run = _copy(finished_run, tmp_path / "run")
    for i in (0, 1):  # both agents are to train on
        (rundir.agent_dir(run, "fv", i) / rundir.DONE).unlink()
    link = run / name
    outside = tmp_path / "outside"
    if link.exists():  # the file or agent directory moves out of the run; a link to it replaces it
        shutil.move(link, outside)
    else:
        outside.write_text("someone else's file\n")
    before = {p: p.read_bytes() for p in [outside, *outside.rglob("*")] if p.is_file()}
    link.symlink_to(outside)

    r = _resume(run)
    _one_line_error(r, "is a symbolic link", name)
    assert {p: p.read_bytes() for p in before} == before
    assert sorted(before) == sorted(p for p in [outside, *outside.rglob("*")] if p.is_file())


def test_files_modified_in_place_are_never_opened_through_a_link(tmp_path):
    outside = tmp_path / "outside.txt"
    outside.write_text("keep\n")
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / rundir.LOCK).symlink_to(outside)
    with pytest.raises(rundir.UnsafeRunDirError, match="run.lock is a symbolic link"):
        with rundir.locked(tmp_path / "run"):
            pass
    with pytest.raises(rundir.UnsafeRunDirError):
        rundir.open_in_run(tmp_path / "run" / rundir.LOCK, os.O_WRONLY | os.O_APPEND, "ab")
    assert outside.read_text() == "keep\n"
    # a linked agent directory: everything fvrs would write below it would land outside the run
    (tmp_path / "run" / rundir.LOCK).unlink()
    agents = tmp_path / "run" / rundir.AGENTS / "fv"
    agents.mkdir(parents=True)
    (agents / "000").symlink_to(tmp_path, target_is_directory=True)
    with pytest.raises(rundir.UnsafeRunDirError, match="agents/fv/000 is a symbolic link"):
        rundir.check_no_links(tmp_path / "run")


def _edit_checkpoint(adir: Path, **loop) -> None:
    ck = checkpoint.load(adir / rundir.CHECKPOINT)
    ck["loop"].update(loop)
    checkpoint.save(adir / rundir.CHECKPOINT, ck)


def _rollout_records(adir: Path) -> list[int]:
    return [x["rollouts"] for x in rundir.read_jsonl(adir / rundir.METRICS) if x["type"] == "rollout"]


@pytest.mark.slow
@pytest.mark.parametrize("damage", ["metrics_bytes_1e12", "torn_last_line"])
def test_a_resumed_agent_keeps_only_complete_metrics_records(finished_run, tmp_path, damage):
    run = _copy(finished_run, tmp_path / "run")
    adir = rundir.agent_dir(run, "fv", 0)
    metrics = adir / rundir.METRICS
    size = metrics.stat().st_size
    (adir / rundir.DONE).unlink()
    if damage == "metrics_bytes_1e12":
        _edit_checkpoint(adir, metrics_bytes=10**12)
    else:  # the file lost its end after the checkpoint: the last record is torn
        os.truncate(metrics, size - 7)
    budget = rundir.read_json(run / rundir.CONFIG)["train"]["rollouts"]

    r = _resume(run, "--rollouts", str(budget + 3))
    assert r.returncode == 0, r.stderr
    data = metrics.read_bytes()
    assert b"\0" not in data and len(data) < size + 10_000  # no sparse or padded file
    assert all(json.loads(line) for line in data.decode().splitlines())  # every line is a whole record
    records = _rollout_records(adir)
    assert records[-3:] == [budget + 1, budget + 2, budget + 3]


@pytest.mark.slow
def test_a_checkpoint_value_of_the_wrong_type_is_a_one_line_error(finished_run, tmp_path):
    run = _copy(finished_run, tmp_path / "run")
    adir = rundir.agent_dir(run, "fv", 0)
    (adir / rundir.DONE).unlink()
    _edit_checkpoint(adir, metrics_bytes=-5)
    _one_line_error(
        _resume(run), "agent fv #0", "metrics_bytes: expected a count, found -5", "--restart-broken"
    )


@pytest.mark.slow
def test_a_resume_runs_where_the_command_says_not_where_a_shared_config_points(finished_run, tmp_path):
    run = _copy(finished_run, tmp_path / "run")
    cfg = json.loads((run / rundir.CONFIG).read_text())
    # a host nobody here runs Ray on: connecting would hang in Ray's retries or fail
    (run / rundir.CONFIG).write_text(json.dumps(cfg | {"executor": "ray", "address": "192.0.2.1:6379"}))
    (rundir.agent_dir(run, "fv", 1) / rundir.DONE).unlink()
    t0 = time.time()
    r = subprocess.run(
        [*FVRS, "train", "--resume", "--out", str(run), "--no-progress"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert r.returncode == 0, r.stderr
    assert "trained with --executor ray --address 192.0.2.1:6379" in r.stderr
    assert "this resume runs on --executor local" in r.stderr
    assert time.time() - t0 < 170 and (rundir.agent_dir(run, "fv", 1) / rundir.DONE).exists()


@pytest.mark.slow
def test_a_swapped_plan_file_is_refused_on_resume(finished_run, tmp_path):
    run = _copy(finished_run, tmp_path / "run")
    assert len(rundir.read_json(run / rundir.CONFIG)["plan_sha256"]) == 64
    short_push_plan(goal_x=0.4).save(run / rundir.PLAN)  # the same task, another plan
    (rundir.agent_dir(run, "fv", 0) / rundir.DONE).unlink()
    _one_line_error(_resume(run), "plan.npz is not the plan this run was trained on")


@pytest.mark.slow
def test_swapped_agent_directories_are_refused_by_resume_and_report(finished_run, tmp_path):
    run = _copy(finished_run, tmp_path / "run")
    a, b = rundir.agent_dir(run, "fv", 0), rundir.agent_dir(run, "fv", 1)
    a.rename(a.with_name("tmp"))
    b.rename(a)
    a.with_name("tmp").rename(b)
    _one_line_error(_report(run), "belongs to another agent", "index 1")
    _one_line_error(_resume(run), "belongs to another agent")
    (a / rundir.DONE).unlink()  # the checkpoints carry the identity too
    (b / rundir.DONE).unlink()
    _one_line_error(_resume(run, "--rollouts", "8"), "checkpoint.pt belongs to another agent")


@pytest.mark.slow
def test_a_garbage_invocations_file_is_kept_and_a_deleted_agent_is_named(finished_run, tmp_path):
    import shutil

    from learning.runs import provenance

    run = _copy(finished_run, tmp_path / "run")
    (run / provenance.INVOCATIONS).write_text("{garbage")
    shutil.rmtree(rundir.agent_dir(run, "fv", 1))
    r = _resume(run)
    assert r.returncode == 0, r.stderr
    kept = list(run.glob("invocations.unreadable-*.json"))
    assert len(kept) == 1 and kept[0].read_text() == "{garbage", r.stderr
    assert "kept as invocations.unreadable-" in r.stderr and "the 0 readable ones go on" in r.stderr
    assert "1 agent(s) have no directory (never started, or removed): fv #1" in r.stderr
    assert len(provenance.read_invocations(run)) == 1


@pytest.mark.slow
@pytest.mark.parametrize("content", ["{not json", "[]", '{"rollouts": "six", "history": []}', "null"])
def test_a_malformed_done_file_is_a_one_line_error_for_report_and_resume(finished_run, tmp_path, content):
    run = _copy(finished_run, tmp_path / "run")
    (rundir.agent_dir(run, "fv", 1) / rundir.DONE).write_text(content)
    _one_line_error(_report(run), "agent fv #1", "done.json")
    _one_line_error(_resume(run), "agent fv #1", "done.json")


@pytest.mark.slow
def test_report_into_a_file_or_an_unwritable_place_is_a_one_line_error(finished_run, tmp_path):
    run = _copy(finished_run, tmp_path / "run")
    existing = tmp_path / "existing.md"
    existing.write_text("mine\n")
    _one_line_error(_report(run, "-o", str(existing)), "is a file")
    _one_line_error(_report(run, "-o", str(existing / "sub")), "cannot write the report")
    assert existing.read_text() == "mine\n"


def test_report_in_a_read_only_run_directory_is_a_one_line_error(finished_run, tmp_path, capsys, monkeypatch):
    from cli_helpers import fvrs_in_process

    from sim import atomic_file

    run = _copy(finished_run, tmp_path / "run")

    def read_only(*args, **kwargs):  # what a read-only mount answers (root ignores mode bits)
        raise PermissionError(13, "Permission denied", str(run / ".summary.x.tmp.json"))

    monkeypatch.setattr(atomic_file.tempfile, "mkstemp", read_only)
    code, _, err = fvrs_in_process(capsys, "report", str(run))
    assert code == 2 and err.strip().count("\n") == 0 and "Permission denied" in err, err
    assert "-o DIR" in err


def test_a_run_directory_name_that_is_not_utf8_is_refused_before_anything_is_written(plan_file, tmp_path):
    out = os.fsencode(tmp_path) + b"/run-\xff"
    r = subprocess.run(
        [*FVRS, "train", "--plan", str(plan_file), "--agents", "1", "--rollouts", "1", "--out", out],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    _one_line_error(r, "not valid UTF-8")
    assert not os.path.exists(out)


def test_malformed_records_of_invocations_metrics_and_status_are_skipped_not_tracebacks(
    finished_run, tmp_path
):
    from learning.reports.report import write_report
    from learning.reports.results import load_results
    from learning.runs.progress import read_progress

    run = _copy(finished_run, tmp_path / "run")
    (run / "invocations.json").write_text('[{"wall_s": "abc", "started_unix": "x"}, 5]')
    adir = rundir.agent_dir(run, "fv", 1)
    evals = [x for x in rundir.read_jsonl(adir / rundir.METRICS) if x["type"] == "eval"]
    (adir / rundir.DONE).unlink()
    with open(adir / rundir.METRICS, "ab") as f:
        f.write(b'{"type": "eval", "d_a": "x", "rollouts": "q"}\n5\n\xff\xfe\n')
    (adir / rundir.STATUS).write_text('{"rollouts": 3, "best_d_a": "y"}')

    assert read_progress(run)["fv"].best_d_a == min(
        h["d_a"] for h in rundir.read_done(rundir.agent_dir(run, "fv", 0))["history"]
    )
    running = load_results(run, include_running=True)["fv"][1]
    assert not running.finished and [h.d_a for h in running.history] == [e["d_a"] for e in evals]
    assert write_report(run)["report"].is_file()


def test_default_run_names_of_runs_started_in_the_same_second_differ():
    import re

    first, second = rundir.new_run_name("push"), rundir.new_run_name("push")
    assert re.fullmatch(r"push-\d{8}-\d{6}-[0-9a-f]{6}", first) and first != second  # 1 in 16.7 million alike
