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


def _span(first: str, last: str) -> slice:
    return slice(PICK_PLACE_LAYOUT.index(first), PICK_PLACE_LAYOUT.index(last) + 1)


# Where each part of the state lies, from the names above: index states with these, never with numbers.
EE: Final = _span("ee_x", "ee_z")  # end-effector position (world frame)
EE_XY: Final = _span("ee_x", "ee_y")
OBJ_POS: Final = _span("obj_x", "obj_z")  # object centre (world frame)
POSITIONS: Final = _span("ee_x", "obj_z")  # end-effector and object positions, EE then OBJ_POS
OBJ_XY: Final = _span("obj_x", "obj_y")
OBJ_QUAT: Final = _span("obj_qw", "obj_qz")  # object orientation (w, x, y, z)
GRASP: Final = PICK_PLACE_LAYOUT.index("grasp")  # pick-and-place only: 1.0 while the disk is held

IDENTITY_QUAT_WXYZ: Final = (1.0, 0.0, 0.0, 0.0)  # an upright, unrotated object in OBJ_QUAT's order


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
