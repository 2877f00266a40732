"""The Panda planner: arm model -> joint-space motion planner (OMPL) -> contact optimiser (CasADi) -> IK ->
retimer (toppra) -> Plan.

The stages run in the sequence every planner shares (``planning.stages.StagePlanner``), in the arm's
joint space:

- free motions: :class:`~planning.panda_motion.PandaMotionPlanner` (OMPL RRTConnect in the 7-D
  joint space on the hand-down manifold, the links checked against the table and the object);
- contact phases: :class:`~planning.panda_contact.PandaContactOptimizer` (CasADi: push
  lengths, faces and stand-offs; grasp point and carry), their end-effector paths mapped to
  joints by the env's IK within the joint limits (``PandaArmModel.ik_path``), the links checked
  against the table;
- retiming: :class:`~planning.panda_retime.PandaRetimer` (toppra under the joint velocity and
  acceleration limits and the env's per-axis end-effector step), sampled at the control step.

The plan's states are the env's observation layout (``sim.panda_layout``): the end effector by
forward kinematics of the plan's joints, the object from the contact model (put while free,
translated with the fingers while pushed, hanging from the hand once grasped), the grasp flag
for pick-and-place, then the 7 joints; ``Plan.joint_velocities`` holds the joints' velocities.
The first state is the env's start: its joints are the env's IK solution for the end-effector
start (``sim.panda_env``). :func:`plan_panda_scene` runs it all; the same seed gives the same plan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planning.contact import Grasp
from planning.errors import PlanningError
from planning.panda_arm import Clearance, PandaArmModel
from planning.panda_contact import PandaContactOptimizer, PandaContactSettings
from planning.panda_motion import PandaMotionPlanner, PandaMotionSettings
from planning.panda_retime import PANDA_JOINT_ACCELERATION_LIMITS, PandaRetimer, PandaRetimeSettings
from planning.plan import Plan
from planning.retime import Trajectory
from planning.stages import Gripper, Phase, StagePlanner
from sim.panda_robot import ARM_JOINTS, FINGER_OPEN
from sim.panda_scene import PandaScene
from sim.scene import DiskObject

PANDA_PLANNER_NAME = "fvrs-panda-ompl-casadi-toppra"


@dataclass(frozen=True)
class PandaPlannerSettings:
    """Settings of every stage; stored in the plan file's ``planner`` field.

    ``contact_step_m``: spacing of the IK points along a contact phase's end-effector path.
    ``escape_clearance``: a start whose arm lies closer than the motion planner's clearances to
    the object first lifts straight up until it keeps this much.
    """

    motion: PandaMotionSettings = field(default_factory=PandaMotionSettings)
    contact: PandaContactSettings = field(default_factory=PandaContactSettings)
    retime: PandaRetimeSettings = field(default_factory=PandaRetimeSettings)
    contact_step_m: float = 0.004
    escape_clearance: float = 0.01


class PandaPlanner(StagePlanner):
    """Plans one Panda scene: builds the stages from the scene and composes them in :meth:`plan`."""

    name = PANDA_PLANNER_NAME
    source = "fvrs planning.plan_panda_scene"
    stages = ("ompl", "casadi", "ik", "toppra")
    motion: PandaMotionPlanner
    contact: PandaContactOptimizer
    retimer: PandaRetimer

    def __init__(self, scene: PandaScene, settings: PandaPlannerSettings | None = None) -> None:
        super().__init__()
        self.scene: PandaScene = scene
        self.settings = settings or PandaPlannerSettings()
        self.arm = PandaArmModel(scene)
        self.motion = PandaMotionPlanner(self.arm, self.settings.motion)
        self.contact = PandaContactOptimizer(self.arm, self.settings.contact)
        self.retimer = PandaRetimer(self.arm, scene.control, self.settings.retime)
        self.start_q = self.arm.ik(np.asarray(scene.example.ee_start, dtype=np.float64))  # the env's start
        self._table_only = Clearance(table=self.settings.motion.table_clearance, object=0.0)

    def finger(self, gripper: Gripper) -> float:
        """The fingers' opening (m, each): closed to push, open to grasp, on the disk's side holding it."""
        if gripper == "open":
            return FINGER_OPEN
        if gripper == "holding":
            disk = self.scene.object
            assert isinstance(disk, DiskObject)
            return disk.radius
        return 0.0

    def start(self, obj: np.ndarray, gripper: Gripper) -> tuple[np.ndarray, list[Phase]]:
        """The start joints, lifted straight up first if the arm lies within the motion clearances of the object."""
        finger = self.finger(gripper)
        q = self.start_q
        self.arm.set_obstacle(
            obj, Clearance(self.settings.motion.table_clearance, self.settings.motion.object_clearance)
        )
        if self.motion.is_valid(q, finger):
            return q, []
        ee = self.arm.ee_position(q)
        lifted = Clearance(self.settings.motion.table_clearance, self.settings.escape_clearance)
        top = self.scene.workspace.z[1]
        for z in np.arange(ee[2] + 0.005, top + 1e-9, 0.005):
            target = np.array([ee[0], ee[1], z])
            try:
                q_up = self.arm.ik(target, q)
            except PlanningError:
                break
            self.arm.set_obstacle(obj, lifted)
            if self.motion.is_valid(q_up, finger):
                traj = self.retime(*self.follow(q, np.stack([ee, target]), gripper, None))
                return traj.joints[-1], [self.free_phase("back off", traj, obj)]
        raise PlanningError(
            f"the arm at its start {np.round(ee, 3).tolist()} is too close to the object and cannot lift clear of it "
            "inside the workspace"
        )

    def motion_path(
        self, q: np.ndarray, goal: np.ndarray, obstacle: np.ndarray, gripper: Gripper
    ) -> tuple[np.ndarray, np.ndarray]:
        """The joint-space motion planner's path around the object."""
        motion = self.motion.plan(q, goal, obstacle, self.finger(gripper))
        return motion.joints, motion.points

    def follow(
        self, q: np.ndarray, vertices: np.ndarray, gripper: Gripper, obstacle: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The polyline's points at most ``contact_step_m`` apart and their joints by the env's IK from ``q``,
        every point checked against the table (and the object at ``obstacle``, with no clearance: no
        penetration)."""
        points = self._densify(vertices)
        finger = self.finger(gripper)
        with self._timings.stage("ik"):
            joints = np.vstack([q[None], self.arm.ik_path(points[1:], q)])
            self.arm.set_obstacle(obstacle, Clearance(self._table_only.table, 0.0))
            for p, qk in zip(points[1:], joints[1:]):
                if not self.arm.collision_free(qk, finger):
                    raise PlanningError(
                        f"the arm collides with the {'table' if obstacle is None else 'table or object'} with the "
                        f"end effector at {np.round(p, 4).tolist()}"
                    )
        return joints, points

    def ee_position(self, q: np.ndarray) -> np.ndarray:
        """Forward kinematics."""
        return self.arm.ee_position(q)

    def hold(self, carry: Trajectory, grasp: Grasp) -> tuple[Trajectory, np.ndarray]:
        """The disk ``grasp.offset`` below the end effector, never below its resting height."""
        disk = self.scene.object
        held = carry.points - grasp.offset
        held[:, 2] = np.maximum(held[:, 2], disk.rest_z)
        return carry, held

    def first_sample(self) -> Trajectory:
        """The env's start posture, at rest."""
        q0 = self.start_q
        return Trajectory(q0[None], np.zeros((1, 7)), self.arm.ee_position(q0)[None])

    def robot_fields(self, path: Trajectory) -> tuple[list[np.ndarray], dict[str, Any]]:
        """The joints' columns, their velocities and the limits they keep."""
        limits = {
            "joints": list(ARM_JOINTS),
            "position_limits_rad": [[float(a), float(b)] for a, b in zip(self.arm.lower, self.arm.upper)],
            "velocity_limits_rad_s": [float(v) for v in self.retimer.joint_velocity_limit],
            "acceleration_limits_rad_s2": [float(a) for a in PANDA_JOINT_ACCELERATION_LIMITS],
        }
        return [path.joints], {"joint_velocities": path.velocities, "joint_trajectory": limits}

    def _densify(self, vertices: np.ndarray) -> np.ndarray:
        """Points of a polyline at most ``contact_step_m`` apart, its vertices among them."""
        out = [vertices[:1]]
        for a, b in zip(vertices[:-1], vertices[1:]):
            n = max(1, math.ceil(float(np.linalg.norm(b - a)) / self.settings.contact_step_m))
            out.append(a + (b - a) * (np.arange(1, n + 1)[:, None] / n))
        dense = np.concatenate(out)
        dense[-1] = vertices[-1]
        return dense


def plan_panda_scene(scene: PandaScene, seed: int = 0, settings: PandaPlannerSettings | None = None) -> Plan:
    """Plan the Panda ``scene`` (start to goal) with the default stages; PlanningError if no plan exists."""
    return PandaPlanner(scene, settings).plan(seed=seed)
