"""The report's sections on runs written without training: the learner as a table of the settings that
differ from the nearest preset (all of them folded), each strategy's row listing only the parameters
its potential uses, and the median over agents left undefined unless more than half succeeded, in
report.md and summary.json alike."""

from __future__ import annotations

import json

from report_helpers import finished_run

from learning.agents.ddpg_config import DDPGConfig
from learning.reports.report import _learner_lines, write_report
from learning.runs.experiment_config import ExperimentConfig


def _section(md: str, title: str) -> str:
    """The text of section ``## title`` of a report."""
    return md.split(f"## {title}\n", 1)[1].split("\n## ", 1)[0]


def _table(section: str) -> dict[str, list[str]]:
    """The rows of the first Markdown table of a section (not in a <details> block), by first cell."""
    shown = section.split("<details>", 1)[0]
    rows = [line.strip("|").split("|") for line in shown.splitlines() if line.startswith("| ")]
    return {cells[0].strip(): [c.strip() for c in cells[1:]] for cells in rows[1:]}


def test_the_learner_section_tables_only_the_settings_that_differ_from_the_preset(tmp_path):
    run = finished_run(
        tmp_path / "run", {"fv": [20, 40]}, ddpg=DDPGConfig(epsilon=0.5, actor_hidden=(128, 128))
    )
    write_report(run)
    learner = _section((run / "report.md").read_text(), "Learner")
    assert "`--preset ddpg` (standard DDPG" in learner
    assert _table(learner) == {"actor_hidden": ["128x128", "64x64"], "epsilon": ["0.5", "0.2"]}
    shown, folded = learner.split("<details>", 1)
    assert "tau" not in shown and "buffer_size" not in shown  # equal to the preset's: folded away
    assert "| tau | 0.005 |" in folded and "| epsilon | 0.5 |" in folded
    assert folded.count("\n| ") == 1 + len(DDPGConfig.__dataclass_fields__) - 1  # header + all but device
    assert "</details>" in folded


def test_the_learner_section_names_the_nearest_preset_and_an_unchanged_one():
    default = ExperimentConfig(task="push").with_task_defaults()
    lines = "\n".join(_learner_lines(default, "ddpg"))
    assert (
        "`--preset paper` (fvrs's default learner" in lines and "Every setting is --preset paper's." in lines
    )
    authors = ExperimentConfig(task="push", ddpg=DDPGConfig.authors(batch_size=64)).with_task_defaults()
    section = "\n".join(_learner_lines(authors, "ddpg"))
    assert "`--preset authors`" in section and _table(section) == {"batch_size": ["64", "32"]}


def test_a_panda_run_is_compared_with_the_preset_at_the_panda_defaults():
    panda = ExperimentConfig(task="panda-push", ddpg=DDPGConfig()).with_task_defaults()
    assert panda.ddpg.normalize_obs and panda.ddpg.scale_critic_action
    lines = "\n".join(_learner_lines(panda, "ddpg"))
    assert "`--preset ddpg`" in lines and "Panda tasks' normalize_obs and scale_critic_action on" in lines
    assert "Every setting is --preset ddpg's." in lines  # the Panda defaults are not differences


def test_a_ppo_run_is_compared_with_the_ppo_defaults():
    ppo = ExperimentConfig(task="push", algo="ppo").with_task_defaults()
    ppo.ppo.clip = 0.2
    section = "\n".join(_learner_lines(ppo, "ppo"))
    assert "PPO on cpu, compared with the defaults" in section and _table(section) == {"clip": ["0.2", "0.1"]}


def test_a_strategy_row_lists_only_the_parameters_its_potential_uses(tmp_path):
    run = finished_run(
        tmp_path / "run",
        {
            "fv": [20, 40],
            "pb[potential=dist]": [None, None],
            "fv[potential=dist]": [None, 60],
            "pb": [None, 40],
        },
    )
    write_report(run)
    shaping = _section((run / "report.md").read_text(), "Shaping")
    rows = _table(shaping)
    # reward, potential, sigma, K, gamma~, plan index weight
    assert rows["fv"] == ["FV-RS", "gauss", "0.2", "-", "-", "(k+1)/L"]
    assert rows["pb"] == ["PB-RS", "gauss", "0.2", "50", "0.9", "(k+1)/L"]
    assert rows["pb[potential=dist]"] == ["PB-RS", "dist", "-", "50", "0.9", "-"]
    assert rows["fv[potential=dist]"] == ["FV-RS", "dist", "-", "-", "-", "-"]
    assert "dist: Phi(s) = -|object(s) - object at the plan's last state|" in shaping


def test_the_median_of_one_successful_agent_in_two_is_undefined_in_report_and_summary(tmp_path):
    run = finished_run(tmp_path / "run", {"fv": [30, None], "pb": [30, 50], "none": [None, None]}, every=10)
    write_report(run)
    md = (run / "report.md").read_text()
    rows = _table(_section(md, "Rollouts to consistent success"))
    # agents, successful, fraction, 25 %, median, 75 %, ...
    assert rows["fv"][:6] == ["2", "1", "0.50", "30", "-", "-"]
    assert rows["pb"][:6] == ["2", "2", "1.00", "30", "30", "50"]  # the lower of the two middle agents'
    assert rows["none"][:6] == ["2", "0", "0.00", "-", "-", "-"]
    assert "is - unless more than half succeeded" in md
    summary = json.loads((run / "summary.json").read_text())
    fv, pb = summary["strategies"]["fv"], summary["strategies"]["pb"]
    assert (fv["q25"], fv["median"], fv["q75"]) == (30, None, None)
    assert (pb["q25"], pb["median"], pb["q75"]) == (30, 30, 50)
    assert fv["rollouts_to_success"] == [30, None] and fv["successful"] == 1
    assert (
        "the median" in summary["quartiles"]
        and "null unless more than half succeeded" in summary["quartiles"]
    )


def test_the_comparison_report_counts_invocations_and_leaves_an_even_split_median_out(
    tmp_path,
):
    from learning.reports.peers import MethodRecord, write_comparison
    from learning.reports.results import AgentResult
    from learning.runs.evaluation import EvalRecord

    tested = [EvalRecord(0, 0, 1.0, 0.0)]
    agents = [AgentResult("fv", i, tested, 100, rollouts_to_success=h) for i, h in enumerate((30, None))]
    about = {
        "task": "push",
        "example": "easy",
        "scene": "",
        "command": "fvrs bench peers",
        "wall_s": 12.0,
        "invocations": "over 2 invocation(s)",
        "protocol": {
            "every": 10, "episodes": 2, "max_steps": 30, "success_distance": 0.1,
            "min_rollout_steps": 1, "max_rollout_steps": 30, "seed": 0,
        },
    }  # fmt: skip
    write_comparison(tmp_path / "a", {"fvrs DDPG fv": MethodRecord(agents, 100)}, about)
    md = (tmp_path / "a" / "report.md").read_text()
    assert "12 s wall time over 2 invocation(s)." in md and "| 30 / - / - |" in md
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["methods"]["fvrs DDPG fv"]["median"] is None and "the median" in summary["quartiles"]
    older = {k: v for k, v in about.items() if k != "invocations"} | {"sessions": "over 1 invocation(s)"}
    write_comparison(tmp_path / "b", {"fvrs DDPG fv": MethodRecord(agents, 100)}, older)
    assert "12 s wall time over 1 invocation(s)." in (tmp_path / "b" / "report.md").read_text()
