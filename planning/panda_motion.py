"""Collision-free free motions of the Panda with OMPL in its 7-D joint space, the hand held pointing down.

A free motion goes from a joint configuration to an end-effector position with the object at
a fixed pose (an obstacle; none while it is held) and the table below. The env's controller
holds the hand pointing down (``sim.panda_robot.EE_ROTATION``) and moves only the end
effector, so the motions it can execute lie on the hand-down manifold of the joint space:
4-D (the end effector's position and the elbow's one redundant degree of freedom) in the
7-D joint space. OMPL plans on exactly that manifold: a constrained state space
(``ProjectedStateSpace``, then ``TangentBundleStateSpace`` where that fails) over the 7-D
joint box (the joint limits less the env's margin, cut down to the two ends' joints +-
``attempts``) with the orientation error as its constraint, RRTConnect, and a state
validity check of the links against the table and the object with a clearance
(``planning.panda_arm``), the end effector inside the workspace and the arm's reach.

As the sphere's planner (``planning.motion``): the straight end-effector line is taken when it
is clear, and OMPL's path is shortcut greedily and deterministically. Every motion returned is
a straight end-effector polyline mapped to joints by the env's IK from the start
configuration (``PandaArmModel.ik_path``), checked at points ``check_step_m`` apart: the joint
path the env's controller would follow when commanded along it.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import ompl.base as ob
import ompl.geometric as og
import pinocchio as pin

from planning.errors import PlanningError
from planning.motion import OmplPlanner, bounded_space
from planning.panda_arm import Clearance, PandaArmModel
from sim.panda_robot import EE_ROTATION

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class PandaMotionSettings:
    """Settings of :class:`PandaMotionPlanner` (metres, radians, seconds).

    ``object_clearance`` / ``table_clearance``: what every checked configuration keeps from
    the object and the table (OMPL's states too; its motions are checked between states at most
    ``delta_rad`` apart on the manifold, so the clearances cover what lies between).
    ``check_step_m``: spacing of the checked points of a straight end-effector move.
    ``check_budget``: OMPL's work for one attempt, in state validity checks (a budget of work, not
    time, so that a plan does not depend on how busy the machine is: the examples' and the tests'
    random queries use at most ~330 when solved, the hardest random query of the tests needs between
    1000 and 3000, and a free core checks ~2500 per second); ``time_limit_s`` only guards against a
    hang. ``attempts``: OMPL's constrained state space
    (``projected``: ``ProjectedStateSpace``; ``tangent-bundle``: ``TangentBundleStateSpace``, an
    atlas that projects lazily) and how far beyond the two ends' joint positions it may sample
    (rad, within the limits), per attempt: a query whose path cannot be followed (OMPL checks its
    motions only every ``delta_rad``) or that finds none in time is planned again with the next,
    the random numbers going on from the last attempt. A small box finds the local path the arm
    needs around a box in a fraction of the time of a large one (0.3 rad: 30 of 30 queries solved in
    a median 0.06-0.18 s; 0.8 rad: 0.4 s and 2 of 12 not within 1 s; the examples' approach and
    repositioning motions); the projected space is the faster, the tangent bundle solves the long
    motions across the workspace that the projected one misses (from a stretched arm at one side to
    a folded one at the other: 6 of 6 in a median 0.22 s, against 3 of 6 within 1 s; measured with
    a 0.5 s limit per attempt).
    """

    object_clearance: float = 0.005
    table_clearance: float = 0.003
    check_step_m: float = 0.004
    check_budget: int = 3000
    time_limit_s: float = 30.0
    delta_rad: float = 0.03
    attempts: tuple[tuple[str, float], ...] = (
        ("projected", 0.3),
        ("tangent-bundle", 0.3),
        ("tangent-bundle", 0.8),
    )
    constraint_tolerance: float = 1e-5


@dataclass(frozen=True)
class JointMotion:
    """A motion: end-effector vertices (K x 3, world frame; straight between them) and the joint path along
    them (N x 7, rad, the first the start configuration), with ``points`` (N x 3) its end-effector positions."""

    vertices: np.ndarray
    points: np.ndarray
    joints: np.ndarray
    used_ompl: bool


class _HandDown(ob.Constraint):
    """OMPL constraint: the hand's orientation error (rad, 3-D) to pointing down, zero on the manifold."""

    def __init__(self, arm: PandaArmModel, tolerance: float) -> None:
        super().__init__(7, 3, tolerance)
        kin = arm.kinematics
        self._model, self._data, self._frame = kin.model, kin.data, kin.frame_id
        self._rotation = np.array(EE_ROTATION)

    def function(self, x: np.ndarray, out: np.ndarray) -> None:
        pin.forwardKinematics(self._model, self._data, np.asarray(x))
        m = pin.updateFramePlacement(self._model, self._data, self._frame)
        out[:] = -pin.log3(self._rotation @ m.rotation.T)

    def jacobian(self, x: np.ndarray, out: np.ndarray) -> None:
        # At the manifold, d(-log3(R_t R^T))/dq is the angular rows of the world-aligned frame Jacobian.
        jac = pin.computeFrameJacobian(
            self._model, self._data, np.asarray(x), self._frame, pin.LOCAL_WORLD_ALIGNED
        )
        out[:, :] = jac[3:]


