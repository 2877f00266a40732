"""Contact phases optimised with CasADi (ipopt) in the kinematic model: one formulation for every end
effector (:class:`ContactPhaseOptimizer`), and the sphere's (:class:`ContactOptimizer`); the Panda's
is ``planning.panda_contact``.

Push (quasi-static): while the end effector pushes the centre of a face, the box
translates with it along that face's normal, without rotating. Only axis-aligned
faces are pushed, so the box goes from start to goal in one straight push when the
goal lies along a face normal, else in two pushes (x then y, or y then x). For each
candidate order a small NLP chooses the signed push lengths (so the pushed faces),
and the stand-off of each pre-push position, keeping the box on the table and the
pre-push positions (and, for an end effector that says so, the push ends) inside the
workspace while minimising end-effector travel; the cheapest candidate wins.

Pick-and-place: the end effector comes straight down onto the disk inside the grasp
region; the carry is a trajectory optimisation (knots one control step
apart, per-axis step bounds, vertical lift and lowering at the ends, the disk
clear of the table in between, smoothness cost) that ends where the disk rests at
the goal.
"""

from __future__ import annotations

import logging
import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from planning.errors import PlanningError
from sim.panda_scene import PandaScene
from sim.scene import BoxObject, DiskObject, Scene

logger = logging.getLogger(__name__)

_IPOPT: dict[str, Any] = {
    "ipopt.print_level": 0,
    "print_time": False,
    "ipopt.sb": "yes",
    "ipopt.max_iter": 200,
}


def solve_or_raise(opti: ca.Opti, failure: str) -> ca.OptiSol:
    """Solve ``opti`` with ipopt (quiet, at most 200 iterations); if it fails, raise a
    :class:`PlanningError` saying ``failure`` and ipopt's return status."""
    opti.solver("ipopt", _IPOPT)
    try:
        return opti.solve()
    except RuntimeError as e:
        raise PlanningError(f"{failure} ({opti.return_status()})") from e


@dataclass(frozen=True)
class ContactSettings:
    """Settings of :class:`ContactOptimizer` (metres).

    ``gap_max`` / ``gap_min``: stand-off between the end effector and the face it is
    about to push (the NLP prefers ``gap_max`` and shrinks it only where the
    workspace ends). ``aligned_tol``: a goal this close to a face normal's line is
    reached by one push. ``grasp_depth``: how far below the grasp region's top the
    grasp point lies (the end effector stays above the disk's top face).
    ``carry_clearance``: height of the disk's bottom above the table while carried.
    ``lift_steps``: knots of vertical lift (and lowering) at the carry's ends.
    """

    gap_max: float = 0.03
    gap_min: float = 0.015
    aligned_tol: float = 1e-6
    pregrasp_height: float = 0.1
    grasp_depth: float = 0.004
    carry_clearance: float = 0.1
    lift_steps: int = 2


@dataclass(frozen=True)
class PushSegment:
    """One quasi-static push (world frame): the end effector goes from ``pre_push`` to ``end``.

    It touches the face at ``contact`` (``gap`` after ``pre_push``); from there the
    box translates with it along ``direction`` from ``box_start`` to ``box_end``.
    """

    direction: np.ndarray
    box_start: np.ndarray
    box_end: np.ndarray
    gap: float
    pre_push: np.ndarray
    contact: np.ndarray
    end: np.ndarray

    def object_position(self, ee: np.ndarray) -> np.ndarray:
        """Box position when the end effector is at ``ee`` on this push's line (the quasi-static model)."""
        travel = float((np.asarray(ee) - self.contact) @ self.direction)
        return self.box_start + self.direction * max(0.0, travel)


@dataclass(frozen=True)
class Grasp:
    """The pick: from ``pre_grasp`` straight down to ``grasp_point``; the disk then hangs ``offset`` below."""

    pre_grasp: np.ndarray
    grasp_point: np.ndarray
    offset: np.ndarray


