"""Cost of one DDPG gradient step per critic size and batch, measured in one process (run: python
update_cost.py). The LayerNorm critic with 3-step targets of the study, on random transitions;
printed: the best of 5 repetitions of 100 updates and the ratio to the default 2 x 64 critic at
batch 256. Not part of the package: it documents the cost figures in learner-study.md.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from learning.ddpg import DDPG
from learning.ddpg_config import DDPGConfig

CONFIGS = {
    "2x64 b256": {"critic_hidden": (64, 64)},
    "2x128 b256": {"critic_hidden": (128, 128)},
    "3x128 b256": {"critic_hidden": (128, 128, 128)},
    "2x256 b256": {"critic_hidden": (256, 256)},
    "2x256 b128": {"critic_hidden": (256, 256), "batch_size": 128},
    "2x256 b64": {"critic_hidden": (256, 256), "batch_size": 64},
}


def main() -> None:
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    rollout = {
        "obs": rng.normal(size=(2000, 10)).astype(np.float32),
        "actions": rng.uniform(-0.1, 0.1, (2000, 3)).astype(np.float32),
        "rewards": rng.random(2000).astype(np.float32),
        "next_obs": rng.normal(size=(2000, 10)).astype(np.float32),
        "terminated": np.zeros(2000, np.float32),
    }
    agents = {}
    for name, kw in CONFIGS.items():
        cfg = DDPGConfig(critic_layernorm=True, n_step=3, learning_starts=256, **kw)
        agents[name] = DDPG(10, 3, 0.1, cfg, rng=np.random.default_rng(0))
        agents[name].observe_rollout(rollout)
    best = {name: float("inf") for name in CONFIGS}
    for _ in range(5):  # interleaved, so that a change of load hits every configuration alike
        for name, agent in agents.items():
            t = time.perf_counter()
            agent.update(100)
            best[name] = min(best[name], (time.perf_counter() - t) / 100)
    for name, s in best.items():
        print(f"{name}: {1000 * s:.2f} ms per update, {s / best['2x64 b256']:.2f} x the 2 x 64 critic")


if __name__ == "__main__":
    main()
