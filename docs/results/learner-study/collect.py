"""Collect the learner study's runs into study.json and study.png (run: python collect.py RUN_DIR...).

Reads each run directory's config.json and every agent's metrics.jsonl (evaluations only), so it
works on finished and on still-running runs alike. A run already in study.json is replaced by the
one given under its name; the others stay (their run directories need not exist any more). Not part of the package: it documents how the
figure in learner-study.md was made.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

HERE = Path(__file__).resolve().parent
DDPG_KEYS = (
    "critic_layernorm",
    "n_step",
    "updates_per_transition",
    "scale_critic_action",
    "batch_size",
    "normalize_obs",
    "buffer_epochs",
    "buffer_size",
    "tau",
    "twin_critics",
    "target_noise",
    "policy_delay",
    "critic_hidden",
    "preact_penalty",
    "epsilon",
    "random_action_scale",
    "prioritized_alpha",
    "heads",
    "bootstrap_p",
    "actor_lr",
    "ucb",
    "actor_ucb",
    "prior_scale",
    "param_noise",
    "self_imitation",
    "critic_lr",
    "actor_hidden",
    "reset_every",
    "reset_updates",
    "reset_shrink",
    "novelty",
    "novelty_heads",
    "novelty_of",
    "novelty_cell",
    "novelty_updates_per_transition",
    "novelty_handoff",
    "goal_replay",
    "random_repeat",
    "hindsight_goals",
)


def collect(run: Path) -> dict:
    cfg = json.loads((run / "config.json").read_text())
    agents = []
    for adir in sorted((run / "agents").glob("*/*")):
        evals = [json.loads(x) for x in (adir / "metrics.jsonl").read_text().splitlines() if '"eval"' in x]
        done = adir / "done.json"
        agents.append(
            {
                "agent": f"{adir.parent.name}/{adir.name}",
                "evals": [[e["rollouts"], round(e["d_a"], 4)] for e in evals],
                "best_d_a": round(min(e["d_a"] for e in evals), 4) if evals else None,
                "rollouts_to_success": next((e["rollouts"] for e in evals if e["d_a"] < 0.1), None),
                "finished": done.exists(),
                "wall_s": round(json.loads(done.read_text())["wall_s"]) if done.exists() else None,
            }
        )
    return {
        "name": run.name,
        "seed": cfg["seed"],
        "strategies": cfg["strategies"],
        "ddpg": {k: cfg["ddpg"].get(k) for k in DDPG_KEYS},
        "agents": agents,
    }


def main(runs: list[str]) -> None:
    by_name = {r["name"]: r for r in json.loads((HERE / "study.json").read_text())}
    for r in runs:
        run = collect(Path(r))
        by_name[run["name"]] = run  # new runs go last, replaced ones keep their place
    study = list(by_name.values())
    (HERE / "study.json").write_text(json.dumps(study, indent=1) + "\n")
    cols = min(5, len(study))
    rows = -(-len(study) // cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(3.2 * cols, 3.1 * rows), sharey=True, squeeze=False, layout="constrained"
    )
    for ax in axes.flat[len(study) :]:
        ax.set_visible(False)
    for ax, run in zip(axes.flat, study, strict=False):
        for a in run["agents"]:
            xs, ys = zip(*a["evals"], strict=True) if a["evals"] else ((), ())
            ax.plot(xs, ys, marker=".", label=a["agent"])
        ax.axhline(0.1, color="k", lw=0.8, ls="--")
        ax.text(5, 0.12, "d_a = 0.1 (success)", fontsize=7)
        ax.set_title(run["name"], fontsize=8)
        ax.set_xlabel("training rollouts")
        ax.set_xlim(0, max(300, max((x for a in run["agents"] for x, _ in a["evals"]), default=0)))
        ax.grid(alpha=0.3)
    for row in axes:
        row[0].set_ylabel("d_a (mean final distance, 30 tests)")
    axes[0][0].set_ylim(0, 2.0)
    axes[0][0].legend(fontsize=7, loc="upper right")
    fig.savefig(HERE / "study.png", dpi=110)


if __name__ == "__main__":
    main(sys.argv[1:])
