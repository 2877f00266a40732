"""Turn a state sequence made elsewhere (another planner, a demonstration) into a validated :class:`Plan`."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from planning.plan import Plan, PlanError
from sim.layout import COMPARED, IDENTITY_QUAT_WXYZ, LAYOUTS, OBJ_QUAT
from sim.scene import Scene


def read_states(path: str | Path) -> tuple[np.ndarray, list[str] | None]:
    """Read an L x D array from ``.npy`` or ``.csv`` (an optional header row names the columns)."""
    path = Path(path)
    if not path.is_file():
        raise PlanError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        try:
            arr = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise PlanError(f"{path}: unreadable .npy file ({e})") from None
        return np.asarray(arr, dtype=np.float64), None
    if suffix == ".csv":
        try:
            rows = list(csv.reader(path.read_text().splitlines()))
        except (OSError, UnicodeDecodeError) as e:
            raise PlanError(f"{path}: unreadable .csv file ({e})") from None
        rows = [r for r in rows if r and any(c.strip() for c in r)]
        header = None
        if rows and not _is_numeric(rows[0]):
            header = [c.strip() for c in rows[0]]
            rows = rows[1:]
        try:
            arr = np.array([[float(c) for c in r] for r in rows], dtype=np.float64)
        except ValueError as e:
            raise PlanError(f"{path}: every row after the header must be numbers ({e})") from None
        if arr.ndim != 2 or len({len(r) for r in rows}) > 1:
            raise PlanError(f"{path}: rows have different lengths")
        return arr, header
    raise PlanError(f"{path}: expected a .npy or .csv file, got {suffix or 'no suffix'}")


def _is_numeric(row: list[str]) -> bool:
    try:
        [float(c) for c in row]
    except ValueError:
        return False
    return True


def states_to_layout(states: np.ndarray, scene: Scene, header: list[str] | None = None) -> np.ndarray:
    """Bring ``states`` into the task's full layout.

    Accepted: the full layout (push 10 columns, pick-place 11), or only the compared
    coordinates (push 6: end effector and object position; pick-place 7: plus the grasp
    flag, as in the authors' plans), whose object orientation is then upright (identity).
    With a header, columns are matched by their layout names, in any order.
    """
    full, compared = LAYOUTS[scene.task], COMPARED[scene.task]
    if states.ndim != 2:
        raise PlanError(f"states must be a 2-D L x D array, got shape {states.shape}")
    if header is not None:
        unknown = [h for h in header if h not in full]
        if unknown:
            raise PlanError(f"unknown column(s) {unknown}; the {scene.task} layout is {list(full)}")
        names = header
    elif states.shape[1] == len(full):
        names = list(full)
    elif states.shape[1] == len(compared):
        names = list(compared)
    else:
        raise PlanError(
            f"states have {states.shape[1]} columns; a {scene.task} plan needs {len(full)} ({', '.join(full)}) "
            f"or {len(compared)} ({', '.join(compared)})"
        )
    missing = [n for n in compared if n not in names]
    if missing:
        raise PlanError(f"states lack the column(s) {missing}")
    out = np.zeros((states.shape[0], len(full)))
    out[:, OBJ_QUAT] = IDENTITY_QUAT_WXYZ  # upright unless given
    for j, n in enumerate(names):
        out[:, full.index(n)] = states[:, j]
    return out


def import_plan(path: str | Path, scene: Scene) -> Plan:
    """Read states from ``path`` and return the validated plan for ``scene``."""
    states, header = read_states(path)
    plan = Plan(
        states_to_layout(states, scene, header), scene, planner={"imported_from": str(path)}, source="import"
    )
    return plan.validate(str(path))
