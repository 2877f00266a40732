"""The Panda tasks' scene description: the sphere tasks' scenes at the arm's scale, with the arm.

World frame as for the sphere (``sim.scene``): the table top is the plane z = 0, the table
centred on the origin. The Panda stands just off the table's -x edge, its base on the table
top's plane (``PandaArm.base_xyz``), so the whole table top lies in front of it. Lengths are
the sphere scene's at 1/4 scale: a 0.1 x 0.1 x 0.05 box (the sphere's 0.4 x 0.4 x 0.2), a
0.025 goal tolerance (0.1), a 0.025 m bound on each axis of the step (0.1). The disk is the
exception: the fingers open 8 cm, so it is 5 cm across, not 10 (see :class:`PandaGrasp`).

The SAPIEN scene (``sim.panda_builder``), the env's IK (``sim.panda_robot``) and the planner's
collision model (``planning.panda_model``) are all built from a :class:`PandaScene`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Final

from sim.errors import ConfigError
from sim.layout import TASKS
from sim.panda_layout import PANDA_TASKS, SPHERE_TASK, check_panda_task
from sim.panda_robot import FINGER_OPEN, MOUNT_CLEARANCE, PAD_HALF_SIZE
from sim.scene import (
    FRICTION,
    POSITIVE,
    BoxObject,
    Control,
    DiskObject,
    Example,
    ExampleTable,
    Table,
    TaskScene,
    Workspace,
    check_ee_start_in_workspace,
    example_tables,
    require_number,
)

# The Panda scene's lengths are the sphere scene's times this (the module docstring lists them). Whatever
# is a length in the sphere tasks' settings scales with it too: the shaping width sigma and the success
# distance of the evaluation (``length_scale``); dimensionless settings (K, gamma, noise) do not.
PANDA_SCALE: Final = 0.25
# More damped least-squares steps per control step buy nothing (two leave 0.08 mm to the target, see
# PandaArm) and each costs a Jacobian; a bound keeps a plan file's value from stalling every step.
MAX_IK_ITERATIONS: Final = 10


@dataclass(frozen=True)
class PandaArm:
    """The Franka Panda: where its base stands, its joint drives and its IK controller.

    Drives: every joint is a PhysX PD drive (force mode) towards a target that the controller
    moves each physics substep, with the target's velocity as feed-forward; gravity is off for
    the arm's links (the drives would otherwise sag under it; a real Panda compensates gravity
    too). ManiSkill3's Panda gains (1000 N m/rad, 100 N m s/rad) left the end effector a median
    6 mm (at most 16 mm) behind its target under random steps; 10x the stiffness and 5x the
    damping (time constant damping / stiffness = 0.05 s, half a control step) a median 0.9 mm
    (at most 4 mm); the force limit is ManiSkill's. IK: ``ik_iterations`` damped least-squares
    steps per control step (``sim.panda_robot.ArmKinematics``) with damping ``ik_damping``
    (one step left a median 1.1 mm to the target, two 0.08 mm), joint targets kept
    ``joint_margin`` inside the joint limits. The commanded end-effector target may lead the
    measured end effector by at most ``max_lag`` (m) at the start of a step: an arm blocked by
    an obstacle then presses with a bounded force instead of one that grows every step.
    """

    base_xyz: tuple[float, ...] = (-0.5, 0.0, 0.0)
    stiffness: float = 10000.0  # N m / rad
    damping: float = 500.0  # N m s / rad
    force_limit: float = 100.0  # N m
    finger_stiffness: float = 1000.0  # N / m
    finger_damping: float = 100.0  # N s / m
    finger_force_limit: float = 100.0  # N
    friction: float = 0.1  # of every link, the fingertips' as the sphere end effector's
    ik_damping: float = 0.05  # lambda of the damped least squares (m and rad weighted alike)
    ik_iterations: int = 2  # damped least-squares steps per control step
    joint_margin: float = 0.01  # rad
    max_lag: float = 0.01  # m
    # How far from the base's vertical axis (m, horizontally) the end-effector target may go. With the
    # hand pointing down the arm stretches out straight (a singular posture) at 0.78-0.80 m; there the
    # IK's steps and the drives' tracking degrade, the arm swings and flings a held disk at 1.5 m/s.
    max_reach: float = 0.74

    def validate(self) -> None:
        """Raise a ConfigError naming the first field that is no usable value."""
        b = self.base_xyz
        if not (
            isinstance(b, tuple | list)
            and len(b) == 3
            and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in b)
        ):
            raise ConfigError(f"arm.base_xyz: expected 3 finite numbers (m), got {b!r}")
        for name in ("stiffness", "damping", "force_limit", "finger_stiffness", "finger_damping"):
            require_number(f"arm.{name}", getattr(self, name), POSITIVE)
        require_number("arm.finger_force_limit", self.finger_force_limit, POSITIVE)
        require_number("arm.friction", self.friction, FRICTION)
        require_number("arm.ik_damping", self.ik_damping, POSITIVE)
        n = self.ik_iterations
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_IK_ITERATIONS:
            raise ConfigError(
                f"arm.ik_iterations: expected an integer from 1 to {MAX_IK_ITERATIONS}, got {n!r}"
            )
        require_number(
            "arm.joint_margin", self.joint_margin, ("a margin in [0, 0.1) rad", lambda v: 0 <= v < 0.1)
        )
        require_number("arm.max_lag", self.max_lag, POSITIVE)
        require_number(
            "arm.max_reach", self.max_reach, ("a distance in [0.3, 0.8] m", lambda v: 0.3 <= v <= 0.8)
        )


@dataclass(frozen=True)
class PandaGrasp:
    """Where the open fingers surround the disk, so that closing them grasps it.

    The disk's axis lies within ``radius_xy`` of the end effector (horizontally; the open
    pads' inner faces stand 4 cm either side of it, so with a 2.5 cm radius up to 1.5 cm
    off-axis the fingers come down beside the disk, not on it), and the end effector lies
    between ``min_dz`` and ``max_dz`` above the disk's centre (the pads beside the disk's side).

    The grasp is the paper's sticky one, made visible: inside the region the fingers close to
    the disk's surface and the disk attaches to the hand, kinematically, at the offset it had. Not a friction grasp: under the 10 % random steps a
    friction grasp slips or drops the disk depending on solver details, the action has no
    gripper command (it stays the 3-D displacement of the sphere task), and the grasp flag
    then means exactly what it means for the sphere (held from the grasp until reset), which
    the plan and the shaping compare.
    """

    radius_xy: float = 0.015
    min_dz: float = -0.02
    max_dz: float = 0.02

    def validate(self) -> None:
        """Raise a ConfigError naming the first field that is no usable value."""
        require_number("grasp.radius_xy", self.radius_xy, POSITIVE)
        require_number("grasp.min_dz", self.min_dz, ("a finite number of metres", lambda v: True))
        require_number(
            "grasp.max_dz", self.max_dz, (f"a number above min_dz {self.min_dz}", lambda v: v > self.min_dz)
        )

    def contains(self, dx: float, dy: float, dz: float) -> bool:
        """Whether an end effector at (dx, dy, dz) from the disk's centre (world frame) is in the region."""
        return bool(dx * dx + dy * dy < self.radius_xy**2 and self.min_dz < dz < self.max_dz)


