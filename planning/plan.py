"""The :class:`Plan` value and its file format.

A plan file is one ``.npz`` archive, readable with numpy alone (no pickle):

- ``states``: float64 array, L x D, the plan p_0..p_{L-1} in the env's state layout;
- ``metadata``: a 0-d unicode array holding one JSON object with the keys
  ``schema_version``, ``task``, ``layout``, ``compared``, ``scene`` (the full scene
  description, ``sim.scene.Scene.to_dict``), ``control_step_s``, ``planner``
  (settings), ``seed``, ``timings_s``, ``versions`` and ``source``, and optionally
  ``phases``: a list of ``{"name", "kind", "start", "end"}`` objects naming the
  plan's phases (``kind`` is ``free`` or ``contact``; ``start``/``end`` are the first
  and last state index, neighbouring phases sharing their boundary state).

A plan of a Panda task (``panda-push``, ``panda-pick-place``: states in ``sim.panda_layout``'s
layouts, the scene a ``sim.panda_scene.PandaScene``) may also carry its joint trajectory: the
positions are the states' joint columns ``q1``..``q7`` at times k * ``control_step_s``, and

- ``joint_velocities``: float64 array, L x 7, the joints' velocities (rad/s) at those times;
- ``joint_trajectory`` (metadata): ``joints`` (the 7 URDF joint names), ``position_limits_rad``
  (7 ``[lower, upper]`` pairs), ``velocity_limits_rad_s`` and ``acceleration_limits_rad_s2``
  (7 numbers each): the limits the trajectory keeps.

Both or neither; sphere plans have neither, so their files are as before.

``np.load(path)["states"]`` and ``json.loads(str(np.load(path)["metadata"]))``
read it anywhere.
"""

from __future__ import annotations

import json
import math
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sim.atomic_file import atomic_open
from sim.errors import FvrsError
from sim.layout import COMPARED, EE, GRASP, LAYOUTS, OBJ_POS, TASKS
from sim.panda_layout import JOINTS, PANDA_COMPARED, PANDA_LAYOUTS, PANDA_TASKS
from sim.panda_robot import ARM_JOINTS
from sim.panda_scene import PandaScene
from sim.scene import Scene

SCHEMA_VERSION = 1
STEP_TOLERANCE = 1e-9  # slack on the per-axis step limit, for floating-point round-off
START_TOLERANCE = 1e-2  # how far p_0's positions may lie from the scene's start (settling, rounding)
_REQUIRED = ("schema_version", "task", "layout", "compared", "scene", "control_step_s")
_ALL_LAYOUTS: dict[str, tuple[str, ...]] = {**LAYOUTS, **PANDA_LAYOUTS}
_ALL_COMPARED: dict[str, tuple[str, ...]] = {**COMPARED, **PANDA_COMPARED}
N_JOINTS = 7


class PlanError(FvrsError, ValueError):
    """A plan file or plan value that cannot be used; the message names the file and the problem."""


