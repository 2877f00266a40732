"""The shared machinery of fvrs's tabletop tasks: a kinematic sphere moving an object on a table.

Tasks (``sim.push``, ``sim.pick_place``) subclass :class:`TabletopEnv` and override
a few hooks: ``_after_substep`` (grasping), ``_ee_low_z`` (workspace floor),
``_object_held`` (a held object is no floor) and ``_extra_obs`` (the grasp flag).
"""

from __future__ import annotations

import logging
import math
from typing import Any

import gymnasium as gym
import numpy as np
import sapien

from sim.builder import build_physics_scene
from sim.errors import InvalidActionError
from sim.layout import EE, GRASP, OBJ_POS, OBJ_QUAT, layout
from sim.scene import Scene, make_scene

logger = logging.getLogger(__name__)

_SETTLE_STEPS = 20  # physics steps that let the object come to rest before the start state is stored
# The end effector's floor over the object (TabletopEnv._move_over_object) is checked only near it:
# within the object's footprint radius + press reach + _MOTION_MARGIN of its centre (m; the object
# moves at most a few centimetres while the end effector is above it), and above its top face less
# _TILT_MARGIN (m; how far a slightly tilted object's top edge may rise above the upright one's).
_MOTION_MARGIN = 0.05
_TILT_MARGIN = 0.02
_OBS_BOUND = 10.0  # observation bound of object positions; an object beyond it has long left the table


