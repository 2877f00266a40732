"""How often each agent's training rollouts reached the goal region (run: python goal_visits.py RUN_DIR...).

For every FV-RS agent of the runs, the transitions of its replay buffer (replay.npy; it holds all
of them, the buffer of 100,000 rows is never full within 300 rollouts) are split by where the
object is after the transition: in the goal region (within the task's 0.1 of the goal, in the
plane: the box rests on the table), near it (0.1-0.3), or elsewhere. Printed per agent: the
counts, the closest approach, the agent's best d_a, the training rollouts that reached the goal
(sparse return > 0 in metrics.jsonl) and the first of them, and, from its critic (checkpoint.pt), the mean
Q(s, a) and TD error |Q - y| on each group (y = r + discount * Q'(s', pi'(s')), the n-step target
as stored). Not part of the package: it documents the table "Goal visits" in learner-study.md.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch

from learning import checkpoint
from learning.ddpg import DDPG
from learning.experiment_config import read_run_config
from planning.plan import Plan

BUDGET = 300  # the summary line counts goal visits and successes within the budget of rollouts


def main(runs: list[str]) -> None:
    torch.set_num_threads(1)
    agents = visited = successful = successful_unvisited = 0
    for name in runs:
        run = Path(name)
        plan = Plan.load(run / "plan.npz")
        goal = np.asarray(plan.scene.goal_position, dtype=np.float64)[:2]
        tol = plan.scene.goal_tolerance
        config = read_run_config(run).ddpg
        for agent_dir in sorted(run.glob("agents/fv/*")):
            ck = checkpoint.load(agent_dir / "checkpoint.pt")["algo"]
            obs_dim = next(iter(ck["actor"].values())).shape[1]
            buf = np.load(agent_dir / "replay.npy", mmap_mode="r")
            rows = np.asarray(buf[: int(ck["buffer"]["size"])])
            width = rows.shape[1]
            act_dim = width - 2 * obs_dim - 2
            agent = DDPG(obs_dim, act_dim, 0.1, config, rng=np.random.default_rng(0))
            agent.load_state_dict({**ck, "buffer": {"pos": 0, "size": 0}})
            s, a = rows[:, :obs_dim], rows[:, obs_dim : obs_dim + act_dim]
            r, s2, disc = rows[:, obs_dim + act_dim], rows[:, obs_dim + act_dim + 1 : -1], rows[:, -1]
            dist = np.linalg.norm(s2[:, 3:5] - goal, axis=1)

            def tensor(x: np.ndarray) -> torch.Tensor:
                return torch.as_tensor(np.ascontiguousarray(x), dtype=torch.float32)

            with torch.no_grad():
                q = agent.critic(agent._norm(tensor(s)), tensor(a)).squeeze(-1).numpy()
                n2 = agent._norm(tensor(s2))
                y = r + disc * agent.critic_target(n2, agent.actor_target(n2)).squeeze(-1).numpy()
            metrics = [json.loads(line) for line in (agent_dir / "metrics.jsonl").read_text().splitlines()]
            best = min(m["d_a"] for m in metrics if m.get("type") == "eval")
            visits = [m["rollouts"] for m in metrics if m.get("type") == "rollout" and m["sparse_return"] > 0]
            success = any(
                m["d_a"] < tol for m in metrics if m.get("type") == "eval" and m["rollouts"] <= BUDGET
            )
            agents += 1
            visited += bool(visits) and visits[0] <= BUDGET
            successful += success
            successful_unvisited += success and not (visits and visits[0] <= BUDGET)
            groups = {"goal": dist < tol, "near": (dist >= tol) & (dist < 0.3), "rest": dist >= 0.3}
            parts = [
                f"{g} {int(m.sum())} (Q {q[m].mean():.2f}, |td| {np.abs(q[m] - y[m]).mean():.3f})"
                if m.any()
                else f"{g} 0"
                for g, m in groups.items()
            ]
            print(
                f"{agent_dir.relative_to(run.parent)}: {len(rows)} transitions, closest {dist.min():.3f}, "
                f"best d_a {best:.3f}; rollouts that reached the goal {len(visits)}"
                f" (first {visits[0] if visits else '-'}); " + "; ".join(parts)
            )
    print(
        f"{agents} agents: {visited} pushed the box into the goal region in training, {successful} became "
        f"consistently successful ({successful_unvisited} of them without a goal visit in training)"
    )


if __name__ == "__main__":
    main(sys.argv[1:])