@dataclass
class Plan:
    """A noise-free approximate plan p_0..p_{L-1} for one scene, in the env's state layout.

    ``compared`` names the coordinates the shaping distance d(s, p) uses (push: end
    effector and object position; pick-and-place: also the grasp flag).
    """

    states: np.ndarray
    scene: Scene | PandaScene
    planner: dict[str, Any] = field(default_factory=dict)
    seed: int | None = None
    timings_s: dict[str, float] = field(default_factory=dict)
    versions: dict[str, str] = field(default_factory=dict)
    source: str = "fvrs"
    phases: list[dict[str, Any]] = field(default_factory=list)
    # Panda plans: the joints' velocities (L x 7, rad/s) and the limits they keep (module docstring).
    joint_velocities: np.ndarray | None = None
    joint_trajectory: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        self.states = np.asarray(self.states, dtype=np.float64)
        if self.joint_velocities is not None:
            self.joint_velocities = np.asarray(self.joint_velocities, dtype=np.float64)

    @property
    def task(self) -> str:
        return self.scene.task

    @property
    def layout(self) -> tuple[str, ...]:
        return _ALL_LAYOUTS[self.scene.task]

    @property
    def compared(self) -> tuple[str, ...]:
        return _ALL_COMPARED[self.scene.task]

    @property
    def joints(self) -> np.ndarray | None:
        """The arm's joint positions (L x 7, rad) of a Panda plan; None for the sphere's."""
        return self.states[:, JOINTS[self.task]] if self.task in PANDA_TASKS else None

    @property
    def compared_indices(self) -> np.ndarray:
        """Indices of the compared coordinates in the state vector."""
        return np.array([self.layout.index(n) for n in self.compared], dtype=np.intp)

    @property
    def control_step_s(self) -> float:
        return self.scene.control.step_s

    def __len__(self) -> int:
        return int(self.states.shape[0])

    @property
    def final_distance(self) -> float:
        """Distance of the last planned object position to the goal."""
        return float(np.linalg.norm(self.states[-1, OBJ_POS] - np.asarray(self.scene.goal_position)))

    # -- validation ------------------------------------------------------
    def validate(self, where: str = "plan") -> Plan:
        """Raise :class:`PlanError` unless the states fit the task, stay within the step limit and end in the goal."""
        s = self.states
        names = self.layout
        if s.ndim != 2 or s.shape[0] < 1:
            raise PlanError(f"{where}: states must be an L x D array with L >= 1, got shape {s.shape}")
        if s.shape[1] != len(names):
            raise PlanError(
                f"{where}: states have {s.shape[1]} columns but the {self.task} layout has {len(names)} "
                f"({', '.join(names)})"
            )
        bad = ~np.isfinite(s)
        if bad.any():
            i, j = np.argwhere(bad)[0]
            raise PlanError(f"{where}: non-finite state value at step {i}, coordinate {names[j]} ({s[i, j]})")
        if "grasp" in names:
            flag = s[:, GRASP]
            if not np.all((flag == 0.0) | (flag == 1.0)):
                i = int(np.argmax((flag != 0.0) & (flag != 1.0)))
                raise PlanError(f"{where}: grasp flag at step {i} is {flag[i]}, expected 0 or 1")
            if np.any(np.diff(flag) < 0):
                i = int(np.argmax(np.diff(flag) < 0))
                raise PlanError(
                    f"{where}: grasp flag drops from 1 to 0 at step {i}->{i + 1}; a grasp is never released"
                )
        self._validate_phases(where)
        self._validate_joint_trajectory(where)
        if len(s) > 1:
            steps = np.abs(np.diff(s[:, EE], axis=0))
            limit = self.scene.control.max_step + STEP_TOLERANCE
            if steps.max() > limit:
                i, j = np.unravel_index(np.argmax(steps), steps.shape)
                raise PlanError(
                    f"{where}: end-effector step {i}->{i + 1} moves {steps[i, j]:.6f} along {'xyz'[j]}, "
                    f"more than the limit {self.scene.control.max_step} per control step"
                )
        start = np.array([*self.scene.example.ee_start, *self.scene.object_start_position])
        off = float(np.abs(np.concatenate([s[0, EE], s[0, OBJ_POS]]) - start).max())
        if off > START_TOLERANCE:
            raise PlanError(
                f"{where}: p_0 is {off:.4f} away from the scene's start state (end effector "
                f"{self.scene.example.ee_start}, object {self.scene.object_start_position})"
            )
        d = self.final_distance
        if not d < self.scene.goal_tolerance:
            raise PlanError(
                f"{where}: the last state's object lies {d:.4f} from the goal {self.scene.goal_position}, "
                f"outside the goal region (tolerance {self.scene.goal_tolerance})"
            )
        return self

    def _validate_phases(self, where: str) -> None:
        if not isinstance(self.phases, list):
            raise PlanError(f"{where}: phases must be a list, got {type(self.phases).__name__}")
        last = len(self.states) - 1
        expected_start = 0
        for i, ph in enumerate(self.phases):
            if not isinstance(ph, dict) or not {"name", "kind", "start", "end"} <= set(ph):
                raise PlanError(
                    f"{where}: phase {i} must be an object with name, kind, start and end, got {ph!r}"
                )
            if ph["kind"] not in ("free", "contact"):
                raise PlanError(
                    f"{where}: phase {i} ({ph['name']}) has kind {ph['kind']!r}, expected free or contact"
                )
            a, b = ph["start"], ph["end"]
            if not (isinstance(a, int) and isinstance(b, int) and a == expected_start and a < b <= last):
                raise PlanError(
                    f"{where}: phase {i} ({ph['name']}) spans states {a!r}..{b!r}; expected consecutive phases "
                    f"starting at {expected_start} and ending by the last state {last}"
                )
            expected_start = b

    def _validate_joint_trajectory(self, where: str) -> None:
        v, meta = self.joint_velocities, self.joint_trajectory
        if self.task not in PANDA_TASKS:
            if v is not None or meta is not None:
                raise PlanError(
                    f"{where}: a {self.task} plan has no arm joints, but it carries a joint trajectory"
                )
            return
        if (v is None) != (meta is None):
            given, missing = (
                ("joint_velocities", "joint_trajectory")
                if meta is None
                else ("joint_trajectory", "joint_velocities")
            )
            raise PlanError(f"{where}: {given} is given without {missing}; a joint trajectory needs both")
        if v is None or meta is None:
            return
        n = len(self.states)
        if v.shape != (n, N_JOINTS):
            raise PlanError(
                f"{where}: joint_velocities must be an L x 7 array (L = {n}), got shape {v.shape}"
            )
        bad = ~np.isfinite(v)
        if bad.any():
            i, j = np.argwhere(bad)[0]
            raise PlanError(
                f"{where}: joint_velocities: non-finite value at step {i}, joint {j + 1} ({v[i, j]})"
            )
        limits = _joint_limits(meta, where)
        q = self.states[:, JOINTS[self.task]]
        lower, upper = limits["position_limits_rad"][:, 0], limits["position_limits_rad"][:, 1]
        outside = (q < lower - JOINT_TOLERANCE) | (q > upper + JOINT_TOLERANCE)
        if outside.any():
            i, j = np.argwhere(outside)[0]
            raise PlanError(
                f"{where}: joint q{j + 1} at step {i} is {q[i, j]:.4f} rad, outside its limits "
                f"[{lower[j]:.4f}, {upper[j]:.4f}] (joint_trajectory.position_limits_rad)"
            )
        vmax = limits["velocity_limits_rad_s"]
        fast = np.abs(v) > vmax + JOINT_TOLERANCE
        if fast.any():
            i, j = np.argwhere(fast)[0]
            raise PlanError(
                f"{where}: joint_velocities: joint {j + 1} at step {i} moves at {v[i, j]:.4f} rad/s, beyond its "
                f"limit {vmax[j]:.4f} (joint_trajectory.velocity_limits_rad_s)"
            )
        if n > 1:
            mean = np.abs(np.diff(q, axis=0)) / self.control_step_s
            fast = mean > vmax + JOINT_TOLERANCE
            if fast.any():
                i, j = np.argwhere(fast)[0]
                raise PlanError(
                    f"{where}: joint q{j + 1} moves {mean[i, j] * self.control_step_s:.4f} rad in step {i}->{i + 1}, "
                    f"faster than its limit {vmax[j]:.4f} rad/s (joint_trajectory.velocity_limits_rad_s)"
                )

    # -- files -------------------------------------------------------------
    def metadata(self) -> dict[str, Any]:
        """The JSON metadata stored beside ``states``."""
        return {
            "schema_version": SCHEMA_VERSION,
            "task": self.task,
            "layout": list(self.layout),
            "compared": list(self.compared),
            "scene": self.scene.to_dict(),
            "control_step_s": self.control_step_s,
            "planner": self.planner,
            "seed": self.seed,
            "timings_s": self.timings_s,
            "versions": self.versions,
            "source": self.source,
            "phases": self.phases,
            **({"joint_trajectory": self.joint_trajectory} if self.joint_trajectory is not None else {}),
        }

    def save(self, path: str | os.PathLike) -> Path:
        """Validate and write the plan to ``path`` (.npz) atomically: a temporary file, then a rename."""
        path = Path(path)
        self.validate(str(path))
        meta = json.dumps(self.metadata(), sort_keys=True)
        with atomic_open(path, "wb") as f:
            if self.joint_velocities is None:
                np.savez(f, states=self.states, metadata=np.array(meta))
            else:
                np.savez(
                    f, states=self.states, metadata=np.array(meta), joint_velocities=self.joint_velocities
                )
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> Plan:
        """Read and validate a plan file; raise :class:`PlanError` with the file and the problem otherwise."""
        path = Path(path)
        if not path.is_file():
            raise PlanError(f"{path}: no such plan file")
        if path.suffix.lower() in _STATE_ARRAY_SUFFIXES:
            raise PlanError(_bare_states_message(path))
        try:
            with open(path, "rb") as f:
                magic = f.read(6)
            # np.load takes anything that is neither .npz (a zip) nor .npy for a pickle, and says so.
            if magic[:4] != b"PK\x03\x04" and magic != b"\x93NUMPY":
                raise PlanError(
                    f"{path}: not a plan file (expected an .npz archive as `fvrs plan` writes; "
                    f"it starts with {magic!r})"
                )
            loaded = np.load(path, allow_pickle=False)
            if isinstance(loaded, np.ndarray):  # a .npy file under another name
                raise PlanError(_bare_states_message(path))
            with loaded as z:
                keys = set(z.files)
                if "states" not in keys or "metadata" not in keys:
                    raise PlanError(
                        f"{path}: not a plan file (needs arrays 'states' and 'metadata', found {sorted(keys)})"
                    )
                states = np.array(z["states"])
                meta_text = str(z["metadata"])
                velocities = np.array(z["joint_velocities"]) if "joint_velocities" in keys else None
        except PlanError:
            raise
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
            raise PlanError(f"{path}: unreadable plan file ({type(e).__name__}: {e})") from None
        try:
            meta = json.loads(meta_text)
        except json.JSONDecodeError as e:
            raise PlanError(f"{path}: metadata is not valid JSON ({e})") from None
        return cls.from_arrays(states, meta, where=str(path), joint_velocities=velocities)

    @classmethod
    def from_arrays(
        cls,
        states: np.ndarray,
        meta: dict[str, Any],
        where: str = "plan",
        joint_velocities: np.ndarray | None = None,
    ) -> Plan:
        """Build and validate a plan from its ``states`` array, metadata dictionary and, for a Panda plan,
        its ``joint_velocities`` array."""
        if not isinstance(meta, dict):
            raise PlanError(f"{where}: metadata must be a JSON object")
        missing = [k for k in _REQUIRED if k not in meta]
        if missing:
            raise PlanError(f"{where}: metadata lacks the field(s) {', '.join(missing)}")
        _check_metadata_types(meta, where)
        _check_schema_version(meta["schema_version"], where)
        task = meta["task"]
        _check_task_layout(meta, task, where)
        if joint_velocities is not None and joint_velocities.dtype.kind not in "fiu":
            raise PlanError(f"{where}: joint_velocities must be numeric, got dtype {joint_velocities.dtype}")
        scene = _metadata_scene(meta, task, where)
        if states.dtype.kind not in "fiu":
            raise PlanError(f"{where}: states must be numeric, got dtype {states.dtype}")
        plan = cls(
            states=states,
            scene=scene,
            planner=dict(meta.get("planner") or {}),
            seed=meta.get("seed"),
            timings_s=dict(meta.get("timings_s") or {}),
            versions=dict(meta.get("versions") or {}),
            source=str(meta.get("source", "fvrs")),
            phases=meta.get("phases") or [],
            joint_velocities=joint_velocities,
            joint_trajectory=meta.get("joint_trajectory"),
        )
        return plan.validate(where)

    def check_matches(self, scene: Scene, where: str = "plan") -> None:
        """Raise :class:`PlanError` unless this plan was made for ``scene``'s task, start and goal."""
        if scene.task != self.task:
            raise PlanError(f"{where}: plan is for task {self.task!r}, the env is {scene.task!r}")
        mine, theirs = self.scene.example, scene.example
        for name in ("ee_start", "object_start", "goal"):
            a, b = np.asarray(getattr(mine, name)), np.asarray(getattr(theirs, name))
            if a.shape != b.shape or not np.allclose(a, b, atol=1e-6):
                raise PlanError(
                    f"{where}: plan's {name} {tuple(a.tolist())} does not match the env's {tuple(b.tolist())}"
                )


