"""Scene values out of their physical bounds are refused where a plan file is read.

Each case takes a real plan file (``fvrs plan``'s, made once per module), rewrites one scene field
(or the metadata's ``control_step_s``) to a value that earlier versions accepted and that breaks
training (a hang, objects sinking through the table, a success anywhere), and checks that
``Plan.load`` raises a PlanError and ``fvrs plan-check FILE`` exits 2 with one line naming the
file, the field and the value found.
"""

from __future__ import annotations

import dataclasses
import json
import math

import gymnasium as gym
import numpy as np
import pytest
from cli_helpers import fvrs_in_process

import sim
from planning import Plan, PlanError
from planning.planner import plan_scene
from sim.errors import ConfigError
from sim.panda_robot import have_robot_files
from sim.panda_scene import make_panda_scene
from sim.scene import MAX_SUBSTEPS, MIN_SUBSTEPS, Control, make_scene

EXAMPLE = {"push": "easy", "pick-place": "paper", "panda-push": "easy", "panda-pick-place": "paper"}


@pytest.fixture(scope="module")
def plan_meta() -> dict[str, tuple[np.ndarray, dict, np.ndarray | None]]:
    """Each task's (states, metadata, joint velocities) of a small real plan."""
    out = {}
    for task, example in EXAMPLE.items():
        if task.startswith("panda") and not have_robot_files():
            continue
        make = make_panda_scene if task.startswith("panda") else make_scene
        plan = plan_scene(make(task, example), seed=0)
        out[task] = (plan.states, plan.metadata(), plan.joint_velocities)
    return out


def _write(f, states: np.ndarray, meta: dict, velocities: np.ndarray | None) -> None:
    arrays = {"states": states, "metadata": np.array(json.dumps(meta))}
    if velocities is not None:
        arrays["joint_velocities"] = velocities
    np.savez(f, **arrays)


def _rewritten(tmp_path, plan_meta, task: str, path: tuple[str, ...], value) -> str:
    """Write ``task``'s plan with the metadata field at ``path`` (scene fields under "scene") set to ``value``."""
    if task not in plan_meta:
        pytest.skip("the Panda's robot files (example-robot-data) are not installed")
    states, meta, velocities = plan_meta[task]
    meta = json.loads(json.dumps(meta))  # a deep copy
    d = meta
    for key in path[:-1]:
        d = d[key]
    d[path[-1]] = value
    f = tmp_path / "bad.npz"
    _write(f, states, meta, velocities)
    return str(f)


# (task, field path in the metadata, value): each value passed `fvrs plan-check` before scenes had bounds.
CASES = [
    ("push", ("scene", "control", "substeps"), 10**9),  # training hangs
    ("push", ("scene", "control", "substeps"), MAX_SUBSTEPS + 1),
    ("push", ("scene", "control", "substeps"), 1),  # the box sinks 0.7 m
    ("push", ("scene", "control", "substeps"), MIN_SUBSTEPS - 1),
    ("push", ("scene", "control", "step_s"), 100.0),  # 10 s physics steps
    ("push", ("scene", "control", "step_s"), 1.0),  # 0.1 s physics steps: the disk falls through
    ("push", ("scene", "control", "max_step"), 0.5),  # 5 cm a physics step
    ("push", ("control_step_s",), -1.0),
    ("push", ("control_step_s",), 0.25),  # not the scene's control step
    ("push", ("scene", "workspace", "z"), [-0.5, 1.0]),  # below the table
    ("push", ("scene", "workspace", "z"), [-0.01, 1.0]),
    ("push", ("scene", "workspace", "x"), [-1.5, 0.5]),  # the goal (0.6, 0) out of the end effector's reach
    ("push", ("scene", "goal_tolerance"), 100.0),  # every state a success
    ("push", ("scene", "goal_tolerance"), 0.5),  # beyond the box's footprint
    ("push", ("scene", "table", "friction"), 0.0),
    ("push", ("scene", "table", "thickness"), 0.001),
    ("push", ("scene", "table", "size_y"), 100.0),  # beyond the observed positions
    ("push", ("scene", "object", "friction"), 0.0),
    ("push", ("scene", "ee", "friction"), 0.0),
    ("pick-place", ("scene", "control", "substeps"), 5),  # the disk falls through the table
    ("pick-place", ("scene", "grasp", "max_dz"), 0.05),  # below the end effector resting on the disk
    ("pick-place", ("scene", "grasp", "max_dz"), 10.0),
    ("pick-place", ("scene", "grasp", "radius_xy"), 0.5),  # wider than the disk
    ("pick-place", ("scene", "goal_tolerance"), 1.0),
    ("panda-push", ("scene", "control", "substeps"), 10**9),
    ("panda-push", ("scene", "control", "substeps"), 2),
    ("panda-push", ("scene", "arm", "ik_iterations"), 10**9),
    ("panda-push", ("scene", "arm", "friction"), 0.0),
    ("panda-push", ("scene", "arm", "base_xyz"), [math.nan, 0.0, 0.0]),
    ("panda-push", ("scene", "goal_tolerance"), 0.1),
    ("panda-push", ("scene", "workspace", "z"), [-0.1, 0.3]),
    ("panda-push", ("control_step_s",), 0.5),
    ("panda-pick-place", ("scene", "grasp", "min_dz"), -1.0),
    ("panda-pick-place", ("scene", "grasp", "max_dz"), 1.0),
]