def push_segments_of(
    axes: tuple[int, ...],
    lengths: np.ndarray,
    gaps: np.ndarray,
    b0: np.ndarray,
    goal: np.ndarray,
    reach: tuple[float, float],
    rest_z: float,
    ee_z: float,
) -> list[PushSegment]:
    """The push segments of a solved push order: push i moves the box (x-y, from ``b0``) by ``lengths[i]``
    along axis ``axes[i]``, the last exactly to ``goal`` (the NLP meets it to ipopt's tolerance), the end
    effector at ``ee_z``, ``reach[axis]`` behind the box's centre (resting at ``rest_z``) while it pushes
    and ``gaps[i]`` further back before."""
    k = len(axes)
    lift = np.array([0.0, 0.0, ee_z - rest_z])
    segs = []
    pos = b0.copy()
    for i, a in enumerate(axes):
        d2 = np.zeros(2)
        d2[a] = math.copysign(1.0, lengths[i])
        nxt = goal.copy() if i == k - 1 else pos + d2 * abs(lengths[i])
        direction = np.array([d2[0], d2[1], 0.0])
        box_start = np.array([pos[0], pos[1], rest_z])
        box_end = np.array([nxt[0], nxt[1], rest_z])
        contact = box_start - direction * reach[a] + lift
        segs.append(
            PushSegment(
                direction=direction,
                box_start=box_start,
                box_end=box_end,
                gap=float(gaps[i]),
                pre_push=contact - direction * gaps[i],
                contact=contact,
                end=box_end - direction * reach[a] + lift,
            )
        )
        pos = nxt
    return segs


def cheapest_push_order(
    delta: np.ndarray,
    tol: float,
    solve: Callable[[tuple[int, ...]], tuple[float, list[PushSegment]]],
) -> tuple[list[PushSegment] | None, list[str]]:
    """The cheapest axis-aligned push sequence that moves the box by ``delta`` (x-y, metres): no push when
    both components are within ``tol``, one along the only other axis, else x then y or y then x.

    ``solve(axes)`` gives an order's (cost, segments) or raises PlanningError. Returns the cheapest
    order's segments (None if every order failed) and the failed orders' messages.
    """
    if np.all(np.abs(delta) <= tol):
        return [], []
    candidates: list[tuple[int, ...]]
    if abs(delta[1]) <= tol:
        candidates = [(0,)]
    elif abs(delta[0]) <= tol:
        candidates = [(1,)]
    else:
        candidates = [(0, 1), (1, 0)]
    best: tuple[float, list[PushSegment]] | None = None
    errors = []
    for axes in candidates:
        try:
            cost, segs = solve(axes)
        except PlanningError as e:
            errors.append(str(e))
            continue
        logger.info("push order %s: cost %.4f", "".join("xy"[a] for a in axes), cost)
        if best is None or cost < best[0]:
            best = (cost, segs)
    return (best[1] if best is not None else None), errors


