"""Task families: the paper's examples belong to them, and a seed draws the same valid scenes every time."""

from __future__ import annotations

import dataclasses
import math

import pytest

from sim.errors import ConfigError
from sim.panda_scene import PANDA_EXAMPLES, make_panda_scene
from sim.scene import EXAMPLES, make_scene
from sim.task_family import FAMILIES, MAX_DRAWS, TaskFamily, sample_scenes, task_family

NAMED = [(t, n) for t, table in {**EXAMPLES, **PANDA_EXAMPLES}.items() for n in table]


def _coordinates(scene) -> tuple:
    ex = scene.example
    return (ex.ee_start, ex.object_start, ex.goal)


def test_every_task_has_a_family():
    assert set(FAMILIES) == {*EXAMPLES, *PANDA_EXAMPLES}
    for task, family in FAMILIES.items():
        family.validate()
        assert family.task == task


@pytest.mark.parametrize(("task", "name"), NAMED)
def test_the_named_examples_lie_within_their_family(task, name):
    scene = (make_panda_scene if task in PANDA_EXAMPLES else make_scene)(task, name)
    family = task_family(task)
    assert family.outside(scene.example) == []
    assert family.contains(scene)


def test_the_same_seed_draws_the_same_scenes_and_another_seed_others():
    a = sample_scenes("push", 5, seed=7)
    b = sample_scenes("push", 5, seed=7)
    assert [s.to_dict() for s in a] == [s.to_dict() for s in b]
    assert [_coordinates(s) for s in sample_scenes("push", 3, seed=7)] == [_coordinates(s) for s in a[:3]]
    assert _coordinates(sample_scenes("push", 1, seed=8)[0]) != _coordinates(a[0])
    assert len({_coordinates(s) for s in a}) == 5


@pytest.mark.parametrize("task", list(FAMILIES))
def test_drawn_scenes_are_valid_members_of_the_family(task):
    family = task_family(task)
    for i, scene in enumerate(sample_scenes(task, 25, seed=3)):
        scene.validate()
        assert scene.task == task and scene.example.name == f"random-3-{i}"
        assert family.contains(scene) and family.outside(scene.example) == []
        (ox, oy), (gx, gy) = scene.example.object_start, scene.example.goal
        assert math.hypot(gx - ox, gy - oy) >= scene.goal_tolerance
        assert scene.start_distance() > 0.0  # the end effector clear of the object


def test_the_goal_distance_and_bounds_of_a_family_are_kept():
    family = dataclasses.replace(task_family("pick-place"), min_goal_distance=1.0, ee_z=(0.1, 0.1))
    for scene in sample_scenes("pick-place", 10, seed=0, family=family):
        (ox, oy), (gx, gy) = scene.example.object_start, scene.example.goal
        assert math.hypot(gx - ox, gy - oy) >= 1.0 and scene.example.ee_start[2] == 0.1


def test_a_family_without_valid_scenes_is_a_one_line_error():
    off_table = dataclasses.replace(task_family("push"), object_x=(2.0, 2.5))
    with pytest.raises(ConfigError, match=f"{MAX_DRAWS} draws in a row gave no valid scene .*off the table"):
        sample_scenes("push", 1, seed=0, family=off_table)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"goal_x": (1.0, -1.0)}, "goal_x: expected \\(low, high\\) finite bounds"),
        ({"ee_z": (0.1, math.nan)}, "ee_z: expected"),
        ({"min_goal_distance": -1.0}, "min_goal_distance: expected a distance >= 0"),
        ({"task": "stack"}, "unknown task 'stack'"),
    ],
)
def test_bad_bounds_are_named(change, message):
    with pytest.raises(ConfigError, match=message):
        dataclasses.replace(task_family("push"), **change).sample(1, seed=0)


def test_bad_requests_are_one_line_errors():
    with pytest.raises(ConfigError, match="unknown task 'stack'"):
        sample_scenes("stack", 1, seed=0)
    with pytest.raises(ConfigError, match="expected an integer >= 1"):
        sample_scenes("push", 0, seed=0)
    with pytest.raises(ConfigError, match="seed: expected an integer >= 0"):
        sample_scenes("push", 1, seed=-1)
    with pytest.raises(ConfigError, match="a family of 'push'"):
        sample_scenes("pick-place", 1, seed=0, family=task_family("push"))


def test_a_family_is_plain_data():
    d = task_family("panda-push").to_dict()
    assert d["task"] == "panda-push" and d["object_x"] == [-0.12, 0.17] and d["min_goal_distance"] is None
    assert (
        TaskFamily(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})
        == FAMILIES["panda-push"]
    )
