"""Shared helpers of the learning tests: a one-short-push plan and tiny experiment configs."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from learning.evaluation import EvalConfig
from learning.experiment import ExperimentConfig
from learning.training import TrainConfig
from planning.plan import Plan
from sim.layout import IDENTITY_QUAT_WXYZ
from sim.scene import make_scene

REACH = make_scene("push").push_reach[0]  # box half-size 0.2 + end-effector radius 0.06


def short_push_plan(goal_x: float = 0.3) -> Plan:
    """The end effector right behind the box, the goal ``goal_x`` ahead: push straight along +x."""
    scene = make_scene(
        "push", None, ee_start=(-REACH - 0.04, 0.0, 0.09), object_start=(0.0, 0.0), goal=(goal_x, 0.0)
    )
    ee = [np.array(scene.example.ee_start)]
    while ee[-1][0] < goal_x - REACH - 1e-9:
        ee.append(ee[-1] + np.array([min(0.05, goal_x - REACH - ee[-1][0]), 0.0, 0.0]))
    ee_a = np.array(ee)
    obj = np.column_stack([np.maximum(ee_a[:, 0] + REACH, 0.0), np.zeros(len(ee_a)), np.full(len(ee_a), 0.1)])
    return Plan(np.hstack([ee_a, obj, np.tile(IDENTITY_QUAT_WXYZ, (len(ee_a), 1))]), scene)


def tiny_config(plan_path: Path, out: Path, **kw) -> ExperimentConfig:
    """An experiment small enough for CI: few agents, short rollouts, few short test episodes."""
    cfg = ExperimentConfig(
        plan=str(plan_path),
        strategies=("fv", "none"),
        agents=2,
        out=str(out),
        workers=2,
        train=TrainConfig(rollouts=6, max_rollout_steps=40, tensorboard=False),
        eval=EvalConfig(every=3, episodes=2, max_steps=30),
    )
    return dataclasses.replace(cfg, **kw)
