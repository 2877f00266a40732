"""One executor for fvrs's agents and the SB3 peers (learning.runs.executors): jobs of plain data, and
``fvrs bench peers``'s agents on its process pool (a killed worker's agent is restarted) and on Ray."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path, PurePosixPath

import pytest
from learning_helpers import pool_workers

from learning.runs import executors


def test_a_job_is_plain_data_and_names_a_known_task():
    job = executors.Job(("td3-fv", 0), "peer", {"method": "td3-fv", "train": {"rollouts": 3}}, done="x.json")
    assert job.key == ("td3-fv", 0)
    with pytest.raises(ValueError, match=r"args\.train\.cfg: expected plain data .* found PurePosixPath"):
        executors.Job(("td3-fv", 0), "peer", {"train": {"cfg": PurePosixPath("x")}}, done="x.json")
    with pytest.raises(ValueError, match="expected string keys"):
        executors.Job(("fv", 0), "agent", {"run_dir": {1: "x"}}, done="x.json")
    with pytest.raises(ValueError, match="unknown kind 'sac'; expected one of agent, peer"):
        executors.Job(("fv", 0), "sac", {}, done="x.json")
    (agent,) = executors.agent_jobs("runs/r", [("fv:sigma=0.4", 2)])
    assert (agent.kind, agent.args) == (
        "agent",
        {"run_dir": "runs/r", "strategy": "fv:sigma=0.4", "index": 2},
    )
    assert agent.done == str(Path("runs/r") / "agents" / "fv_sigma=0.4" / "002" / "done.json")


def test_every_job_kind_is_a_task_of_fvrs():
    from learning.runs.agent_task import run_agent_task

    assert executors._task("agent") is run_agent_task
    pytest.importorskip("stable_baselines3")
    from learning.runs.peers import run_peer_task

    assert executors._task("peer") is run_peer_task


def test_a_peer_job_trains_on_the_threads_bench_peers_was_given(tmp_path, monkeypatch):
    pytest.importorskip("stable_baselines3")
    import torch

    from learning.runs.evaluation import EvalConfig
    from learning.runs.peers import run_peer_task
    from learning.runs.training import TrainConfig, TrainingInterrupted
    from pipelines.benchmarks.peers import _peer_job

    job = _peer_job(tmp_path, ("td3-fv", 0), {"seed": 3}, TrainConfig(), EvalConfig(), threads=2)
    assert job.args["threads"] == 2
    calls: list[int] = []
    monkeypatch.setattr(torch, "set_num_threads", calls.append)
    with pytest.raises(TrainingInterrupted, match="not started"):
        run_peer_task(**job.args, should_stop=lambda: True)
    assert calls == [2]


def _seed_with_a_short_first_rollout() -> int:
    """A seed whose peer agent 0 first rolls out at most 100 steps (no gradient step before its first
    checkpoint, which then comes within seconds)."""
    import sim
    from learning.runs.peers import RolloutLengthWrapper, peer_seeds
    from sim.scene import make_scene

    scene = make_scene("push", "easy")
    for seed in range(100):
        env = RolloutLengthWrapper(sim.make_env(scene), seed=peer_seeds(seed, 0)["lengths"])
        env.reset()
        env.close()
        if env.lengths[0] <= 100:
            return seed
    raise AssertionError("no seed below 100 draws a first rollout of at most 100 steps")


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="finds the pool's worker through /proc")
def test_a_peer_whose_pool_worker_is_killed_is_restarted_and_continues_as_if_never_stopped(
    tmp_path, capsys, monkeypatch
):
    """`fvrs bench peers` trains its SB3 agents on the executor's process pool, as `fvrs train` its agents:
    a worker killed (as by the kernel's OOM killer) after the agent's first checkpoint is restarted, the
    agent continues from that checkpoint, and its result is that of an agent never stopped."""
    pytest.importorskip("stable_baselines3")
    from cli_helpers import fvrs_in_process

    from learning.runs.evaluation import EvalConfig
    from learning.runs.peers import train_peer
    from learning.runs.training import TrainConfig
    from pipelines.benchmarks import peers as bench_peers
    from planning.plan import Plan

    # fvrs's own agents are not this test's: the comparison trains only the SB3 peer
    monkeypatch.setattr(bench_peers, "_train_fvrs", lambda cfg, args: Path(cfg.out))
    monkeypatch.setattr(bench_peers, "_fvrs_methods", lambda run_dir, source: {})
    out = tmp_path / "cmp"
    ckpt = out / "peers" / "td3-fv" / "000.ckpt"
    killed: list[int] = []
    finished = threading.Event()

    def kill_the_worker_after_the_first_checkpoint() -> None:
        deadline = time.time() + 300
        while not finished.is_set() and time.time() < deadline:
            workers = pool_workers(os.getpid())
            if workers and (ckpt / "current.json").is_file():
                for pid in workers:
                    os.kill(pid, signal.SIGKILL)
                killed.extend(workers)
                return
            time.sleep(0.05)

    seed = _seed_with_a_short_first_rollout()
    killer = threading.Thread(target=kill_the_worker_after_the_first_checkpoint, daemon=True)
    killer.start()
    try:
        code, stdout, err = fvrs_in_process(
            capsys, "bench", "peers", "push", "--example", "easy", "--agents", "1", "--rollouts", "6",
            "--eval-every", "1", "--test-episodes", "1", "--peers", "td3-fv", "--workers", "1",
            "--seed", str(seed), "--out", str(out),
        )  # fmt: skip
    finally:
        finished.set()
        killer.join()
    assert killed, "no pool worker trained the peer agent"
    assert code == 0, err
    assert "SB3 TD3 fv #0: continues from its checkpoint after" in stdout
    result = json.loads((out / "peers" / "td3-fv" / "000.json").read_text())
    assert [h["rollouts"] for h in result["history"]] == list(range(7))
    assert not ckpt.exists()  # removed once the agent finished

    never_stopped = train_peer(
        "td3-fv",
        Plan.load(out / "plan.npz"),
        seed=seed,
        train=TrainConfig(rollouts=6),
        evaluation=EvalConfig(every=1, episodes=1),
    ).to_dict()
    assert result["transitions"] == never_stopped["transitions"]
    assert [h["distances"] for h in result["history"]] == [h["distances"] for h in never_stopped["history"]]


@pytest.mark.slow
def test_bench_peers_trains_its_sb3_agents_on_a_local_ray(tmp_path, capsys, monkeypatch):
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("ray", reason="the ray extra is not installed")
    from cli_helpers import fvrs_in_process

    from pipelines.benchmarks import peers as bench_peers

    monkeypatch.setattr(bench_peers, "_train_fvrs", lambda cfg, args: Path(cfg.out))
    monkeypatch.setattr(bench_peers, "_fvrs_methods", lambda run_dir, source: {})
    out = tmp_path / "cmp"
    code, stdout, err = fvrs_in_process(
        capsys, "bench", "peers", "push", "--example", "easy", "--agents", "2", "--rollouts", "1",
        "--eval-every", "1", "--test-episodes", "1", "--peers", "td3-fv", "--workers", "2",
        "--executor", "ray", "--seed", str(_seed_with_a_short_first_rollout()), "--out", str(out),
    )  # fmt: skip
    assert code == 0, err
    for i in range(2):
        assert json.loads((out / "peers" / "td3-fv" / f"{i:03d}.json").read_text())["rollouts"] == 1
        assert f"SB3 TD3 fv #{i}: rollout 1/1, d_a " in stdout
    assert set(json.loads(stdout.strip().splitlines()[-1])["methods"]) == {"SB3 TD3 fv"}