def _check_schema_version(version: int, where: str) -> None:
    """Raise :class:`PlanError` unless ``version`` is a schema version this fvrs reads."""
    if version < 1:
        raise PlanError(f"{where}: schema_version must be a positive integer, got {version!r}")
    if version > SCHEMA_VERSION:
        raise PlanError(
            f"{where}: schema version {version} is newer than this fvrs reads ({SCHEMA_VERSION}); upgrade fvrs"
        )


def _check_task_layout(meta: dict[str, Any], task: str, where: str) -> None:
    """Raise :class:`PlanError` unless ``task`` is known and the metadata's layout and compared coordinates
    are its own."""
    if task not in _ALL_LAYOUTS:
        raise PlanError(
            f"{where}: unknown task {task!r}: expected one of {', '.join((*TASKS, *PANDA_TASKS))}"
        )
    if list(meta["layout"]) != list(_ALL_LAYOUTS[task]):
        raise PlanError(
            f"{where}: state layout {meta['layout']} does not match the {task} layout {list(_ALL_LAYOUTS[task])}"
        )
    if list(meta["compared"]) != list(_ALL_COMPARED[task]):
        raise PlanError(
            f"{where}: compared coordinates {meta['compared']} do not match {list(_ALL_COMPARED[task])}"
        )


