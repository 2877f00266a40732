"""The scene description: one source of truth for geometry, physics, limits and examples.

World frame: the table top is the plane z = 0, the table centred on the origin.
Both the SAPIEN scenes (``sim.builder``) and the planner's kinematic model
(``planning.model``) are built from a :class:`Scene`. What the Panda's scene
(``sim.panda_scene``) shares with it lies in :class:`TaskScene` and :class:`ExampleTable`.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Mapping
from dataclasses import asdict, dataclass, field, replace
from typing import TYPE_CHECKING, Any, ClassVar, Final, Protocol, Self

from sim.errors import ConfigError
from sim.layout import check_task

# The physics settings the contact solver holds: physics substeps per control step, and how long and how
# far (the end effector's motion) one physics step may be. Measured with the stress runs of
# tests/test_physics_stress.py with these bounds lifted (`python tests/test_physics_stress.py --substeps
# 1,4,5,6,7,8,10 --seeds 20 --steps 2500`): 50,000 random steps a setting (half uniform, half aimed at the
# object's top, noise on) and the 3,072 scripted descents onto the object. The objects' worst sink into the
# table (mm, wholly over it) by substeps of the default 0.5 s, 0.1 m control step:
#
#   substeps        1     4     5     6     7     8     10
#   push          275    15    10   8.6   5.0   4.8   2.3   (1: 89 episodes ended with the box under the table top)
#   pick-place    193   162   168   9.0   4.6   2.5   1.9   (1, 4, 5: 605, 18 and 1 episodes; launched at 1.1-1.9 m/s)
#
# Both the step's length and the end effector's motion per step matter (20,000 random steps each): 8
# substeps of a 1 s control step (0.125 s each) let the disk fall through (407 mm); 4 substeps of a 0.25 s step (0.0625 s, but 25 mm of
# motion each) sank it 17 mm; half the motion (max_step 0.05) in 4 substeps of 0.5 s still let it fall
# through. 8 substeps is the fewest at which every run stays within half the stress tests' 10 mm, so the
# bound is the default's step in 8 substeps: at most MAX_PHYSICS_STEP_S and MAX_SUBSTEP_MOVE_M a physics
# step, and at least MIN_SUBSTEPS substeps, for the Panda too. Its force-limited arm sinks its objects less
# (`--tasks panda-push,panda-pick-place --substeps 1,2,4,8,10 --seeds 2`, 5,000 random steps a setting: the
# box 11, 5.0, 2.7, 0.5 and 0.4 mm, the disk 28, 0.8, 0.1, 1.6 and 3.0 mm), but its 5 cm box sinks 10x the
# default's at 2 substeps, and one bound for every scene is the simpler rule. Making few substeps hold
# failed (1, 4 and 5 substeps, 10,000 random steps and the descents each): SAPIEN's scene-wide enable_ccd
# changed no value, and 50 position and 10 velocity solver iterations (the default 10 and 1) still let
# objects sink under the table top at 1, 4 and 5 substeps (the disk 99 mm at 5) and launched the box at
# 5.3 m/s: the kinematic end effector squeezes the object against the static table, both of infinite mass.
MIN_SUBSTEPS: Final = 8
MAX_PHYSICS_STEP_S: Final = 0.0625  # s: the default 0.5 s control step in MIN_SUBSTEPS
# m of end-effector motion per axis and physics step: the default 0.1 m in MIN_SUBSTEPS
MAX_SUBSTEP_MOVE_M: Final = 0.0125
# More substeps cost time and buy nothing: a push has converged at 10 (within 0.5 % of 40,
# tests/test_envs.py), each substep costs the same (about 0.05 ms for the sphere, 0.3 ms for the Panda), and
# 10**9 of them would hang training. 50 is the authors' 0.01 s physics step (README), 5x the default's cost.
MAX_SUBSTEPS: Final = 50
# Object positions are observed within +-OBS_BOUND m (sim.task_env), so a table may be at most twice that.
OBS_BOUND: Final = 10.0
# A box table's contact pushes an object that has sunk more than half its thickness out through the bottom
# (PhysX separates along the shallower side); objects sink up to 5 mm at the allowed settings, so 2 cm.
MIN_TABLE_THICKNESS: Final = 0.02


@dataclass(frozen=True)
class Table:
    """The table: a box whose top face is z = 0."""

    size_x: float = 3.0
    size_y: float = 3.0
    thickness: float = 0.1
    friction: float = 1.0

    def validate(self) -> None:
        """Raise a ConfigError naming the first field that is no usable value."""
        for name in ("size_x", "size_y"):
            require_number(
                f"table.{name}",
                getattr(self, name),
                (
                    f"a length in (0, {2 * OBS_BOUND:g}] m (the observed positions' range)",
                    lambda v: 0 < v <= 2 * OBS_BOUND,
                ),
            )
        require_number(
            "table.thickness",
            self.thickness,
            (f"a thickness of at least {MIN_TABLE_THICKNESS} m", lambda v: v >= MIN_TABLE_THICKNESS),
        )
        require_number("table.friction", self.friction, FRICTION)

    @property
    def half_size(self) -> tuple[float, float, float]:
        """Half side lengths (x, y, thickness); the top face spans +-x, +-y around the origin."""
        return (self.size_x / 2, self.size_y / 2, self.thickness / 2)


@dataclass(frozen=True)
class BoxObject:
    """The push task's box (full side lengths in metres)."""

    size_x: float = 0.4
    size_y: float = 0.4
    size_z: float = 0.2
    mass_kg: float = 1.0
    friction: float = 0.1
    kind: str = "box"

    def validate(self) -> None:
        """Raise a ConfigError naming the first field that is no usable value."""
        for name in ("size_x", "size_y", "size_z"):
            require_number(f"object.{name}", getattr(self, name), POSITIVE_M)
        require_number("object.mass_kg", self.mass_kg, POSITIVE)
        require_number("object.friction", self.friction, FRICTION)
        if self.kind != "box":
            raise ConfigError(f"object.kind: expected 'box', got {self.kind!r}")

    @property
    def half_size(self) -> tuple[float, float, float]:
        """Half side lengths (x, y, z), the box's own frame."""
        return (self.size_x / 2, self.size_y / 2, self.size_z / 2)

    @property
    def rest_z(self) -> float:
        """Height of the centre when resting on the table."""
        return self.size_z / 2

    @property
    def footprint_radius(self) -> float:
        """Radius of the smallest circle around the footprint (any yaw)."""
        return math.hypot(self.size_x, self.size_y) / 2

    @property
    def top_z(self) -> float:
        """Height of the top face above the centre."""
        return self.size_z / 2

    def footprint_distance(self, u: float, v: float) -> float:
        """Horizontal distance from (u, v), in the box's own frame, to its footprint (0 inside)."""
        hx, hy, _ = self.half_size
        return math.hypot(max(abs(u) - hx, 0.0), max(abs(v) - hy, 0.0))

    def edge_distance(self, ux: float, uy: float) -> float:
        """Distance from the centre to the footprint's edge along the horizontal unit direction (ux, uy), box frame."""
        hx, hy, _ = self.half_size
        return min(hx / max(abs(ux), 1e-12), hy / max(abs(uy), 1e-12))


