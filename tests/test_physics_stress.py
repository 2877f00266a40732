"""Stress tests of the envs' physics: no action sequence pushes an object through the table or launches it.

A kinematic end effector has unlimited force, so an agent that finds a way to press the
object into the table gets a box or disk that sinks and then shoots up. These
tests drive both tasks with thousands of random and adversarial steps (descending onto the
object's top, edges and corners from many offsets, pressing down while pushing sideways)
and check every control step.

Every physics setting the scenes accept (``sim.scene.MIN_SUBSTEPS`` to ``MAX_SUBSTEPS``
substeps per control step) gets a short probe: the grid's descents that sank the objects
deepest at few substeps, then a noisy walk onto the object, for the sphere's tasks and the
Panda's. Fewer substeps sink the objects through the table (``sim.scene`` has the numbers);
``python tests/test_physics_stress.py`` prints the worst values of the long runs.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import pytest

import sim
from sim.layout import EE, GRASP, OBJ_POS, OBJ_XY
from sim.panda_robot import have_robot_files
from sim.panda_scene import make_panda_scene
from sim.scene import MAX_SUBSTEPS, MIN_SUBSTEPS, BoxObject, make_scene
from sim.task_env import BELOW_TABLE, LEFT_TABLE

MAX_PENETRATION = 0.01  # m below the table top
# The Panda's objects are a quarter of the sphere's; its disk, nudged against the box table by the fingers,
# sinks up to 3 mm at the default 10 substeps in 5,000 random steps (the cylinder-box contact, sim.builder).
PANDA_MAX_PENETRATION = 0.005
SPEED_SLACK = 1.05  # the object may outpace the end effector's top speed by this factor (solver slack)
# The Panda's hand is no kinematic body: its drives lag the target and catch up, so its pads push the object
# faster than the commanded speed for a moment (tests/test_panda_envs.py bounds a flung disk alike).
PANDA_SPEED_SLACK = 1.5
TASKS = ("push", "pick-place")
PANDA_TASKS = ("panda-push", "panda-pick-place")
SUBSTEP_SETTINGS = tuple(range(MIN_SUBSTEPS, MAX_SUBSTEPS + 1))  # every setting the scenes accept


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
    sank: int = 0  # episodes that ended with the object below the table top (measurements only)


class _Monitor:
    """Steps an env and checks every control step: finite state, no penetration, no launch.

    With ``strict`` off (the measurements of ``__main__``) it records the worst values and goes on.
    """

    strict = True

    def __init__(
        self,
        env,
        extremes: Extremes,
        max_penetration: float = MAX_PENETRATION,
        speed_slack: float = SPEED_SLACK,
    ) -> None:
        self.env, self.base, self.x = env, env.unwrapped, extremes
        self.max_penetration = max_penetration
        self.step_s = self.base.desc.control.step_s
        self.max_speed = self.base.desc.control.max_speed * speed_slack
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
        where = f"step {self.x.steps}, ee {prev[EE]} -> {obs[EE]}, object {prev[OBJ_POS]} -> {obs[OBJ_POS]}"
        if truncated:  # the object left the table: it may fall now, and must; but not sink through it
            if self.strict:
                assert info["truncation_reason"] == LEFT_TABLE, f"{info['truncation_reason']} at {where}"
            self.x.sank += info["truncation_reason"] == BELOW_TABLE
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
        if self.strict:
            assert penetration <= self.max_penetration, (
                f"object {penetration:.4f} m into the table at {where}"
            )
            assert speed <= self.max_speed, (
                f"object at {speed:.3f} m/s (ee at most {self.max_speed:.3f}) at {where}"
            )
        self.obs = obs
        return obs


def _make(task: str, ee_start, noise_p: float = 0.0, substeps: int | None = None):
    """An env with the object resting at the table's centre and the end effector at ee_start."""
    scene = make_scene(
        task, ee_start=ee_start, object_start=(0.0, 0.0), goal=(0.8, 0.8), noise_p=noise_p, substeps=substeps
    )
    return sim.make_env(scene, max_episode_steps=10**6)


# The grid's descents (indices into _adversarial's offsets, offsets and sides) that sank the objects
# deepest at 1 to 7 substeps (the whole grid run at each): at 4 substeps the push's sank the box 13 mm,
# at 5 the pick-and-place's the disk 12 mm; at 8 or more none reached 5 mm.
WORST_DESCENTS = {
    "push": ((0, 6, 1), (7, 7, 1), (6, 0, 1), (0, 7, 1)),
    "pick-place": ((1, 0, 0), (3, 0, 0), (2, 0, 0), (5, 0, 0), (1, 4, 1), (0, 1, 3)),
}


def _adversarial(
    task: str, extremes: Extremes, substeps: int | None = None, descents: tuple | None = None
) -> None:
    """Descend onto the object's top, edges and corners from a grid of offsets, pressing and pushing
    (``descents``: only those (u, v, side) indices of the grid)."""
    scene = make_scene(task, "paper")
    obj = scene.object
    half, reach = obj.edge_distance(1.0, 0.0), scene.push_reach[0]
    env = _make(task, (0.0, 0.0, obj.rest_z + scene.top_contact_height + 0.15), substeps=substeps)
    mon = _Monitor(env, extremes)
    m = scene.control.max_step
    # One quadrant (the objects are symmetric; the sideways pushes vary the direction): the middle,
    # the top face, the edge and the band just beyond it where the sphere meets the rounded top edge.
    offsets = [0.0, 0.1, half - 0.01, half, half + 0.015, half + 0.03, half + 0.045, reach]
    for iu, u in enumerate(offsets):
        for iv, v in enumerate(offsets):
            inward = -m * np.sign([u, v])
            for k, side in enumerate(((0.0, 0.0), inward, -inward, (inward[1], -inward[0]))):
                if descents is not None and (iu, iv, k) not in descents:
                    continue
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


