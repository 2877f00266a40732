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

# Rows per chunk: the (chunk, L) float64 score array of L = 128 is 2 MiB and stays in the
# cache; 4096 rows were 20 % slower at L = 128, 256 rows pay numpy's per-call overhead.
CHUNK_ROWS = 2048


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
        # Score (s, 1) . (-2 p, ||p||^2) = ||p||^2 - 2 s.p: one product, no separate pass adding ||p||^2.
        self._scorer = np.vstack([-2.0 * p.T, np.einsum("ij,ij->i", p, p)[None, :]])

    def __call__(self, x: np.ndarray, cols: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Return (k, d2) for the states ``x`` (B x D, or B x N with ``cols`` picking the D compared columns).

        ``k`` (int64, B) is the index of the nearest plan point, the first one on exact
        ties (like ``np.argmin``); ``d2`` (float64, B) is the squared distance to it,
        recomputed from the difference so it carries no cancellation error and does not
        depend on how the batch was split.
        """
        x = np.asarray(x)
        D = self.points.shape[1]
        xc = np.asarray(x if cols is None else x[:, cols], dtype=np.float64)
        if xc.ndim != 2 or xc.shape[1] != D:
            raise ValueError(f"states must have {D} compared coordinates, got shape {x.shape}")
        n = xc.shape[0]
        k = np.empty(n, dtype=np.int64)
        step = self.chunk_rows
        if self.method == "matmul":
            buf = np.empty((min(step, n), D + 1))
            buf[:, D] = 1.0
            for lo in range(0, n, step):
                b = buf[: min(step, n - lo)]
                b[:, :D] = xc[lo : lo + step]
                k[lo : lo + step] = np.argmin(b @ self._scorer, axis=1)
        else:
            for lo in range(0, n, step):
                diff = xc[lo : lo + step, None, :] - self.points[None, :, :]
                k[lo : lo + step] = np.argmin(np.einsum("bld,bld->bl", diff, diff), axis=1)
        diff = xc - self.points[k]
        d2 = np.einsum("ij,ij->i", diff, diff)
        return k, d2


def nearest_plan_point(
    x: np.ndarray, points: np.ndarray, method: Method = "matmul"
) -> tuple[np.ndarray, np.ndarray]:
    """One-off query: (k, d2) of the plan point in ``points`` (L x D) nearest to each row of ``x`` (B x D).

    The matmul method ranks by ||p||^2 - 2 s.p, whose rounding error (about 1e-16
    times ||s||^2 + ||p||^2) can only swap two plan points whose distances to s agree
    to that precision; identical plan points (a plan that pauses) score identically,
    so the first is chosen, as with a direct argmin.
    """
    return NearestPlanPoint(points, method)(x)
