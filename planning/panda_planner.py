"""The Panda planner: arm model -> joint-space motion planner (OMPL) -> contact optimiser (CasADi) -> IK ->
retimer (toppra) -> Plan.

The stages mirror the sphere's (``planning.planner``), in the arm's joint space:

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

import logging
import math
from dataclasses import asdict, dataclass, field

import numpy as np

from planning.contact import PushSegment
from planning.errors import PlanningError
from planning.panda_arm import Clearance, PandaArmModel
from planning.panda_contact import PandaContactOptimizer, PandaContactSettings
from planning.panda_motion import PandaMotionPlanner, PandaMotionSettings
from planning.panda_retime import (
    PANDA_JOINT_ACCELERATION_LIMITS,
    PandaRetimer,
    PandaRetimeSettings,
    Trajectory,
)
from planning.plan import Plan
from planning.stages import StageTimings, in_grasp_region, library_versions, validated
from sim.layout import IDENTITY_QUAT_WXYZ
from sim.panda_robot import ARM_JOINTS, FINGER_OPEN
from sim.panda_scene import PandaScene
from sim.scene import DiskObject

logger = logging.getLogger(__name__)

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


@dataclass
class _Phase:
    name: str
    kind: str  # "free" or "contact"
    trajectory: Trajectory
    objects: np.ndarray  # object positions, M x 3
    grasp: np.ndarray  # flag per sample, M


class PandaPlanner:
    """Plans one Panda scene: builds the stages from the scene and composes them in :meth:`plan`."""

    def __init__(self, scene: PandaScene, settings: PandaPlannerSettings | None = None) -> None:
        self.scene = scene
        self.settings = settings or PandaPlannerSettings()
        self.arm = PandaArmModel(scene)
        self.motion = PandaMotionPlanner(self.arm, self.settings.motion)
        self.contact = PandaContactOptimizer(self.arm, self.settings.contact)
        self.retimer = PandaRetimer(self.arm, scene.control, self.settings.retime)
        self.start_q = self.arm.ik(np.asarray(scene.example.ee_start, dtype=np.float64))  # the env's start
        self._table_only = Clearance(table=self.settings.motion.table_clearance, object=0.0)
        self._timings = StageTimings()

    def plan(self, seed: int = 0) -> Plan:
        """A validated plan from the scene's start to its goal; raises :class:`PlanningError` if none exists."""
        self._timings = StageTimings("ompl", "casadi", "ik", "toppra")
        self.motion.seed(seed)
        phases = self._push_phases() if self.scene.task == "panda-push" else self._pick_place_phases()
        plan = self._assemble(phases, seed)
        total = self._timings.stamp(plan)
        logger.info("Panda plan with %d states in %.3f s", len(plan), total)
        return plan

    # -- stage wrappers with timing ---------------------------------------------------
    def _free(
        self, name: str, q: np.ndarray, goal: np.ndarray, obstacle: np.ndarray, finger: float
    ) -> _Phase:
        """A free motion from joints ``q`` to the end-effector position ``goal`` around the object at ``obstacle``."""
        with self._timings.stage("ompl"):
            motion = self.motion.plan(q, goal, obstacle, finger)
        traj = self._retime(motion.joints, motion.points)
        return _Phase(name, "free", traj, np.tile(obstacle, (len(traj), 1)), np.zeros(len(traj)))

    def _line(
        self, q: np.ndarray, points: np.ndarray, finger: float, obstacle: np.ndarray | None
    ) -> np.ndarray:
        """Joints (N x 7) along an end-effector polyline's points from ``q``: the env's IK, every point checked
        against the table (and the object at ``obstacle``, if given, with no clearance: no penetration)."""
        with self._timings.stage("ik"):
            joints = np.vstack([q[None], self.arm.ik_path(points[1:], q)])
            clearance = Clearance(self._table_only.table, 0.0)
            self.arm.set_obstacle(obstacle, clearance)
            for p, qk in zip(points[1:], joints[1:]):
                if not self.arm.collision_free(qk, finger):
                    raise PlanningError(
                        f"the arm collides with the {'table' if obstacle is None else 'table or object'} with the "
                        f"end effector at {np.round(p, 4).tolist()}"
                    )
            return joints

    def _retime(self, joints: np.ndarray, points: np.ndarray) -> Trajectory:
        with self._timings.stage("toppra"):
            return self.retimer.retime(joints, points)

    def _densify(self, vertices: np.ndarray) -> np.ndarray:
        """Points of a polyline at most ``contact_step_m`` apart, its vertices among them."""
        out = [vertices[:1]]
        for a, b in zip(vertices[:-1], vertices[1:]):
            n = max(1, math.ceil(float(np.linalg.norm(b - a)) / self.settings.contact_step_m))
            out.append(a + (b - a) * (np.arange(1, n + 1)[:, None] / n))
        dense = np.concatenate(out)
        dense[-1] = vertices[-1]
        return dense

    def _start(self, obj: np.ndarray, finger: float) -> tuple[np.ndarray, list[_Phase]]:
        """The start joints, lifted straight up first if the arm lies within the motion clearances of the object."""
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
                points = self._densify(np.stack([ee, target]))
                joints = self._line(q, points, finger, obstacle=None)
                traj = self._retime(joints, points)
                return traj.joints[-1], [
                    _Phase("back off", "free", traj, np.tile(obj, (len(traj), 1)), np.zeros(len(traj)))
                ]
        raise PlanningError(
            f"the arm at its start {np.round(ee, 3).tolist()} is too close to the object and cannot lift clear of it "
            "inside the workspace"
        )

    # -- push ------------------------------------------------------------------------
    def _push_phases(self) -> list[_Phase]:
        obj = np.array(self.scene.object_start_position, dtype=float)
        q, phases = self._start(obj, 0.0)
        with self._timings.stage("casadi"):
            segments = self.contact.push_segments(self.arm.ee_position(q))
        for i, seg in enumerate(segments):
            move = self._free("approach" if i == 0 else "reposition", q, seg.pre_push, seg.box_start, 0.0)
            phases.append(move)
            push = self._push(f"push {i + 1}", move.trajectory.joints[-1], seg)
            phases.append(push)
            q = push.trajectory.joints[-1]
            if i + 1 < len(segments):
                back = seg.end - seg.direction * seg.gap  # back off along the normal before moving around
                points = self._densify(np.stack([seg.end, back]))
                joints = self._line(q, points, 0.0, obstacle=None)
                traj = self._retime(joints, points)
                phases.append(
                    _Phase("retreat", "free", traj, np.tile(seg.box_end, (len(traj), 1)), np.zeros(len(traj)))
                )
                q = traj.joints[-1]
        return phases

    def _push(self, name: str, q: np.ndarray, seg: PushSegment) -> _Phase:
        points = self._densify(np.stack([seg.pre_push, seg.end]))
        joints = self._line(q, points, 0.0, obstacle=None)  # the fingers touch the box: only the table
        traj = self._retime(joints, points)
        objects = np.array([seg.object_position(p) for p in traj.points])
        objects[-1] = seg.box_end
        return _Phase(name, "contact", traj, objects, np.zeros(len(traj)))

    # -- pick and place ----------------------------------------------------------------
    def _pick_place_phases(self) -> list[_Phase]:
        obj = np.array(self.scene.object_start_position, dtype=float)
        q, phases = self._start(obj, FINGER_OPEN)
        with self._timings.stage("casadi"):
            grasp = self.contact.grasp()
        approach = self._free("approach", q, grasp.pre_grasp, obj, FINGER_OPEN)
        phases.append(approach)
        q = approach.trajectory.joints[-1]

        points = self._densify(np.stack([grasp.pre_grasp, grasp.grasp_point]))
        joints = self._line(q, points, FINGER_OPEN, obstacle=obj)  # the open fingers pass beside the disk
        down = self._retime(joints, points)
        # The env grasps at the first substep inside the region; keep only the grasp point inside it so
        # the plan's flag switches exactly where its descent ends.
        inside = np.array([in_grasp_region(self.scene, p, obj) for p in down.points])
        inside[-1] = False
        down = Trajectory(down.joints[~inside], down.velocities[~inside], down.points[~inside])
        flag = np.zeros(len(down))
        flag[-1] = 1.0
        phases.append(_Phase("grasp", "contact", down, np.tile(obj, (len(down), 1)), flag))
        q = down.joints[-1]

        with self._timings.stage("casadi"):
            knots = self.contact.carry(grasp)
        disk = self.scene.object
        assert isinstance(disk, DiskObject)
        points = self._densify(knots)
        joints = self._line(q, points, disk.radius, obstacle=None)  # held: the fingers closed on the disk
        carry = self._retime(joints, points)
        held = carry.points - grasp.offset
        held[:, 2] = np.maximum(held[:, 2], disk.rest_z)  # the disk never below the table top
        phases.append(_Phase("carry", "contact", carry, held, np.ones(len(carry))))
        return phases

    # -- assembly --------------------------------------------------------------------
    def _assemble(self, phases: list[_Phase], seed: int) -> Plan:
        start_obj = np.array(self.scene.object_start_position, dtype=float)
        q0 = self.start_q
        ee, objs, flags = [self.arm.ee_position(q0)[None]], [start_obj[None]], [np.zeros(1)]
        joints, velocities = [q0[None]], [np.zeros((1, 7))]
        records = []
        index = 0
        for ph in phases:
            tr = ph.trajectory
            if len(tr) < 2:
                continue
            ee.append(tr.points[1:])
            objs.append(ph.objects[1:])
            flags.append(ph.grasp[1:])
            joints.append(tr.joints[1:])
            velocities.append(tr.velocities[1:])
            records.append({"name": ph.name, "kind": ph.kind, "start": index, "end": index + len(tr) - 1})
            index += len(tr) - 1
        ee_a, obj_a = np.concatenate(ee), np.concatenate(objs)
        quat = np.tile(np.array(IDENTITY_QUAT_WXYZ), (len(ee_a), 1))
        cols = [ee_a, obj_a, quat]
        if self.scene.task == "panda-pick-place":
            cols.append(np.concatenate(flags)[:, None])
        cols.append(np.concatenate(joints))
        limits = {
            "joints": list(ARM_JOINTS),
            "position_limits_rad": [[float(a), float(b)] for a, b in zip(self.arm.lower, self.arm.upper)],
            "velocity_limits_rad_s": [float(v) for v in self.retimer.joint_velocity_limit],
            "acceleration_limits_rad_s2": [float(a) for a in PANDA_JOINT_ACCELERATION_LIMITS],
        }
        plan = Plan(
            states=np.concatenate(cols, axis=1),
            scene=self.scene,
            planner={"name": PANDA_PLANNER_NAME, "settings": asdict(self.settings)},
            seed=int(seed),
            versions=library_versions(),
            source="fvrs planning.plan_panda_scene",
            phases=records,
            joint_velocities=np.concatenate(velocities),
            joint_trajectory=limits,
        )
        return validated(plan)


def plan_panda_scene(scene: PandaScene, seed: int = 0, settings: PandaPlannerSettings | None = None) -> Plan:
    """Plan the Panda ``scene`` (start to goal) with the default stages; PlanningError if no plan exists."""
    return PandaPlanner(scene, settings).plan(seed=seed)
