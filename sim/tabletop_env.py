"""The shared machinery of fvrs's tabletop tasks: a kinematic sphere moving an object on a table.

Tasks (``sim.push``, ``sim.pick_place``) subclass :class:`TabletopEnv` and override
a few hooks: ``_after_substep`` (grasping), ``_ee_low_z`` (workspace floor),
``_object_held`` (a held object is no floor) and ``_extra_obs`` (the grasp flag). What the
sphere shares with the Panda's env (spaces, noise, reward, truncation, reset) is
``sim.task_env.TaskEnv``'s.
"""

from __future__ import annotations

import logging

import numpy as np
import sapien

from sim.builder import PhysicsScene, build_physics_scene
from sim.layout import EE, GRASP, OBJ_POS, layout
from sim.scene import Scene, make_scene
from sim.task_env import SETTLE_STEPS, TaskEnv

logger = logging.getLogger(__name__)

# The end effector's floor over the object (TabletopEnv._move_over_object) is checked only near it:
# within the object's footprint radius + press reach + _MOTION_MARGIN of its centre (m; the object
# moves at most a few centimetres while the end effector is above it), and above its top face less
# _TILT_MARGIN (m; how far a slightly tilted object's top edge may rise above the upright one's).
_MOTION_MARGIN = 0.05
_TILT_MARGIN = 0.02


