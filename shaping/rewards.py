"""Plan-based shaped rewards (paper Sec. 5.2 and App. A.1), vectorised over batches of transitions.

With a plan p_0..p_{L-1}, the distance d is Euclidean over the plan's compared
coordinates (``sim.layout.COMPARED``: end effector and object position, never the
orientation; pick-and-place adds the grasp flag, so a grasp mismatch adds 1 to d^2
as in the authors' code), and k(s) = argmin_i d(p_i, s):

- sparse reward R(s, a, s') = 1 if s' in B else 0, B = {object centre within
  ``scene.goal_tolerance`` of ``scene.goal_position``, 3-D};
- Gaussian potential Phi_FV(s) = 1/2 (k(s) + c)/L exp(-d(s, p_k(s))^2 / (2 sigma^2)),
  c = 1 (the paper, ``index_convention="paper"``) or c = 0 (the authors' code,
  ``"authors"``);
- distance potential Phi_Dist(s) = -|obj(s) - obj(p_{L-1})|;
- FV-RS: R~ = 1 if s' in B else Phi(s');
- PB-RS: R~ = R + gamma~ K Phi(s') - K Phi(s);
- none: R~ = R.
"""

from __future__ import annotations

import logging
import math
import numbers
from typing import Any, Literal

import numpy as np

from planning.plan import Plan
from shaping.nearest import Method, NearestPlanPoint, SingleStateNearest, column_selector
from sim.errors import ConfigError
from sim.layout import OBJ_POS
from sim.panda_layout import SPHERE_TASK
from sim.panda_scene import length_scale

logger = logging.getLogger(__name__)

Mode = Literal["fv", "pb", "none"]
PotentialKind = Literal["gauss", "dist"]
IndexConvention = Literal["paper", "authors"]

MODES: tuple[str, ...] = ("fv", "pb", "none")
POTENTIALS: tuple[str, ...] = ("gauss", "dist")
INDEX_CONVENTIONS: tuple[str, ...] = ("paper", "authors")

# PB-RS scale K of Phi_PB = K Phi (paper Sec. 5.2 and App. A.4; the authors' code agrees). K is
# dimensionless (Phi is unchanged when d and sigma scale together), so a Panda task takes its sphere task's.
_SPHERE_K: dict[str, float] = {"push": 50.0, "pick-place": 30.0}
DEFAULT_K: dict[str, float] = {**_SPHERE_K, **{task: _SPHERE_K[s] for task, s in SPHERE_TASK.items()}}
DEFAULT_SIGMA = 0.2  # m: the paper's width for the sphere tasks; default_sigma scales it to a task's scene
DEFAULT_GAMMA = 0.9


def default_sigma(task: str) -> float:
    """The task's width of the Gaussian potential (m): the paper's 0.2 at the task scene's scale
    (``sim.panda_scene.length_scale``: 0.2 for push and pick-place, 0.05 for the Panda tasks)."""
    return DEFAULT_SIGMA * length_scale(task)


# Widths of the Gaussian potential whose 1/(2 sigma^2) is a finite, non-zero float (with room to spare).
SIGMA_MIN = 1e-150
SIGMA_MAX = 1e150


def sigma_value(sigma: Any, task: str) -> float:
    """The potential's width: ``sigma`` checked (a number in [SIGMA_MIN, SIGMA_MAX]), or ``task``'s
    (:func:`default_sigma`) when it is None; a ConfigError names a bad one. The one check of sigma for
    Python callers (the config rule ``learning.runs.strategies.SHAPING_RULES["sigma"]`` has the same
    bounds for config files and options)."""
    value = default_sigma(task) if sigma is None else _number("sigma", sigma)
    if not SIGMA_MIN <= value <= SIGMA_MAX:
        raise ConfigError(
            f"sigma: expected a width in [{SIGMA_MIN:g}, {SIGMA_MAX:g}] (so that 1/(2 sigma^2) is a "
            f"finite, non-zero number), got {sigma!r}"
        )
    return value


