"""Plan files: save/load round-trips exactly; every malformed file gives its own clear PlanError."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from planning import SCHEMA_VERSION, Plan, PlanError
from planning.planner import plan_scene
from sim.layout import GRASP
from sim.scene import make_scene


@pytest.fixture(scope="module")
def plans() -> dict[str, Plan]:
    return {t: plan_scene(make_scene(t, "paper"), seed=0) for t in ("push", "pick-place")}


def _write(path, states, meta) -> None:
    np.savez(path, states=np.asarray(states), metadata=np.array(json.dumps(meta)))


@pytest.mark.parametrize("task", ["push", "pick-place"])
def test_save_load_round_trips_exactly(tmp_path, plans, task):
    plan = plans[task]
    path = plan.save(tmp_path / "plan.npz")
    back = Plan.load(path)
    np.testing.assert_array_equal(back.states, plan.states)
    assert back.metadata() == plan.metadata()
    assert back.scene == plan.scene and back.phases == plan.phases and back.seed == plan.seed


def test_plan_file_reads_with_numpy_alone(tmp_path, plans):
    path = plans["push"].save(tmp_path / "plan.npz")
    with np.load(path, allow_pickle=False) as z:
        assert z["states"].shape == plans["push"].states.shape
        meta = json.loads(str(z["metadata"]))
    assert meta["schema_version"] == SCHEMA_VERSION and meta["task"] == "push"


def test_save_leaves_no_temporary_files(tmp_path, plans):
    plans["push"].save(tmp_path / "plan.npz")
    assert [p.name for p in tmp_path.iterdir()] == ["plan.npz"]


def test_missing_file_is_reported(tmp_path):
    with pytest.raises(PlanError, match="no such plan file"):
        Plan.load(tmp_path / "nope.npz")


def test_unreadable_file_is_reported(tmp_path):
    p = tmp_path / "bad.npz"
    p.write_bytes(b"this is not a zip archive")
    with pytest.raises(PlanError, match="unreadable"):
        Plan.load(p)


def test_archive_without_plan_arrays_is_reported(tmp_path):
    p = tmp_path / "other.npz"
    np.savez(p, x=np.zeros(3))
    with pytest.raises(PlanError, match="not a plan file"):
        Plan.load(p)


@pytest.mark.parametrize("content", [b'{"states": [1, 2]}', b"", b"\x80\x04pickle"])
def test_a_file_that_is_no_npz_archive_is_named_as_such(tmp_path, content):
    p = tmp_path / "plan.json"
    p.write_bytes(content)
    with pytest.raises(PlanError, match="not a plan file.*npz archive") as e:
        Plan.load(p)
    assert "pickle" not in str(e.value)  # not numpy's advice to load it unsafely


def test_pickled_states_are_refused(tmp_path, plans):
    p = tmp_path / "pickle.npz"
    np.savez(
        p, states=np.array([{"a": 1}], dtype=object), metadata=np.array(json.dumps(plans["push"].metadata()))
    )
    with pytest.raises(PlanError, match="unreadable"):
        Plan.load(p)


def test_metadata_that_is_not_json_is_reported(tmp_path, plans):
    p = tmp_path / "m.npz"
    np.savez(p, states=plans["push"].states, metadata=np.array("{not json"))
    with pytest.raises(PlanError, match="not valid JSON"):
        Plan.load(p)


@pytest.mark.parametrize(
    ("version", "match"), [(0, "positive integer"), ("1", "positive integer"), (99, "newer")]
)
def test_wrong_or_future_schema_version_is_reported(tmp_path, plans, version, match):
    meta = plans["push"].metadata() | {"schema_version": version}
    _write(tmp_path / "v.npz", plans["push"].states, meta)
    with pytest.raises(PlanError, match=match):
        Plan.load(tmp_path / "v.npz")


@pytest.mark.parametrize("field", ["schema_version", "task", "layout", "compared", "scene", "control_step_s"])
def test_missing_field_is_named(tmp_path, plans, field):
    meta = plans["push"].metadata()
    del meta[field]
    _write(tmp_path / "f.npz", plans["push"].states, meta)
    with pytest.raises(PlanError, match=f"lacks the field.*{field}"):
        Plan.load(tmp_path / "f.npz")


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_states_are_reported(tmp_path, plans, bad):
    states = plans["push"].states.copy()
    states[5, 3] = bad
    _write(tmp_path / "n.npz", states, plans["push"].metadata())
    with pytest.raises(PlanError, match="non-finite state value at step 5, coordinate obj_x"):
        Plan.load(tmp_path / "n.npz")


def test_layout_that_does_not_match_the_task_is_reported(tmp_path, plans):
    meta = plans["push"].metadata() | {"layout": plans["pick-place"].metadata()["layout"]}
    _write(tmp_path / "l.npz", plans["push"].states, meta)
    with pytest.raises(PlanError, match="does not match the push layout"):
        Plan.load(tmp_path / "l.npz")


def test_states_with_the_wrong_number_of_columns_are_reported(tmp_path, plans):
    _write(tmp_path / "c.npz", plans["pick-place"].states[:, :10], plans["pick-place"].metadata())
    with pytest.raises(PlanError, match="10 columns but the pick-place layout has 11"):
        Plan.load(tmp_path / "c.npz")


def test_unknown_task_is_reported(tmp_path, plans):
    _write(tmp_path / "t.npz", plans["push"].states, plans["push"].metadata() | {"task": "stack"})
    with pytest.raises(PlanError, match="unknown task"):
        Plan.load(tmp_path / "t.npz")


def test_malformed_scene_is_reported(tmp_path, plans):
    meta = plans["push"].metadata()
    del meta["scene"]["object"]
    _write(tmp_path / "s.npz", plans["push"].states, meta)
    with pytest.raises(PlanError, match="malformed scene"):
        Plan.load(tmp_path / "s.npz")


def test_last_state_outside_goal_region_is_reported(tmp_path, plans):
    states = plans["push"].states[:-10]
    _write(tmp_path / "g.npz", states, plans["push"].metadata() | {"phases": []})
    with pytest.raises(PlanError, match="outside the goal region"):
        Plan.load(tmp_path / "g.npz")


def test_too_large_steps_are_reported(tmp_path, plans):
    states = plans["push"].states.copy()
    states[10:, 1] += 0.2  # a jump of 0.2 in y between steps 9 and 10
    _write(tmp_path / "j.npz", states, plans["push"].metadata())
    with pytest.raises(PlanError, match="step 9->10 moves .* along y"):
        Plan.load(tmp_path / "j.npz")


def test_first_state_away_from_the_start_is_reported(tmp_path, plans):
    states = plans["push"].states.copy()
    states[0, 0] += 0.05
    _write(tmp_path / "p.npz", states, plans["push"].metadata())
    with pytest.raises(PlanError, match="p_0 is"):
        Plan.load(tmp_path / "p.npz")


@pytest.mark.parametrize(("value", "match"), [(0.5, "expected 0 or 1"), ("drop", "never released")])
def test_bad_grasp_flags_are_reported(tmp_path, plans, value, match):
    states = plans["pick-place"].states.copy()
    if value == "drop":
        states[-3, GRASP] = 0.0
    else:
        states[4, GRASP] = value
    _write(tmp_path / "gr.npz", states, plans["pick-place"].metadata())
    with pytest.raises(PlanError, match=match):
        Plan.load(tmp_path / "gr.npz")


@pytest.mark.parametrize(
    ("phases", "match"),
    [
        ("nope", "phases must be a list"),
        ([{"name": "a"}], "must be an object with name"),
        ([{"name": "a", "kind": "magic", "start": 0, "end": 3}], "expected free or contact"),
        ([{"name": "a", "kind": "free", "start": 2, "end": 3}], "spans states"),
        ([{"name": "a", "kind": "free", "start": 0, "end": 10_000}], "spans states"),
    ],
)
def test_malformed_phases_are_reported(tmp_path, plans, phases, match):
    _write(tmp_path / "ph.npz", plans["push"].states, plans["push"].metadata() | {"phases": phases})
    with pytest.raises(PlanError, match=match):
        Plan.load(tmp_path / "ph.npz")


def test_a_plan_file_without_phases_still_loads(tmp_path, plans):
    meta = plans["push"].metadata()
    del meta["phases"]
    _write(tmp_path / "old.npz", plans["push"].states, meta)
    assert Plan.load(tmp_path / "old.npz").phases == []


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("versions", 5),
        ("layout", 5),
        ("compared", 3),
        ("planner", 5),
        ("task", 5),
        ("task", ["push"]),
        ("schema_version", True),
        ("scene", 7),
        ("control_step_s", "0.5"),
        ("seed", "zero"),
        ("timings_s", [1.0]),
        ("source", 3),
    ],
)
def test_metadata_of_the_wrong_json_type_is_named(tmp_path, plans, field, value):
    _write(tmp_path / "t.npz", plans["push"].states, plans["push"].metadata() | {field: value})
    with pytest.raises(
        PlanError, match=rf"metadata field {field}: expected .*, got {re.escape(repr(value))}"
    ):
        Plan.load(tmp_path / "t.npz")


@pytest.mark.parametrize(
    ("part", "key", "value", "match"),
    [
        ("control", "max_step", 1e6, r"control.max_step: expected at most .*, got 1000000.0"),
        ("control", "max_step", float("nan"), r"control.max_step: expected a positive finite number of metres, got nan"),
        ("control", "substeps", 0, r"control.substeps: expected an integer from 8 to 50 .*, got 0"),
        ("table", "size_x", -3.0, r"table.size_x: expected a length in \(0, 20\] m .*, got -3.0"),
        ("table", "thickness", -0.1, r"table.thickness: expected a thickness of at least 0.02 m, got -0.1"),
        ("table", "friction", "high", r"table.friction: expected a positive finite friction coefficient, got 'high'"),
        ("object", "mass_kg", 0.0, r"object.mass_kg: expected a positive finite number, got 0.0"),
        ("ee", "radius", float("inf"), r"ee.radius: expected a positive finite number of metres, got inf"),
        ("workspace", "z", [1.0, 0.065], r"workspace.z: expected \(low, high\) finite bounds"),
        ("example", "goal", [1.0], r"example.goal: expected 2 finite numbers"),
        (None, "goal_tolerance", float("inf"), r"goal_tolerance: expected a distance in \(0, 0.282843\] m .*, got inf"),
        (None, "noise_p", 1.5, r"noise_p: expected a probability in \[0, 1\], got 1.5"),
    ],
)  # fmt: skip
def test_scene_values_out_of_range_are_refused_on_load(tmp_path, plans, part, key, value, match):
    meta = plans["push"].metadata()
    (meta["scene"][part] if part else meta["scene"])[key] = value
    _write(tmp_path / "s.npz", plans["push"].states, meta)
    with pytest.raises(PlanError, match=match):
        Plan.load(tmp_path / "s.npz")


def test_plan_check_of_a_plan_with_a_huge_step_limit_is_one_line(tmp_path, plans, capsys):
    from pipelines.cli import main

    meta = plans["push"].metadata()
    meta["scene"]["control"]["max_step"] = 1e6
    _write(tmp_path / "huge.npz", plans["push"].states, meta)
    assert main(["plan-check", str(tmp_path / "huge.npz")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "huge.npz" in err and "control.max_step" in err, err
