"""The nearest plan point k(s) = argmin_i d(p_i, s) for a batch of states, without a Python loop per state.

Two vectorised methods, both exact in the index they return up to floating-point
ties (see :func:`nearest_plan_point`):

- ``"matmul"``: argmin_i (||p_i||^2 - 2 s.p_i), one BLAS matrix product per chunk
  (||s||^2 is the same for every i and is left out of the argmin);
- ``"broadcast"``: argmin_i sum_j (s_j - p_ij)^2 on a (chunk, L, D) difference array.

``fvrs bench shaping`` measures both; ``"matmul"`` is the default because it is
the faster one for every plan length we measured (see the README).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

Method = Literal["matmul", "broadcast"]

# Rows per chunk: a (chunk, L) float64 score array for L = 128 is 4 MiB, which stays in
# the cache; larger chunks were slower, smaller ones pay numpy's per-call overhead.
CHUNK_ROWS = 4096


class NearestPlanPoint:
    """Precomputed plan points for repeated nearest-point queries.

    ``points`` is the plan restricted to the compared coordinates, L x D (float64).
    """

    def __init__(self, points: np.ndarray, method: Method = "matmul", chunk_rows: int = CHUNK_ROWS) -> None:
        p = np.ascontiguousarray(points, dtype=np.float64)
        if p.ndim != 2 or p.shape[0] < 1:
            raise ValueError(f"plan points must be an L x D array with L >= 1, got shape {p.shape}")
        if method not in ("matmul", "broadcast"):
            raise ValueError(f"unknown nearest-point method {method!r}: expected 'matmul' or 'broadcast'")
        self.points = p
        self.method: Method = method
        self.chunk_rows = max(1, int(chunk_rows))
        # Scores are ||p||^2 - 2 s.p; folding ||p||^2 into the product as an extra
        # coordinate (s, 1) . (-2 p, ||p||^2) would need a copy of s, so it is added after.
        self._minus_2pt = np.ascontiguousarray(-2.0 * p.T)
        self._pnorm2 = np.einsum("ij,ij->i", p, p)

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return (k, d2) for states ``x`` (B x D, compared coordinates only).

        ``k`` (int64, B) is the index of the nearest plan point, the first one on exact
        ties (like ``np.argmin``); ``d2`` (float64, B) is the squared distance to it,
        recomputed from the difference so it carries no cancellation error.
        """
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.points.shape[1]:
            raise ValueError(f"states must be B x {self.points.shape[1]}, got shape {x.shape}")
        n = x.shape[0]
        k = np.empty(n, dtype=np.int64)
        step = self.chunk_rows
        for lo in range(0, n, step):
            xs = x[lo : lo + step]
            if self.method == "matmul":
                scores = xs @ self._minus_2pt
                scores += self._pnorm2
            else:
                diff = xs[:, None, :] - self.points[None, :, :]
                scores = np.einsum("bld,bld->bl", diff, diff)
            k[lo : lo + step] = np.argmin(scores, axis=1)
        diff = x - self.points[k]
        d2 = np.einsum("ij,ij->i", diff, diff)
        return k, d2


def nearest_plan_point(
    x: np.ndarray, points: np.ndarray, method: Method = "matmul"
) -> tuple[np.ndarray, np.ndarray]:
    """One-off query: (k, d2) of the plan point in ``points`` (L x D) nearest to each row of ``x`` (B x D).

    The matmul method ranks by ||p||^2 - 2 s.p, whose rounding error (about 1e-16
    times ||s||^2) can only swap two plan points whose distances to s agree to that
    precision; identical plan points (a plan that pauses) score identically, so the
    first is chosen, as with a direct argmin.
    """
    return NearestPlanPoint(points, method)(x)
