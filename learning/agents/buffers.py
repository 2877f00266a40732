"""Storage shared by the algorithms: a preallocated replay buffer and a running observation normaliser."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from learning.runs import rundir


class ReplayBuffer:
    """A preallocated ring buffer of transitions (s, a, r, s', discount), float32.

    ``r`` is the (possibly n-step) return before bootstrapping and ``discount`` the
    factor on the bootstrap value of s' (gamma^n, 0 when the episode terminated),
    so the TD target is ``r + discount * Q'(s', pi'(s'))`` whatever n is.
    One row per transition, laid out ``[s | a | r | s' | discount]`` so that a
    minibatch is a single fancy-indexing call. With ``path`` the rows live in a
    memory-mapped ``.npy`` file: a checkpoint then only needs the write position
    and size (see :meth:`state`), not a copy of the whole buffer; rows written
    after the last checkpoint are ignored on resume (they are overwritten).
    """

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, path: str | Path | None = None) -> None:
        self.capacity, self.obs_dim, self.act_dim = int(capacity), int(obs_dim), int(act_dim)
        self.width = 2 * obs_dim + act_dim + 2
        shape = (self.capacity, self.width)
        self.path = Path(path) if path is not None else None
        # A memory map follows links: never write a file outside the run through one.
        if self.path is not None:
            rundir.check_no_links(self.path, run_dir=self.path.parent)
        if self.path is None:
            self.data = np.zeros(shape, dtype=np.float32)
        elif self.path.exists():
            self.data = np.load(self.path, mmap_mode="r+", allow_pickle=False)
            if self.data.shape != shape:
                raise ValueError(f"{self.path}: replay buffer has shape {self.data.shape}, expected {shape}")
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            # open_memmap makes a sparse file: disk is used only for rows actually written.
            self.data = np.lib.format.open_memmap(self.path, mode="w+", dtype=np.float32, shape=shape)
        # A torch view of the same memory: minibatches are gathered straight into preallocated tensors.
        self._rows = torch.from_numpy(self.data)
        self.pos = 0
        self.size = 0
        o, a = obs_dim, act_dim
        self._cols = {
            "obs": slice(0, o),
            "act": slice(o, o + a),
            "rew": o + a,
            "next_obs": slice(o + a + 1, 2 * o + a + 1),
            "discount": 2 * o + a + 1,
        }

    def __len__(self) -> int:
        return self.size

    def add(
        self,
        obs: np.ndarray,
        act: np.ndarray,
        rew: np.ndarray,
        next_obs: np.ndarray,
        discount: np.ndarray,
    ) -> np.ndarray:
        """Append a batch of n transitions (arrays with n rows), overwriting the oldest when full;
        returns the indices written (the last ``capacity`` rows' when n exceeds the capacity)."""
        n = len(obs)
        rows = np.concatenate(
            [obs, act, np.asarray(rew).reshape(n, 1), next_obs, np.asarray(discount).reshape(n, 1)], axis=1
        ).astype(np.float32)
        if n >= self.capacity:
            rows, n = rows[-self.capacity :], self.capacity
        written = (self.pos + np.arange(n)) % self.capacity
        end = self.pos + n
        if end <= self.capacity:
            self.data[self.pos : end] = rows
        else:
            k = self.capacity - self.pos
            self.data[self.pos :] = rows[:k]
            self.data[: n - k] = rows[k:]
        self.pos = end % self.capacity
        self.size = min(self.size + n, self.capacity)
        return written

    def sample_rows(self, idx: np.ndarray) -> np.ndarray:
        """The rows at indices ``idx`` (an n x width float32 array)."""
        return self.data[idx]

    def sample_into(self, idx: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
        """Gather the rows at indices ``idx`` into ``out`` (a preallocated len(idx) x width tensor)."""
        return torch.index_select(self._rows, 0, idx, out=out)

    def split(self, rows: Any) -> tuple[Any, Any, Any, Any, Any]:
        """Split rows (numpy or torch) into (s, a, r, s', discount) column blocks."""
        c = self._cols
        return (
            rows[:, c["obs"]],
            rows[:, c["act"]],
            rows[:, c["rew"]],
            rows[:, c["next_obs"]],
            rows[:, c["discount"]],
        )

    def flush(self) -> None:
        """Write memory-mapped rows to disk (before a checkpoint records the size)."""
        if isinstance(self.data, np.memmap):
            self.data.flush()

    def state(self) -> dict[str, Any]:
        """Position and size (plus the rows themselves when the buffer is not file-backed)."""
        st: dict[str, Any] = {"pos": self.pos, "size": self.size}
        if self.path is None:
            st["rows"] = self.data[: self.size].copy() if self.size < self.capacity else self.data.copy()
        return st

    def load_state(self, st: dict[str, Any]) -> None:
        self.pos, self.size = int(st["pos"]), int(st["size"])
        if "rows" in st:
            self.data[: len(st["rows"])] = st["rows"]


class RunningNormalizer:
    """Running mean and variance of observations (Chan et al.'s parallel update), for optional normalisation."""

    def __init__(self, dim: int, clip: float = 10.0, eps: float = 1e-4) -> None:
        self.mean = np.zeros(dim, dtype=np.float64)
        self.var = np.ones(dim, dtype=np.float64)
        self.count = eps
        self.clip = clip

    def update(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=np.float64).reshape(-1, self.mean.size)
        n = len(x)
        if n == 0:
            return
        bm, bv = x.mean(axis=0), x.var(axis=0)
        delta = bm - self.mean
        total = self.count + n
        self.mean = self.mean + delta * n / total
        self.var = (self.var * self.count + bv * n + delta**2 * self.count * n / total) / total
        self.count = total

    @property
    def std(self) -> np.ndarray:
        # A floor keeps constant coordinates (e.g. the box's z at rest) from blowing up.
        return np.sqrt(np.maximum(self.var, 1e-6))

    def state(self) -> dict[str, Any]:
        return {"mean": self.mean.copy(), "var": self.var.copy(), "count": self.count}

    def load_state(self, st: dict[str, Any]) -> None:
        self.mean, self.var, self.count = np.array(st["mean"]), np.array(st["var"]), float(st["count"])
