"""Every algorithm's checkpoint continues training exactly where the saved agent would have."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import torch
from point_env import PointReachEnv, PointReachGoalEnv

from learning.agents.ddpg import DDPG
from learning.agents.ddpg_config import DDPGConfig
from learning.agents.heads import HeadsDDPG
from learning.agents.her import GoalInObservation, HindsightDDPG
from learning.agents.ppo import PPO
from learning.agents.ppo_config import PPOConfig
from learning.runs import checkpoint
from learning.runs.training import collect_rollout

torch.set_num_threads(1)

SMALL = {"learning_starts": 8, "batch_size": 8, "buffer_size": 500}
HER_K = 2


def _goal_env() -> GoalInObservation:
    return GoalInObservation(PointReachGoalEnv())


def _her(cfg: DDPGConfig, rng: np.random.Generator) -> Any:
    env = _goal_env()
    dim = int(env.observation_space.shape[0])
    if cfg.heads > 1:
        return HeadsDDPG(dim, 3, 0.1, cfg, rng=rng, her=(env.columns, HER_K))
    return HindsightDDPG(dim, 3, 0.1, env.columns, HER_K, cfg, rng=rng)


def _ddpg(cfg: DDPGConfig, rng: np.random.Generator) -> Any:
    return HeadsDDPG(3, 3, 0.1, cfg, rng=rng) if cfg.heads > 1 else DDPG(3, 3, 0.1, cfg, rng=rng)


# name: (agent of a seed, env)
ALGORITHMS: dict[str, tuple[Callable[[np.random.Generator], Any], Callable[[], Any]]] = {
    "ddpg": (lambda rng: _ddpg(DDPGConfig(**SMALL), rng), PointReachEnv),
    "ddpg-normalized": (lambda rng: _ddpg(DDPGConfig(normalize_obs=True, **SMALL), rng), PointReachEnv),
    "paper-heads": (lambda rng: _ddpg(DDPGConfig.paper(**SMALL), rng), PointReachEnv),
    "authors": (
        lambda rng: _ddpg(DDPGConfig.authors(actor_hidden=(16, 8), critic_hidden=(16, 8), **SMALL), rng),
        PointReachEnv,
    ),
    "her": (lambda rng: _her(DDPGConfig(**SMALL), rng), _goal_env),
    "her-paper-heads": (lambda rng: _her(DDPGConfig.paper(**SMALL), rng), _goal_env),
    "ppo": (
        lambda rng: PPO(3, 3, 0.1, PPOConfig(steps_per_update=20, minibatch_size=8, epochs=2), rng=rng),
        PointReachEnv,
    ),
}


def _train_and_act(agent: Any, env: Any, rollouts: int) -> np.ndarray:
    """Train on ``rollouts`` rollouts of 15 steps; the deterministic action at the start after each."""
    acts = []
    for _ in range(rollouts):
        r = collect_rollout(env, agent, 15)
        agent.observe_rollout(r)
        agent.update(len(r["rewards"]))
        acts.append(agent.act(np.zeros(env.observation_space.shape, np.float32)))
    return np.array(acts)


@pytest.mark.parametrize("name", list(ALGORITHMS))
def test_a_checkpoint_round_trip_continues_identically(tmp_path, name):
    make, make_env = ALGORITHMS[name]
    torch.manual_seed(1)
    a, env = make(np.random.default_rng(1)), make_env()
    env.reset(seed=3)
    _train_and_act(a, env, 3)
    assert a.updates >= 1  # it has trained before the checkpoint
    checkpoint.save(tmp_path / "ck.pt", {"algo": a.state_dict(), "loop": {}})
    env_state = env.unwrapped.np_random.bit_generator.state
    ref = _train_and_act(a, env, 3)

    torch.manual_seed(99)  # other initial weights and generator: everything must come from the checkpoint
    b = make(np.random.default_rng(99))
    b.load_state_dict(checkpoint.load(tmp_path / "ck.pt")["algo"])
    env.unwrapped.np_random.bit_generator.state = env_state
    np.testing.assert_array_equal(_train_and_act(b, env, 3), ref)
    assert getattr(b, "gradient_steps", 0) == getattr(a, "gradient_steps", 0)
    for opt_a, opt_b in zip(getattr(a, "optimizers", []), getattr(b, "optimizers", []), strict=True):
        for sa, sb in zip(
            opt_a.state_dict()["state"].values(), opt_b.state_dict()["state"].values(), strict=True
        ):
            assert sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)
