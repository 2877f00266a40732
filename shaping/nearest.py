"""The nearest plan point k(s) = argmin_i d(p_i, s) for a batch of states, without a Python loop per state.

Two vectorised methods, both exact in the index they return up to floating-point
ties (see :func:`nearest_plan_point`):

- ``"matmul"``: argmin_i (||p_i||^2 - 2 s.p_i), one BLAS matrix product per chunk
  (||s||^2 is the same for every i and is left out of the argmin);
- ``"broadcast"``: argmin_i sum_j (s_j - p_ij)^2 on a (chunk, L, D) difference array.

``fvrs bench shaping`` measures both; ``"matmul"`` is the default because it is
the faster one for every plan length we measured (see the README).

The batch is processed in blocks of :data:`BLOCK_ROWS` states held transposed, one
coordinate per row (D x block, float64): the float32 -> float64 conversion, the
squared distance to the chosen point and the callers' per-state arithmetic (the
goal test, the potential) then run on contiguous vectors that stay in the cache.
Inside a block the (chunk, L) score array of the argmin is sized by L
(:func:`chunk_rows_for`) so that it stays in the core's L2 cache.

:class:`SingleStateNearest` answers one state at a time (an env wrapper's per-step query),
where the block machinery's fixed cost would outweigh the work: one matrix-vector product of
precomputed scores, one argmin, and d^2 in plain Python floats.
"""

from __future__ import annotations

import operator
from collections.abc import Iterator
from typing import Literal

import numpy as np

Method = Literal["matmul", "broadcast"]

# States per block (see the module docstring): 8192 x (D + 1) float64 is 0.5 MiB for the
# push layout; the per-block numpy calls cost ~1 % of the block at this size.
BLOCK_ROWS = 8192
# Bytes of the (chunk, L) float64 score array of one argmin: 512 KiB stays in the L2 cache
# (1 MiB per core here); at L = 128 a 2048-row chunk (2 MiB) made the product ~30 % slower.
SCORE_BYTES = 512 * 1024


def chunk_rows_for(L: int) -> int:
    """Rows per argmin chunk for a plan of L points: SCORE_BYTES of scores, 256..2048 rows, dividing BLOCK_ROWS."""
    rows = 2048
    while rows > 256 and rows * L * 8 > SCORE_BYTES:
        rows //= 2
    return rows


def column_selector(cols: np.ndarray | None) -> slice | np.ndarray | None:
    """A slice for consecutive increasing ``cols`` (a view, no copy of the batch), else ``cols`` itself."""
    if cols is None:
        return None
    c = np.asarray(cols, dtype=np.intp)
    if c.ndim == 1 and c.size > 0 and c[0] >= 0 and np.array_equal(c, np.arange(c[0], c[0] + c.size)):
        return slice(int(c[0]), int(c[0]) + c.size)
    return c


