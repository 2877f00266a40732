"""Contact phases of the Panda tasks, optimised with CasADi (ipopt) as the sphere's (``planning.contact``).

The contact model is the sphere's, at the arm's scale, with the hand held pointing down:

- Push (quasi-static): while the closed fingers push the middle of a face at the push height
  (``PandaScene.push_height``: the fingertips against the box's side, the rest of the hand over
  its top), the box translates with them along the face's normal. One push when the goal lies
  along a face normal, else two (x then y, or y then x); for each order a small NLP chooses
  the signed push lengths (so the faces) and the stand-offs, keeping the box on the table and
  every pre-push and push-end position inside the workspace *and within the arm's reach*
  (``arm.max_reach`` from its base's axis, where the env stops the end effector), minimising
  travel; the cheaper order wins.
- Pick-and-place: the open fingers come straight down around the disk into the grasp region;
  the carry is the sphere's trajectory optimisation (``ContactOptimizer.carry``: knots one
  control step apart, vertical lift and lowering, the disk ``carry_clearance`` above the
  table), here checked against the arm's reach.

The distance at which the fingers touch the box's face (the push reach) is measured on the
planner's collision model of the hand (``planning.panda_model``), not taken from the scene's
pad-block estimate (``PandaScene.push_reach``): along y the fingers' slanted middle boxes,
reaching 2.13 cm either side of the hand's axis at the box's height, touch before the pads
(1.52 cm), so the estimate is 6 mm short there (0.0652 m; measured 0.0713).

The end-effector path of each phase becomes a joint path by the env's IK within the joint
limits (``PandaArmModel.ik_path``), in ``planning.panda_planner``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, cast

import casadi as ca
import numpy as np

from planning.contact import (
    ContactOptimizer,
    ContactSettings,
    Grasp,
    PushSegment,
    cheapest_push_order,
    push_segments_of,
    solve_or_raise,
)
from planning.errors import PlanningError
from planning.panda_arm import PandaArmModel
from sim.panda_scene import PandaScene
from sim.scene import BoxObject, DiskObject, Scene

logger = logging.getLogger(__name__)

_SIGN_SCALE = 1e-4  # tanh(l / _SIGN_SCALE) stands in for sign(l) so the NLP stays smooth (m)


@dataclass(frozen=True)
class PandaContactSettings:
    """Settings of :class:`PandaContactOptimizer` (metres).

    ``gap_max`` / ``gap_min``: stand-off of the fingers from the face they are about to push
    (``gap_max`` unless the workspace or the reach ends sooner; it must exceed the motion
    planner's object clearance). ``reach_margin``: how far inside ``arm.max_reach`` every
    planned end-effector position stays. ``pregrasp_height``: start of the straight descent
    above the grasp point. ``grasp_depth``: how far below the grasp region's top the grasp
    point lies. ``carry_clearance``: the disk's bottom above the table while carried.
    """

    gap_max: float = 0.012
    gap_min: float = 0.008
    reach_margin: float = 0.005
    aligned_tol: float = 1e-6
    pregrasp_height: float = 0.05
    grasp_depth: float = 0.002
    carry_clearance: float = 0.03
    lift_steps: int = 2


def measure_push_reach(arm: PandaArmModel, height: float) -> tuple[float, float]:
    """Distances (m) from the box's centre to the end effector when the closed fingers, at ``height``, touch
    the middle of an x face and of a y face (the larger of an axis's two faces), on the collision model.

    Moving the end effector towards the face by the signed distance of the arm to the box (a secant
    step: the distance falls one for one with the fingers facing the face, and a part passing over
    the box's top only shortens the step) converges on the touching distance in a few steps.
    """
    scene = arm.scene
    box = scene.object
    if not isinstance(box, BoxObject):
        raise PlanningError("a push reach needs a box object")
    # The hand's shape about the end effector is the same wherever it points down: measure mid-workspace.
    ws = scene.workspace
    centre = np.array([(ws.x[0] + ws.x[1]) / 2, (ws.y[0] + ws.y[1]) / 2, box.rest_z])
    model = arm.collision
    reach = []
    for axis in (0, 1):
        sides = []
        for sign in (1.0, -1.0):
            r, q = box.half_size[axis] + 0.03, None
            for _ in range(20):
                ee = centre.copy()
                ee[axis] += sign * r
                ee[2] = height
                q = arm.ik(ee, q)
                d = model.distances(model.configuration(q, 0.0), centre).arm_object
                if abs(d) < 1e-7:
                    break
                r -= d
            else:
                raise PlanningError(f"the fingers' touching distance along {'xy'[axis]} did not converge")
            sides.append(r)
        reach.append(max(sides))
    return reach[0], reach[1]


class PandaContactOptimizer:
    """Contact phases of a Panda scene: push segments (box) or grasp and carry (disk)."""

    def __init__(self, arm: PandaArmModel, settings: PandaContactSettings | None = None) -> None:
        self.arm = arm
        self.scene: PandaScene = arm.scene
        self.settings = settings or PandaContactSettings()
        self.push_reach: tuple[float, float] | None = None
        if isinstance(self.scene.object, BoxObject):
            self.push_reach = measure_push_reach(arm, self.scene.push_height)

    # -- push ------------------------------------------------------------------------
    def push_segments(self, ee_start: np.ndarray) -> list[PushSegment]:
        """Pushes that take the box from the scene's start exactly to its goal, the end effector starting at
        ``ee_start``, at the push height; PlanningError if no order keeps within the workspace and reach."""
        if self.push_reach is None:
            raise PlanningError("push segments need a box object")
        b0 = np.array(self.scene.example.object_start, dtype=float)
        goal = np.array(self.scene.example.goal, dtype=float)
        ee0 = np.asarray(ee_start, float)[:2]
        segs, errors = cheapest_push_order(
            goal - b0, self.settings.aligned_tol, lambda axes: self._solve_push(axes, b0, goal, ee0)
        )
        if segs is None:
            ws, reach = self.scene.workspace, self.scene.arm.max_reach
            raise PlanningError(
                f"no push sequence keeps the fingers, {self.push_reach[0]:.3f} m (x) and {self.push_reach[1]:.3f} m (y) "
                f"behind the box's centre, inside the workspace x {ws.x}, y {ws.y} and within arm.max_reach = "
                f"{reach} m of the arm's base ({'; '.join(errors)})"
            )
        return segs

    def _solve_push(
        self, axes: tuple[int, ...], b0: np.ndarray, goal: np.ndarray, ee0: np.ndarray
    ) -> tuple[float, list[PushSegment]]:
        sc, st = self.scene, self.settings
        box = sc.object
        assert isinstance(box, BoxObject) and self.push_reach is not None
        reach = self.push_reach
        table_half = sc.table.half_size
        ws = (sc.workspace.x, sc.workspace.y)
        base = ca.DM(list(sc.arm.base_xyz[:2]))
        max_r2 = (sc.arm.max_reach - st.reach_margin) ** 2
        k = len(axes)
        unit = [ca.DM([1.0, 0.0]) if a == 0 else ca.DM([0.0, 1.0]) for a in axes]

        opti = ca.Opti()
        length = opti.variable(k)
        gap = opti.variable(k)
        boxes: list[Any] = [ca.DM(b0)]
        for i in range(k):
            boxes.append(boxes[-1] + length[i] * unit[i])
        opti.subject_to(boxes[-1] == ca.DM(goal))
        cost: Any = 0
        here: Any = ca.DM(ee0)
        for i, a in enumerate(axes):
            sign = ca.tanh(length[i] / _SIGN_SCALE)
            pre = boxes[i] - sign * (reach[a] + gap[i]) * unit[i]
            end = boxes[i + 1] - sign * reach[a] * unit[i]
            for j in (0, 1):
                lim = table_half[j] - box.half_size[j]
                opti.subject_to(opti.bounded(-lim, boxes[i + 1][j], lim))  # the box stays on the table
                # Inside by ipopt's tolerance: the env stops the end effector at the bounds.
                for p in (pre, end):
                    opti.subject_to(opti.bounded(ws[j][0] + 1e-6, p[j], ws[j][1] - 1e-6))
            for p in (pre, end):
                opti.subject_to(ca.sumsqr(p - base) <= max_r2)  # the arm reaches it
            opti.subject_to(opti.bounded(st.gap_min, gap[i], st.gap_max))
            cost += ca.sqrt(ca.sumsqr(pre - here) + 1e-12) + ca.sqrt(length[i] ** 2 + 1e-12)
            # Steeper than travel saves: the gap shrinks only where it must.
            cost += 3.0 * (st.gap_max - gap[i])
            here = end
        opti.minimize(cost)
        opti.set_initial(length, [float(goal[a] - b0[a]) for a in axes])
        opti.set_initial(gap, [st.gap_max] * k)
        sol = solve_or_raise(opti, f"push order {''.join('xy'[a] for a in axes)} is infeasible")
        lengths = np.atleast_1d(np.asarray(sol.value(length), dtype=float))
        gaps = np.atleast_1d(np.asarray(sol.value(gap), dtype=float))
        segs = push_segments_of(axes, lengths, gaps, b0, goal, reach, box.rest_z, sc.push_height)
        return float(sol.value(cost)), segs

    # -- pick and place ----------------------------------------------------------------
    def grasp(self) -> Grasp:
        """The pre-grasp point above the disk and the grasp point below the grasp region's top, on its axis."""
        sc, st = self.scene, self.settings
        g = sc.grasp
        if not isinstance(sc.object, DiskObject) or g is None:
            raise PlanningError("a grasp needs a disk object and a grasp region")
        dz = g.max_dz - st.grasp_depth
        if not g.min_dz < dz:
            raise PlanningError(
                f"the grasp depth {st.grasp_depth} puts the grasp point below the grasp region ({g.min_dz}, {g.max_dz})"
            )
        disk = np.array(sc.object_start_position, dtype=float)
        point = disk + np.array([0.0, 0.0, dz])
        return Grasp(
            pre_grasp=point + np.array([0.0, 0.0, st.pregrasp_height]),
            grasp_point=point,
            offset=np.array([0.0, 0.0, dz]),
        )

    def carry(self, grasp: Grasp) -> np.ndarray:
        """Knots (N x 3) of the end effector carrying the disk from the grasp to where it rests at the goal: the
        sphere's carry optimisation on this scene, every knot checked against the arm's reach."""
        st = self.settings
        sphere_settings = ContactSettings(carry_clearance=st.carry_clearance, lift_steps=st.lift_steps)
        # ContactOptimizer.carry reads only what a PandaScene has too: the workspace, the control step's
        # bound, the goal and the object.
        knots = ContactOptimizer(cast(Scene, self.scene), sphere_settings).carry(grasp)
        for p in knots:
            if not self.arm.in_workspace(p):
                raise PlanningError(
                    f"the carry passes {np.round(p, 3).tolist()}, outside the workspace or the arm's reach"
                )
        return knots
