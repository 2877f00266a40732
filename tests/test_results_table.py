"""The README's results table is the one tools/results_table.py makes from the committed final runs."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("results_table", ROOT / "tools" / "results_table.py")
assert _spec and _spec.loader
results_table = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(results_table)


def test_the_readme_table_is_made_from_the_committed_summaries():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    made = results_table.table([results_table.RESULTS / name for name in results_table.RUNS])
    assert results_table.block(readme) == made, "run `python tools/results_table.py --write README.md`"


def test_the_script_prints_the_table_and_writes_it_between_the_markers(tmp_path):
    printed = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "results_table.py")], capture_output=True, text=True, check=True
    ).stdout
    assert printed.strip() == results_table.table([results_table.RESULTS / n for n in results_table.RUNS])
    page = tmp_path / "page.md"
    page.write_text(f"before\n{results_table.START}\nstale\n{results_table.END}\nafter\n")
    results_table.main(["--write", str(page)])
    assert (
        page.read_text() == f"before\n{results_table.START}\n{printed.strip()}\n{results_table.END}\nafter\n"
    )


def _run_dir(tmp_path: Path, strategies: dict, ddpg: dict, seed: int = 0) -> Path:
    run = tmp_path / "run"
    run.mkdir()
    summary = {
        "task": "push",
        "example": "easy",
        "rollout_budget": 300,
        "wall_s": 1800.0,
        "strategies": strategies,
    }
    (run / "summary.json").write_text(json.dumps(summary))
    (run / "config.json").write_text(json.dumps({"seed": seed, "ddpg": ddpg}))
    return run


def _strategy(successes: list[int | None], q25=None, median=None, q75=None) -> dict:
    return {
        "agents": len(successes),
        "rollouts_to_success": successes,
        "q25": q25,
        "median": median,
        "q75": q75,
    }


def test_a_row_counts_successful_agents_and_gives_their_quartiles(tmp_path):
    run = _run_dir(
        tmp_path,
        {
            "fv": _strategy([40, 60, 20, 80], 40.0, 60.0, 60.0),
            "pb": _strategy([None, 120, None, None], 120.0, None, None),
            "none": _strategy([None] * 4),
        },
        {"heads": 1, "critic_layernorm": False},
        seed=3,
    )
    row = results_table.row(run)
    assert row == (
        "| push `easy` | standard DDPG, seed 3 | 4 x 300 | 4 of 4 (40 / 60 / 60) | 1 of 4 (120 / - / -) | 0 of 4 | 30 min |"
    )


def test_the_default_learner_is_named_so_and_an_old_config_without_its_fields_is_not(tmp_path):
    from learning.agents.ddpg_config import DDPGConfig

    paper = DDPGConfig.paper()
    ddpg = {k: getattr(paper, k) for k in ("heads", "bootstrap_p", "updates_per_transition", "goal_replay")}
    assert results_table._learner({**ddpg, "critic_layernorm": paper.critic_layernorm}) == "default"
    # A config.json written before heads existed ran one actor-critic.
    assert results_table._learner({"critic_layernorm": False}) == "standard DDPG"
    assert results_table._learner({**ddpg, "critic_layernorm": True, "goal_replay": 0.0}).startswith(
        "3 heads"
    )
