"""How much do a critic and its prior vary with the action? (python action_spread.py RUN_DIR [AGENTS])

For the first AGENTS (default 4) FV-RS agents of a heads run, loads the last checkpoint and, at 64
states drawn from head 0's replay buffer, evaluates head 0's critic at 64 uniform random actions:
prints the mean over states of the standard deviation over actions of the trained network's value
and, with ``--ddpg.prior-scale``, of the scaled prior's. Not part of the package: it documents
run AR's reading in learner-study.md.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

from learning.policy import load_agent


def main(run: Path, agents: int) -> None:
    torch.set_num_threads(1)
    rows = []
    for i in range(agents):
        head = load_agent(run, "fv", i).heads[0]
        idx = np.random.default_rng(1).integers(0, len(head.buffer), 64)
        obs = head.buffer.split(torch.from_numpy(head.buffer.sample_rows(idx)))[0]
        acts = torch.as_tensor(
            np.random.default_rng(2).uniform(-1, 1, (64, 64, head.act_dim)).astype(np.float32)
        )
        critic, trained, prior = head.critic, [], []
        with torch.no_grad():
            for o, a in zip(obs, acts * head.act_limit, strict=True):
                o = o.expand(len(a), -1)
                q = critic.net(torch.cat([o, a * critic.action_scale], -1)).squeeze(-1)
                trained.append(float(q.std()))
                if critic.prior_scale > 0:  # the scaled prior: the whole critic less its trained net
                    prior.append(float((critic(o, a) - q).std()))
        rows.append(
            f"{i:03d}: trained {np.mean(trained):.3f}" + (f", prior {np.mean(prior):.3f}" if prior else "")
        )
    print(f"{run.name}: " + "; ".join(rows))


if __name__ == "__main__":
    main(Path(sys.argv[1]), int(sys.argv[2]) if len(sys.argv) > 2 else 4)
