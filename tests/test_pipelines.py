"""The three jobs end to end through the real CLI: plan-then-learn, plan only, learn from saved plans."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from planning import Plan
from sim.atomic_file import temporary_files

pytestmark = pytest.mark.slow  # every test runs the CLI end to end (plan, train, report, video)

TINY = ["--agents", "1", "--rollouts", "4", "--eval-every", "2", "--test-episodes", "2", "--test-steps", "40",
        "--train.max-rollout-steps", "40", "--workers", "1", "--no-progress"]  # fmt: skip


def _fvrs(*args: str, env: dict | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pipelines.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, **(env or {})},
    )


def _one_line_error(r: subprocess.CompletedProcess, text: str) -> None:
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and text in lines[0] and "Traceback" not in r.stderr, r.stderr


@pytest.fixture(scope="module")
def end_to_end_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("e2e") / "run"
    r = _fvrs("run", "push", "--example", "easy", "--strategies", "fv,none", *TINY, "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert f"report: {out / 'report.md'}" in r.stdout
    return out


def test_end_to_end_run_writes_plan_agents_and_report(end_to_end_run):
    out = end_to_end_run
    for name in (
        "plan.npz",
        "plan.png",
        "config.json",
        "report.md",
        "success_fraction.png",
        "top_quartile.png",
    ):
        assert (out / name).stat().st_size > 0, name
    plan = Plan.load(out / "plan.npz")
    assert plan.task == "push" and plan.scene.example.name == "easy"
    for strategy in ("fv", "none"):
        agent = out / "agents" / strategy / "000"
        records = [json.loads(line) for line in (agent / "metrics.jsonl").read_text().splitlines()]
        assert any("d_a" in rec for rec in records)
        assert (agent / "done.json").exists() and (agent / "checkpoint.pt").exists()
    report = (out / "report.md").read_text()
    assert "| fv |" in report and "| none |" in report
    assert temporary_files(out, recursive=True) == [] and not list(out.glob(".*"))


def test_rerun_from_the_stored_config_uses_the_same_plan(end_to_end_run, tmp_path):
    again = tmp_path / "again"
    r = _fvrs("run", "--config", str(end_to_end_run / "config.json"), "--out", str(again), "--no-progress")
    assert r.returncode == 0, r.stderr
    np.testing.assert_array_equal(
        Plan.load(again / "plan.npz").states, Plan.load(end_to_end_run / "plan.npz").states
    )
    old, new = (json.loads((d / "config.json").read_text()) for d in (end_to_end_run, again))
    assert {k: v for k, v in old.items() if k not in ("out", "plan")} == {
        k: v for k, v in new.items() if k not in ("out", "plan")
    }
    # Same seed, same plan, same config: the same learning history.
    m_old = (end_to_end_run / "agents/fv/000/metrics.jsonl").read_text().splitlines()
    m_new = (again / "agents/fv/000/metrics.jsonl").read_text().splitlines()
    d_old = [json.loads(x).get("d_a") for x in m_old]
    d_new = [json.loads(x).get("d_a") for x in m_new]
    assert d_old == d_new


def test_run_from_a_toml_config_file(tmp_path):
    cfg = tmp_path / "exp.toml"
    cfg.write_text(
        'task = "push"\nexample = "easy"\nstrategies = ["fv"]\nagents = 1\nworkers = 1\n'
        "[train]\nrollouts = 2\nmax_rollout_steps = 30\n[eval]\nevery = 2\nepisodes = 1\nmax_steps = 30\n"
    )
    r = _fvrs("run", "--config", str(cfg), "--out", str(tmp_path / "run"), "--no-progress")
    assert r.returncode == 0, r.stderr
    stored = json.loads((tmp_path / "run" / "config.json").read_text())
    assert stored["train"]["rollouts"] == 2 and stored["strategies"] == ["fv"]


def test_plan_only_then_learn_from_the_saved_plan(tmp_path):
    plan_file = tmp_path / "plan.npz"
    r = _fvrs("plan", "pick-place", "--example", "second", "-o", str(plan_file))
    assert r.returncode == 0, r.stderr
    r = _fvrs("train", "--plan", str(plan_file), "--strategies", "pb", *TINY, "--out", str(tmp_path / "run"))
    assert r.returncode == 0, r.stderr
    stored = json.loads((tmp_path / "run" / "config.json").read_text())
    assert stored["task"] == "pick-place"
    # The env was rebuilt from the plan's scene: same start and goal.
    assert Plan.load(tmp_path / "run" / "plan.npz").scene == Plan.load(plan_file).scene
    r = _fvrs("report", str(tmp_path / "run"))
    assert r.returncode == 0 and (tmp_path / "run" / "report.md").exists()


def test_learn_from_an_imported_outside_plan(tmp_path):
    from planning.handmade import straight_plan
    from sim.scene import make_scene

    states = straight_plan(
        make_scene("push", ee_start=(-1.0, 0.2, 0.09), object_start=(-0.5, 0.2), goal=(0.4, 0.2))
    )
    np.savetxt(tmp_path / "demo.csv", states.states, delimiter=",")
    plan_file = tmp_path / "imported.npz"
    r = _fvrs("plan-import", str(tmp_path / "demo.csv"), "--task", "push", "--ee-start", "-1.0,0.2,0.09",
              "--object-start", "-0.5,0.2", "--goal", "0.4,0.2", "-o", str(plan_file))  # fmt: skip
    assert r.returncode == 0, r.stderr
    r = _fvrs("train", "--plan", str(plan_file), "--strategies", "fv", *TINY, "--out", str(tmp_path / "run"))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "run" / "agents" / "fv" / "000" / "done.json").exists()


def test_run_errors_are_one_line(tmp_path):
    _one_line_error(_fvrs("run"), "give the task")
    _one_line_error(_fvrs("run", "push", "--goal", "5,5"), "off the table")
    _one_line_error(_fvrs("run", "push", "--strategies", "fv,bogus", "--out", str(tmp_path / "r")), "bogus")
    (tmp_path / "junk.json").write_text("{not json")
    _one_line_error(_fvrs("run", "--config", str(tmp_path / "junk.json")), "junk.json")
    _one_line_error(_fvrs("train", "--plan", str(tmp_path / "junk.json")), "junk.json")
    assert not (tmp_path / "r").exists() or not (tmp_path / "r" / "config.json").exists()


@pytest.fixture(scope="module")
def easy_plan_file(tmp_path_factory) -> Path:
    """The `easy` push's plan, made by `fvrs plan` once for the Ray error tests."""
    plan_file = tmp_path_factory.mktemp("easy-plan") / "plan.npz"
    assert _fvrs("plan", "push", "--example", "easy", "-o", str(plan_file)).returncode == 0
    return plan_file


