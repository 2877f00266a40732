"""Run directories: atomic file writes and where each file of a run lives.

Layout of ``RUN_DIR``::

    config.json                 everything needed to rerun (the resolved ExperimentConfig)
    plan.npz                    a copy of the plan the agents were shaped with
    agents/<strategy>/<i>/
        metrics.jsonl           one JSON object per line: evaluations and training rollouts
        checkpoint.pt           networks, optimisers, RNG states, loop state (atomic: temp + rename)
        replay.npy              the replay buffer, memory-mapped (DDPG)
        status.json             latest rollouts / d_a, for the live progress display
        tb/                     TensorBoard event files
        done.json               written last, once the agent has finished (its result)

Every file that is replaced is written to a temporary file in the same directory,
flushed to disk and renamed over the old one, so a reader (or a resumed run after
``kill -9``) sees the old or the new version, never half of one.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from sim.atomic_file import atomic_open

CONFIG = "config.json"
PLAN = "plan.npz"
AGENTS = "agents"
METRICS = "metrics.jsonl"
CHECKPOINT = "checkpoint.pt"
REPLAY = "replay.npy"
STATUS = "status.json"
DONE = "done.json"
TENSORBOARD = "tb"


def agent_dir(run_dir: str | Path, strategy: str, index: int) -> Path:
    """The directory of agent ``index`` (0-based) of ``strategy``."""
    return Path(run_dir) / AGENTS / strategy_slug(strategy) / f"{index:03d}"


def strategy_slug(strategy: str) -> str:
    """A directory name for a strategy label such as ``fv:sigma=0.4``."""
    return "".join(ch if ch.isalnum() or ch in "-_.=" else "_" for ch in strategy)


def atomic_write(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` via a temporary file, fsync and rename."""
    with atomic_open(path, "wb") as f:
        f.write(data)
    return Path(path)


def atomic_write_json(path: str | Path, obj: Any) -> Path:
    """Write ``obj`` as indented JSON, atomically."""
    return atomic_write(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


def atomic_torch_save(path: str | Path, obj: Any) -> Path:
    """``torch.save`` to a temporary file, fsync, then rename over ``path``."""
    import torch

    with atomic_open(path, "wb") as f:
        torch.save(obj, f)
    return Path(path)


def read_json(path: str | Path) -> Any:
    return json.loads(Path(path).read_text(encoding="utf-8"))


def read_jsonl(path: str | Path) -> list[dict[str, Any]]:
    """The complete lines of a JSON-lines file (a torn last line is ignored)."""
    out = []
    p = Path(path)
    if not p.exists():
        return out
    for line in p.read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return out
