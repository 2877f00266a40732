"""Stress tests of the envs' physics: no action sequence pushes an object through the table or launches it.

A kinematic end effector has unlimited force, so an agent that finds a way to press the
object into the table gets a box or disk that sinks and then shoots up (issue 10). These
tests drive both tasks with thousands of random and adversarial steps (descending onto the
object's top, edges and corners from many offsets, pressing down while pushing sideways)
and check every control step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

import sim
from sim.layout import EE, GRASP, OBJ_POS, OBJ_XY
from sim.scene import BoxObject, make_scene

MAX_PENETRATION = 0.01  # m below the table top
SPEED_SLACK = 1.05  # the object may outpace the end effector's top speed by this factor (solver slack)
TASKS = ("push", "pick-place")


def _lowest_z(env) -> float:
    """Height of the object's lowest point (world frame) from its pose and the scene's geometry."""
    o = env.desc.object
    pose = env.physics.obj.pose
    rot = pose.to_transformation_matrix()[:3, :3]
    z = float(pose.p[2])
    if isinstance(o, BoxObject):
        return z - sum(h * abs(rot[2, i]) for i, h in enumerate(o.half_size))
    axis_z = min(abs(float(rot[2, 2])), 1.0)  # the disk's axis is its local z
    return z - o.height / 2 * axis_z - o.radius * math.sqrt(1.0 - axis_z**2)


@dataclass
class Extremes:
    """The worst values seen over a stress run."""

    steps: int = 0
    penetration: float = 0.0  # m the object's lowest point reached below the table top
    speed: float = 0.0  # m/s, the object's centre: displacement per control step and PhysX velocity


class _Monitor:
    """Steps an env and checks every control step: finite state, no penetration, no launch."""

    def __init__(self, env, extremes: Extremes) -> None:
        self.env, self.base, self.x = env, env.unwrapped, extremes
        self.step_s = self.base.desc.control.step_s
        self.max_speed = self.base.desc.control.max_speed * SPEED_SLACK
        self.obs = None
        desc = self.base.desc
        self.footprint_radius = desc.object.footprint_radius
        self.half_table = min(desc.table.half_size[:2])

    def reset(self, seed: int | None = None) -> np.ndarray:
        self.obs, _ = self.env.reset(seed=seed)
        return self.obs

    def step(self, action) -> np.ndarray:
        prev = self.obs
        obs, _, _, truncated, info = self.env.step(np.asarray(action, dtype=np.float32))
        assert "non-finite" not in info.get("truncation_reason", ""), f"step {self.x.steps}: {info}"
        assert np.all(np.isfinite(obs))
        self.x.steps += 1
        if truncated:  # the object left the table: it may fall now, and must
            assert info["truncation_reason"] == "object left the table"
            return self.reset()
        # Over the table's edge an object tips legitimately; measure penetration where all of it is over the table.
        over_table = float(np.abs(obs[OBJ_XY]).max()) + self.footprint_radius <= self.half_table
        penetration = -_lowest_z(self.base) if over_table else 0.0
        speed = float(np.linalg.norm(obs[OBJ_POS] - prev[OBJ_POS])) / self.step_s
        body = self.base.physics.obj_body
        if not body.kinematic:
            speed = max(speed, float(np.linalg.norm(body.linear_velocity)))
        self.x.penetration = max(self.x.penetration, penetration)
        self.x.speed = max(self.x.speed, speed)
        where = f"step {self.x.steps}, ee {prev[EE]} -> {obs[EE]}, object {prev[OBJ_POS]} -> {obs[OBJ_POS]}"
        assert penetration <= MAX_PENETRATION, f"object {penetration:.4f} m into the table at {where}"
        assert speed <= self.max_speed, (
            f"object at {speed:.3f} m/s (ee at most {self.max_speed:.3f}) at {where}"
        )
        self.obs = obs
        return obs


def _make(task: str, ee_start, noise_p: float = 0.0):
    """An env with the object resting at the table's centre and the end effector at ee_start."""
    scene = make_scene(task, ee_start=ee_start, object_start=(0.0, 0.0), goal=(0.8, 0.8), noise_p=noise_p)
    return sim.make_env(scene, max_episode_steps=10**6)


def _adversarial(task: str, extremes: Extremes) -> None:
    """Descend onto the object's top, edges and corners from a grid of offsets, pressing and pushing."""
    scene = make_scene(task, "paper")
    obj = scene.object
    half, reach = obj.edge_distance(1.0, 0.0), scene.push_reach[0]
    env = _make(task, (0.0, 0.0, obj.rest_z + scene.top_contact_height + 0.15))
    mon = _Monitor(env, extremes)
    m = scene.control.max_step
    # One quadrant (the objects are symmetric; the sideways pushes vary the direction): the middle,
    # the top face, the edge and the band just beyond it where the sphere meets the rounded top edge.
    offsets = [0.0, 0.1, half - 0.01, half, half + 0.015, half + 0.03, half + 0.045, reach]
    for u in offsets:
        for v in offsets:
            inward = -m * np.sign([u, v])
            for side in ((0.0, 0.0), inward, -inward, (inward[1], -inward[0])):
                obs = mon.reset(seed=0)
                for _ in range(3):  # above the offset, high up
                    ee_x, ee_y, _ = obs[EE]
                    obs = mon.step(np.clip([u - ee_x, v - ee_y, 0.0], -m, m))
                for _ in range(4):  # down onto the object, pushing sideways
                    obs = mon.step([side[0], side[1], -m])
                for _ in range(2):  # press straight down
                    obs = mon.step([0.0, 0.0, -m])
                for _ in range(3):  # press down while pushing sideways
                    obs = mon.step([side[0] or m, side[1], -m])