PANDA_EXAMPLES: dict[str, ExampleTable] = example_tables(
    ExampleTable(
        "panda-push",
        (
            Example(
                "paper",
                (-0.12, 0.1, 0.06),
                (-0.12, -0.1),
                (0.16, 0.12),
                "paper Fig. 2 at the arm's scale (two pushes)",
            ),
            Example(
                "easy", (-0.2, 0.0, 0.03), (-0.1, 0.0), (0.175, 0.0), "paper Fig. 5a-c: one straight push"
            ),
            Example(
                "hard",
                (0.2, 0.12, 0.06),
                (0.12, -0.12),
                (-0.18, 0.13),
                "paper Fig. 5d-f: move around the box, then two pushes",
            ),
        ),
    ),
    ExampleTable(
        "panda-pick-place",
        (
            Example(
                "paper", (-0.15, -0.05, 0.1), (0.05, -0.18), (0.1, 0.18), "paper Fig. 6e/f at the arm's scale"
            ),
            Example(
                "second", (0.15, 0.2, 0.1), (-0.1, 0.15), (0.12, -0.2), "paper Fig. 6a-c at the arm's scale"
            ),
        ),
    ),
)

# The defaults of the parts at the arm's scale (see the module docstring).
PANDA_TABLE = Table(size_x=0.8, size_y=0.8, thickness=0.05, friction=1.0)
PANDA_BOX = BoxObject(size_x=0.1, size_y=0.1, size_z=0.05)
PANDA_DISK = DiskObject(radius=0.025, height=0.04)
# 0.1 s control steps of 10 substeps (0.01 s, the step ManiSkill's Panda uses), at most 0.025 m an axis.
PANDA_CONTROL = Control(step_s=0.1, substeps=10, max_step=0.025)
# Where the end effector may go: the part of the table in front of the arm (0.3 to 0.75 m ahead of the
# base; PandaArm.max_reach cuts the far corners), from 15 mm (the pads 6 mm above the table) to 0.3 m high.
PANDA_WORKSPACE = Workspace(x=(-0.2, 0.25), y=(-0.3, 0.3), z=(0.015, 0.3))