def _field_name(path: tuple[str, ...]) -> str:
    """The field as the error names it: the scene's dotted path, or the metadata field."""
    return ".".join(path[1:]) if path[0] == "scene" else path[0]


@pytest.mark.parametrize(
    ("task", "path", "value"), CASES, ids=[f"{t}-{'.'.join(p)}={v!r}" for t, p, v in CASES]
)
def test_out_of_bounds_scene_value_is_refused_by_plan_load_and_plan_check(
    tmp_path, plan_meta, capsys, task, path, value
):
    from pipelines.cli import main

    f = _rewritten(tmp_path, plan_meta, task, path, value)
    name = _field_name(path)
    with pytest.raises(PlanError) as e:
        Plan.load(f)
    message = str(e.value)
    assert message.startswith(f"{f}: ") and name in message and "expected" in message, message
    assert "\n" not in message

    assert main(["plan-check", f]) == 2
    out, err = capsys.readouterr()
    err = err.strip()
    assert "valid plan" not in out
    assert err.count("\n") == 0 and f in err and name in err, err
    shown = value if isinstance(value, list) else [value]
    assert all(str(v) in err for v in shown), err  # the value found


def test_the_unmodified_plans_still_load(tmp_path, plan_meta):
    for task, (states, meta, velocities) in plan_meta.items():
        f = tmp_path / f"{task}.npz"
        _write(f, states, meta, velocities)
        assert Plan.load(f).task == task


@pytest.mark.parametrize("substeps", [MIN_SUBSTEPS, 10, MAX_SUBSTEPS])
def test_the_allowed_substeps_pass_and_their_neighbours_do_not(substeps):
    Control(substeps=substeps).validate()
    for bad in (MIN_SUBSTEPS - 1, MAX_SUBSTEPS + 1):
        with pytest.raises(
            ConfigError, match=rf"control.substeps: expected an integer from {MIN_SUBSTEPS} to"
        ):
            Control(substeps=bad).validate()


ENV_IDS = ("fvrs/Push-v0", "fvrs/PickPlace-v0", "fvrs/PandaPush-v0", "fvrs/PandaPickPlace-v0")
REFUSED_SUBSTEPS = (0, 1, MIN_SUBSTEPS - 1, MAX_SUBSTEPS + 1, 10**9)


def _one_line_substeps_error(message: str, substeps: int) -> None:
    assert "\n" not in message and "control.substeps" in message, message
    assert f"from {MIN_SUBSTEPS} to {MAX_SUBSTEPS}" in message and f"got {substeps}" in message, message


@pytest.mark.parametrize("substeps", REFUSED_SUBSTEPS)
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gym_make_refuses_substeps_the_contact_solver_cannot_hold(env_id, substeps):
    with pytest.raises(ConfigError) as e:
        gym.make(env_id, substeps=substeps)
    _one_line_substeps_error(str(e.value), substeps)


@pytest.mark.parametrize("task", ["push", "pick-place", "panda-push", "panda-pick-place"])
def test_scene_and_control_config_refuse_them_too(task):
    make = make_panda_scene if task.startswith("panda") else make_scene
    for substeps in REFUSED_SUBSTEPS:
        with pytest.raises(ConfigError) as e:
            make(task, "paper", substeps=substeps)
        _one_line_substeps_error(str(e.value), substeps)
        with pytest.raises(ConfigError):
            Control(substeps=substeps).validate()
    # A scene built past make_scene (dataclasses.replace skips its checks) is checked when its env is made.
    scene = make(task, "paper")
    bad = dataclasses.replace(scene, control=dataclasses.replace(scene.control, substeps=1))
    with pytest.raises(ConfigError) as e:
        sim.make_env(bad)
    _one_line_substeps_error(str(e.value), 1)


@pytest.mark.parametrize("substeps", ["1", str(MIN_SUBSTEPS - 1), str(MAX_SUBSTEPS + 1)])
def test_fvrs_plan_refuses_them_in_one_line_with_exit_2(tmp_path, capsys, substeps):
    out_file = tmp_path / "plan.npz"
    code, out, err = fvrs_in_process(capsys, "plan", "push", "--substeps", substeps, "-o", str(out_file))
    assert code == 2 and not out_file.exists()
    err = err.strip()
    assert err.startswith("fvrs plan: error: control.substeps") and "Traceback" not in err, err
    _one_line_substeps_error(err, int(substeps))