class PandaMotionPlanner(OmplPlanner):
    """Free motions of the arm from a joint configuration to an end-effector position (see the module docstring)."""

    def __init__(self, arm: PandaArmModel, settings: PandaMotionSettings | None = None) -> None:
        super().__init__()
        self.arm = arm
        self.settings = settings or PandaMotionSettings()
        self._clearance = Clearance(self.settings.table_clearance, self.settings.object_clearance)

    def is_valid(self, q: np.ndarray, finger: float) -> bool:
        """Whether ``q`` is inside the joint limits, its end effector inside the workspace and reach, and its
        links clear of the table and of the obstacle :meth:`plan` last set."""
        arm = self.arm
        if np.any(q < arm.lower - 1e-9) or np.any(q > arm.upper + 1e-9):
            return False
        return arm.in_workspace(arm.ee_position(q)) and arm.collision_free(q, finger)

    def straight(
        self, q0: np.ndarray, goal: np.ndarray, finger: float | None = None
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """End-effector points every ``check_step_m`` from where ``q0`` puts it to ``goal`` and their joints
        (the env's IK from ``q0``); with ``finger``, None as soon as one point is out of reach or not valid."""
        start = self.arm.ee_position(q0)
        n = max(1, math.ceil(float(np.linalg.norm(goal - start)) / self.settings.check_step_m))
        points = start + (goal - start) * (np.arange(n + 1)[:, None] / n)
        points[-1] = goal
        joints = np.empty((n + 1, 7))
        joints[0] = q = prev = q0
        for k in range(1, n + 1):
            try:
                q, prev = self.arm.ik(points[k], 2.0 * q - prev), q  # as PandaArmModel.ik_path
            except PlanningError:
                if finger is None:
                    raise
                return None
            if finger is not None and not self.is_valid(q, finger):
                return None
            joints[k] = q
        return points, joints

    def plan(
        self, q_start: np.ndarray, goal: np.ndarray, obstacle: np.ndarray | None, finger: float
    ) -> JointMotion:
        """A collision-free motion from ``q_start`` to the end-effector position ``goal`` around the object at
        ``obstacle`` (world frame; None: no object to avoid), the fingers open ``finger`` (m).

        Raises :class:`PlanningError` if either end is not free or no path is found in OMPL's time.
        """
        arm = self.arm
        q_start, goal = np.asarray(q_start, dtype=np.float64), np.asarray(goal, dtype=np.float64)
        arm.set_obstacle(obstacle, self._clearance)
        start = arm.ee_position(q_start)
        if not self.is_valid(q_start, finger):
            raise PlanningError(
                f"motion start {np.round(start, 4).tolist()} is not free: the arm must keep "
                f"{self.settings.object_clearance} m from the object and {self.settings.table_clearance} m from "
                "the table"
            )
        q_goal = arm.ik(goal, q_start)
        if not self.is_valid(q_goal, finger):
            raise PlanningError(
                f"motion goal {np.round(goal, 4).tolist()} is not free: the arm must keep "
                f"{self.settings.object_clearance} m from the object and {self.settings.table_clearance} m from "
                "the table"
            )
        line = self.straight(q_start, goal, finger)
        if line is not None:
            return JointMotion(np.stack([start, goal]), line[0], line[1], used_ompl=False)
        errors = []
        for manifold, padding in self.settings.attempts:
            try:
                vertices = self._ompl(q_start, q_goal, finger, manifold, padding)
                return self._shortcut(q_start, vertices, finger)
            except PlanningError as e:
                logger.info("joint-space motion, %s, padding %.2f rad: %s", manifold, padding, e)
                errors.append(f"{e} ({manifold}, joints +-{padding} rad)")
        raise PlanningError("; ".join(errors))

    def _shortcut(self, q_start: np.ndarray, vertices: np.ndarray, finger: float) -> JointMotion:
        """From each kept vertex, the farthest later vertex (of those at halving distances) that the straight
        end-effector line reaches clear; O(log n) tries per kept vertex on OMPL's dense path."""
        keep, points, joints = [vertices[0]], [vertices[:1]], [q_start[None]]
        q, i = q_start, 0
        while i < len(vertices) - 1:
            for j in _farthest_first(i, len(vertices) - 1):
                line = self.straight(q, vertices[j], finger)
                if line is not None:
                    break
            else:
                raise PlanningError(
                    f"OMPL's path from {np.round(vertices[0], 3).tolist()} to {np.round(vertices[-1], 3).tolist()} "
                    "cannot be followed with the hand pointing down (a straight piece of it collides)"
                )
            keep.append(vertices[j])
            points.append(line[0][1:])
            joints.append(line[1][1:])
            q, i = line[1][-1], j
        return JointMotion(np.stack(keep), np.concatenate(points), np.concatenate(joints), used_ompl=True)

    def _ompl(
        self, q_start: np.ndarray, q_goal: np.ndarray, finger: float, manifold_kind: str, padding: float
    ) -> np.ndarray:
        """End-effector positions of the states of OMPL's path (RRTConnect on the hand-down manifold, in the
        constrained space ``manifold_kind``), its joint box the two ends' joints +- ``padding`` (rad) within
        the limits."""
        st, arm = self.settings, self.arm
        low = np.maximum(arm.lower, np.minimum(q_start, q_goal) - padding)
        high = np.minimum(arm.upper, np.maximum(q_start, q_goal) + padding)
        space = bounded_space(low, high)
        constraint = _HandDown(arm, st.constraint_tolerance)
        kinds = {"projected": ob.ProjectedStateSpace, "tangent-bundle": ob.TangentBundleStateSpace}
        if manifold_kind not in kinds:
            raise PlanningError(f"motion.attempts: unknown constrained state space {manifold_kind!r}")
        manifold = kinds[manifold_kind](space, constraint)
        manifold.setDelta(st.delta_rad)
        si = ob.ConstrainedSpaceInformation(manifold)
        ss = og.SimpleSetup(si)

        checks = [0]

        def valid(s: ob.State) -> bool:
            checks[0] += 1
            q = np.array([s[0], s[1], s[2], s[3], s[4], s[5], s[6]])
            return bool(np.all(q >= low) and np.all(q <= high)) and self.is_valid(q, finger)

        ss.setStateValidityChecker(valid)
        manifold.setup()
        a, b = manifold.allocState(), manifold.allocState()
        a.copy([float(v) for v in q_start])
        b.copy([float(v) for v in q_goal])
        if manifold_kind == "tangent-bundle":  # an atlas needs charts at the ends before it samples
            manifold.anchorChart(a)
            manifold.anchorChart(b)
        ss.setStartAndGoalStates(a, b)
        ss.setPlanner(og.RRTConnect(si))
        # A budget of work, not of wall time: the same seed gives the same plan however busy the machine.
        # The wall-clock limit only guards against a hang.
        budget = ob.plannerOrTerminationCondition(
            ob.PlannerTerminationCondition(lambda: checks[0] >= st.check_budget),
            ob.timedPlannerTerminationCondition(st.time_limit_s),
        )
        solved = ss.solve(budget)
        if not solved or not ss.haveExactSolutionPath():
            raise PlanningError(
                f"no collision-free arm motion from {np.round(arm.ee_position(q_start), 3).tolist()} to "
                f"{np.round(arm.ee_position(q_goal), 3).tolist()} within OMPL's budget of {st.check_budget} "
                "state checks"
            )
        path = ss.getSolutionPath()
        path.interpolate()  # states about delta_rad apart: straight end-effector lines between them stay close
        states = path.getStates()
        joints = np.array([[s[i] for i in range(7)] for s in states], dtype=np.float64)
        vertices = np.array([arm.ee_position(q) for q in joints])
        vertices[0], vertices[-1] = arm.ee_position(q_start), arm.ee_position(q_goal)
        logger.info("OMPL joint-space path with %d states", len(joints))
        return vertices


def _farthest_first(i: int, last: int) -> list[int]:
    """Candidates after vertex ``i`` up to ``last``: the last, then ever closer, halving the distance, down to i + 1."""
    out, gap = [], last - i
    while gap >= 1:
        out.append(i + gap)
        gap //= 2
    return out