@dataclass(frozen=True)
class DiskObject:
    """The pick-and-place disk (a cylinder with a vertical axis)."""

    radius: float = 0.2
    height: float = 0.1
    mass_kg: float = 1.0
    friction: float = 0.1
    kind: str = "disk"

    def validate(self) -> None:
        """Raise a ConfigError naming the first field that is no usable value."""
        for name in ("radius", "height"):
            require_number(f"object.{name}", getattr(self, name), POSITIVE_M)
        require_number("object.mass_kg", self.mass_kg, POSITIVE)
        require_number("object.friction", self.friction, FRICTION)
        if self.kind != "disk":
            raise ConfigError(f"object.kind: expected 'disk', got {self.kind!r}")

    @property
    def rest_z(self) -> float:
        """Height of the centre when resting on the table."""
        return self.height / 2

    @property
    def footprint_radius(self) -> float:
        """Radius of the footprint."""
        return self.radius

    @property
    def top_z(self) -> float:
        """Height of the top face above the centre."""
        return self.height / 2

    def footprint_distance(self, u: float, v: float) -> float:
        """Horizontal distance from (u, v), relative to the disk's axis, to its footprint (0 inside)."""
        return max(math.hypot(u, v) - self.radius, 0.0)

    def edge_distance(self, ux: float, uy: float) -> float:
        """Distance from the axis to the footprint's edge along any horizontal unit direction: the radius."""
        return self.radius


@dataclass(frozen=True)
class EndEffector:
    """The spherical end effector ("finger"), moved kinematically."""

    radius: float = 0.06
    friction: float = 0.1

    def validate(self) -> None:
        """Raise a ConfigError naming the first field that is no usable value."""
        require_number("ee.radius", self.radius, POSITIVE_M)
        require_number("ee.friction", self.friction, FRICTION)


