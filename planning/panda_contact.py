"""Contact phases of the Panda tasks: the CasADi (ipopt) formulation of ``planning.contact``
(:class:`~planning.contact.ContactPhaseOptimizer`) with what the arm's end effector supplies.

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
  the carry is the shared trajectory optimisation (``ContactPhaseOptimizer.carry``: knots one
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
from typing import Any

import casadi as ca
import numpy as np

from planning.contact import ContactPhaseOptimizer, ContactSettings
from planning.errors import PlanningError
from planning.panda_arm import PandaArmModel
from sim.panda_scene import PandaScene
from sim.scene import BoxObject

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class PandaContactSettings(ContactSettings):
    """Settings of :class:`PandaContactOptimizer` (metres): the sphere's (:class:`ContactSettings`) at the
    arm's scale, and ``reach_margin``.

    ``gap_max`` must exceed the motion planner's object clearance. ``reach_margin``: how far inside
    ``arm.max_reach`` every planned end-effector position stays. ``grasp_depth``: how far below the
    grasp region's top the grasp point lies (the pads beside the disk).
    """

    gap_max: float = 0.012
    gap_min: float = 0.008
    reach_margin: float = 0.005
    pregrasp_height: float = 0.05
    grasp_depth: float = 0.002
    carry_clearance: float = 0.03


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


class PandaContactOptimizer(ContactPhaseOptimizer):
    """Contact phases of a Panda scene: the closed fingers push at the push height, every pushing and
    carrying position within the arm's reach, and the open fingers grasp around the disk."""

    sign_scale = 1e-4
    smoothing = 1e-12
    workspace_margin = 1e-6  # inside by ipopt's tolerance: the env stops the end effector at the bounds
    bound_push_ends = True

    def __init__(self, arm: PandaArmModel, settings: PandaContactSettings | None = None) -> None:
        super().__init__(arm.scene, settings or PandaContactSettings())
        self.arm = arm
        self.scene: PandaScene = arm.scene
        self.settings: PandaContactSettings
        self._push_reach: tuple[float, float] | None = None
        if isinstance(self.scene.object, BoxObject):
            self._push_reach = measure_push_reach(arm, self.scene.push_height)

    @property
    def push_reach(self) -> tuple[float, float] | None:
        """Measured on the collision model (:func:`measure_push_reach`); None without a box."""
        return self._push_reach

    @property
    def push_height(self) -> float:
        """The scene's: the fingertips against the box's side, the rest of the hand over its top."""
        return self.scene.push_height

    def constrain_push_points(self, opti: ca.Opti, points: tuple[Any, ...]) -> None:
        """Every position within ``arm.max_reach`` less ``reach_margin`` of the arm's base: the arm reaches it."""
        sc = self.scene
        base = ca.DM(list(sc.arm.base_xyz[:2]))
        max_r2 = (sc.arm.max_reach - self.settings.reach_margin) ** 2
        for p in points:
            opti.subject_to(ca.sumsqr(p - base) <= max_r2)

    def gap_cost(self, shortfall: Any) -> Any:
        """Linear, steeper than travel saves: the stand-off shrinks only where it must."""
        return 3.0 * shortfall

    def no_push_message(self, errors: list[str]) -> str:
        """The workspace, the reach and the orders' errors."""
        reach = self.push_reach
        assert reach is not None
        ws, max_reach = self.scene.workspace, self.scene.arm.max_reach
        return (
            f"no push sequence keeps the fingers, {reach[0]:.3f} m (x) and {reach[1]:.3f} m (y) "
            f"behind the box's centre, inside the workspace x {ws.x}, y {ws.y} and within arm.max_reach = "
            f"{max_reach} m of the arm's base ({'; '.join(errors)})"
        )

    def check_grasp_height(self, dz: float) -> None:
        """Raise a PlanningError if the grasp point lies below the grasp region."""
        g = self.scene.grasp
        assert g is not None
        if not g.min_dz < dz:
            raise PlanningError(
                f"the grasp depth {self.settings.grasp_depth} puts the grasp point below the grasp region "
                f"({g.min_dz}, {g.max_dz})"
            )

    def check_carry(self, knots: np.ndarray) -> None:
        """Raise a PlanningError at the first knot outside the workspace or the arm's reach."""
        for p in knots:
            if not self.arm.in_workspace(p):
                raise PlanningError(
                    f"the carry passes {np.round(p, 3).tolist()}, outside the workspace or the arm's reach"
                )