class TabletopEnv(gym.Env):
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
    ``info["truncation_reason"]``, if the object leaves the table or the physics
    yields non-finite values.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}
    task: str = ""

    def __init__(
        self,
        example: str | None = "paper",
        *,
        ee_start: tuple[float, float, float] | None = None,
        object_start: tuple[float, float] | None = None,
        goal: tuple[float, float] | None = None,
        noise_p: float | None = None,
        substeps: int | None = None,
        terminate_on_success: bool = False,
        scene: Scene | dict | None = None,
        render_mode: str | None = None,
    ) -> None:
        if scene is None:
            scene = make_scene(
                self.task,
                example if (ee_start is None or object_start is None or goal is None) else None,
                ee_start=ee_start,
                object_start=object_start,
                goal=goal,
                noise_p=noise_p,
                substeps=substeps,
            )
        elif isinstance(scene, dict):
            scene = Scene.from_dict(scene)
        if scene.task != self.task:
            raise ValueError(f"scene is for task {scene.task!r}, this env is {self.task!r}")
        self.desc: Scene = scene
        self.terminate_on_success = bool(terminate_on_success)
        self.render_mode = render_mode
        self.state_names = layout(self.task)

        c = scene.control
        self._max_step = float(c.max_step)
        self._substeps = int(c.substeps)
        self._fractions = [(k + 1) / self._substeps for k in range(self._substeps)]
        # Plain tuples: the step loop reads them as floats (see step()).
        self._ws_low, self._ws_high = scene.workspace.low, scene.workspace.high
        self._goal = scene.goal_position
        self._target_pose = sapien.Pose()
        self._half_table = scene.table.half_size[:2]
        # The object's top as a floor for the end effector (see _move_over_object).
        self._top_z = scene.object.top_z
        self._press_reach = scene.press_reach
        self._near_object_sq = (scene.object.footprint_radius + scene.press_reach + _MOTION_MARGIN) ** 2

        self.action_space = gym.spaces.Box(-self._max_step, self._max_step, shape=(3,), dtype=np.float32)
        low = np.full(len(self.state_names), -_OBS_BOUND, dtype=np.float32)
        high = np.full(len(self.state_names), _OBS_BOUND, dtype=np.float32)
        low[EE], high[EE] = self._ws_low, self._ws_high
        low[OBJ_QUAT], high[OBJ_QUAT] = -1.0, 1.0
        if len(low) > GRASP:
            low[GRASP:], high[GRASP:] = 0.0, 1.0
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self._obs_low, self._obs_high = low, high

        self.physics = build_physics_scene(scene, renderer=render_mode == "rgb_array")
        self._ee: tuple[float, ...] = tuple(scene.example.ee_start)
        for _ in range(_SETTLE_STEPS):
            self.physics.ee_body.set_kinematic_target(sapien.Pose(list(self._ee)))
            self.physics.scene.step()
        self._start_physics = self.physics.scene.physx_system.pack()
        self._reset_task_state()
        self._last_obs = self._observe()
        self.start_state: np.ndarray = np.array(self._last_obs, dtype=np.float32)
        self._camera: Any = None

    # -- hooks for tasks -------------------------------------------------
    def _reset_task_state(self) -> None:
        """Reset per-episode task state (e.g. the grasp)."""

    def _object_held(self) -> bool:
        """Whether the object is attached to the end effector (then it is no obstacle to it)."""
        return False

    def _ee_low_z(self) -> float:
        """Lowest allowed end-effector z at this moment."""
        return float(self._ws_low[2])

    def _after_substep(self) -> None:
        """Called after every physics substep (e.g. to detect a grasp)."""

    def _extra_obs(self) -> list[float]:
        """Task coordinates appended to the 10-D base state."""
        return []

    # -- Gymnasium API ---------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Restore the fixed start state (end effector, then object, settled); ``seed`` seeds the noise."""
        super().reset(seed=seed)
        self._reset_task_state()
        self.physics.obj_body.set_kinematic(False)
        self.physics.scene.physx_system.unpack(self._start_physics)
        self._ee = tuple(self.desc.example.ee_start)
        self.physics.ee_body.set_kinematic_target(sapien.Pose(list(self._ee)))
        obs = self._observe()
        self._last_obs = obs
        return np.array(obs, dtype=np.float32), self._info(obs, noise=False)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        ax, ay, az = self._check_action(action)
        noise = self.desc.noise_p > 0.0 and self.np_random.random() < self.desc.noise_p
        if noise:
            ax, ay, az = self.np_random.uniform(-self._max_step, self._max_step, size=3).tolist()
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

        obs = self._observe()
        info = self._info(obs, noise=noise)
        truncated = False
        if not all(map(math.isfinite, obs)):
            obs, truncated = self._last_obs, True
            info["truncation_reason"] = "physics returned non-finite values"
            logger.warning("physics returned non-finite values; episode truncated")
        elif self._object_left_table(obs):
            truncated = True
            info["truncation_reason"] = "object left the table"
        self._last_obs = obs
        reward = 1.0 if info["is_success"] else 0.0
        terminated = bool(self.terminate_on_success and info["is_success"])
        out = np.array(obs, dtype=np.float32)
        if truncated:  # only then can the object lie beyond the observation bounds
            out = np.clip(out, self._obs_low, self._obs_high)
        return out, reward, terminated, truncated, info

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

    def render(self) -> np.ndarray | None:
        """An RGB frame (H x W x 3, uint8) with ``render_mode="rgb_array"``; needs a Vulkan device."""
        if self.render_mode != "rgb_array":
            return None
        if self._camera is None:
            self._camera = _add_camera(self.physics.scene)
        self.physics.scene.update_render()
        self._camera.take_picture()
        rgba = self._camera.get_picture("Color")
        return (np.clip(rgba[..., :3], 0, 1) * 255).astype(np.uint8)

    # -- helpers ---------------------------------------------------------
    def _check_action(self, action: Any) -> tuple[float, float, float]:
        """The action clipped to the limits, as floats; InvalidActionError for a wrong shape or non-finite values."""
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise InvalidActionError(f"action must be 3 numbers, got {action!r}") from None
        if a.shape != (3,):
            raise InvalidActionError(f"action must have shape (3,), got shape {a.shape}")
        m = self._max_step
        x, y, z = a.tolist()
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            raise InvalidActionError(f"action must be finite, got {[x, y, z]}")
        return min(max(x, -m), m), min(max(y, -m), m), min(max(z, -m), m)

    def _observe(self) -> list[float]:
        p = self.physics.obj.pose
        return [*self._ee, *p.p.tolist(), *p.q.tolist(), *self._extra_obs()]

    def _info(self, obs: list[float], noise: bool) -> dict:
        d = math.dist(obs[OBJ_POS], self._goal)
        return {"distance": d, "is_success": d < self.desc.goal_tolerance, "noise": bool(noise)}

    def _object_left_table(self, obs: list[float]) -> bool:
        x, y, z = obs[OBJ_POS]
        return bool(z < -0.05 or abs(x) > self._half_table[0] or abs(y) > self._half_table[1])

    def object_distance(self) -> float:
        """Current 3-D distance of the object's centre to the goal."""
        return float(math.dist(self.physics.obj.pose.p, self._goal))

    @property
    def goal(self) -> np.ndarray:
        """3-D goal of the object's centre (world frame)."""
        return np.array(self._goal)

    def close(self) -> None:
        self._camera = None


def _add_camera(scene: sapien.Scene):
    scene.set_ambient_light([0.5, 0.5, 0.5])
    scene.add_directional_light([0.3, 0.3, -1.0], [0.8, 0.8, 0.8])
    cam = scene.add_camera("camera", 480, 360, 1.0, 0.05, 20.0)
    # Looking at the table centre from the -y side, above.
    eye = np.array([0.0, -3.2, 2.6])
    fwd = -eye / np.linalg.norm(eye)
    left = np.cross([0.0, 0.0, 1.0], fwd)
    left /= np.linalg.norm(left)
    up = np.cross(fwd, left)
    mat = np.eye(4)
    mat[:3, :3] = np.stack([fwd, left, up], axis=1)
    mat[:3, 3] = eye
    cam.entity.set_pose(sapien.Pose(mat))
    return cam
