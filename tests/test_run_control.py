"""Stopping and continuing runs as a researcher does: Ctrl-C, kill -9 of the main process, --resume with
options (a larger budget extends a run, the rest is refused), moved run directories, and the progress
a run prints on the way."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from cli_helpers import fvrs_in_process
from learning_helpers import short_push_plan

from learning.runs import rundir

ROOT = Path(__file__).resolve().parents[1]
FVRS = [sys.executable, "-m", "pipelines.cli"]
pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="finds processes through /proc")


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory) -> Path:
    return short_push_plan().save(tmp_path_factory.mktemp("plan") / "short.npz")


def _long_run(plan_file: Path, out: Path, *extra: str) -> list[str]:
    """Two agents on one worker with a budget no test waits for: the second agent is queued."""
    return [
        *FVRS, "train", "--plan", str(plan_file), "--strategies", "fv", "--agents", "2", "--workers", "1",
        "--rollouts", "100000", "--eval-every", "1000", "--test-episodes", "1", "--train.max-rollout-steps", "10",
        "--no-train.tensorboard", "--out", str(out), "--no-progress", *extra,
    ]  # fmt: skip


def _rollouts(adir: Path) -> int:
    try:
        return int(json.loads((adir / rundir.STATUS).read_text())["rollouts"])
    except (OSError, ValueError, KeyError):
        return -1


def _interruptible() -> None:
    # As in a terminal's foreground: a test run from a background job (CI, nohup) inherits SIGINT
    # ignored, and Python keeps an ignored SIGINT ignored, so Ctrl-C could not be tested there.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(cmd: list[str], adir: Path, more_than: int) -> tuple[subprocess.Popen, list[int]]:
    """Start ``cmd`` in its own session, wait until agent ``adir`` trained past ``more_than`` rollouts."""
    proc = subprocess.Popen(
        cmd,
        cwd=ROOT,
        start_new_session=True,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_interruptible,
    )
    deadline = time.time() + 120
    while _rollouts(adir) <= more_than:
        if time.time() > deadline or proc.poll() is not None:
            os.killpg(proc.pid, signal.SIGKILL)
            pytest.fail(
                f"the run never trained (exit {proc.poll()}): {proc.stderr.read() if proc.stderr else ''}"
            )
        time.sleep(0.05)
    return proc, _children(proc.pid)


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            if int(stat.read_text().rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(stat.parent.name))
        except (OSError, ValueError, IndexError):
            continue
    return out


def _alive(pids: list[int]) -> list[int]:
    out = []
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":  # a zombie has exited; only its parent's reaping is left
            out.append(pid)
    return out


def _gone_within(pids: list[int], seconds: float) -> list[int]:
    deadline = time.time() + seconds
    while _alive(pids) and time.time() < deadline:
        time.sleep(0.1)
    return _alive(pids)


def _contiguous(adir: Path) -> list[int]:
    lines = rundir.read_jsonl(adir / rundir.METRICS)
    return [x["rollouts"] for x in lines if x["type"] == "rollout"]


@pytest.mark.slow
def test_ctrl_c_stops_every_worker_within_seconds_and_resume_continues(plan_file, tmp_path):
    out = tmp_path / "run"
    first, queued = rundir.agent_dir(out, "fv", 0), rundir.agent_dir(out, "fv", 1)
    proc, workers = _start(_long_run(plan_file, out), first, more_than=2)
    assert workers, "no pool worker found"
    t0 = time.time()
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole foreground group
    try:
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130 and time.time() - t0 < 15, err
    assert err.strip().splitlines()[-1] == (
        f"fvrs train: interrupted: every agent stopped at its last checkpoint; --resume --out {out} continues the run"
    )
    assert "Traceback" not in err
    assert _gone_within(workers, 5) == []
    assert not queued.exists()  # the queued agent never started training
    stopped = _rollouts(first)
    assert (first / rundir.CHECKPOINT).is_file() and _contiguous(first) == list(range(1, stopped + 1))

    # --resume continues from that checkpoint; a second Ctrl-C stops it again
    proc, workers = _start([*_long_run(plan_file, out), "--resume"], first, more_than=stopped)
    os.killpg(proc.pid, signal.SIGINT)
    proc.communicate(timeout=30)
    assert proc.returncode == 130 and _gone_within(workers, 5) == []
    assert _contiguous(first) == list(range(1, _rollouts(first) + 1)) and _rollouts(first) > stopped


@pytest.mark.slow
def test_workers_die_with_the_main_process_after_kill_9(plan_file, tmp_path):
    out = tmp_path / "run"
    first = rundir.agent_dir(out, "fv", 0)
    proc, workers = _start(_long_run(plan_file, out), first, more_than=2)
    os.kill(proc.pid, signal.SIGKILL)  # the main process only, as `kill -9 PID` does
    proc.wait()
    assert _gone_within(workers, 5) == []
    time.sleep(1.0)
    at_kill = (first / rundir.STATUS).read_bytes()
    time.sleep(2.0)
    assert (first / rundir.STATUS).read_bytes() == at_kill  # nobody trains behind the released lock
    assert not (first / rundir.DONE).exists()


def _tiny(capsys, plan_file: Path, out: Path, *extra: str) -> tuple[int, str, str]:
    return fvrs_in_process(
        capsys, "train", "--plan", str(plan_file), "--strategies", "fv,none", "--agents", "1", "--workers", "1",
        "--rollouts", "2", "--eval-every", "1", "--test-episodes", "1", "--test-steps", "10",
        "--train.max-rollout-steps", "10", "--no-train.tensorboard", "--out", str(out), *extra,
    )  # fmt: skip


@pytest.mark.slow
def test_resume_extends_a_run_with_a_larger_budget_and_refuses_other_changes(plan_file, tmp_path, capsys):
    out = tmp_path / "run"
    code, stdout, err = _tiny(capsys, plan_file, out, "--progress-every", "0.2")
    assert code == 0, err
    lines = stdout.splitlines()
    # without a terminal: progress lines, the first while the worker starts, totals from the run's budget
    progress = [x for x in lines if x.startswith("[elapsed ")]
    assert progress and "starting 1 worker(s)" in progress[0] and "/2 rollouts" in progress[0]
    # fvrs train ends with the outcome of each strategy
    assert any(x.strip().startswith("fv: 0/1 agents consistently successful") for x in lines), stdout
    assert any(x.strip().startswith("none: ") for x in lines)

    for args, named in [
        (["--rollouts", "1"], "--rollouts 1 (the run has 2)"),
        (["--strategies", "fv", "--agents", "3"], "--strategies fv (the run has fv,none); --agents 3 (the run has 1)"),
        (["--eval-every", "5"], "--eval-every 5 (the run has 1)"),
    ]:  # fmt: skip
        code, _, err = fvrs_in_process(capsys, "train", "--resume", "--out", str(out), *args)
        assert code == 2 and err.count("\n") == 1, err
        assert f"refused: {named}" in err and "Only a larger --rollouts" in err

    code, stdout, err = fvrs_in_process(capsys, "train", "--resume", "--out", str(out), "--rollouts", "4", "--workers", "1",
                              "--progress-every", "0.2")  # fmt: skip
    assert code == 0, err
    assert "/4 rollouts" in stdout and "/1500 rollouts" not in stdout
    assert json.loads((out / "config.json").read_text())["train"]["rollouts"] == 4
    for strategy in ("fv", "none"):
        adir = rundir.agent_dir(out, strategy, 0)
        assert rundir.read_json(adir / rundir.DONE)["rollouts"] == 4
        assert _contiguous(adir) == [1, 2, 3, 4]
    # a resume that gives no budget shows the run's own totals, not the default 1500 per agent
    code, stdout, err = fvrs_in_process(
        capsys, "train", "--resume", "--out", str(out), "--progress-every", "0.2"
    )
    assert code == 0, err
    assert "4/4 rollouts" in stdout and "/1500" not in stdout and "/3000" not in stdout


@pytest.mark.slow
def test_a_moved_run_directory_reruns_resumes_and_reports(plan_file, tmp_path, capsys):
    out = tmp_path / "run"
    assert _tiny(capsys, plan_file, out, "--no-progress")[0] == 0
    moved = tmp_path / "elsewhere" / "moved"
    moved.parent.mkdir()
    shutil.move(str(out), moved)
    again = tmp_path / "again"
    code, _, err = fvrs_in_process(
        capsys, "run", "--config", str(moved / "config.json"), "--out", str(again), "--no-progress"
    )
    assert code == 0, err
    code, _, err = fvrs_in_process(capsys, "train", "--resume", "--out", str(moved), "--no-progress")
    assert code == 0, err
    code, _, err = fvrs_in_process(capsys, "report", str(moved))
    assert code == 0, err
    report = (moved / "report.md").read_text()
    assert "Plan `plan.npz`" in report and str(tmp_path) not in report


def test_the_progress_status_shows_elapsed_time_an_eta_and_the_start():
    from learning.runs.progress import StrategyProgress
    from pipelines.progress import ProgressClock, progress_line, progress_table

    clock = ProgressClock()
    clock.t0 -= 60  # a minute into the invocation
    start = {"fv": StrategyProgress(agents=2, budget=100, rollouts=20, left=180)}
    assert clock.status(start, workers=2) == (
        "elapsed 0:01:00; starting 2 worker(s): loading torch and SAPIEN"
    )
    later = {"fv": StrategyProgress(agents=2, budget=100, rollouts=50, left=150, best_d_a=0.31)}
    assert clock.status(later, workers=2) == "elapsed 0:01:00, ETA at most 0:05:00"  # 30 rollouts a minute
    line = progress_line(later, clock.status(later, workers=2))
    assert (
        line
        == "[elapsed 0:01:00, ETA at most 0:05:00] fv: 0/2 done, 0 successful, 50/200 rollouts, best d_a 0.310"
    )
    table = progress_table(later, "elapsed 0:01:00")
    assert table.caption == "elapsed 0:01:00" and [c.header for c in table.columns][3] == "rollouts"


@pytest.mark.slow
def test_on_a_terminal_the_live_table_shows_elapsed_time_and_the_budget(plan_file, tmp_path):
    import pty

    master, slave = pty.openpty()  # stderr on a terminal, stdout into a pipe: `fvrs train ... | tee log`
    cmd = [
        *FVRS, "train", "--plan", str(plan_file), "--strategies", "fv", "--agents", "1", "--workers", "1",
        "--rollouts", "2", "--eval-every", "1", "--test-episodes", "1", "--test-steps", "10",
        "--train.max-rollout-steps", "10", "--no-train.tensorboard", "--out", str(tmp_path / "run"),
    ]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=slave, text=True)
    os.close(slave)
    screen = b""
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:  # the terminal's other end closed: the command ended
            break
        if not chunk:
            break
        screen += chunk
    stdout = proc.communicate(timeout=300)[0]
    os.close(master)
    assert proc.returncode == 0, screen.decode(errors="replace")
    text = screen.decode(errors="replace")
    assert "fvrs train" in text and "elapsed 0:00:" in text and "2/2" in text, text
    assert "fv: 0/1 agents consistently successful" in stdout or "fv: 1/1 agents" in stdout
