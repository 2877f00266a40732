"""State layouts: the names of every coordinate of the env state vector, in one place.

The planner writes plans in these layouts, the shaping functions compare the
coordinates named in ``COMPARED``, and the envs emit observations in them.
Quaternions are (w, x, y, z) as in SAPIEN.
"""

from __future__ import annotations

from typing import Final

TASKS: Final = ("push", "pick-place")

PUSH_LAYOUT: Final[tuple[str, ...]] = (
    "ee_x", "ee_y", "ee_z",
    "obj_x", "obj_y", "obj_z",
    "obj_qw", "obj_qx", "obj_qy", "obj_qz",
)  # fmt: skip
PICK_PLACE_LAYOUT: Final[tuple[str, ...]] = (*PUSH_LAYOUT, "grasp")

LAYOUTS: Final[dict[str, tuple[str, ...]]] = {"push": PUSH_LAYOUT, "pick-place": PICK_PLACE_LAYOUT}

# Coordinates the plan-based distance d(s, p) compares (paper Sec. 5.2 and A.4):
# end effector and object position, never the orientation; pick-and-place adds the grasp flag.
COMPARED: Final[dict[str, tuple[str, ...]]] = {
    "push": ("ee_x", "ee_y", "ee_z", "obj_x", "obj_y", "obj_z"),
    "pick-place": ("ee_x", "ee_y", "ee_z", "obj_x", "obj_y", "obj_z", "grasp"),
}

EE: Final = slice(0, 3)
OBJ_POS: Final = slice(3, 6)
OBJ_QUAT: Final = slice(6, 10)
GRASP: Final = 10


def layout(task: str) -> tuple[str, ...]:
    """State layout (coordinate names) of ``task``."""
    check_task(task)
    return LAYOUTS[task]


def compared_indices(task: str) -> tuple[int, ...]:
    """Indices into the state vector of the coordinates the shaping distance compares."""
    names = layout(task)
    return tuple(names.index(n) for n in COMPARED[task])


def check_task(task: str) -> str:
    """Return ``task`` if it is a known task name, else raise a ConfigError naming the choices."""
    from sim.errors import ConfigError

    if task not in LAYOUTS:
        raise ConfigError(f"unknown task {task!r}: expected one of {', '.join(TASKS)}")
    return task
