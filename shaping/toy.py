"""The discrete toy example of paper Sec. 5.1 (Fig. 1): why FV-RS propagates shaping that PB-RS cancels.

**Setup.** A chain of ``n_states`` cells 0..n-1 with walls at both ends (moving into
a wall leaves the state unchanged). The agent starts in the middle cell; the flag
stands at ``finish`` (default: one cell from the right wall, so that a rollout to
the right steps onto the flag's cell and past it). Actions: ``left``, ``right`` and
``grab``; ``grab`` never changes the state. gamma = gamma~ = 0.7.

**Rewards** (of a transition s -a-> s'):

- none: R = 1 if a = grab and s' = finish, else 0 (grabbing the flag; it can be
  grabbed again on every step, so the optimal final volume is {finish});
- pb: R + gamma~ Phi(s') - Phi(s), Phi(finish) = 0.5, 0 elsewhere;
- fv: 1 if s' = finish and a = grab, 0.5 if s' = finish and a != grab, 0 else.

**Data.** Two rollouts of ``episode_steps`` steps from the start: one always
``right``, one always ``left`` (default 4 steps: with 7 cells the right rollout goes
3 -> 4 -> 5 (finish) -> 6 -> 6, the left one 3 -> 2 -> 1 -> 0 -> 0).

**Q-evaluation** of pi(s) = right from that data only: tabular fitted Q evaluation,
Q(s, a) <- r + gamma Q(s', right) for every recorded (s, a, r, s'), iterated to its
fixed point. Episode ends are time limits, not terminal states, so the last
transition still bootstraps. (s, a) pairs absent from the data keep their initial
value 0 and enter targets as 0: with no data the critic has no information, which
is what the paper's Fig. 1c shows for unvisited pairs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from shaping.theory import FiniteMDP

ACTIONS: tuple[str, ...] = ("left", "right", "grab")
SHAPINGS: tuple[str, ...] = ("none", "pb", "fv")
LEFT, RIGHT, GRAB = 0, 1, 2


@dataclass(frozen=True)
class ToyConfig:
    """The toy chain: its size, the flag's cell, the rollout length, the discounts and shaping values."""

    n_states: int = 7  # cells of the chain
    finish: int | None = None  # the flag's cell; None: n_states - 2
    start: int | None = None  # the start cell; None: the middle, n_states // 2
    episode_steps: int = 4  # steps of each of the two rollouts
    gamma: float = 0.7  # gamma = gamma~ of the paper
    phi_finish: float = 0.5  # PB-RS potential at finish
    fv_finish: float = 0.5  # FV-RS reward for being at finish without grabbing
    fqe_iterations: int = 1000  # sweeps of fitted Q evaluation (converges long before at gamma 0.7)

    @property
    def start_cell(self) -> int:
        return self.n_states // 2 if self.start is None else self.start

    @property
    def finish_cell(self) -> int:
        return self.n_states - 2 if self.finish is None else self.finish

    def validate(self) -> ToyConfig:
        """Raise ValueError naming the field unless the configuration describes a usable chain."""
        if self.n_states < 3:
            raise ValueError(f"n_states must be at least 3, got {self.n_states}")
        for name, v in (("start", self.start_cell), ("finish", self.finish_cell)):
            if not 0 <= v < self.n_states:
                raise ValueError(f"{name} cell {v} lies outside the chain 0..{self.n_states - 1}")
        if self.start_cell == self.finish_cell:
            raise ValueError("start and finish must be different cells")
        if self.episode_steps < 1:
            raise ValueError(f"episode_steps must be at least 1, got {self.episode_steps}")
        if not 0.0 <= self.gamma < 1.0:
            raise ValueError(f"gamma must lie in [0, 1), got {self.gamma}")
        if not self.fv_finish < 1.0:
            raise ValueError(f"fv_finish must be below 1 (Theorem 4.1), got {self.fv_finish}")
        return self


def transitions(cfg: ToyConfig) -> np.ndarray:
    """Deterministic next state ``nxt[s, a]`` of the chain."""
    n = cfg.n_states
    s = np.arange(n)
    return np.stack([np.maximum(s - 1, 0), np.minimum(s + 1, n - 1), s], axis=1)