def test_missing_ray_is_a_one_line_error(easy_plan_file, tmp_path):
    # Hide Ray from this one process, as on a machine installed without the `ray` extra.
    code = (
        "import sys; sys.modules['ray'] = None; from pipelines.cli import main; sys.exit(main(sys.argv[1:]))"
    )
    r = subprocess.run(
        [sys.executable, "-c", code, "train", "--plan", str(easy_plan_file), "--executor", "ray", *TINY,
         "--out", str(tmp_path / "run")],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    _one_line_error(r, "ray")


def test_a_ray_cluster_the_driver_has_no_token_for_is_a_one_line_error(easy_plan_file, tmp_path):
    pytest.importorskip("ray._private.authentication", reason="this Ray has no token authentication")
    # Token authentication on, and no token: neither RAY_AUTH_TOKEN_PATH nor ~/.ray/auth_token.
    env = {"RAY_AUTH_MODE": "token", "HOME": str(tmp_path / "home")}
    run = tmp_path / "run"
    r = _fvrs("train", "--plan", str(easy_plan_file), "--executor", "ray", "--address", "127.0.0.1:6379", *TINY,
              "--out", str(run), env=env, timeout=120)  # fmt: skip
    _one_line_error(r, "could not join the Ray cluster")
    assert "token" in r.stderr and f"--resume --out {run}" in r.stderr
    assert not (run / "agents").exists()


def test_video_without_a_vulkan_device_says_so(end_to_end_run, tmp_path):
    # An ICD list naming no driver: Vulkan finds no device, as on a machine without GPU or lavapipe.
    r = _fvrs(
        "video",
        str(end_to_end_run),
        "-o",
        str(tmp_path / "v.mp4"),
        env={"VK_ICD_FILENAMES": "/nonexistent.json"},
    )
    _one_line_error(r, "Vulkan")
    assert not (tmp_path / "v.mp4").exists()


def test_video_renders_the_best_agent(end_to_end_run, tmp_path):
    from sim.builder import make_render_system
    from sim.errors import MissingDependencyError

    try:
        make_render_system()
    except MissingDependencyError as e:
        pytest.skip(f"no Vulkan device for rendering: {e}")
    out = tmp_path / "best.mp4"
    r = _fvrs("video", str(end_to_end_run), "--agent", "best", "--max-steps", "5", "-o", str(out))
    assert r.returncode == 0, r.stderr
    assert out.stat().st_size > 1000
    assert "agent fv/0" in r.stdout or "agent none/0" in r.stdout


def test_the_report_says_what_ran_how_and_where(end_to_end_run):
    report = (end_to_end_run / "report.md").read_text()
    # the task and example with start and goal, and the plan figure
    assert "Task **push**, example **easy**" in report
    assert "end effector from (-1, 0, 0.09), box from (-0.5, 0) to the goal (0.6, 0)" in report
    assert "![plan](plan.png)" in report and (end_to_end_run / "plan.png").stat().st_size > 0
    # the shaping and learner settings
    assert "| fv | FV-RS | gauss | 0.2 | - | - | (k+1)/L |" in report
    assert "| none | sparse (no shaping) |" in report
    assert "DDPG on cpu, compared with the nearest preset, `--preset paper`" in report
    assert "| epsilon | 0.2 |" in report and "| gamma | 0.9 |" in report
    # each agent's seed, rollouts to success and best d_a
    from learning.runs.agent_task import agent_seed

    torch_seed = int(agent_seed(0, 0).spawn(3)[0].generate_state(1)[0])
    done = json.loads((end_to_end_run / "agents" / "fv" / "000" / "done.json").read_text())
    best = min(h["d_a"] for h in done["history"])
    assert f"| fv | 0 | {torch_seed} | {done['rollouts']} |" in report and f"| {best:.3f} |" in report
    # wall time, machine and versions
    assert "Wall time " in report and "over 1 invocation(s)" in report and f"{os.cpu_count()} cores" in report
    for library in ("fvrs", "torch", "sapien", "ompl", "toppra"):
        assert f"{library} " in report.split("## Where and how long")[1]


def test_train_writes_the_report_itself_unless_told_not_to(tmp_path, capsys):
    from cli_helpers import TINY_TRAIN_ARGS, fvrs_in_process
    from learning_helpers import short_push_plan

    plan = short_push_plan().save(tmp_path / "plan.npz")
    tiny = ("--plan", str(plan), "--strategies", "fv", "--agents", "1", "--workers", "1", "--rollouts", "1",
            "--eval-every", "1", "--no-progress", *TINY_TRAIN_ARGS)  # fmt: skip
    code, out, err = fvrs_in_process(capsys, "train", *tiny, "--out", str(tmp_path / "a"))
    assert code == 0, err
    assert (tmp_path / "a" / "report.md").is_file() and (tmp_path / "a" / "success_fraction.png").is_file()
    assert f"report: {tmp_path / 'a' / 'report.md'}" in out
    code, out, err = fvrs_in_process(capsys, "train", *tiny, "--out", str(tmp_path / "b"), "--no-report")
    assert code == 0, err
    assert not (tmp_path / "b" / "report.md").exists() and f"the report: fvrs report {tmp_path / 'b'}" in out
