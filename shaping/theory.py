"""The paper's theory as checks: Theorem 4.1's reward conditions, the discount bounds, finite MDPs.

- :func:`check_fv_conditions`: do sampled rewards meet Theorem 4.1 (R~ = 1 in B,
  R~ <= Delta < 1 outside)? Reports Delta, the largest reward seen outside B.
- :func:`discount_lower_bound` (Corollary 4.1.1) and :func:`stepwise_discount_lower_bound`
  (appendix A.6): gamma~ must exceed Delta^(1/(t0-1)) or Delta^(1/(w-1)).
- :func:`fv_plan_summary`: Delta of the Gaussian FV-RS reward of a plan and the
  discount bound with t0 = L.
- :class:`FiniteMDP`, :func:`value_iteration`, :func:`final_volume`,
  :func:`optimal_final_volume`, :func:`check_compatible`: Definitions 4.1 and 4.2 on
  finite MDPs.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.sparse.csgraph import connected_components

from planning.plan import Plan
from shaping.rewards import sigma_value
from sim.layout import OBJ_POS

logger = logging.getLogger(__name__)


# -- Theorem 4.1 on samples ------------------------------------------------------
@dataclass(frozen=True)
class FvConditions:
    """Result of checking Theorem 4.1's conditions on sampled rewards.

    ``delta`` is the largest shaped reward seen outside B (``-inf`` if no sample lay
    outside); ``holds`` is true when every reward in B is exactly 1 and ``delta < 1``.
    """

    holds: bool
    delta: float
    n_inside: int
    n_outside: int
    min_inside: float
    max_inside: float

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def check_fv_conditions(rewards: np.ndarray, in_goal: np.ndarray) -> FvConditions:
    """Check R~ = 1 for the transitions whose s' lies in B and R~ <= Delta < 1 for the others."""
    r = np.asarray(rewards, dtype=np.float64).ravel()
    g = np.asarray(in_goal, dtype=bool).ravel()
    if r.shape != g.shape:
        raise ValueError(f"rewards and in_goal differ in length: {r.shape} vs {g.shape}")
    inside, outside = r[g], r[~g]
    delta = float(outside.max()) if outside.size else -math.inf
    lo = float(inside.min()) if inside.size else math.nan
    hi = float(inside.max()) if inside.size else math.nan
    holds = bool(np.all(inside == 1.0) and delta < 1.0)
    return FvConditions(holds, delta, int(inside.size), int(outside.size), lo, hi)


def discount_lower_bound(delta: float, t0: int) -> float:
    """Corollary 4.1.1: gamma~ > Delta^(1/(t0-1)) makes M~ compatible with M.

    ``t0`` is the number of steps the optimal policy of M needs to reach its final
    volume; t0 = 1 (the goal is reached on the first step) bounds nothing (0). A
    Delta <= 0 also bounds nothing: the agent never gains by staying outside B.
    """
    return _power_bound(delta, t0, "t0")


def stepwise_discount_lower_bound(delta: float, w: int) -> float:
    """Appendix A.6: with a step-wise reward of step height Delta and step width w, gamma~ > Delta^(1/(w-1))."""
    return _power_bound(delta, w, "w")


def _power_bound(delta: float, n: int, name: str) -> float:
    if int(n) != n or n < 1:
        raise ValueError(f"{name} must be a positive integer, got {n}")
    if not delta < 1.0:
        raise ValueError(f"Delta must be below 1 (Theorem 4.1), got {delta}")
    if delta <= 0.0 or n == 1:
        return 0.0
    return float(delta ** (1.0 / (n - 1)))