@dataclass(frozen=True)
class Control:
    """Timing and action limits of one control step.

    ``substeps`` physics steps of ``step_s / substeps`` seconds make one control
    step; the commanded displacement is spread evenly over them. 10 substeps hold
    the box displacement of a push within 0.5 % of the converged value with no
    visible penetration (``fvrs bench env`` and ``tests/test_envs.py::test_default_substeps_are_converged``).
    The contact solver holds from ``MIN_SUBSTEPS`` (8) to ``MAX_SUBSTEPS`` (50) substeps, physics steps of at
    most ``MAX_PHYSICS_STEP_S`` (0.0625 s) and ``MAX_SUBSTEP_MOVE_M`` (0.0125 m of motion an axis); with fewer
    or longer ones the objects sink through the table (the measurements are at those constants;
    ``tests/test_physics_stress.py`` runs every allowed substep setting).
    """

    step_s: float = 0.5
    substeps: int = 10
    max_step: float = 0.1  # metres per axis per control step

    def validate(self) -> None:
        """Raise a ConfigError naming the first field that is no usable value."""
        require_number("control.step_s", self.step_s, ("a positive number of seconds", lambda v: v > 0))
        n = self.substeps
        if isinstance(n, bool) or not isinstance(n, int) or not MIN_SUBSTEPS <= n <= MAX_SUBSTEPS:
            raise ConfigError(
                f"control.substeps: expected an integer from {MIN_SUBSTEPS} to {MAX_SUBSTEPS} (with fewer physics "
                f"substeps per control step the objects sink through the table; more only cost time), got {n!r}"
            )
        require_number("control.max_step", self.max_step, POSITIVE_M)
        # A little slack for round-off: the default's 0.5 s and 0.1 m in 8 substeps are the bounds themselves.
        if self.step_s > MAX_PHYSICS_STEP_S * n * (1 + 1e-9):
            raise ConfigError(
                f"control.step_s: expected at most {MAX_PHYSICS_STEP_S * n:g} s with {n} substeps (physics steps "
                f"of at most {MAX_PHYSICS_STEP_S} s; longer ones let the objects sink through the table), "
                f"got {self.step_s!r}"
            )
        if self.max_step > MAX_SUBSTEP_MOVE_M * n * (1 + 1e-9):
            raise ConfigError(
                f"control.max_step: expected at most {MAX_SUBSTEP_MOVE_M * n:g} m with {n} substeps (the end "
                f"effector moving at most {MAX_SUBSTEP_MOVE_M} m a physics step; farther lets the objects sink "
                f"through the table), got {self.max_step!r}"
            )

    @property
    def dt_s(self) -> float:
        """Physics time step."""
        return self.step_s / self.substeps

    @property
    def max_speed(self) -> float:
        """Fastest end-effector speed (m/s): ``max_step`` along every axis in one control step."""
        return self.max_step * math.sqrt(3) / self.step_s


@dataclass(frozen=True)
class Workspace:
    """Bounds of the end-effector centre (world frame, metres).

    x and y stop at the table's edges (the authors' code: 1.7, beyond the table);
    the lowest z leaves the sphere 5 mm above the table (the authors': 30 mm
    into it, which a kinematic sphere cannot feel).
    """

    x: tuple[float, float] = (-1.5, 1.5)
    y: tuple[float, float] = (-1.5, 1.5)
    z: tuple[float, float] = (0.065, 1.0)

    def validate(self) -> None:
        """Raise a ConfigError unless every axis is a (low, high) pair of finite numbers with low < high and
        the lowest z is not below the table top (z = 0)."""
        for axis in ("x", "y", "z"):
            b = getattr(self, axis)
            if not (
                isinstance(b, tuple | list)
                and len(b) == 2
                and all(_is_finite_number(v) for v in b)
                and b[0] < b[1]
            ):
                raise ConfigError(
                    f"workspace.{axis}: expected (low, high) finite bounds in metres with low < high, got {b!r}"
                )
        # x and y may reach beyond the table (the authors' +-1.7): the end effector moves in the air there.
        if self.z[0] < 0.0:
            raise ConfigError(
                f"workspace.z: expected a lowest z >= 0 (the end effector's centre not below the table top), "
                f"got {self.z!r}"
            )

    @property
    def low(self) -> tuple[float, float, float]:
        return (self.x[0], self.y[0], self.z[0])

    @property
    def high(self) -> tuple[float, float, float]:
        return (self.x[1], self.y[1], self.z[1])