def reward_tables(cfg: ToyConfig) -> dict[str, np.ndarray]:
    """R(s, a) = R(s, a, nxt(s, a)) for each shaping, arrays (n_states, 3)."""
    cfg.validate()
    nxt = transitions(cfg)
    f = cfg.finish_cell
    s = np.arange(cfg.n_states)[:, None]
    a = np.arange(len(ACTIONS))[None, :]
    at_finish = nxt == f
    sparse = (at_finish & (a == GRAB)).astype(np.float64)
    phi = np.where(np.arange(cfg.n_states) == f, cfg.phi_finish, 0.0)
    pb = sparse + cfg.gamma * phi[nxt] - phi[s]
    fv = np.where(at_finish, np.where(a == GRAB, 1.0, cfg.fv_finish), 0.0)
    return {"none": sparse, "pb": pb, "fv": fv}


def rollouts(cfg: ToyConfig) -> list[tuple[int, int, int]]:
    """The recorded (s, a, s') of the two rollouts: always right, then always left."""
    nxt = transitions(cfg)
    data = []
    for action in (RIGHT, LEFT):
        s = cfg.start_cell
        for _ in range(cfg.episode_steps):
            data.append((s, action, int(nxt[s, action])))
            s = int(nxt[s, action])
    return data


def evaluate_right_policy(cfg: ToyConfig, rewards: np.ndarray) -> np.ndarray:
    """Q^pi for pi(s) = right, fitted on the two rollouts only (see the module docstring), (n_states, 3)."""
    data = rollouts(cfg)
    seen = sorted(set(data))
    Q = np.zeros((cfg.n_states, len(ACTIONS)))
    for _ in range(cfg.fqe_iterations):
        new = Q.copy()
        for s, a, s2 in seen:
            new[s, a] = rewards[s, a] + cfg.gamma * Q[s2, RIGHT]
        if np.max(np.abs(new - Q)) < 1e-15:
            Q = new
            break
        Q = new
    return Q


def toy_mdp(cfg: ToyConfig, shaping: str) -> FiniteMDP:
    """The toy chain as a finite MDP with the reward of ``shaping``, for value iteration."""
    n, A = cfg.n_states, len(ACTIONS)
    nxt = transitions(cfg)
    T = np.zeros((n, A, n))
    T[np.arange(n)[:, None], np.arange(A)[None, :], nxt] = 1.0
    R = np.zeros((n, A, n))
    R[np.arange(n)[:, None], np.arange(A)[None, :], nxt] = reward_tables(cfg)[shaping]
    start = np.zeros(n)
    start[cfg.start_cell] = 1.0
    return FiniteMDP(T, R, cfg.gamma, start)


def toy_tables(cfg: ToyConfig | None = None) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """(rewards, q): the reward tables and the fitted Q tables of pi = right, by shaping, arrays (n_states, 3)."""
    cfg = (cfg or ToyConfig()).validate()
    rewards = reward_tables(cfg)
    return rewards, {k: evaluate_right_policy(cfg, r) for k, r in rewards.items()}


def toy_results(cfg: ToyConfig | None = None) -> dict[str, Any]:
    """JSON-ready results: ``rewards`` and ``q`` as [shaping][state][action] -> float, plus config and data."""
    cfg = (cfg or ToyConfig()).validate()
    rewards, q = toy_tables(cfg)

    def nest(tables: dict[str, np.ndarray]) -> dict[str, dict[str, dict[str, float]]]:
        return {
            k: {str(s): {a: float(t[s, i]) for i, a in enumerate(ACTIONS)} for s in range(cfg.n_states)}
            for k, t in tables.items()
        }

    return {
        "config": {
            "n_states": cfg.n_states,
            "start": cfg.start_cell,
            "finish": cfg.finish_cell,
            "episode_steps": cfg.episode_steps,
            "gamma": cfg.gamma,
        },
        "data": [{"s": s, "a": ACTIONS[a], "s_next": s2} for s, a, s2 in rollouts(cfg)],
        "rewards": nest(rewards),
        "q": nest(q),
    }