def _number(name: str, value: Any) -> float:
    """``value`` as a finite float, or a ConfigError naming the parameter."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{name}: expected a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ConfigError(f"{name}: expected a finite number, got {value!r}")
    return x


def _squared_norm3(diff: np.ndarray) -> np.ndarray:
    """(e_0^2 + e_1^2) + e_2^2 of each row of a (B, 3) array, in that order.

    Every path adds the three squares in this order (the fused kernel, the single-state path),
    so a goal test or a distance agrees bit for bit between them; ``np.einsum`` pairs them as its
    SIMD loop pleases.
    """
    out = diff[:, 0] * diff[:, 0]
    out += diff[:, 1] * diff[:, 1]
    out += diff[:, 2] * diff[:, 2]
    return out


def _is_torch(x: Any) -> bool:
    return type(x).__module__.split(".")[0] == "torch"


class RewardShaper:
    """Sparse, PB-RS and FV-RS rewards from one plan, for single states or batches.

    Parameters
    ----------
    plan:
        The plan p_0..p_{L-1}; its scene gives the goal region B.
    mode:
        ``"fv"`` (FV-RS), ``"pb"`` (PB-RS) or ``"none"`` (the sparse reward).
    potential:
        ``"gauss"`` (Phi_FV, the paper's choice) or ``"dist"`` (Phi_Dist, minus the object's
        distance to its planned final position, in metres).
    sigma:
        Width of the Gaussian potential, in metres of the compared coordinates; ``None`` takes the
        task's (:func:`default_sigma`: the paper's 0.2 for the sphere tasks, 0.05 for the Panda
        tasks at their 1/4 scale; the authors' scripts: 0.1).
    K:
        PB-RS scale of Phi_PB = K Phi; ``None`` takes 50 for push and 30 for pick-and-place (and
        their Panda tasks).
    gamma:
        PB-RS discount gamma~ in R + gamma~ Phi_PB(s') - Phi_PB(s) (paper: 0.9).
    index_convention:
        ``"paper"`` uses (k+1)/L, ``"authors"`` uses k/L (their code; the first plan point is worth 0).
    method:
        Nearest-plan-point method, see :mod:`shaping.nearest`.

    States are arrays in the plan's state layout, (D,) or (B, D); any float dtype is
    accepted and computed in float64. Results are float64 arrays of shape (B,), or
    0-d for a single state. Torch tensors in give tensors out (computed via numpy).
    """

    def __init__(
        self,
        plan: Plan,
        mode: Mode = "fv",
        potential: PotentialKind = "gauss",
        sigma: float | None = None,
        K: float | None = None,
        gamma: float = DEFAULT_GAMMA,
        index_convention: IndexConvention = "paper",
        method: Method = "matmul",
    ) -> None:
        if mode not in MODES:
            raise ConfigError(f"unknown shaping mode {mode!r}: expected one of {', '.join(MODES)}")
        if potential not in POTENTIALS:
            raise ConfigError(f"unknown potential {potential!r}: expected one of {', '.join(POTENTIALS)}")
        if index_convention not in INDEX_CONVENTIONS:
            raise ConfigError(
                f"unknown index convention {index_convention!r}: expected one of {', '.join(INDEX_CONVENTIONS)}"
            )
        sigma = sigma_value(sigma, plan.task)
        gamma = _number("gamma", gamma)
        if not 0.0 <= gamma <= 1.0:
            raise ConfigError(f"gamma: expected a number in [0, 1], got {gamma!r}")
        if K is not None:
            K = _number("K", K)
        self.plan = plan
        self.mode: Mode = mode
        self.potential_kind: PotentialKind = potential
        self.sigma = float(sigma)
        self.K = float(DEFAULT_K[plan.task] if K is None else K)
        self.gamma = float(gamma)
        self.index_convention: IndexConvention = index_convention
        self.L = len(plan)
        self.dim = len(plan.layout)
        self.compared_indices = np.asarray(plan.compared_indices, dtype=np.intp)
        self._nearest = NearestPlanPoint(plan.states[:, self.compared_indices], method=method)
        self._cols = column_selector(self.compared_indices)  # a slice where the columns are consecutive
        # Rows of the object's centre among the compared coordinates (every task compares it, see
        # sim.layout.COMPARED): the goal test reuses the nearest-point block's float64 copy of them.
        comp = self.compared_indices.tolist()
        self._obj_rows = [comp.index(j) for j in list(range(self.dim))[OBJ_POS]]
        self._offset = 1.0 if index_convention == "paper" else 0.0
        self._inv_2sigma2 = 1.0 / (2.0 * self.sigma**2)
        # The factor 1/2 (k + c)/L of each plan index, computed as in the formula, gathered by k.
        self._index_weight = (0.5 / self.L) * (np.arange(self.L) + self._offset)
        self._final_obj = plan.states[-1, OBJ_POS].copy()
        scene = plan.scene
        self.goal_position = np.asarray(scene.goal_position, dtype=np.float64)
        self.goal_tolerance = float(scene.goal_tolerance)
        # The single-state path (sparse_and_potential): the same constants as Python floats.
        self._single = SingleStateNearest(self._nearest, self.compared_indices, self.dim)
        self._weights = self._index_weight.tolist()
        self._goal_xyz = tuple(self.goal_position.tolist())
        self._final_xyz = tuple(self._final_obj.tolist())
        self._obj_cols = tuple(range(self.dim)[OBJ_POS])
        self._single_shape = (self.dim,)
        self._gauss_potential = self.potential_kind == "gauss"
        self._pb = self.mode == "pb"
        self._neg_inv_2sigma2 = -self._inv_2sigma2  # the batched kernel multiplies by this same float
        self._tol2 = self.goal_tolerance**2

    def __repr__(self) -> str:
        return (
            f"RewardShaper(mode={self.mode!r}, potential={self.potential_kind!r}, sigma={self.sigma}, "
            f"K={self.K}, gamma={self.gamma}, index_convention={self.index_convention!r}, L={self.L}, "
            f"task={self.plan.task!r})"
        )

    # -- input handling ---------------------------------------------------
    def _states(self, s: Any, name: str) -> tuple[np.ndarray, bool]:
        """(B, D) float array of ``s`` and whether it was a single state."""
        if _is_torch(s):
            s = s.detach().cpu().numpy()
        x = np.asarray(s)
        if x.dtype not in (np.float32, np.float64):
            x = x.astype(np.float64)
        # float32 stays float32 here (no copy of the whole batch); the kernels promote
        # exactly to float64 where they mix it with the plan.
        single = x.ndim == 1
        if single:
            x = x[None, :]
        if x.ndim != 2 or x.shape[1] != self.dim:
            raise ValueError(
                f"{name} must have shape ({self.dim},) or (B, {self.dim}) in the {self.plan.task} layout, "
                f"got shape {tuple(x.shape)}"
            )
        # ~1-4 % of a batched reward's time (200,000 push states); a NaN would come back as a NaN reward.
        if not np.isfinite(x).all():
            rows = np.flatnonzero(~np.isfinite(x).all(axis=1))
            more = f" and {len(rows) - 5} more" if len(rows) > 5 else ""
            raise ValueError(f"{name} holds NaN or infinite values in row(s) {rows[:5].tolist()}{more}")
        return x, single

    @staticmethod
    def _out(v: np.ndarray, single: bool, like: Any) -> Any:
        out = v[0] if single else v
        if _is_torch(like):
            import torch

            return torch.as_tensor(np.asarray(out), device=like.device)
        return np.asarray(out)

    # -- the paper's functions -------------------------------------------
    def nearest_index(self, s: Any) -> Any:
        """k(s): index of the nearest plan point over the compared coordinates (int64)."""
        x, single = self._states(s, "s")
        k, _ = self._nearest(x, self._cols)
        return self._out(k, single, s)

    def in_goal(self, s_next: Any) -> Any:
        """Whether the object's 3-D centre lies strictly within ``goal_tolerance`` of the goal (bool)."""
        x, single = self._states(s_next, "s_next")
        return self._out(self._in_goal(x), single, s_next)

    def sparse(self, s_next: Any) -> Any:
        """R(s, a, s') = 1 if s' in B else 0 (float64)."""
        x, single = self._states(s_next, "s_next")
        return self._out(self._in_goal(x).astype(np.float64), single, s_next)

    def potential(self, s: Any) -> Any:
        """Phi(s), unscaled: Phi_FV (``"gauss"``) or Phi_Dist (``"dist"``); PB-RS uses K times this."""
        x, single = self._states(s, "s")
        return self._out(self._potential(x), single, s)

    def reward(self, s: Any, a: Any, s_next: Any) -> Any:
        """Shaped reward R~(s, a, s') of this shaper's mode for one transition or a batch.

        ``a`` is unused by all three modes and may be ``None``; ``s`` may be ``None``
        for ``"fv"`` and ``"none"``, which depend on s' only.
        """
        del a  # none of the paper's rewards depends on the action
        xn, single = self._states(s_next, "s_next")
        if self.mode == "none":
            r = self._in_goal(xn).astype(np.float64)
        elif self.mode == "fv":
            if self.potential_kind == "gauss":
                r = self._fv_gauss(xn)  # fused kernel: the goal test happens inside
            else:
                r = np.where(self._in_goal(xn), 1.0, self._potential(xn))
        else:
            if s is None:
                raise ValueError("PB-RS needs the state s of each transition, got None")
            x, _ = self._states(s, "s")
            if x.shape[0] != xn.shape[0]:
                raise ValueError(f"s and s_next hold {x.shape[0]} and {xn.shape[0]} states")
            r = (
                self._in_goal(xn).astype(np.float64)
                + self.gamma * (self.K * self._potential(xn))
                - self.K * self._potential(x)
            )
        return self._out(r, single, s_next)

    def shaping_potential(self, s: Any) -> Any:
        """The potential this mode uses: K Phi for ``"pb"``, Phi otherwise (the wrapper's ``info["potential"]``)."""
        x, single = self._states(s, "s")
        phi = self._potential(x)
        return self._out(self.K * phi if self.mode == "pb" else phi, single, s)

    def sparse_and_potential(self, s: np.ndarray) -> tuple[float, float]:
        """``(sparse(s), shaping_potential(s))`` of one state as Python floats: the wrapper's per-step path.

        ``s`` is one state, a 1-D array in the plan's layout (any float dtype, read exactly as
        float64; not a torch tensor). Same values as the batched methods give for ``s``, bit for bit
        (the same float operations in the same order; NumPy's ``exp``), at a fraction of their
        fixed cost per call: no batch set-up, no temporaries beyond one vector of L scores.
        """
        if type(s) is not np.ndarray:
            s = np.asarray(s)
        if s.shape != self._single_shape:
            raise ValueError(
                f"s must have shape ({self.dim},) in the {self.plan.task} layout, got shape {tuple(s.shape)}"
            )
        gauss = self._gauss_potential
        if gauss:
            k, d2, xs = self._single(s)
            phi = float(np.exp(d2 * self._neg_inv_2sigma2)) * self._weights[k]
        else:
            xs = s.tolist()
        i0, i1, i2 = self._obj_cols
        x0, x1, x2 = xs[i0], xs[i1], xs[i2]
        g0, g1, g2 = self._goal_xyz
        e0, e1, e2 = x0 - g0, x1 - g1, x2 - g2
        sparse = 1.0 if (e0 * e0 + e1 * e1) + e2 * e2 < self._tol2 else 0.0
        if not gauss:
            f0, f1, f2 = self._final_xyz
            e0, e1, e2 = x0 - f0, x1 - f1, x2 - f2
            phi = -math.sqrt((e0 * e0 + e1 * e1) + e2 * e2)
        return sparse, self.K * phi if self._pb else phi

    # -- kernels ------------------------------------------------------------
    def _in_goal(self, x: np.ndarray) -> np.ndarray:
        return _squared_norm3(x[:, OBJ_POS] - self.goal_position) < self.goal_tolerance**2

    def _potential(self, x: np.ndarray) -> np.ndarray:
        if self.potential_kind == "dist":
            return -np.sqrt(_squared_norm3(x[:, OBJ_POS] - self._final_obj))
        return self._gauss(x, goal_is_one=False)

    def _fv_gauss(self, x: np.ndarray) -> np.ndarray:
        """FV-RS with Phi_FV: 1 where s' is in B, else Phi_FV(s')."""
        return self._gauss(x, goal_is_one=True)

    def _gauss(self, x: np.ndarray, goal_is_one: bool) -> np.ndarray:
        """Phi_FV(s) = 1/2 (k + c)/L exp(-d^2 / (2 sigma^2)), block by block; 1 in B when ``goal_is_one``.

        One pass per block of states (see :meth:`NearestPlanPoint.blocks`): the goal test
        reads the block's float64 copy of the object's centre, so nothing is recomputed or
        converted twice. Same arithmetic as the formula and :meth:`_in_goal`, state by state.
        """
        out = np.empty(x.shape[0])
        tol2 = self.goal_tolerance**2
        g = self.goal_position
        tmp = np.empty(0)
        for lo, hi, xt, k, d2 in self._nearest.blocks(x, self._cols):
            r = out[lo:hi]
            np.multiply(d2, -self._inv_2sigma2, out=r)
            np.exp(r, out=r)
            r *= self._index_weight[k]
            if not goal_is_one:
                continue
            if tmp.shape[1:] != (hi - lo,):
                tmp = np.empty((2, hi - lo))
            e, t = tmp[0], tmp[1]
            i0, i1, i2 = self._obj_rows
            np.subtract(xt[i0], g[0], out=e)
            np.multiply(e, e, out=e)
            np.subtract(xt[i1], g[1], out=t)
            np.multiply(t, t, out=t)
            e += t
            np.subtract(xt[i2], g[2], out=t)
            np.multiply(t, t, out=t)
            e += t
            np.copyto(r, 1.0, where=e < tol2)
        return out