@dataclass(frozen=True)
class Grasp:
    """The "sticky" grasp region of the pick-and-place disk (the red area, paper Fig. 6a).

    A grasp happens at the end of a step when the end effector is within
    ``radius_xy`` of the disk's axis and 0 < ee_z - disk_z < ``max_dz``.
    """

    radius_xy: float = 0.08
    max_dz: float = 0.116

    def validate(self) -> None:
        """Raise a ConfigError naming the first field that is no usable value."""
        require_number("grasp.radius_xy", self.radius_xy, POSITIVE_M)
        require_number("grasp.max_dz", self.max_dz, POSITIVE_M)

    def contains(self, dx: float, dy: float, dz: float) -> bool:
        """Whether an end effector at (dx, dy, dz) from the disk's centre (world frame) is in the region.

        The one grasp test: the env grasps (``sim.pick_place``) and the planner places its
        grasp (``planning.planner``) with it.
        """
        return bool(dx**2 + dy**2 < self.radius_xy**2 and 0.0 < dz < self.max_dz)


@dataclass(frozen=True)
class Example:
    """A named start/goal: end-effector start (x, y, z), object start (x, y), goal (x, y)."""

    name: str
    ee_start: tuple[float, ...]  # (x, y, z)
    object_start: tuple[float, ...]  # (x, y)
    goal: tuple[float, ...]  # (x, y)
    figure: str = ""

    def validate(self) -> None:
        """Raise a ConfigError unless the start and goal are vectors of finite numbers of the right length."""
        if not isinstance(self.name, str):
            raise ConfigError(f"example.name: expected a string, got {self.name!r}")
        for name, n in (("ee_start", 3), ("object_start", 2), ("goal", 2)):
            v = getattr(self, name)
            if not (isinstance(v, tuple | list) and len(v) == n and all(_is_finite_number(x) for x in v)):
                raise ConfigError(f"example.{name}: expected {n} finite numbers (metres), got {v!r}")