@dataclass(frozen=True)
class PandaScene(TaskScene):
    """Everything that defines one Panda task instance: geometry, physics, the arm, limits, noise, start/goal."""

    example_tables: ClassVar[dict[str, ExampleTable]] = PANDA_EXAMPLES
    pick_place_task: ClassVar[str] = "panda-pick-place"
    description: ClassVar[str] = "Panda scene"
    start_overlap: ClassVar[tuple[str, str]] = ("puts the fingertips into the object", "distance")
    grasp_type: ClassVar[type[PandaGrasp]] = PandaGrasp

    task: str
    example: Example
    table: Table = PANDA_TABLE
    object: BoxObject | DiskObject = PANDA_BOX
    arm: PandaArm = field(default_factory=PandaArm)
    control: Control = PANDA_CONTROL
    workspace: Workspace = PANDA_WORKSPACE
    grasp: PandaGrasp | None = None
    noise_p: float = 0.1  # probability that a step's displacement is replaced by a random one
    goal_tolerance: float = 0.025  # success: 3-D object-goal distance below this

    @property
    def sphere_task(self) -> str:
        """The sphere task this one mirrors (its object, success rule and leading state coordinates)."""
        return SPHERE_TASK[self.task]

    @property
    def fingers_open_at_start(self) -> bool:
        """Pick-and-place starts with the fingers open; push keeps them closed (the pads push)."""
        return self.picks

    @property
    def start_finger_position(self) -> float:
        """Finger joint position (m) at the start: open for pick-and-place, closed for push."""
        return FINGER_OPEN if self.fingers_open_at_start else 0.0

    @property
    def push_height(self) -> float:
        """End-effector height for pushing: the pads against the object's side, the fingers' mounts
        (``MOUNT_CLEARANCE`` above the end effector) clear of its top by 5 mm, and the pads above the table."""
        return max(self.object.top_z + self.object.rest_z - MOUNT_CLEARANCE + 0.005, self.workspace.z[0])

    def push_reach_along(self, ux: float, uy: float) -> float:
        """Horizontal distance from the object's centre to the end effector when the closed pads touch its
        side along the unit direction (ux, uy) (object frame, the hand unrotated): the distance to the
        footprint's edge plus the pad block's extent along the direction."""
        hx, hy, _ = PAD_HALF_SIZE
        return self.object.edge_distance(ux, uy) + abs(ux) * hx + abs(uy) * hy

    @property
    def push_reach(self) -> tuple[float, float]:
        """The end effector's distance from the object's centre when the pads touch the middle of an x face
        and of a y face (0.0588 and 0.0652 m for the default box)."""
        return (self.push_reach_along(1.0, 0.0), self.push_reach_along(0.0, 1.0))

    def reach_of(self, x: float, y: float) -> float:
        """Horizontal distance (m) of the world point (x, y) from the arm base's vertical axis."""
        bx, by, _ = self.arm.base_xyz
        return math.hypot(x - bx, y - by)

    @staticmethod
    def check_task_name(task: str) -> str:
        """Return ``task`` if it is a Panda task, else raise a ConfigError naming the choices."""
        return check_panda_task(task)

    @classmethod
    def default_parts(cls, picks: bool) -> dict[str, Any]:
        """The arm's scale's box (or, ``picks``, disk and grasp region) and control step."""
        return {
            "object": PANDA_DISK if picks else PANDA_BOX,
            "grasp": PandaGrasp() if picks else None,
            "control": PANDA_CONTROL,
        }

    @classmethod
    def effector_from_dict(cls, d: dict[str, Any]) -> dict[str, Any]:
        """The arm of a scene's dictionary."""
        arm = dict(d["arm"])
        arm["base_xyz"] = tuple(arm["base_xyz"])
        return {"arm": PandaArm(**arm)}

    def effector_parts(self) -> list[Any]:
        """The arm."""
        return [self.arm]

    def check_grasp(self) -> None:
        """Raise a ConfigError unless, in pick-and-place, the disk fits between the open fingers and the grasp
        region puts the pads beside its side."""
        if not self.picks:
            return
        assert isinstance(self.object, DiskObject) and self.grasp is not None
        if self.object.radius + self.grasp.radius_xy > FINGER_OPEN:
            raise ConfigError(
                f"object.radius {self.object.radius} + grasp.radius_xy {self.grasp.radius_xy}: the open "
                f"fingers stand {FINGER_OPEN} m either side of the hand's axis, so the disk would not fit between"
            )
        # The pads beside the disk's side: the end effector (between the pads) within its height.
        half = self.object.height / 2
        g = self.grasp
        for name, v in (("min_dz", g.min_dz), ("max_dz", g.max_dz)):
            if not -half - 1e-12 <= v <= half + 1e-12:
                raise ConfigError(
                    f"grasp.{name}: expected a height in [{-half:g}, {half:g}] m from the disk's centre (the pads "
                    f"beside its side), got {v!r}"
                )

    def check_ee_start(self) -> None:
        """Raise a ConfigError unless the end-effector start lies in the workspace, within the arm's reach."""
        ex, reach = self.example, self.arm.max_reach
        check_ee_start_in_workspace(ex, self.workspace)
        if self.reach_of(ex.ee_start[0], ex.ee_start[1]) > reach:
            raise ConfigError(
                f"end-effector start {ex.ee_start} lies {self.reach_of(ex.ee_start[0], ex.ee_start[1]):.3f} m from "
                f"the arm's base axis, beyond its reach arm.max_reach = {reach}"
            )

    def check_object_reachable(self, what: str, name: str, xy: tuple[float, ...]) -> None:
        """Raise a ConfigError unless the object at ``xy`` lies in the workspace within the arm's reach."""
        ws, reach = self.workspace, self.arm.max_reach
        x, y = xy
        if not (ws.x[0] <= x <= ws.x[1] and ws.y[0] <= y <= ws.y[1]) or self.reach_of(x, y) > reach:
            raise ConfigError(
                f"{what} ({x}, {y}) lies outside the workspace x {ws.x}, y {ws.y} within arm.max_reach = "
                f"{reach} m of the arm's base, the part of the table the arm reaches"
            )

    def start_distance(self) -> float:
        """The distance of the fingertip pads' bounding box to the object's (:func:`gripper_object_distance`)."""
        ex = self.example
        return gripper_object_distance(self, ex.ee_start, ex.object_start)


