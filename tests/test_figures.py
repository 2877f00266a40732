"""Figures a researcher can share: the plan's legend leaves the goal, the table and the "grasped" label
visible, pick-and-place shows its heights, every toy-table number contrasts with its cell, equal learning
curves stay visible at their true values and are named as ties, and the success threshold is labelled."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from learning.reports.report import success_figure, tie_note, top_quartile_figure
from learning.reports.results import AgentResult, rollout_grid
from learning.runs.evaluation import EvalRecord
from planning import plan_scene
from planning.plot import plan_figure
from shaping.figures import relative_luminance, toy_figure
from sim.scene import EXAMPLES, make_scene

NAMED = [(task, name) for task, examples in EXAMPLES.items() for name in examples]


@pytest.mark.parametrize(("task", "example"), NAMED, ids=[f"{t}-{e}" for t, e in NAMED])
def test_the_plan_figure_legend_covers_neither_the_goal_nor_the_table(task, example):
    plan = plan_scene(make_scene(task, example), seed=0)
    fig = plan_figure(plan)
    FigureCanvasAgg(fig).draw()
    top = fig.axes[0]
    legend = fig.legends[0].get_window_extent()
    goal = top.transData.transform(plan.scene.example.goal)
    assert not legend.contains(*goal)
    assert not legend.overlaps(top.get_window_extent())
    if task == "pick-place":  # the lift and put-down a top view cannot show
        heights = fig.axes[1]
        assert "height" in heights.get_ylabel()
        ys = np.concatenate([line.get_ydata() for line in heights.get_lines()[:2]])
        assert ys.max() > plan.scene.object.rest_z + 0.1
    else:
        assert len(fig.axes) == 1


def _assert_legends_cover_no_label(fig) -> None:
    """No legend of ``fig`` overlaps an axes or a text drawn in one (the "grasped" label), and each lies
    inside the figure."""
    FigureCanvasAgg(fig).draw()
    renderer = fig.canvas.get_renderer()
    legends = [*fig.legends, *(ax.get_legend() for ax in fig.axes if ax.get_legend() is not None)]
    assert legends
    boxes = [legend.get_window_extent(renderer) for legend in legends]
    for box in boxes:
        for text in (t for ax in fig.axes for t in ax.texts):
            assert not box.overlaps(text.get_window_extent(renderer)), text.get_text()
    for box in boxes:
        assert fig.bbox.x0 <= box.x0 and box.x1 <= fig.bbox.x1 and fig.bbox.y0 <= box.y0, box
        for ax in fig.axes:
            assert not box.overlaps(ax.get_window_extent(renderer)), ax.get_title()


def test_the_pick_and_place_plan_legend_leaves_the_grasped_label_visible():
    plan = plan_scene(make_scene("pick-place", "paper"), seed=0)
    fig = plan_figure(plan)
    assert any("grasped" in t.get_text() for t in fig.axes[1].texts)
    _assert_legends_cover_no_label(fig)


def test_the_panda_pick_and_place_plan_legend_leaves_the_grasped_label_visible():
    from sim.panda_robot import INSTALL_HINT, have_robot_files

    if not have_robot_files():
        pytest.skip(INSTALL_HINT)
    from planning.panda_planner import plan_panda_scene
    from sim.panda_scene import make_panda_scene

    plan = plan_panda_scene(make_panda_scene("panda-pick-place", "paper"), seed=0)
    fig = plan_figure(plan)
    assert any("grasped" in t.get_text() for t in fig.axes[1].texts)
    _assert_legends_cover_no_label(fig)


def _contrast(a: float, b: float) -> float:
    hi, lo = max(a, b), min(a, b)
    return (hi + 0.05) / (lo + 0.05)


def test_every_toy_table_number_contrasts_with_its_cell_and_each_row_has_a_colour_bar():
    from matplotlib.colors import to_rgba

    fig = toy_figure()
    tables = [ax for ax in fig.axes if ax.images]
    assert len(tables) == 6 and len(fig.axes) == 8  # two colour bars, one per row
    for ax in tables:
        image = ax.images[0]
        for text in ax.texts:
            cell = image.cmap(image.norm(float(text.get_text())))
            ratio = _contrast(relative_luminance(cell), relative_luminance(to_rgba(text.get_color())))
            assert ratio >= 4.5, (ax.get_title(), text.get_text(), ratio)  # WCAG AA for small text


def _agent(strategy: str, d_a: list[float], success: int | None = None) -> AgentResult:
    history = [EvalRecord(20 * i, 0, d, 0.0) for i, d in enumerate(d_a)]
    return AgentResult(strategy, 0, history, rollouts=20 * (len(d_a) - 1), rollouts_to_success=success)


def test_tied_success_curves_are_drawn_at_their_values_and_named_as_ties():
    # fv, pb and none never succeed: their success fractions are 0 at every test
    results = {s: [_agent(s, [1.4, 1.2, 1.0])] for s in ("fv", "pb", "none")}
    results["her"] = [_agent("her", [1.4, 0.5, 0.05], success=40)]
    grid = rollout_grid([r for lst in results.values() for r in lst])

    fig = success_figure(results, grid, 0.1)
    lines = {line.get_label().split()[0]: line for line in fig.axes[0].get_lines()}
    for s in ("fv", "pb", "none"):
        assert np.array_equal(lines[s].get_ydata(), np.zeros(len(grid)))  # at 0, not nudged off it
    assert list(lines["her"].get_ydata()) == [0.0, 0.0, 1.0]
    styles = {(line.get_linestyle(), line.get_marker()) for line in lines.values()}
    assert len(styles) == 4  # told apart by dash pattern and marker
    assert fig.legends[0].get_title().get_text() == "fv, pb, none tie at 0"
    assert not any("apart" in t.get_text() for t in fig.axes[0].texts)
    _assert_legends_cover_no_label(fig)


def test_the_tie_note_names_each_group_of_equal_curves():
    one, rising = np.array([0.0, 0.5, 1.0]), np.array([0.0, 0.25, 0.5])
    assert tie_note({"fv": one, "pb": one.copy(), "none": rising}) == "fv, pb tie throughout"
    assert tie_note({"fv": one, "pb": rising}) == ""
    zero = np.zeros(3)
    assert tie_note({"a": zero, "b": one, "c": zero, "d": one}) == "a, c tie at 0; b, d tie throughout"


def test_equal_top_quartile_curves_stay_visible_and_the_threshold_is_labelled():
    # two strategies that never succeed and reach the same d_a: their curves coincide
    results = {s: [_agent(s, [1.4, 1.2, 1.0])] for s in ("pb", "none")}
    results["fv"] = [_agent("fv", [1.4, 0.5, 0.05], success=40)]
    grid = rollout_grid([r for lst in results.values() for r in lst])

    quartile = top_quartile_figure(results, grid, 0.1).axes[0]
    curves = [line for line in quartile.get_lines() if "threshold" not in line.get_label()]
    styles = {(line.get_linestyle(), line.get_marker()) for line in curves}
    assert len(styles) == len(curves) == 3
    assert all(line.get_markerfacecolor() == "none" for line in curves)  # hollow: one shows through another
    sizes = [line.get_markersize() for line in curves]
    assert sizes == sorted(sizes, reverse=True) and len(set(sizes)) == 3
    labels = [t.get_text() for t in quartile.get_legend().get_texts()]
    assert "success threshold d_a = 0.1" in labels
