"""One stage sequence, contact formulation and retimer for every robot: the sphere's and the Panda's planners
are ``planning.stages.StagePlanner``s and plan the same phases."""

from __future__ import annotations

import pytest

from planning.contact import ContactOptimizer, ContactPhaseOptimizer
from planning.planner import Planner
from planning.retime import PathRetimer
from planning.stages import StagePlanner
from sim.panda_robot import INSTALL_HINT, have_robot_files
from sim.scene import make_scene


def _panda_planner(task: str, example: str):
    from planning.panda_planner import PandaPlanner
    from sim.panda_scene import make_panda_scene

    return PandaPlanner(make_panda_scene(task, example))


def test_the_sphere_planner_runs_the_shared_stages():
    planner = Planner(make_scene("push", "easy"))
    assert isinstance(planner, StagePlanner) and isinstance(planner.contact, ContactOptimizer)
    assert isinstance(planner.contact, ContactPhaseOptimizer) and isinstance(planner.retimer, PathRetimer)
    plan = planner.plan(seed=0)
    assert set(plan.timings_s) == {*planner.stages, "total"}
    assert [p["name"] for p in plan.phases] == ["approach", "push 1"]


@pytest.mark.skipif(not have_robot_files(), reason=INSTALL_HINT)
@pytest.mark.parametrize(
    ("task", "example"),
    [("push", "paper"), ("push", "hard"), ("pick-place", "paper"), ("pick-place", "second")],
)
def test_the_sphere_and_the_panda_plan_the_same_phases(task, example):
    panda = _panda_planner(f"panda-{task}", example)
    assert isinstance(panda, StagePlanner) and isinstance(panda.contact, ContactPhaseOptimizer)
    sphere_plan = Planner(make_scene(task, example)).plan(seed=0)
    panda_plan = panda.plan(seed=0)
    names = [p["name"] for p in sphere_plan.phases]
    assert names == [p["name"] for p in panda_plan.phases]
    assert [p["kind"] for p in sphere_plan.phases] == [p["kind"] for p in panda_plan.phases]
    assert names[-1] == ("carry" if task == "pick-place" else "push 2")