def _random(
    task: str,
    seed: int,
    steps: int,
    extremes: Extremes,
    substeps: int | None = None,
    uniform_steps: int | None = None,
) -> None:
    """From the paper example: ``uniform_steps`` (half the steps unless given) uniform random actions, then the
    rest drawn towards the object's top (noise on). The Panda's tasks too, at their scale."""
    panda = task in PANDA_TASKS
    make = make_panda_scene if panda else make_scene
    env = sim.make_env(make(task, "paper", substeps=substeps), max_episode_steps=10**6)
    mon = (
        _Monitor(env, extremes, PANDA_MAX_PENETRATION, PANDA_SPEED_SLACK)
        if panda
        else _Monitor(env, extremes)
    )
    desc = env.unwrapped.desc
    m, top = desc.control.max_step, desc.object.rest_z + desc.object.top_z
    # Aim on or just beside the object, below its top: the sphere's centre up to its radius beside the
    # footprint and 5 cm below the top, the Panda's fingertips 2 and 3 cm.
    beside, below = (0.02, 0.03) if panda else (desc.ee.radius, 0.05)
    reach = desc.object.footprint_radius + beside
    rng = np.random.default_rng(seed)
    obs = mon.reset(seed=seed)
    uniform = steps // 2 if uniform_steps is None else uniform_steps
    for _ in range(uniform):
        obs = mon.step(rng.uniform(-m, m, size=3))
    target = np.zeros(3)
    for k in range(steps - uniform):
        if k % 8 == 0:  # a new aim
            target = np.array([*(obs[OBJ_XY] + rng.uniform(-reach, reach, size=2)), top - below])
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


# The probe of every allowed setting, as short as still catches the sinking (checked with the bounds lifted):
# at 1 to 4 (push) and 1 to 5 (pick-and-place) substeps the worst descents sink the object beyond
# MAX_PENETRATION, and the walk's 20 steps alone catch 1 and 2 (push) and 1 (pick-and-place). The Panda's
# force-limited arm pushes its objects no deeper than 3 mm in a 16-step walk at any setting from 1 to 10
# substeps (2.6 mm at 1; the hand meets the object after about 9 steps), and a step costs it 2-15 ms (IK,
# the arm's joints): its probe checks that every setting runs, holds the object and launches nothing.
PROBE_WALK_STEPS = 20
PANDA_PROBE_STEPS = 16


@pytest.mark.parametrize("substeps", SUBSTEP_SETTINGS)
@pytest.mark.parametrize("task", TASKS)
def test_every_allowed_substep_setting_keeps_the_object_on_the_table(task, substeps):
    extremes = Extremes()
    _adversarial(task, extremes, substeps=substeps, descents=WORST_DESCENTS[task])
    _random(task, substeps, PROBE_WALK_STEPS, extremes, substeps=substeps, uniform_steps=0)
    assert extremes.steps == 12 * len(WORST_DESCENTS[task]) + PROBE_WALK_STEPS


@pytest.mark.skipif(
    not have_robot_files(), reason="needs the Panda's robot files (pip install -e '.[panda]')"
)
@pytest.mark.parametrize("substeps", SUBSTEP_SETTINGS)
@pytest.mark.parametrize("task", PANDA_TASKS)
def test_every_allowed_substep_setting_keeps_the_panda_object_on_the_table(task, substeps):
    extremes = Extremes()
    _random(task, substeps, PANDA_PROBE_STEPS, extremes, substeps=substeps, uniform_steps=0)
    assert extremes.steps == PANDA_PROBE_STEPS


def _measure(argv: list[str] | None = None) -> None:
    """Print the worst values of the long runs (the whole grid of descents, and random steps) per task and
    setting, asserting nothing. Settings below ``sim.scene``'s bounds run with the bounds lifted: that is how
    they were measured (``sim.scene.MIN_SUBSTEPS``'s comment has the numbers)."""
    import argparse

    import sim.scene

    parser = argparse.ArgumentParser(description=_measure.__doc__)
    parser.add_argument(
        "--tasks", default=",".join(TASKS), help="comma-separated tasks (default: the sphere's)"
    )
    parser.add_argument("--substeps", default="10", help="comma-separated settings (default 10)")
    parser.add_argument("--seeds", type=int, default=3, help="random runs per setting (default 3)")
    parser.add_argument("--steps", type=int, default=1000, help="steps of each random run (default 1000)")
    args = parser.parse_args(argv)
    logging.getLogger("sim").setLevel(logging.ERROR)  # one warning per sunk object otherwise
    for name, value in (
        ("MIN_SUBSTEPS", 1),
        ("MAX_PHYSICS_STEP_S", math.inf),
        ("MAX_SUBSTEP_MOVE_M", math.inf),
    ):
        setattr(sim.scene, name, value)
    _Monitor.strict = False
    for task in args.tasks.split(","):
        for n in (int(v) for v in args.substeps.split(",")):
            runs = {"random": Extremes()}
            if task in TASKS:
                runs["adversarial"] = Extremes()
                _adversarial(task, runs["adversarial"], substeps=n)
            for seed in range(args.seeds):
                _random(task, seed, args.steps, runs["random"], substeps=n)
            for name, x in runs.items():
                print(
                    f"{task} {n} substeps {name}: {x.steps} steps, penetration {x.penetration * 1000:.1f} mm, "
                    f"speed {x.speed:.3f} m/s, {x.sank} sank below the table top",
                    flush=True,
                )


if __name__ == "__main__":  # the worst values seen, for the record
    _measure()