class ContactPhaseOptimizer(ABC):
    """The contact phases of a scene, one CasADi formulation for every end effector: push segments (box) or
    grasp and carry (disk), as the module docstring describes.

    An end effector supplies where it touches the box (:attr:`push_reach`, at :attr:`push_height`), the
    smoothing of the push NLP (``sign_scale``, ``smoothing``), which of its positions stay inside the
    workspace (``workspace_margin``; ``bound_push_ends``: the push ends too, not only the pre-push
    positions) and what else they keep (:meth:`constrain_push_points`), the stand-off's cost
    (:meth:`gap_cost`), how high the grasp point may lie (:meth:`check_grasp_height`) and what the carry
    must keep besides (:meth:`check_carry`).
    """

    sign_scale: float  # tanh(l / sign_scale) stands in for sign(l) so the NLP stays smooth (m)
    smoothing: float  # under the square roots of the travel cost, so that they stay smooth at 0
    workspace_margin: float  # how far inside the workspace the bounded positions stay (m)
    bound_push_ends: bool

    def __init__(self, scene: Scene | PandaScene, settings: ContactSettings) -> None:
        self.scene = scene
        self.settings = settings

    @property
    @abstractmethod
    def push_reach(self) -> tuple[float, float] | None:
        """The end effector's distance from the box's centre when touching the middle of an x face and of a
        y face (None: no box)."""

    @property
    @abstractmethod
    def push_height(self) -> float:
        """The end effector's height while pushing."""

    @abstractmethod
    def constrain_push_points(self, opti: ca.Opti, points: tuple[Any, ...]) -> None:
        """Constraints on the bounded end-effector positions (x-y) of one push beyond the workspace's."""

    @abstractmethod
    def gap_cost(self, shortfall: Any) -> Any:
        """The cost of a stand-off ``shortfall`` (``gap_max`` less the stand-off) short of ``gap_max``."""

    @abstractmethod
    def no_push_message(self, errors: list[str]) -> str:
        """The error when no push order is feasible, the orders' own errors being ``errors``."""

    @abstractmethod
    def check_grasp_height(self, dz: float) -> None:
        """Raise a PlanningError if a grasp point ``dz`` above the disk's centre is out of bounds."""

    @abstractmethod
    def check_carry(self, knots: np.ndarray) -> None:
        """Raise a PlanningError if the carry's knots (N x 3) leave where the end effector may go."""

    # -- push ------------------------------------------------------------------
    def push_segments(self, ee_start: np.ndarray) -> list[PushSegment]:
        """Pushes that take the box from the scene's start exactly to its goal, the end effector starting at
        ``ee_start``, at the push height; PlanningError if no push order is feasible."""
        if not isinstance(self.scene.object, BoxObject):
            raise PlanningError("push segments need a box object")
        b0 = np.array(self.scene.example.object_start, dtype=float)
        goal = np.array(self.scene.example.goal, dtype=float)
        ee0 = np.asarray(ee_start, float)[:2]
        segs, errors = cheapest_push_order(
            goal - b0, self.settings.aligned_tol, lambda axes: self._solve_push(axes, b0, goal, ee0)
        )
        if segs is None:
            raise PlanningError(self.no_push_message(errors))
        return segs

    def _solve_push(
        self, axes: tuple[int, ...], b0: np.ndarray, goal: np.ndarray, ee0: np.ndarray
    ) -> tuple[float, list[PushSegment]]:
        sc, st = self.scene, self.settings
        o = sc.object
        reach = self.push_reach
        assert isinstance(o, BoxObject) and reach is not None
        half = o.half_size
        table_half = sc.table.half_size
        ws = (sc.workspace.x, sc.workspace.y)
        margin, eps = self.workspace_margin, self.smoothing
        k = len(axes)
        unit = [ca.DM([1.0, 0.0]) if a == 0 else ca.DM([0.0, 1.0]) for a in axes]

        opti = ca.Opti()
        length = opti.variable(k)
        gap = opti.variable(k)
        box: list[Any] = [ca.DM(b0)]  # DM, then MX expressions
        for i in range(k):
            box.append(box[-1] + length[i] * unit[i])
        opti.subject_to(box[-1] == ca.DM(goal))
        cost: Any = 0
        here: Any = ca.DM(ee0)
        for i, a in enumerate(axes):
            sign = ca.tanh(length[i] / self.sign_scale)
            pre = box[i] - sign * (reach[a] + gap[i]) * unit[i]
            end = box[i + 1] - sign * reach[a] * unit[i]
            bounded = (pre, end) if self.bound_push_ends else (pre,)
            for j in (0, 1):
                lim = table_half[j] - half[j]
                opti.subject_to(opti.bounded(-lim, box[i + 1][j], lim))  # the box stays on the table
                for p in bounded:
                    opti.subject_to(opti.bounded(ws[j][0] + margin, p[j], ws[j][1] - margin))
            self.constrain_push_points(opti, bounded)
            opti.subject_to(opti.bounded(st.gap_min, gap[i], st.gap_max))
            cost += ca.sqrt(ca.sumsqr(pre - here) + eps) + ca.sqrt(length[i] ** 2 + eps)
            cost += self.gap_cost(st.gap_max - gap[i])
            here = end
        opti.minimize(cost)
        opti.set_initial(length, [float(goal[a] - b0[a]) for a in axes])
        opti.set_initial(gap, [st.gap_max] * k)
        sol = solve_or_raise(opti, f"push order {''.join('xy'[a] for a in axes)} is infeasible")
        lengths = np.atleast_1d(np.asarray(sol.value(length), dtype=float))
        gaps = np.atleast_1d(np.asarray(sol.value(gap), dtype=float))
        segs = push_segments_of(axes, lengths, gaps, b0, goal, reach, o.rest_z, self.push_height)
        return float(sol.value(cost)), segs

    # -- pick and place ----------------------------------------------------------
    def grasp(self) -> Grasp:
        """The pre-grasp point above the disk and the grasp point ``grasp_depth`` below the grasp region's
        top, on the disk's axis."""
        sc, st = self.scene, self.settings
        g = sc.grasp
        if not isinstance(sc.object, DiskObject) or g is None:
            raise PlanningError("a grasp needs a disk object and a grasp region")
        dz = g.max_dz - st.grasp_depth
        self.check_grasp_height(dz)
        disk = np.array(sc.object_start_position, dtype=float)
        point = disk + np.array([0.0, 0.0, dz])
        return Grasp(
            pre_grasp=point + np.array([0.0, 0.0, st.pregrasp_height]),
            grasp_point=point,
            offset=np.array([0.0, 0.0, dz]),
        )

    def carry(self, grasp: Grasp) -> np.ndarray:
        """Knots (N x 3) of the end effector carrying the disk from the grasp to where it rests at the goal.

        Knots are one control step apart at most (per-axis bound ``max_step``); the
        first and last ``lift_steps`` moves are vertical; the knots in between keep
        the disk's bottom ``carry_clearance`` above the table.
        """
        sc, st = self.scene, self.settings
        o = sc.object
        start = grasp.grasp_point
        place = np.array(sc.goal_position, dtype=float) + grasp.offset
        ws_low, ws_high = np.array(sc.workspace.low), np.array(sc.workspace.high)
        high_z = start[2] + st.carry_clearance
        if high_z > ws_high[2]:
            raise PlanningError(
                f"carrying the disk {st.carry_clearance} above the table leaves the workspace"
            )
        m = max(1, st.lift_steps)
        step = sc.control.max_step
        lift_per = (high_z - start[2]) / m
        if lift_per > step:
            m = math.ceil((high_z - start[2]) / step)
        horizontal = np.abs(place[:2] - start[:2]).max()
        n_mid = max(2, math.ceil(horizontal / (0.8 * step)) + 1)
        n = 2 * m + n_mid  # number of moves

        opti = ca.Opti()
        x = opti.variable(3, n + 1)
        opti.subject_to(x[:, 0] == ca.DM(start))
        opti.subject_to(x[:, n] == ca.DM(place))
        for i in range(1, m + 1):
            opti.subject_to(x[0:2, i] == ca.DM(start[:2]))
            opti.subject_to(x[0:2, n - i] == ca.DM(place[:2]))
        for i in range(m, n - m + 1):
            opti.subject_to(x[2, i] >= high_z)  # the disk clear of the table
        for i in range(n + 1):
            opti.subject_to(opti.bounded(ca.DM(ws_low), x[:, i], ca.DM(ws_high)))
            opti.subject_to(x[2, i] >= start[2])  # the disk never below the table top
        dx = x[:, 1:] - x[:, :-1]
        opti.subject_to(opti.bounded(-step, ca.vec(dx), step))
        acc = dx[:, 1:] - dx[:, :-1]
        opti.minimize(ca.sumsqr(acc) + 1e-2 * ca.sumsqr(dx))
        opti.set_initial(x, _carry_guess(start, place, high_z, m, n))
        sol = solve_or_raise(opti, "no carry trajectory for the disk")
        knots = np.asarray(sol.value(x), dtype=float).T
        knots[0], knots[-1] = start, place
        # ipopt's tolerance must not put the disk into the table.
        knots[:, 2] = np.maximum(knots[:, 2], start[2])
        logger.info("carry: %d knots, rest height %.3f", len(knots), o.rest_z)
        self.check_carry(knots)
        return knots


