"""The named examples of every task: one table type and one lookup, for the sphere's and the Panda's scenes."""

from __future__ import annotations

import pytest

from sim.errors import ConfigError
from sim.panda_scene import PANDA_EXAMPLES, PandaScene, make_panda_scene
from sim.scene import EXAMPLES, Example, ExampleTable, Scene, TaskScene, make_scene

KINDS = [(Scene, EXAMPLES, make_scene), (PandaScene, PANDA_EXAMPLES, make_panda_scene)]
NAMED = [(make, task, name) for _, tables, make in KINDS for task, table in tables.items() for name in table]


def test_every_task_has_one_table_keyed_by_the_examples_names():
    for kind, tables, _ in KINDS:
        assert issubclass(kind, TaskScene) and kind.example_tables is tables
        for task, table in tables.items():
            assert isinstance(table, ExampleTable) and table.task == task
            assert list(table) == [e.name for e in table.examples] and len(table) == len(table.examples)
            assert "paper" in table


@pytest.mark.parametrize(("make", "task", "name"), NAMED)
def test_each_example_makes_a_scene_that_round_trips(make, task, name):
    scene = make(task, name)
    assert scene.example == scene.example_tables[task][name]
    assert type(scene).from_dict(scene.to_dict()) == scene


@pytest.mark.parametrize(("task", "make"), [("push", make_scene), ("panda-pick-place", make_panda_scene)])
def test_an_unknown_example_names_the_known_ones(task, make):
    known = ", ".join(make(task).example_tables[task])
    with pytest.raises(ConfigError, match=f"unknown {task} example 'nope': expected one of {known}"):
        make(task, "nope")


def test_coordinates_override_an_example_and_without_one_all_three_are_needed():
    paper = EXAMPLES["push"]["paper"]
    ex = EXAMPLES["push"].resolve("paper", goal=(0.2, 0.3))
    assert ex == Example("custom", paper.ee_start, paper.object_start, (0.2, 0.3))
    with pytest.raises(ConfigError, match="without an example, give ee_start, object_start$"):
        PANDA_EXAMPLES["panda-push"].resolve(None, goal=(0.1, 0.1))
    with pytest.raises(ConfigError, match="goal must be 2 numbers"):
        EXAMPLES["pick-place"].resolve("paper", goal=("a", 1))


def test_a_table_takes_each_name_once():
    ex = Example("a", (0.0, 0.0, 0.1), (0.0, 0.0), (0.1, 0.0))
    with pytest.raises(ValueError, match="each name once"):
        ExampleTable("push", (ex, ex))
    with pytest.raises(KeyError):
        ExampleTable("push", (ex,))["b"]