def _metadata_scene(meta: dict[str, Any], task: str, where: str) -> Scene | PandaScene:
    """The metadata's scene (a :class:`PandaScene` for a Panda ``task``), checked against ``task`` and the
    metadata's ``control_step_s``."""
    scene: Scene | PandaScene
    try:
        scene = PandaScene.from_dict(meta["scene"]) if task in PANDA_TASKS else Scene.from_dict(meta["scene"])
    except FvrsError as e:
        raise PlanError(f"{where}: {e}") from None
    if scene.task != task:
        raise PlanError(f"{where}: scene is for task {scene.task!r} but the plan says {task!r}")
    # The plan's times are the scene's control steps (Plan.control_step_s reads the scene's); a copy that
    # disagrees (negative, or another step) means the file was edited or mixed up.
    step = meta["control_step_s"]
    if not (math.isfinite(step) and math.isclose(step, scene.control.step_s, rel_tol=1e-9)):
        raise PlanError(
            f"{where}: metadata field control_step_s: expected the scene's control.step_s "
            f"{scene.control.step_s:g} s, got {step!r}"
        )
    return scene


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _is_str_list(v: Any) -> bool:
    return isinstance(v, list) and all(isinstance(x, str) for x in v)


# The JSON type of each metadata field (optional ones may also be null or absent).
_METADATA_TYPES: dict[str, tuple[str, Any]] = {
    "schema_version": ("a positive integer", lambda v: isinstance(v, int) and not isinstance(v, bool)),
    "task": ("a string", lambda v: isinstance(v, str)),
    "layout": ("a list of coordinate names", _is_str_list),
    "compared": ("a list of coordinate names", _is_str_list),
    "scene": ("an object (the scene description)", lambda v: isinstance(v, dict)),
    "control_step_s": ("a number", _is_number),
    "planner": ("an object", lambda v: isinstance(v, dict)),
    "seed": ("an integer", lambda v: isinstance(v, int) and not isinstance(v, bool)),
    "timings_s": (
        "an object of numbers",
        lambda v: isinstance(v, dict) and all(_is_number(x) for x in v.values()),
    ),
    "versions": (
        "an object of strings",
        lambda v: isinstance(v, dict) and all(isinstance(x, str) for x in v.values()),
    ),
    "source": ("a string", lambda v: isinstance(v, str)),
    "joint_trajectory": ("an object (joints and their limits)", lambda v: isinstance(v, dict)),
}