class ContactOptimizer(ContactPhaseOptimizer):
    """Contact phases of a sphere scene: the sphere pushes with its surface, at the box's mid-height (no
    tipping moment), and grasps just above the disk's top face."""

    sign_scale = 1e-3
    smoothing = 1e-9
    workspace_margin = 0.0
    bound_push_ends = False

    def __init__(self, scene: Scene, settings: ContactSettings | None = None) -> None:
        super().__init__(scene, settings or ContactSettings())
        self.scene: Scene = scene

    @property
    def push_reach(self) -> tuple[float, float]:
        """The scene's: half size plus the sphere's radius."""
        return self.scene.push_reach

    @property
    def push_height(self) -> float:
        """The box's mid-height."""
        return self.scene.object.rest_z

    def constrain_push_points(self, opti: ca.Opti, points: tuple[Any, ...]) -> None:
        """None: the workspace bounds the sphere."""

    def gap_cost(self, shortfall: Any) -> Any:
        """Quadratic: the stand-off shrinks only where the workspace ends."""
        return 10.0 * shortfall**2

    def no_push_message(self, errors: list[str]) -> str:
        """The orders' errors."""
        return "no feasible push sequence: " + "; ".join(errors)

    def check_grasp_height(self, dz: float) -> None:
        """Raise a PlanningError if the grasp point lies in the disk (the sphere touching its top)."""
        g, top_touch = self.scene.grasp, self.scene.top_contact_height
        assert g is not None
        if dz <= top_touch:
            raise PlanningError(
                f"the grasp region (ee {g.max_dz} above the disk centre) cannot be reached without "
                f"penetrating the disk (touching at {top_touch})"
            )

    def check_carry(self, knots: np.ndarray) -> None:
        """None: the carry's optimisation keeps the sphere in the workspace."""


def _carry_guess(start: np.ndarray, place: np.ndarray, high_z: float, m: int, n: int) -> np.ndarray:
    guess = np.zeros((3, n + 1))
    for i in range(n + 1):
        if i <= m:
            p = start.copy()
            p[2] = start[2] + (high_z - start[2]) * i / m
        elif i >= n - m:
            p = place.copy()
            p[2] = place[2] + (high_z - place[2]) * (n - i) / m
        else:
            f = (i - m) / (n - 2 * m)
            p = np.array([*(start[:2] + f * (place[:2] - start[:2])), high_z])
        guess[:, i] = p
    return guess
