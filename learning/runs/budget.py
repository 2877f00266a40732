"""How long a run may take, from its config alone, before it starts.

The estimate is an upper bound for fvrs's default learner on one core per worker: every agent
trains its whole rollout budget (no agent halts at success), each rollout is as long as the mean
of its uniform length (``(min + max) / 2`` steps), and each test runs every episode to its step
limit. Its two rates come from the committed seed-0 final runs on a 2-core VM (push ``easy``, two
workers): an unshaped agent that never succeeded (300 rollouts, 16 tests) took 320 s, an FV-RS agent
that succeeded at 40 rollouts (3 tests) 47 s; the two give about 5.3 ms per training transition
(both gradient steps of every head included) and 0.57 ms per test step.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from learning.runs.experiment_config import ExperimentConfig

SECONDS_PER_TRANSITION = 5.3e-3
SECONDS_PER_TEST_STEP = 0.57e-3
CONFIRM_ABOVE_S = 3600.0  # a new run estimated longer than this asks before it starts on a terminal


@dataclass(frozen=True)
class Budget:
    """A run's budget and the upper bound of its wall time (s)."""

    strategies: int
    agents: int
    rollouts: int
    workers: int
    transitions: int  # training transitions, all agents together, at most
    test_steps: int  # test steps, all agents together, at most
    seconds: float

    def line(self) -> str:
        """``3 strategies x 40 agents x up to 1500 rollouts on 2 workers: at most 335:47:43 (estimate)``."""
        return (
            f"{self.strategies} strategies x {self.agents} agents x up to {self.rollouts} rollouts on "
            f"{self.workers} worker(s): {self.transitions:,} training transitions and {self.test_steps:,} "
            f"test steps at most, about {clock(self.seconds)} at most on this learner (estimate)"
        )


def estimate(cfg: ExperimentConfig) -> Budget:
    """The budget of ``cfg`` and its upper-bound wall time (this module's docstring says how)."""
    tr, ev = cfg.train, cfg.eval
    runs = len(cfg.strategies) * cfg.agents
    per_rollout = (tr.min_rollout_steps + tr.max_rollout_steps) / 2
    tests = tr.rollouts // ev.every + (1 if ev.at_start else 0)
    transitions = int(runs * tr.rollouts * per_rollout)
    test_steps = runs * tests * ev.episodes * ev.max_steps
    workers = max(1, min(cfg.workers or os.cpu_count() or 1, runs))
    seconds = (transitions * SECONDS_PER_TRANSITION + test_steps * SECONDS_PER_TEST_STEP) / workers
    return Budget(len(cfg.strategies), cfg.agents, tr.rollouts, workers, transitions, test_steps, seconds)


def clock(seconds: float) -> str:
    """``h:mm:ss``."""
    s = int(round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"
