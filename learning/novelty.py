"""Count-based novelty for exploring heads: visit counts of discretised states (``--ddpg.novelty``).

With ``--ddpg.novelty b`` the last ``--ddpg.novelty-heads`` heads of :class:`learning.heads.HeadsDDPG`
train on the shaped reward plus an exploration bonus ``b / sqrt(n(s'))``, where ``n(s')`` counts the
stored transitions whose next state fell in the same cell of a grid of side ``--ddpg.novelty-cell``
(after Tang et al. 2017's #Exploration, with the grid as the hash), over the object's position
(``--ddpg.novelty-of object``, the default: where every task's goal lies) or the whole observation. The bonus is
read at minibatch time, so a state's bonus shrinks as it is visited again. Those heads only explore:
the tests use the best-valued of the other heads, which train on the reward alone, on the same
buffer (the split of exploring and exploiting policies of Badia et al. 2020's Never Give Up).

Why: on push ``paper`` the learner study found that agents succeed only when their rollouts push the
box into the goal region, and that heads trained on the shaped reward all stall where the data leads
them, hovering behind the box (``docs/results/learner-study.md``). A head paid for new states finds
the stall's states worth nothing once they have been visited often, and goes where the box has not
been.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sim.errors import ConfigError


class VisitCounts:
    """Visits per grid cell of stored next states, and each buffer row's cell."""

    def __init__(self, capacity: int, cell: float, columns: slice | None = None) -> None:
        if cell <= 0:
            raise ValueError(f"novelty cell must be > 0, got {cell}")
        self.cell = float(cell)
        self.columns = columns if columns is not None else slice(None)  # the counted coordinates
        self.row_cell = np.full(int(capacity), -1, dtype=np.int64)  # -1: no row stored there
        self.counts = np.zeros(1024, dtype=np.int64)
        self._index: dict[bytes, int] = {}

    def __len__(self) -> int:
        """The number of cells visited."""
        return len(self._index)

    def cells(self, states: np.ndarray) -> np.ndarray:
        """The grid cell of each row of ``states`` (int64 coordinates of the counted columns)."""
        counted = np.asarray(states, dtype=np.float64)[:, self.columns]
        return np.floor(counted / self.cell).astype(np.int64)

    def add(self, next_obs: np.ndarray, written: np.ndarray) -> None:
        """Count the next states of the rows just stored at buffer indices ``written`` (the last
        ``len(written)`` of ``next_obs`` when the buffer kept fewer than were given)."""
        cells = self.cells(next_obs)[-len(written) :] if len(written) else self.cells(next_obs)[:0]
        ids = np.empty(len(cells), dtype=np.int64)
        for i, row in enumerate(cells):
            key = row.tobytes()
            k = self._index.get(key)
            if k is None:
                k = self._index[key] = len(self._index)
            ids[i] = k
        if len(self._index) > len(self.counts):
            self.counts = np.concatenate([self.counts, np.zeros(len(self._index), dtype=np.int64)])
        np.add.at(self.counts, ids, 1)
        self.row_cell[written] = ids

    def bonus(self, idx: np.ndarray) -> np.ndarray:
        """1 / sqrt(visits of the cell of each row's next state), float32 (0 for rows never stored)."""
        ids = self.row_cell[idx]
        n = self.counts[np.maximum(ids, 0)]
        return np.where(ids >= 0, 1.0 / np.sqrt(np.maximum(n, 1)), 0.0).astype(np.float32)

    def state(self) -> dict[str, Any]:
        keys = np.array(list(self._index), dtype=object)
        dim = len(keys[0]) // 8 if len(keys) else 0
        cells = np.frombuffer(b"".join(keys), dtype=np.int64).reshape(-1, dim) if len(keys) else None
        return {
            "cell": self.cell,
            "cells": cells,
            "counts": self.counts[: len(self._index)].copy(),
            "row_cell": self.row_cell.copy(),
        }

    def load_state(self, st: dict[str, Any]) -> None:
        if float(st["cell"]) != self.cell:
            raise ConfigError(f"checkpoint counts novelty in cells of {st['cell']}, this agent {self.cell}")
        cells = st["cells"]
        self._index = {} if cells is None else {row.tobytes(): i for i, row in enumerate(np.asarray(cells))}
        self.counts = np.zeros(max(1024, len(self._index)), dtype=np.int64)
        self.counts[: len(st["counts"])] = st["counts"]
        self.row_cell[:] = st["row_cell"]