class NearestPlanPoint:
    """Precomputed plan points for repeated nearest-point queries.

    ``points`` is the plan restricted to the compared coordinates, L x D (float64).
    ``chunk_rows`` is the number of states scored against all L points at once
    (``None``: chosen by L, see :func:`chunk_rows_for`).
    """

    def __init__(self, points: np.ndarray, method: Method = "matmul", chunk_rows: int | None = None) -> None:
        p = np.ascontiguousarray(points, dtype=np.float64)
        if p.ndim != 2 or p.shape[0] < 1:
            raise ValueError(f"plan points must be an L x D array with L >= 1, got shape {p.shape}")
        if method not in ("matmul", "broadcast"):
            raise ValueError(f"unknown nearest-point method {method!r}: expected 'matmul' or 'broadcast'")
        self.points = p
        self.method: Method = method
        L, D = p.shape
        self.chunk_rows = chunk_rows_for(L) if chunk_rows is None else max(1, int(chunk_rows))
        # Blocks hold a whole number of chunks.
        self.block_rows = max(self.chunk_rows, BLOCK_ROWS // self.chunk_rows * self.chunk_rows)
        # Score (s, 1) . (-2 p, ||p||^2) = ||p||^2 - 2 s.p: one product, no separate pass adding ||p||^2.
        self._scorer = np.vstack([-2.0 * p.T, np.einsum("ij,ij->i", p, p)[None, :]])
        self._points_t = np.ascontiguousarray(p.T)  # D x L, for gathering p_k coordinate by coordinate

    def __call__(
        self, x: np.ndarray, cols: np.ndarray | slice | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Return (k, d2) for the states ``x`` (B x D, or B x N with ``cols`` picking the D compared columns).

        ``k`` (int64, B) is the index of the nearest plan point, the first one on exact
        ties (like ``np.argmin``); ``d2`` (float64, B) is the squared distance to it,
        recomputed from the difference so it carries no cancellation error and does not
        depend on how the batch was split.
        """
        x = np.asarray(x)
        n = x.shape[0] if x.ndim == 2 else 0
        k = np.empty(n, dtype=np.intp)
        d2 = np.empty(n, dtype=np.float64)
        for lo, hi, _xt, kb, d2b in self.blocks(x, cols):
            k[lo:hi] = kb
            d2[lo:hi] = d2b
        return k, d2

    def blocks(
        self, x: np.ndarray, cols: np.ndarray | slice | None = None
    ) -> Iterator[tuple[int, int, np.ndarray, np.ndarray, np.ndarray]]:
        """Yield ``(lo, hi, xt, k, d2)`` block by block for the states ``x[lo:hi]``.

        ``xt`` is the block's compared coordinates transposed to float64, D x (hi - lo);
        ``k`` and ``d2`` are as in :meth:`__call__`. The three arrays are work buffers,
        overwritten by the next block: use them before advancing the iterator.
        """
        x = np.asarray(x)
        L, D = self.points.shape
        sel = column_selector(cols) if not isinstance(cols, slice) else cols
        if x.ndim != 2 or (sel is None and x.shape[1] != D):
            raise ValueError(f"states must have {D} compared coordinates, got shape {x.shape}")
        n = x.shape[0]
        if sel is not None:
            probe = x[:0, sel]
            if probe.shape[1] != D:
                raise ValueError(f"states must have {D} compared coordinates, got shape {probe.shape}")
        block = min(self.block_rows, max(n, 1))
        chunk = min(self.chunk_rows, block)
        # Transposed block with a row of ones: xa.T @ scorer is the (rows, L) score array.
        xa = np.empty((D + 1, block))
        xa[D] = 1.0
        kbuf = np.empty(block, dtype=np.intp)
        d2buf = np.empty(block)
        pbuf = np.empty((D, block))
        if self.method == "matmul":
            sbuf = np.empty((chunk, L))
        for lo in range(0, n, block):
            hi = min(n, lo + block)
            m = hi - lo
            xb = x[lo:hi] if sel is None else x[lo:hi, sel]
            xt = xa[:D, :m]
            xt[...] = xb.T  # exact float32 -> float64
            k = kbuf[:m]
            if self.method == "matmul":
                a = xa[:, :m].T  # m x (D + 1), a transposed view: BLAS reads it in place
                for j in range(0, m, chunk):
                    c = min(chunk, m - j)
                    np.argmin(np.matmul(a[j : j + c], self._scorer, out=sbuf[:c]), axis=1, out=k[j : j + c])
            else:
                pts = self.points
                for j in range(0, m, chunk):
                    diff = xt[:, j : j + chunk].T[:, None, :] - pts[None, :, :]
                    k[j : j + chunk] = np.argmin(np.einsum("bld,bld->bl", diff, diff), axis=1)
            # d2 = sum_j (x_j - p_kj)^2, coordinate by coordinate on contiguous vectors.
            d2 = d2buf[:m]
            pk = pbuf[:, :m]
            np.take(self._points_t, k, axis=1, out=pk)
            np.subtract(xt, pk, out=pk)
            np.multiply(pk, pk, out=pk)
            if D == 1:
                d2[...] = pk[0]
            else:
                np.add(pk[0], pk[1], out=d2)
                for i in range(2, D):
                    np.add(d2, pk[i], out=d2)
            yield lo, hi, xt, k, d2


class SingleStateNearest:
    """k(s) and d(s, p_k)^2 for one full state at a time, with everything but the L scores precomputed.

    ``nearest`` gives the plan points (L x D), ``cols`` the D compared columns of the full
    states, of ``width`` coordinates. A call fills one preallocated float64 vector with the
    state, scores all L points by ``||p||^2 - 2 s.p`` in one matrix-vector product (the
    ``"matmul"`` ranking; columns not compared have zero weight) and takes its argmin, then
    recomputes d^2 from the differences in Python floats, adding the squares in the order
    :meth:`NearestPlanPoint.blocks` adds them, so d^2 is the batched value bit for bit. The
    index agrees with the batched one up to floating-point ties (see :func:`nearest_plan_point`).
    """

    def __init__(self, nearest: NearestPlanPoint, cols: np.ndarray, width: int) -> None:
        p = nearest.points
        D = p.shape[1]
        c = np.asarray(cols, dtype=np.intp)
        if c.shape != (D,) or c.min() < 0 or c.max() >= width:
            raise ValueError(f"need {D} compared columns in [0, {width}), got {c.tolist()}")
        self.width = int(width)
        # A plan that pauses repeats points; only the first of equal points is scored, so that the
        # first index wins their tie whatever order the matrix-vector kernel adds in.
        first = np.sort(np.unique(p, axis=0, return_index=True)[1])
        self._index = first.tolist()
        # Row i: (-2 p_i scattered to the compared columns, ||p_i||^2) in C order, so scorer @ (s, 1)
        # is one BLAS matrix-vector product over contiguous rows.
        scorer = np.zeros((first.size, self.width + 1))
        scorer[:, c] = -2.0 * p[first]
        scorer[:, self.width] = nearest._scorer[D, first]
        self._scorer = scorer
        self._x = np.empty(self.width + 1)
        self._x[self.width] = 1.0
        self._state = self._x[: self.width]  # a view: filling it fills the product's input
        self._scores = np.empty(first.size)
        self._pick = operator.itemgetter(*c.tolist()) if D > 1 else lambda xs: (xs[c[0]],)
        self._points = [tuple(row) for row in p[first].tolist()]

    def __call__(self, state: np.ndarray) -> tuple[int, float, list[float]]:
        """``(k, d2, xs)`` for one state of ``width`` coordinates; ``xs`` is the state as Python floats.

        ``state`` is a 1-D array of any float dtype (converted exactly to float64).
        """
        self._state[...] = state
        x = self._x
        self._scorer.dot(x, out=self._scores)
        i = int(self._scores.argmin())
        xs = x.tolist()
        d2 = 0.0  # 0 + e_0^2 is e_0^2 exactly: the sums are the batched ones, term by term
        for xj, pj in zip(self._pick(xs), self._points[i]):  # noqa: B905 (both have D entries)
            e = xj - pj
            d2 += e * e
        return self._index[i], d2, xs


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