def fv_plan_summary(
    plan: Plan, sigma: float | None = None, index_convention: str = "paper"
) -> dict[str, Any]:
    """Delta of the Gaussian FV-RS reward of ``plan`` and the discount bound of Corollary 4.1.1 with t0 = L.

    ``sigma`` (m): the potential's width; ``None`` takes the task's (``shaping.rewards.default_sigma``).

    Outside B, R~ = Phi_FV(s) = 1/2 (k+c)/L exp(-d(s, p_k)^2 / (2 sigma^2)) with k = k(s)
    (c = 1 for the paper's convention, 0 for the authors'). d includes the object
    position, and an s outside B has its object at least max(0, tol - r_k) from p_k's
    object, where r_k is the distance of p_k's object to the goal centre. Hence

        Delta = max_k 1/2 (k+c)/L exp(-max(0, tol - r_k)^2 / (2 sigma^2)),

    an upper bound of Phi_FV outside B that is attained (at s = p_k) when the
    maximising k is a plan state outside B, and otherwise approached only if p_k stays
    the nearest plan point up to B's boundary. For plans that enter B in their last
    steps it is close to 1/2 (k_last + c)/L; it never exceeds 1/2, so Theorem 4.1
    always holds. Also returned: ``delta_at_plan_states``, 1/2 (k+c)/L of the last plan
    state outside B (a value R~ certainly takes outside B), and the bounds
    ``gamma_lower_bound`` (t0 = L, the plan's length taken as the time to reach B)
    and ``gamma_lower_bound_at_plan_states``.
    """
    sigma = sigma_value(sigma, plan.task)
    c = {"paper": 1.0, "authors": 0.0}[index_convention]
    L = len(plan)
    scene = plan.scene
    r = np.linalg.norm(plan.states[:, OBJ_POS] - np.asarray(scene.goal_position), axis=1)
    gap = np.maximum(0.0, scene.goal_tolerance - r)
    factor = 0.5 * (np.arange(L) + c) / L
    bound = factor * np.exp(-(gap**2) / (2 * sigma**2))
    k_sup = int(np.argmax(bound))
    delta = float(bound[k_sup])
    outside = np.flatnonzero(r >= scene.goal_tolerance)
    k_out = int(outside[-1]) if outside.size else None
    delta_plan = float(factor[k_out]) if k_out is not None else 0.0
    summary = {
        "L": L,
        "sigma": float(sigma),
        "index_convention": index_convention,
        "delta": delta,
        "delta_index": k_sup,
        "delta_attained": bool(r[k_sup] >= scene.goal_tolerance),
        "delta_at_plan_states": delta_plan,
        "last_index_outside_goal": k_out,
        "first_index_inside_goal": int(np.flatnonzero(r < scene.goal_tolerance)[0]),
        "t0": L,
        "gamma_lower_bound": discount_lower_bound(delta, L),
        "gamma_lower_bound_at_plan_states": discount_lower_bound(delta_plan, L),
    }
    logger.info("FV-RS plan summary: %s", summary)
    return summary


# -- finite MDPs --------------------------------------------------------------
@dataclass
class FiniteMDP:
    """A finite MDP <S, A, T, gamma, R> with start distribution ``start``.

    ``T[s, a, s']`` are transition probabilities (each T[s, a] sums to 1),
    ``R[s, a, s']`` rewards, ``start[s]`` the initial-state distribution p_0.
    """

    T: np.ndarray
    R: np.ndarray
    gamma: float
    start: np.ndarray

    def __post_init__(self) -> None:
        self.T = np.asarray(self.T, dtype=np.float64)
        self.R = np.asarray(self.R, dtype=np.float64)
        self.start = np.asarray(self.start, dtype=np.float64)
        S, A, S2 = self.T.shape
        if S != S2 or self.R.shape != self.T.shape or self.start.shape != (S,):
            raise ValueError(
                f"T {self.T.shape}, R {self.R.shape} and start {self.start.shape} do not fit (S, A, S)"
            )
        if not np.allclose(self.T.sum(axis=2), 1.0) or (self.T < 0).any():
            raise ValueError("each T[s, a, :] must be a probability distribution")
        if not np.isclose(self.start.sum(), 1.0):
            raise ValueError("start must be a probability distribution")
        if not 0.0 <= self.gamma < 1.0:
            raise ValueError(f"gamma must lie in [0, 1), got {self.gamma}")

    @property
    def n_states(self) -> int:
        return self.T.shape[0]

    @property
    def n_actions(self) -> int:
        return self.T.shape[1]

    def with_reward(self, R: np.ndarray, gamma: float | None = None) -> FiniteMDP:
        """The MDP with the same dynamics and start, and reward ``R`` (and discount ``gamma``): M~."""
        return FiniteMDP(self.T, R, self.gamma if gamma is None else gamma, self.start)


@dataclass(frozen=True)
class ValueIterationResult:
    """Optimal values V*(s), Q*(s, a), a greedy optimal policy (first best action) and the iterations used."""

    V: np.ndarray
    Q: np.ndarray
    policy: np.ndarray
    iterations: int