class TabletopEnv(TaskEnv):
    """A noisy tabletop manipulation task in SAPIEN 3 (physics only, no renderer).

    Action: the end effector's 3-D displacement for one control step, float32 in
    [-max_step, max_step]^3 (clipped); a move that would leave the workspace stops
    at its bound. With probability ``noise_p`` the commanded displacement is
    replaced by a uniformly random one drawn from ``self.np_random``. The end
    effector is kinematic: its displacement is spread over the physics substeps,
    a kinematic target set before each. It cannot press the object into the table:
    the object's top is a floor for it, as the workspace bounds are (it stops on the
    top, or rides up over the top edge; see ``_move_over_object``).

    Reward: 1.0 when the object's centre lies within ``goal_tolerance`` of the goal
    (3-D), else 0.0. ``info`` has ``distance``, ``is_success`` and ``noise`` (whether
    the step's action was replaced). Episodes are truncated cleanly, with
    ``info["truncation_reason"]``, if the object leaves the table, sinks below the
    table top (``sim.task_env.BELOW_TABLE``) or the physics yields non-finite values.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}
    desc: Scene
    physics: PhysicsScene
    _make_scene = staticmethod(make_scene)
    _scene_type = Scene
    _layout = staticmethod(layout)
    _logger = logger
    _camera_view = ((0.0, -3.2, 2.6), (0.0, 0.0, 0.0), 0.05, 20.0)  # the table centre from the -y side, above

    def _set_up(self) -> None:
        scene = self.desc
        self._substeps = int(scene.control.substeps)
        self._target_pose = sapien.Pose()
        # The object's top as a floor for the end effector (see _move_over_object).
        self._top_z = scene.object.top_z
        self._press_reach = scene.press_reach
        self._near_object_sq = (scene.object.footprint_radius + scene.press_reach + _MOTION_MARGIN) ** 2

    def _bound_observation(self, low: np.ndarray, high: np.ndarray) -> None:
        low[EE], high[EE] = self._ws_low, self._ws_high
        if len(low) > GRASP:
            low[GRASP:], high[GRASP:] = 0.0, 1.0

    def _build_physics(self, renderer: bool) -> PhysicsScene:
        return build_physics_scene(self.desc, renderer=renderer)

    def _settle_start(self) -> None:
        self._ee: tuple[float, ...] = tuple(self.desc.example.ee_start)
        for _ in range(SETTLE_STEPS):
            self.physics.ee_body.set_kinematic_target(sapien.Pose(list(self._ee)))
            self.physics.scene.step()

    def _restore_start(self) -> None:
        self._ee = tuple(self.desc.example.ee_start)
        self.physics.ee_body.set_kinematic_target(sapien.Pose(list(self._ee)))

    # -- hooks for tasks -------------------------------------------------
    def _object_held(self) -> bool:
        """Whether the object is attached to the end effector (then it is no obstacle to it)."""
        return False

    # -- the end effector's motion ---------------------------------------
    def _move(self, ax: float, ay: float, az: float) -> None:
        # Plain floats, not numpy: this loop runs once per substep and is the env's hot path.
        x0, y0, z0 = self._ee
        (lx, ly, lz), (hx, hy, hz) = self._ws_low, self._ws_high
        lz = max(lz, self._ee_low_z())
        dx = min(max(x0 + ax, lx), hx) - x0
        dy = min(max(y0 + ay, ly), hy) - y0
        dz = min(max(z0 + az, lz), hz) - z0
        # The object's top bounds the end effector's motion, as the workspace does; standing still,
        # the end effector stays where it is (also if the object moves under it).
        if (dx or dy or dz) and self._may_touch_object_top(x0, y0, max(z0, z0 + dz), dx, dy):
            self._move_over_object(x0, y0, z0, dx, dy, dz, hz)
        else:
            body, scene, pose = self.physics.ee_body, self.physics.scene, self._target_pose
            for f in self._fractions:
                self._ee = (x0 + f * dx, y0 + f * dy, z0 + f * dz)
                pose.set_p(self._ee)
                body.set_kinematic_target(pose)
                self._after_substep()
                scene.step()

    def _output(self, obs: list[float], truncated: bool) -> np.ndarray:
        out = np.array(obs, dtype=np.float32)
        if truncated:  # only then can the object lie beyond the observation bounds
            out = np.clip(out, self._obs_low, self._obs_high)
        return out

    def _may_touch_object_top(self, x0: float, y0: float, z_max: float, dx: float, dy: float) -> bool:
        """Whether this step's motion may bring the end effector onto the object's top or top edge.

        A cheap, conservative test on the object's pose at the start of the step: the end
        effector's centre rises above the top face (less a margin for tilt) and its path's
        bounding box comes near the object. Pushes below the top face never pass it.
        """
        if self._object_held():
            return False
        ox, oy, oz = self._last_obs[OBJ_POS]
        if z_max < oz + self._top_z - _TILT_MARGIN:
            return False
        nx = min(max(ox, min(x0, x0 + dx)), max(x0, x0 + dx))
        ny = min(max(oy, min(y0, y0 + dy)), max(y0, y0 + dy))
        return (nx - ox) ** 2 + (ny - oy) ** 2 < self._near_object_sq

    def _move_over_object(
        self, x0: float, y0: float, z0: float, dx: float, dy: float, dz: float, hz: float
    ) -> None:
        """The substep loop when the end effector may touch the object from above.

        The object's top (and, within ``press_reach`` of its footprint, its rounded top edge)
        is a floor for the end-effector centre, as the workspace's lowest z is: the end
        effector stops on it instead of pressing the object into the table, and rides up
        over it when moving sideways. Once lifted it does not sink back within the step, so
        its path stays continuous when it leaves the floor. Where the floor never binds,
        the path is exactly the straight one of the plain loop.
        """
        body, scene, pose = self.physics.ee_body, self.physics.scene, self._target_pose
        obj, desc, o = self.physics.obj, self.desc, self.desc.object
        reach, near_sq, top_z = self._press_reach, self._near_object_sq, self._top_z
        rest_z = o.rest_z
        lift = 0.0  # how far the floor has raised the end effector above its straight path
        for f in self._fractions:
            x, y, z = x0 + f * dx, y0 + f * dy, z0 + f * dz
            z_prev = self._ee[2]
            if self._object_held():
                # A grasp earlier in this step may have raised the floor (a held disk stops on the table).
                lift = max(lift, self._ee_low_z() - z)
            else:
                p = obj.pose
                ox, oy, oz = p.p.tolist()
                # Never below the resting height: pressed a fraction of a millimetre into the table by
                # the solver, the object springs back, and should not lift the end effector then.
                oz = max(oz, rest_z)
                ex, ey = x - ox, y - oy
                # Only an end effector above the top face rests on it; beside the object it pushes.
                if ex * ex + ey * ey < near_sq and z_prev > oz + top_z:
                    w, qx, qy, qz = p.q.tolist()
                    # The centre in the object's frame (yaw only: the object stays upright).
                    u = (1 - 2 * (qy * qy + qz * qz)) * ex + 2 * (qx * qy + w * qz) * ey
                    v = 2 * (qx * qy - w * qz) * ex + (1 - 2 * (qx * qx + qz * qz)) * ey
                    d = o.footprint_distance(u, v)
                    if d < reach:
                        floor = oz + top_z + desc.rest_height(d)
                        lift = max(lift, floor - z)
            self._ee = (x, y, min(z + lift, hz))
            pose.set_p(self._ee)
            body.set_kinematic_target(pose)
            self._after_substep()
            scene.step()

    # -- helpers ---------------------------------------------------------
    def _observe(self) -> list[float]:
        p = self.physics.obj.pose
        return [*self._ee, *p.p.tolist(), *p.q.tolist(), *self._extra_obs()]