def _check_metadata_types(meta: dict[str, Any], where: str) -> None:
    """Raise a PlanError naming the first metadata field of the wrong JSON type."""
    for name, (expected, ok) in _METADATA_TYPES.items():
        value = meta.get(name)
        if value is None and name not in _REQUIRED:
            continue
        if not ok(value):
            raise PlanError(f"{where}: metadata field {name}: expected {expected}, got {value!r}")


JOINT_TOLERANCE = 1e-6  # slack on the joint position and velocity limits (rad, rad/s), for round-off
_JOINT_LIMIT_FIELDS = ("velocity_limits_rad_s", "acceleration_limits_rad_s2")


def _joint_limits(meta: dict[str, Any], where: str) -> dict[str, np.ndarray]:
    """The joint_trajectory metadata's limits as arrays; a PlanError naming the first bad field."""
    field_name = "joint_trajectory"
    if list(meta.get("joints", [])) != list(ARM_JOINTS):
        raise PlanError(
            f"{where}: metadata field {field_name}.joints: expected the Panda's arm joints {list(ARM_JOINTS)}, "
            f"got {meta.get('joints')!r}"
        )
    out: dict[str, np.ndarray] = {}
    pos = meta.get("position_limits_rad")
    try:
        lim = np.array(pos, dtype=np.float64)
    except (TypeError, ValueError):
        lim = np.zeros(0)
    if lim.shape != (N_JOINTS, 2) or not np.all(np.isfinite(lim)) or np.any(lim[:, 0] >= lim[:, 1]):
        raise PlanError(
            f"{where}: metadata field {field_name}.position_limits_rad: expected 7 [lower, upper] pairs with "
            f"lower < upper (rad), got {pos!r}"
        )
    out["position_limits_rad"] = lim
    for name in _JOINT_LIMIT_FIELDS:
        value = meta.get(name)
        ok = (
            isinstance(value, list) and len(value) == N_JOINTS and all(_is_number(x) and x > 0 for x in value)
        )
        if not ok or not np.all(np.isfinite(np.array(value, dtype=np.float64))):
            raise PlanError(
                f"{where}: metadata field {field_name}.{name}: expected 7 positive numbers, got {value!r}"
            )
        out[name] = np.array(value, dtype=np.float64)
    return out


_STATE_ARRAY_SUFFIXES = (".npy", ".csv", ".txt")


def _bare_states_message(path: Path) -> str:
    return (
        f"{path}: a bare state array, not a plan file (.npz with states and metadata); make one with "
        f"`fvrs plan-import {path} --task TASK --example NAME -o plan.npz`"
    )