def value_iteration(
    mdp: FiniteMDP, tol: float = 1e-12, max_iterations: int = 100_000
) -> ValueIterationResult:
    """Q*(s, a) = sum_s' T(s'|s, a) [R(s, a, s') + gamma max_a' Q*(s', a')], iterated to ``tol`` (sup norm).

    Ties between optimal actions (within 1e-9 of the best) go to the lowest action
    index, so the greedy policy is deterministic and reproducible.
    """
    expected_r = np.einsum("ijk,ijk->ij", mdp.T, mdp.R)
    V = np.zeros(mdp.n_states)
    iterations = 0
    for iterations in range(1, max_iterations + 1):  # noqa: B007 (the count is reported)
        Q = expected_r + mdp.gamma * mdp.T @ V
        V_new = Q.max(axis=1)
        if np.max(np.abs(V_new - V)) < tol:
            V = V_new
            break
        V = V_new
    else:
        logger.warning("value iteration did not converge to %g in %d iterations", tol, max_iterations)
    Q = expected_r + mdp.gamma * mdp.T @ V
    best = Q >= Q.max(axis=1, keepdims=True) - 1e-9
    return ValueIterationResult(V, Q, np.argmax(best, axis=1), iterations)


def final_volume(mdp: FiniteMDP, policy: np.ndarray) -> frozenset[int]:
    """The states the MDP keeps returning to under ``policy`` from the start distribution.

    ``policy`` is a deterministic policy (S,) of action indices or a stochastic one
    (S, A). In a finite Markov chain the state lies, with probability 1 in the limit,
    in the union of the closed communicating (recurrent) classes reachable from the
    start; that union is the smallest set with this property, so it is the final
    volume of Definition 4.1 (taking "after finite time" as "from some time on, up to
    a probability that vanishes", as the paper's remark after the definition does).
    """
    pi = np.asarray(policy)
    if pi.ndim == 1:
        pi = np.eye(mdp.n_actions)[pi.astype(int)]
    P = np.einsum("sa,sat->st", pi, mdp.T)
    edges = P > 0
    reach = _reachable(edges, np.flatnonzero(mdp.start > 0))
    n, labels = connected_components(edges, directed=True, connection="strong")
    volume: set[int] = set()
    for c in range(n):
        members = np.flatnonzero(labels == c)
        if not reach[members].any():
            continue
        # A class is closed when no edge leaves it: then it is recurrent.
        leaves = edges[members][:, labels != c].any()
        if not leaves:
            volume.update(int(m) for m in members)
    return frozenset(volume)


def _reachable(edges: np.ndarray, sources: np.ndarray) -> np.ndarray:
    seen = np.zeros(edges.shape[0], dtype=bool)
    seen[sources] = True
    frontier = seen.copy()
    while frontier.any():
        nxt = edges[frontier].any(axis=0) & ~seen
        seen |= nxt
        frontier = nxt
    return seen


def optimal_final_volume(mdp: FiniteMDP) -> frozenset[int]:
    """The optimal final volume G of ``mdp``: the final volume of its (greedy) optimal policy."""
    return final_volume(mdp, value_iteration(mdp).policy)


@dataclass(frozen=True)
class Compatibility:
    """Whether M~ is compatible with M (Definition 4.2: G~ is a subset of G), with both volumes."""

    compatible: bool
    volume: frozenset[int]
    shaped_volume: frozenset[int]


def check_compatible(mdp: FiniteMDP, shaped: FiniteMDP) -> Compatibility:
    """Check M~ ⊆ M: the optimal final volume of ``shaped`` lies inside that of ``mdp``."""
    if mdp.T.shape != shaped.T.shape or not np.array_equal(mdp.T, shaped.T):
        raise ValueError("M and M~ must share their dynamics T")
    g, g_shaped = optimal_final_volume(mdp), optimal_final_volume(shaped)
    return Compatibility(bool(g_shaped) and g_shaped <= g, g, g_shaped)


def fv_bound_line(plan: Plan, sigma: float | None = None, gamma: float | None = None) -> str:
    """FV-RS with this plan (Gaussian potential; ``sigma`` ``None``: the task's): Delta of Theorem 4.1 and
    Corollary 4.1.1's bound with t0 = L, in plain words, and what it means for agents of discount ``gamma``."""
    s = fv_plan_summary(plan, sigma=sigma)
    bound = s["gamma_lower_bound"]
    line = (
        f"FV-RS (sigma {s['sigma']}): Delta = {s['delta']:.4f}; Corollary 4.1.1 (t0 = L = {s['L']}) guarantees "
        f"that FV-RS keeps the task's goal for a discount gamma~ > Delta^(1/(L-1)) = {bound:.4f}"
    )
    if gamma is None:
        return line
    if gamma > bound:
        return f"{line}; agents of gamma {gamma} have that guarantee"
    return (
        f"{line}; agents of gamma {gamma} (the presets' and the paper's) lie below it, so this sufficient bound "
        "does not cover them: their guarantee needs the appendix's step-wise bound (gamma~ > Delta^(1/(w-1)) "
        "for a reward the agent can follow in steps of w, none for w = 1)"
    )