def length_scale(task: str) -> float:
    """How the scene of ``task`` scales the sphere scene's lengths: 1 for push and pick-place,
    :data:`PANDA_SCALE` for the Panda tasks; a ConfigError names the choices for other names."""
    if task in PANDA_TASKS:
        return PANDA_SCALE
    if task in TASKS:
        return 1.0
    raise ConfigError(f"unknown task {task!r}: expected one of {', '.join((*TASKS, *PANDA_TASKS))}")


def gripper_object_distance(scene: PandaScene, ee: tuple[float, ...], obj_xy: tuple[float, ...]) -> float:
    """Distance between the fingertip pads' bounding box around the end effector at ``ee`` (the pads open
    or closed as at the start) and the bounding box of the upright object resting at ``obj_xy``; 0 or less
    where they overlap. A conservative check for starts; the planner's model has the exact geometry."""
    hx, hy, hz = PAD_HALF_SIZE
    if scene.fingers_open_at_start:
        hy += FINGER_OPEN
    o = scene.object
    ox, oy, oz = o.half_size if isinstance(o, BoxObject) else (o.radius, o.radius, o.height / 2)
    gaps = (
        abs(ee[0] - obj_xy[0]) - hx - ox,
        abs(ee[1] - obj_xy[1]) - hy - oy,
        abs(ee[2] - o.rest_z) - hz - oz,
    )
    return math.sqrt(sum(max(g, 0.0) ** 2 for g in gaps)) if max(gaps) > 0 else max(gaps)


make_panda_scene = PandaScene.make


__all__ = [
    "PANDA_EXAMPLES",
    "PANDA_SCALE",
    "PANDA_TASKS",
    "PandaArm",
    "PandaGrasp",
    "PandaScene",
    "gripper_object_distance",
    "length_scale",
    "make_panda_scene",
]
