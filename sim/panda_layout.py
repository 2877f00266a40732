"""State layouts of the Panda tasks: the sphere tasks' layouts, then the arm's 7 joint positions.

The first coordinates are exactly the sphere task's (``sim.layout``): end-effector position,
object position and quaternion (w, x, y, z), and for pick-and-place the grasp flag. So
``sim.layout``'s slices (``EE``, ``OBJ_POS``, ``OBJ_QUAT``, ``GRASP``) index Panda states too,
and the plan-based distance compares the same coordinates (``COMPARED``) as for the sphere:
never the joints. The joints follow, in ``sim.panda_robot.ARM_JOINTS`` order, in radians.
"""

from __future__ import annotations

from typing import Final

from sim.layout import COMPARED, PICK_PLACE_LAYOUT, PUSH_LAYOUT

PANDA_TASKS: Final = ("panda-push", "panda-pick-place")
# The sphere task each Panda task mirrors: same object, success rule and leading coordinates.
SPHERE_TASK: Final[dict[str, str]] = {"panda-push": "push", "panda-pick-place": "pick-place"}

JOINT_NAMES: Final[tuple[str, ...]] = ("q1", "q2", "q3", "q4", "q5", "q6", "q7")
PANDA_PUSH_LAYOUT: Final[tuple[str, ...]] = (*PUSH_LAYOUT, *JOINT_NAMES)
PANDA_PICK_PLACE_LAYOUT: Final[tuple[str, ...]] = (*PICK_PLACE_LAYOUT, *JOINT_NAMES)
PANDA_LAYOUTS: Final[dict[str, tuple[str, ...]]] = {
    "panda-push": PANDA_PUSH_LAYOUT,
    "panda-pick-place": PANDA_PICK_PLACE_LAYOUT,
}
PANDA_COMPARED: Final[dict[str, tuple[str, ...]]] = {t: COMPARED[s] for t, s in SPHERE_TASK.items()}


def _joints(names: tuple[str, ...]) -> slice:
    return slice(names.index(JOINT_NAMES[0]), names.index(JOINT_NAMES[-1]) + 1)


# Where the joints lie (they follow the grasp flag in pick-and-place, so each task has its own slice).
PUSH_JOINTS: Final = _joints(PANDA_PUSH_LAYOUT)  # 10:17
PICK_PLACE_JOINTS: Final = _joints(PANDA_PICK_PLACE_LAYOUT)  # 11:18
JOINTS: Final[dict[str, slice]] = {"panda-push": PUSH_JOINTS, "panda-pick-place": PICK_PLACE_JOINTS}


def check_panda_task(task: str) -> str:
    """Return ``task`` if it is a Panda task name, else raise a ConfigError naming the choices."""
    from sim.errors import ConfigError

    if task not in PANDA_LAYOUTS:
        raise ConfigError(f"unknown Panda task {task!r}: expected one of {', '.join(PANDA_TASKS)}")
    return task


def panda_layout(task: str) -> tuple[str, ...]:
    """State layout (coordinate names) of a Panda task."""
    return PANDA_LAYOUTS[check_panda_task(task)]


def joints_slice(task: str) -> slice:
    """Where the 7 joint positions lie in a Panda task's state."""
    return JOINTS[check_panda_task(task)]


def panda_compared_indices(task: str) -> tuple[int, ...]:
    """Indices of the coordinates the shaping distance compares: the sphere task's, at the same places."""
    names = panda_layout(task)
    return tuple(names.index(n) for n in PANDA_COMPARED[task])
