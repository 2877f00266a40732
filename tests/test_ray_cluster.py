"""`fvrs train --executor ray --address` on a real two-node Ray cluster started on this machine.

A head and a second node are two ``ray start --block`` processes (each node with one CPU, so
the two agents train one on each node). Once the second node's agent has checkpointed a few
rollouts, every process of that node (``ray start``, its raylet and Ray's helper processes, its
workers) is killed with SIGKILL, as if the machine had died. Ray retries the task on the head
(the executor's ``max_retries``), where the agent continues from its checkpoint in the shared
run directory: the run exits 0 and every agent's result, metrics line by line, equals a local
run's. The nodes use ports of their own and a temp dir of their own, and only this test's
processes are ever stopped (never ``ray stop``, which would end every Ray on the machine).
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from learning_helpers import short_push_plan

from learning.runs import rundir

pytest.importorskip("ray", reason="the ray extra is not installed")

ROOT = Path(__file__).resolve().parents[1]
FVRS = [sys.executable, "-m", "pipelines.cli"]
RAY = str(Path(sys.executable).with_name("ray"))
ROLLOUTS = 16
KILL_AFTER = 4  # rollouts the second node's agent has checkpointed when the node is killed
pytestmark = pytest.mark.slow


def _free_ports(n: int) -> list[int]:
    socks = [socket.socket() for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def _processes() -> dict[int, tuple[int, str]]:
    """Every process: pid -> (parent pid, start time in clock ticks since boot)."""
    procs: dict[int, tuple[int, str]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            fields = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        procs[int(entry)] = (int(fields[1]), fields[19])
    return procs


def _tree(pid: int) -> dict[int, str]:
    """``pid`` and all its descendants, each with its start time (Ray's workers start sessions of
    their own, so a process group does not hold them all)."""
    procs = _processes()
    kids: dict[int, list[int]] = {}
    for p, (ppid, _) in procs.items():
        kids.setdefault(ppid, []).append(p)
    out: dict[int, str] = {}
    todo = [pid]
    while todo:
        p = todo.pop()
        if p in procs:
            out[p] = procs[p][1]
            todo.extend(kids.get(p, []))
    return out


def _kill(pids: dict[int, str]) -> None:
    """SIGKILL each of ``pids`` still running, and only if it is the same process (start time), not
    another one that has reused its pid since."""
    now = _processes()
    for p, start in pids.items():
        if p != os.getpid() and p in now and now[p][1] == start:
            try:
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass


class Node:
    """One ``ray start --block`` of this test, its own ports, in a session of its own."""

    def __init__(self, args: list[str], log: Path, env: dict[str, str]) -> None:
        agent, grpc, runtime_env, metrics, node_manager, object_manager = _free_ports(6)
        cmd = [
            RAY, "start", *args, "--num-cpus", "1", "--object-store-memory", str(100 * 2**20),
            "--node-manager-port", str(node_manager), "--object-manager-port", str(object_manager),
            "--min-worker-port", "0", "--max-worker-port", "0",
            "--dashboard-agent-listen-port", str(agent), "--dashboard-agent-grpc-port", str(grpc),
            "--runtime-env-agent-port", str(runtime_env), "--metrics-export-port", str(metrics),
            "--disable-usage-stats", "--block",
        ]  # fmt: skip
        self.log = log
        with open(log, "wb") as out:
            self.proc = subprocess.Popen(
                cmd, stdout=out, stderr=subprocess.STDOUT, env=env, start_new_session=True
            )
        self.seen: dict[int, str] = {}  # every process of this node seen so far, with its start time

    def pids(self) -> dict[int, str]:
        self.seen.update(_tree(self.proc.pid))
        return self.seen

    def kill(self) -> None:
        """SIGKILL every process of the node at once, as a machine that dies."""
        _kill(dict(self.pids()))
        self.proc.wait()

    def stop(self) -> None:
        self.pids()
        if self.proc.poll() is None:
            self.proc.terminate()  # ray start --block ends its node's processes on SIGTERM
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                pass
        if self.proc.poll() is None:
            self.pids()
        _kill(self.seen)  # what SIGTERM left, the workers included
        self.proc.wait()


def _wait_for(what: str, check, timeout: float, nodes: list[Node]):
    deadline = time.time() + timeout
    while time.time() < deadline:
        got = check()
        if got:
            return got
        for n in nodes:
            if n.proc.poll() is not None:
                pytest.fail(
                    f"a Ray node exited ({n.proc.returncode}) waiting for {what}:\n{n.log.read_text()[-3000:]}"
                )
        time.sleep(0.2)
    pytest.fail(f"timed out after {timeout:.0f} s waiting for {what}")


def _train(plan: Path, out: Path, *extra: str) -> list[str]:
    return [
        *FVRS, "train", "--plan", str(plan), "--strategies", "fv", "--agents", "2", "--seed", "7",
        "--rollouts", str(ROLLOUTS), "--eval-every", "4", "--test-episodes", "2", "--test-steps", "30",
        "--train.max-rollout-steps", "60", "--no-eval.halt-on-success", "--no-train.tensorboard",
        "--out", str(out), "--no-progress", *extra,
    ]  # fmt: skip


@pytest.fixture
def plan(tmp_path) -> Path:
    return short_push_plan().save(tmp_path / "short.npz")


@pytest.fixture
def local_run(plan, tmp_path) -> Iterator[tuple[subprocess.Popen, Path]]:
    """The same run on a local process pool, started before the cluster (it trains while Ray starts)."""
    out = tmp_path.resolve() / "local"
    proc = subprocess.Popen(
        _train(plan, out, "--executor", "local", "--workers", "2"),
        cwd=ROOT, stdout=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    try:
        yield proc, out
    finally:
        if proc.poll() is None:
            _kill(_tree(proc.pid))
        proc.wait()


@pytest.fixture
def cluster(monkeypatch) -> Iterator[tuple[str, Node, Node]]:
    """A head and a second node, one CPU each; both are stopped (every process of theirs) at the end.

    Ray 2.61 authenticates with a token by default, and ``ray start`` makes none: as on a real
    cluster (README, "On a Ray cluster") the nodes and the driver share one, here a file of this
    cluster's own named by ``RAY_AUTH_TOKEN_PATH``, so that ``~/.ray`` is neither needed nor touched.
    """
    # Ray's socket paths must stay under ~107 characters: a short temp dir, not pytest's tmp_path.
    tmp = tempfile.mkdtemp(prefix="fvrs-rc-")
    token = Path(tmp) / "auth_token"
    token.write_text(secrets.token_hex(32))
    monkeypatch.setenv("RAY_AUTH_TOKEN_PATH", str(token))  # the driver inherits it
    env = {**os.environ, "OMP_NUM_THREADS": "1", "RAY_USAGE_STATS_ENABLED": "0"}
    nodes: list[Node] = []
    try:
        port, client, dashboard = _free_ports(3)
        nodes.append(
            Node(
                ["--head", "--port", str(port), "--temp-dir", tmp, "--include-dashboard", "false",
                 "--dashboard-port", str(dashboard), "--ray-client-server-port", str(client)],
                Path(tmp) / "head.log", env,
            )
        )  # fmt: skip
        address = f"127.0.0.1:{port}"
        _wait_for("the head", lambda: "Ray runtime started" in nodes[0].log.read_text(), 90, nodes)
        nodes.append(Node(["--address", address], Path(tmp) / "node2.log", env))
        _wait_for("the second node", lambda: "Ray runtime started" in nodes[1].log.read_text(), 90, nodes)
        yield address, nodes[0], nodes[1]
    finally:
        for n in reversed(nodes):
            n.stop()
        shutil.rmtree(tmp, ignore_errors=True)


def _agent_of(pid: int, run: Path) -> tuple[str, int] | None:
    """The agent whose metrics file process ``pid`` holds open (a Ray worker training it)."""
    try:
        fds = os.listdir(f"/proc/{pid}/fd")
    except OSError:
        return None
    for fd in fds:
        try:
            target = Path(os.readlink(f"/proc/{pid}/fd/{fd}"))
        except OSError:
            continue
        if target.name == rundir.METRICS and target.parent.parent.parent == run / "agents":
            return target.parent.parent.name, int(target.parent.name)
    return None


def _status_rollouts(adir: Path) -> int:
    try:
        return int(json.loads((adir / rundir.STATUS).read_text())["rollouts"])
    except (OSError, ValueError, KeyError):
        return 0


def test_a_run_on_a_two_node_cluster_survives_the_death_of_a_node(plan, local_run, cluster, tmp_path):
    address, head, node2 = cluster
    run = tmp_path.resolve() / "cluster"
    driver_log = tmp_path / "driver.log"
    with open(driver_log, "wb") as log:
        driver = subprocess.Popen(
            _train(plan, run, "--executor", "ray", "--address", address),
            cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
        )  # fmt: skip
    try:
        # An agent trains on the second node and has checkpointed KILL_AFTER rollouts.
        def on_node2() -> tuple[str, int] | None:
            for pid in node2.pids():
                key = _agent_of(pid, run)
                if key and _status_rollouts(rundir.agent_dir(run, *key)) >= KILL_AFTER:
                    return key
            return None

        key = _wait_for("an agent to train on the second node", on_node2, 120, [head, node2])
        adir = rundir.agent_dir(run, *key)
        node2.kill()
        t_kill, at_kill = time.time(), _status_rollouts(adir)
        inode = (adir / rundir.METRICS).stat().st_ino
        assert not (adir / rundir.DONE).exists() and at_kill < ROLLOUTS, "the agent finished before the kill"
        code = driver.wait(timeout=180)
    finally:
        if driver.poll() is None:
            _kill(_tree(driver.pid))
            driver.wait()
    out = driver_log.read_text()
    assert code == 0, out
    print(
        f"{key} killed on node 2 after {at_kill} rollouts; the run ended {time.time() - t_kill:.1f} s later"
    )
    # Resumed from its checkpoint (which truncates the metrics file), not restarted (which replaces it).
    assert (adir / rundir.METRICS).stat().st_ino == inode

    local, ref = local_run
    assert local.wait(timeout=120) == 0
    for i in range(2):
        a = rundir.read_json(rundir.agent_dir(run, "fv", i) / rundir.DONE)
        b = rundir.read_json(rundir.agent_dir(ref, "fv", i) / rundir.DONE)
        assert a["rollouts"] == b["rollouts"] == ROLLOUTS
        assert [h["rollouts"] for h in a["history"]] == [h["rollouts"] for h in b["history"]]
        assert [h["d_a"] for h in a["history"]] == [h["d_a"] for h in b["history"]], (key, i)
        lines = rundir.read_jsonl(rundir.agent_dir(run, "fv", i) / rundir.METRICS)
        ref_lines = rundir.read_jsonl(rundir.agent_dir(ref, "fv", i) / rundir.METRICS)
        assert [x["rollouts"] for x in lines if x["type"] == "rollout"] == list(range(1, ROLLOUTS + 1))
        assert lines == ref_lines, (key, i)  # the same rollouts, losses and tests, none twice