@dataclass(frozen=True)
class ExampleTable(Mapping[str, Example]):
    """The named start/goal configurations of one task, by name (in their order)."""

    task: str
    examples: tuple[Example, ...]

    def __post_init__(self) -> None:
        names = [e.name for e in self.examples]
        if len(set(names)) != len(names):
            raise ValueError(f"{self.task} examples: each name once, got {names}")

    def __getitem__(self, name: str) -> Example:
        for e in self.examples:
            if e.name == name:
                return e
        raise KeyError(name)

    def __iter__(self) -> Iterator[str]:
        return (e.name for e in self.examples)

    def __len__(self) -> int:
        return len(self.examples)

    def resolve(
        self,
        example: str | None,
        *,
        ee_start: tuple[float, float, float] | None = None,
        object_start: tuple[float, float] | None = None,
        goal: tuple[float, float] | None = None,
    ) -> Example:
        """The start and goal of a scene of this task: the example named ``example``, with the explicit
        coordinates given overriding its (then named ``custom``); with ``example=None`` all three must be
        given. A ConfigError names an unknown example (and the known ones) or the missing coordinates."""
        if example is not None:
            if example not in self:
                raise ConfigError(
                    f"unknown {self.task} example {example!r}: expected one of {', '.join(self)}"
                )
            ex = self[example]
        else:
            missing = [
                n
                for n, v in (("ee_start", ee_start), ("object_start", object_start), ("goal", goal))
                if v is None
            ]
            if missing:
                raise ConfigError(f"without an example, give {', '.join(missing)}")
            ex = Example("custom", (0.0, 0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
        if ee_start is not None or object_start is not None or goal is not None:
            ex = Example(
                "custom",
                _vec(ee_start, 3, "ee_start") if ee_start is not None else ex.ee_start,
                _vec(object_start, 2, "object_start") if object_start is not None else ex.object_start,
                _vec(goal, 2, "goal") if goal is not None else ex.goal,
            )
        return ex


def example_tables(*tables: ExampleTable) -> dict[str, ExampleTable]:
    """``tables`` by their task."""
    return {t.task: t for t in tables}


EXAMPLES: dict[str, ExampleTable] = example_tables(
    ExampleTable(
        "push",
        (
            Example("paper", (-0.6, 0.5, 0.09), (-0.6, -0.3), (1.0, 0.7), "paper Fig. 2"),
            Example(
                "easy",
                (-1.0, 0.0, 0.09),
                (-0.5, 0.0),
                (0.6, 0.0),
                "paper Fig. 5a-c (the very simple example)",
            ),
            Example(
                "hard",
                (0.9, 0.9, 0.09),
                (0.3, -0.2),
                (-0.9, 0.8),
                "paper Fig. 5d-f (move around the box, then two pushes)",
            ),
        ),
    ),
    ExampleTable(
        "pick-place",
        (
            Example("paper", (-0.8, -0.3, 0.09), (0.5, -0.6), (1.0, 0.7), "paper Fig. 6e/f"),
            Example("second", (0.8, 0.9, 0.09), (-0.6, 0.5), (0.7, -0.8), "paper Fig. 6a-c"),
        ),
    ),
)


class GraspRegion(Protocol):
    """Where the end effector grasps the disk: :class:`Grasp` or ``sim.panda_scene.PandaGrasp``."""

    @property
    def max_dz(self) -> float: ...

    def validate(self) -> None: ...

    def contains(self, dx: float, dy: float, dz: float) -> bool: ...


class TaskScene(ABC):
    """What the sphere's :class:`Scene` and the Panda's ``sim.panda_scene.PandaScene`` share: the parts of a
    task instance but the end effector, how one is made from a named example (:meth:`make`), rebuilt from
    its dictionary (:meth:`from_dict`) and validated (:meth:`validate`).

    A subclass names its examples (``example_tables``), its pick-and-place task, the default parts of a
    task, and the checks of its end effector.
    """

    task: str
    example: Example
    table: Table
    object: BoxObject | DiskObject
    control: Control
    workspace: Workspace
    grasp: GraspRegion | None
    noise_p: float
    goal_tolerance: float

    example_tables: ClassVar[dict[str, ExampleTable]]
    pick_place_task: ClassVar[str]
    description: ClassVar[str]  # what from_dict's error calls a malformed one
    grasp_type: ClassVar[Callable[..., GraspRegion]]  # the grasp region's class
    start_overlap: ClassVar[tuple[str, str]]  # the error's words for an overlap and for the distance

    if TYPE_CHECKING:  # every subclass is a dataclass
        __dataclass_fields__: ClassVar[dict[str, Any]]

        def __init__(self, **fields: Any) -> None: ...

    @property
    def picks(self) -> bool:
        """Whether the task is pick-and-place (else push)."""
        return self.task == self.pick_place_task

    @property
    def goal_position(self) -> tuple[float, float, float]:
        """3-D goal of the object's centre: the goal xy, resting on the table."""
        x, y = self.example.goal
        return (x, y, self.object.rest_z)

    @property
    def object_start_position(self) -> tuple[float, float, float]:
        """3-D start of the object's centre, resting on the table."""
        x, y = self.example.object_start
        return (x, y, self.object.rest_z)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary; :meth:`from_dict` inverts it."""
        return asdict(self)

    # -- what a subclass supplies -------------------------------------------------------
    @staticmethod
    @abstractmethod
    def check_task_name(task: str) -> str:
        """Return ``task`` if this kind of scene has it, else raise a ConfigError naming the choices."""

    @classmethod
    @abstractmethod
    def default_parts(cls, picks: bool) -> dict[str, Any]:
        """The ``object``, ``grasp`` and ``control`` of a push (or, ``picks``, pick-and-place) scene."""

    @classmethod
    @abstractmethod
    def effector_from_dict(cls, d: dict[str, Any]) -> dict[str, Any]:
        """The end effector's fields of a scene rebuilt from :meth:`to_dict`'s output ``d``."""

    @abstractmethod
    def effector_parts(self) -> list[Any]:
        """The parts of the end effector that validate themselves."""

    @abstractmethod
    def check_grasp(self) -> None:
        """Raise a ConfigError unless the grasp region (if any) fits the object and the end effector."""

    def check_ee_start(self) -> None:
        """Raise a ConfigError unless the end effector can start where the example says."""
        check_ee_start_in_workspace(self.example, self.workspace)

    def check_object_reachable(self, what: str, name: str, xy: tuple[float, ...]) -> None:
        """Raise a ConfigError unless the end effector reaches the object at ``xy`` (its start or goal,
        ``what``; the example's field ``name``)."""
        check_object_in_workspace(name, xy, self.workspace)

    @abstractmethod
    def start_distance(self) -> float:
        """The end effector's distance to the object at the start (0 or less where they overlap)."""

    # -- the shared parts ------------------------------------------------------------------
    @classmethod
    def make(
        cls,
        task: str,
        example: str | None = "paper",
        *,
        ee_start: tuple[float, float, float] | None = None,
        object_start: tuple[float, float] | None = None,
        goal: tuple[float, float] | None = None,
        noise_p: float | None = None,
        substeps: int | None = None,
        step_s: float | None = None,
    ) -> Self:
        """Build and validate a scene for ``task`` from a named example and/or explicit coordinates.

        Explicit coordinates override the example's; with ``example=None`` all three
        (``ee_start``, ``object_start``, ``goal``) must be given.
        """
        cls.check_task_name(task)
        ex = cls.example_tables[task].resolve(
            example, ee_start=ee_start, object_start=object_start, goal=goal
        )
        parts = cls.default_parts(task == cls.pick_place_task)
        parts["control"] = control_with(parts["control"], substeps=substeps, step_s=step_s)
        scene = cls(task=task, example=ex, noise_p=0.1 if noise_p is None else float(noise_p), **parts)
        scene.validate()
        return scene

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Self:
        """Rebuild a scene from :meth:`to_dict`'s output, validating it."""
        try:
            obj_d = dict(d["object"])
            obj_cls = {"box": BoxObject, "disk": DiskObject}[obj_d.get("kind", "box")]
            ex = dict(d["example"])
            for k in ("ee_start", "object_start", "goal"):
                ex[k] = tuple(ex[k])
            fields = {
                "task": d["task"],
                "example": Example(**ex),
                "table": Table(**d["table"]),
                "object": obj_cls(**obj_d),
                **cls.effector_from_dict(d),
                "control": Control(**d["control"]),
                "workspace": Workspace(**{k: tuple(v) for k, v in d["workspace"].items()}),
                "grasp": cls.grasp_type(**d["grasp"]) if d.get("grasp") else None,
                "noise_p": float(d["noise_p"]),
                "goal_tolerance": float(d["goal_tolerance"]),
            }
            scene = cls(**fields)
        except (KeyError, TypeError, ValueError) as e:
            raise ConfigError(f"malformed {cls.description} description: {type(e).__name__}: {e}") from None
        scene.validate()
        return scene

    def validate(self) -> None:
        """Raise a ConfigError naming the first unusable value: a field out of its range, or a start or
        goal that is off the table, out of the end effector's reach or overlapping the object."""
        self.check_task_name(self.task)
        parts = [self.example, self.table, self.object, *self.effector_parts(), self.control, self.workspace]
        for part in [*parts, self.grasp] if self.grasp is not None else parts:
            part.validate()
        expected = DiskObject if self.picks else BoxObject
        if not isinstance(self.object, expected):
            raise ConfigError(
                f"object: the {self.task} task needs a {expected.__name__}, got {type(self.object).__name__}"
            )
        if self.picks and self.grasp is None:
            raise ConfigError(f"grasp: the {self.task} task needs a grasp region, got none")
        self.check_grasp()
        require_number("noise_p", self.noise_p, ("a probability in [0, 1]", lambda v: 0.0 <= v <= 1.0))
        check_goal_tolerance(self.goal_tolerance, self.object)
        ex = self.example
        check_step_fits_workspace(self.control, self.workspace)
        self.check_ee_start()
        for what, name, xy in (("object start", "object_start", ex.object_start), ("goal", "goal", ex.goal)):
            check_object_on_table(what, xy, self.object, self.table)
            self.check_object_reachable(what, name, xy)
        d = self.start_distance()
        if d <= 0.0:
            overlaps, distance = self.start_overlap
            raise ConfigError(
                f"end-effector start {ex.ee_start} {overlaps} at {ex.object_start} ({distance} {d:.3f})"
            )


@dataclass(frozen=True)
class Scene(TaskScene):
    """Everything that defines one task instance: geometry, physics, limits, noise and start/goal."""

    example_tables: ClassVar[dict[str, ExampleTable]] = EXAMPLES
    pick_place_task: ClassVar[str] = "pick-place"
    description: ClassVar[str] = "scene"
    start_overlap: ClassVar[tuple[str, str]] = ("overlaps the object", "signed distance")
    grasp_type: ClassVar[type[Grasp]] = Grasp

    task: str
    example: Example
    table: Table = field(default_factory=Table)
    object: BoxObject | DiskObject = field(default_factory=BoxObject)
    ee: EndEffector = field(default_factory=EndEffector)
    control: Control = field(default_factory=Control)
    workspace: Workspace = field(default_factory=Workspace)
    grasp: Grasp | None = None
    noise_p: float = 0.1  # probability that a step's displacement is replaced by a random one
    goal_tolerance: float = 0.1  # success: 3-D object-goal distance below this

    def push_reach_along(self, ux: float, uy: float) -> float:
        """Horizontal distance from the object's centre to the end-effector centre touching its side along the
        unit direction (ux, uy) (object frame): the distance to the footprint's edge plus the end-effector radius.
        """
        return self.object.edge_distance(ux, uy) + self.ee.radius

    @property
    def push_reach(self) -> tuple[float, float]:
        """The end-effector centre's distance from the object's centre when touching the middle of an x face
        and of a y face: half size + end-effector radius (0.26 m for the default box)."""
        return (self.push_reach_along(1.0, 0.0), self.push_reach_along(0.0, 1.0))

    @property
    def top_contact_height(self) -> float:
        """Height of the end-effector centre above the object's centre when it touches the object's top face."""
        return self.object.top_z + self.ee.radius

    @property
    def press_angle_rad(self) -> float:
        """Steepest contact (angle from the vertical) at which the end effector may push the object.

        Touching the object's top edge more steeply than the friction angles of the
        object-table and end effector-object contacts together (PhysX averages the two
        materials' coefficients; with the defaults atan(0.55) + atan(0.1) = 34.5 deg), the
        end effector presses the object into the table harder than the table lets it slide
        away, and a kinematic sphere forces it through the table. Just beyond that angle the
        object does slide, but each push still presses it down by cot(angle) times the push
        and sinks it up to 9 mm for a substep; from 60 deg within 3 mm
        (tests/test_physics_stress.py). So: 60 deg, or 10 deg beyond the friction angles if
        those are steeper.
        """
        o = self.object
        mu_table = (self.table.friction + o.friction) / 2
        mu_ee = (self.ee.friction + o.friction) / 2
        wedge = math.atan(mu_table) + math.atan(mu_ee)
        return min(max(math.radians(60.0), wedge + math.radians(10.0)), math.pi / 2)

    @property
    def press_reach(self) -> float:
        """How far beyond the object's footprint (horizontally) the end effector rests on its top.

        Within this distance of the footprint, a sphere touching the object from above
        would press at a steeper angle than :attr:`press_angle_rad`; the env treats the
        object's top there as a floor (:meth:`rest_height`). With the defaults 0.052 m.
        """
        return self.ee.radius * math.sin(self.press_angle_rad)

    def rest_height(self, footprint_distance: float) -> float:
        """Height of the end-effector centre above the object's top face when resting on it.

        ``footprint_distance`` is the centre's horizontal distance to the footprint (0 above it).
        """
        r = self.ee.radius
        return math.sqrt(max(r * r - footprint_distance * footprint_distance, 0.0))

    @staticmethod
    def check_task_name(task: str) -> str:
        """Return ``task`` if it is a sphere task, else raise a ConfigError naming the choices."""
        return check_task(task)

    @classmethod
    def default_parts(cls, picks: bool) -> dict[str, Any]:
        """The default box (or, ``picks``, disk and grasp region) and control step."""
        return {
            "object": DiskObject() if picks else BoxObject(),
            "grasp": Grasp() if picks else None,
            "control": Control(),
        }

    @classmethod
    def effector_from_dict(cls, d: dict[str, Any]) -> dict[str, Any]:
        """The end-effector sphere of a scene's dictionary."""
        return {"ee": EndEffector(**d["ee"])}

    def effector_parts(self) -> list[Any]:
        """The end-effector sphere."""
        return [self.ee]

    def check_grasp(self) -> None:
        """Raise a ConfigError unless the grasp region lies on the disk's top: within its radius, and up to
        one end-effector radius above the height at which the end effector rests on the top (which must be
        inside, or the end effector, stopped there, could never grasp)."""
        g = self.grasp
        if g is None:
            return
        o = self.object
        if isinstance(o, DiskObject) and g.radius_xy > o.radius:
            raise ConfigError(
                f"grasp.radius_xy: expected at most the disk's radius {o.radius:g} m (the region lies on its top), "
                f"got {g.radius_xy!r}"
            )
        low, high = self.top_contact_height, self.top_contact_height + self.ee.radius
        if not low < g.max_dz <= high:
            raise ConfigError(
                f"grasp.max_dz: expected a height in ({low:g}, {high:g}] m above the object's centre (above the "
                f"end effector resting on its top, within one end-effector radius), got {g.max_dz!r}"
            )

    def start_distance(self) -> float:
        """The sphere's signed distance to the object."""
        ex = self.example
        return sphere_object_distance(self, ex.ee_start, ex.object_start)


make_scene = Scene.make


def control_with(control: Control, *, substeps: int | None = None, step_s: float | None = None) -> Control:
    """``control`` with the ``substeps`` and ``step_s`` given replacing its own."""
    if substeps is None and step_s is None:
        return control
    return replace(
        control,
        substeps=int(substeps) if substeps is not None else control.substeps,
        step_s=float(step_s) if step_s is not None else control.step_s,
    )


def check_step_fits_workspace(control: Control, workspace: Workspace) -> None:
    """Raise a ConfigError unless one control step (``control.max_step`` an axis) fits the workspace's
    smallest extent."""
    ws = workspace
    widest_step = min(ws.x[1] - ws.x[0], ws.y[1] - ws.y[0], ws.z[1] - ws.z[0])
    if control.max_step > widest_step:
        raise ConfigError(
            f"control.max_step: expected at most {widest_step:g} m (the workspace's smallest extent) per "
            f"control step, got {control.max_step!r}"
        )


def check_ee_start_in_workspace(example: Example, workspace: Workspace) -> None:
    """Raise a ConfigError naming the axis on which the end-effector start lies outside the workspace."""
    ws = workspace
    for axis, v, (lo, hi) in zip("xyz", example.ee_start, (ws.x, ws.y, ws.z)):
        if not lo <= v <= hi:
            raise ConfigError(f"end-effector start {axis} = {v} lies outside the workspace [{lo}, {hi}]")


def check_object_on_table(
    what: str, xy: tuple[float, ...], obj: BoxObject | DiskObject, table: Table
) -> None:
    """Raise a ConfigError unless the object's footprint, centred at ``xy`` (its start or goal,
    ``what``), lies on the table."""
    (tx, ty, _), r = table.half_size, obj.footprint_radius
    x, y = xy
    if abs(x) + r > tx or abs(y) + r > ty:
        raise ConfigError(
            f"{what} ({x}, {y}) puts the object off the table: its centre must stay "
            f"{r:.3f} inside the {table.size_x} x {table.size_y} table"
        )


def check_object_in_workspace(name: str, xy: tuple[float, ...], workspace: Workspace) -> None:
    """Raise a ConfigError unless the object's centre at ``xy`` (the example's field ``name``, ``object_start``
    or ``goal``) lies within the workspace's x and y bounds, where the end effector reaches it."""
    ws = workspace
    x, y = xy
    if not (ws.x[0] <= x <= ws.x[1] and ws.y[0] <= y <= ws.y[1]):
        raise ConfigError(
            f"example.{name}: expected a point within workspace.x {ws.x} and workspace.y {ws.y} (where the end "
            f"effector reaches the object), got ({x}, {y})"
        )


def check_goal_tolerance(tolerance: Any, obj: BoxObject | DiskObject) -> None:
    """Raise a ConfigError unless ``tolerance`` (the success distance) is positive and at most the object's
    footprint radius: a success is the object over its goal, not anywhere on the table."""
    r = obj.footprint_radius
    require_number(
        "goal_tolerance",
        tolerance,
        (f"a distance in (0, {r:g}] m (the object's footprint radius)", lambda v: 0 < v <= r),
    )


def _vec(v: Any, n: int, name: str) -> tuple[float, ...]:
    try:
        out = tuple(float(x) for x in v)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be {n} numbers, got {v!r}") from None
    if len(out) != n or not all(math.isfinite(x) for x in out):
        raise ConfigError(f"{name} must be {n} finite numbers, got {v!r}")
    return out


def sphere_object_distance(scene: Scene, ee: tuple[float, ...], obj_xy: tuple[float, ...]) -> float:
    """Signed distance between the end-effector sphere and the upright, axis-aligned object resting at obj_xy."""
    o = scene.object
    dx, dy, dz = ee[0] - obj_xy[0], ee[1] - obj_xy[1], ee[2] - o.rest_z
    if isinstance(o, BoxObject):
        hx, hy, hz = o.half_size
        q = (abs(dx) - hx, abs(dy) - hy, abs(dz) - hz)
        outside = math.sqrt(sum(max(c, 0.0) ** 2 for c in q))
        inside = min(max(q), 0.0)
        return outside + inside - scene.ee.radius
    r = math.hypot(dx, dy) - o.radius
    h = abs(dz) - o.height / 2
    outside = math.hypot(max(r, 0.0), max(h, 0.0))
    return outside + min(max(r, h), 0.0) - scene.ee.radius


def validate(scene: Scene) -> None:
    """Raise a ConfigError naming the problem if the scene's start/goal or parameters are unusable."""
    scene.validate()


# (what a number must be, the test) pairs for require_number
POSITIVE = ("a positive finite number", lambda v: v > 0)
POSITIVE_M = ("a positive finite number of metres", lambda v: v > 0)
NON_NEGATIVE = ("a finite number >= 0", lambda v: v >= 0)
# Frictionless contacts are refused too: the press angle (Scene.press_angle_rad) and the pushes the
# planner plans assume that the table holds the object back.
FRICTION = ("a positive finite friction coefficient", lambda v: v > 0)


def _is_finite_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def require_number(name: str, value: Any, rule: tuple[str, Callable[[float], bool]]) -> None:
    """Raise a ConfigError naming field ``name`` unless ``value`` is a finite number that passes ``rule``."""
    expected, ok = rule
    if not (_is_finite_number(value) and ok(value)):
        raise ConfigError(f"{name}: expected {expected}, got {value!r}")