def _random(task: str, seed: int, steps: int, extremes: Extremes) -> None:
    """From the paper example: half uniform random actions, then half drawn towards the object's top (noise on)."""
    env = sim.make_env(make_scene(task, "paper"), max_episode_steps=10**6)
    mon = _Monitor(env, extremes)
    desc = env.unwrapped.desc
    m, top = desc.control.max_step, desc.object.rest_z + desc.object.top_z
    reach = desc.object.footprint_radius + desc.ee.radius
    rng = np.random.default_rng(seed)
    obs = mon.reset(seed=seed)
    for _ in range(steps // 2):
        obs = mon.step(rng.uniform(-m, m, size=3))
    target = np.zeros(3)
    for k in range(steps - steps // 2):
        if k % 8 == 0:  # a new aim: somewhere on or just beside the object, below its top
            target = np.array([*(obs[OBJ_XY] + rng.uniform(-reach, reach, size=2)), top - 0.05])
        obs = mon.step(np.clip(0.7 * (target - obs[EE]) + rng.uniform(-m, m, size=3) / 2, -m, m))


def test_end_effector_stops_on_the_box_top_as_at_a_workspace_bound():
    env = _make("push", (0.0, 0.0, 0.45))
    desc = env.unwrapped.desc
    obs, _ = env.reset(seed=0)
    for _ in range(6):
        obs, *_ = env.step([0.0, 0.0, -0.1])
    resting = desc.object.rest_z + desc.top_contact_height
    assert obs[EE][2] == pytest.approx(resting, abs=1e-4)
    np.testing.assert_allclose(obs[OBJ_POS], desc.object_start_position, atol=1e-3)


def test_end_effector_moving_sideways_at_the_top_edge_rides_over_the_box():
    desc = make_scene("push", "paper")
    top = desc.object.rest_z + desc.object.top_z
    # Low enough to meet the top edge, too high to push it (steeper than press_angle_rad).
    z = top + desc.ee.radius * math.cos(desc.press_angle_rad) + 0.005
    env = _make("push", (-0.4, 0.0, z))
    obs, _ = env.reset(seed=0)
    heights = []
    for _ in range(8):
        obs, *_ = env.step([0.1, 0.0, 0.0])
        heights.append(obs[EE][2])
    assert obs[EE][0] == pytest.approx(0.4)  # across the box
    assert max(heights) == pytest.approx(desc.object.rest_z + desc.top_contact_height, abs=1e-4)
    np.testing.assert_allclose(obs[OBJ_POS], env.unwrapped.desc.object_start_position, atol=0.01)


def test_finger_resting_on_the_disk_is_inside_the_grasp_region():
    desc = make_scene("pick-place", "paper")
    assert desc.grasp is not None
    assert desc.grasp.contains(0.0, 0.0, desc.top_contact_height)
    env = _make("pick-place", (0.0, 0.0, 0.45))
    obs, _ = env.reset(seed=0)
    for _ in range(4):
        obs, *_ = env.step([0.0, 0.0, -0.1])
    assert obs[GRASP] == 1.0


@pytest.mark.parametrize("task", TASKS)
def test_pressing_on_the_object_is_deterministic(task):
    def rollout() -> np.ndarray:
        env = _make(task, (0.1, 0.1, 0.45), noise_p=0.3)
        obs, _ = env.reset(seed=5)
        acts = np.random.default_rng(5).uniform([-0.05, -0.05, -0.1], [0.05, 0.05, 0.02], size=(40, 3))
        return np.stack([obs] + [env.step(a)[0] for a in acts])

    np.testing.assert_array_equal(rollout(), rollout())


@pytest.mark.parametrize("task", TASKS)
def test_no_descent_onto_the_object_pushes_it_through_the_table_or_launches_it(task):
    extremes = Extremes()
    _adversarial(task, extremes)
    assert extremes.steps == 8 * 8 * 4 * 12


@pytest.mark.parametrize("task", TASKS)
def test_random_actions_never_push_the_object_through_the_table_or_launch_it(task):
    extremes = Extremes()
    for seed in range(3):
        _random(task, seed, 1000, extremes)
    assert extremes.steps == 3000


if __name__ == "__main__":  # the worst values seen, for the record
    for task in TASKS:
        adv, rnd = Extremes(), Extremes()
        _adversarial(task, adv)
        for seed in range(3):
            _random(task, seed, 1000, rnd)
        for name, x in (("adversarial", adv), ("random", rnd)):
            print(
                f"{task} {name}: {x.steps} steps, penetration {x.penetration * 1000:.2f} mm, speed {x.speed:.3f} m/s"
            )
