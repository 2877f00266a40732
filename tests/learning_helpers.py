"""Shared helpers of the learning tests: a one-short-push plan, tiny experiment configs and the
autograd reference of DDPG's hand-written gradient step."""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np
import torch

from learning.agents.ddpg import DDPG
from learning.runs.evaluation import EvalConfig
from learning.runs.experiment import ExperimentConfig
from learning.runs.training import TrainConfig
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


def autograd_gradient_step(
    agent: DDPG, idx: np.ndarray, soft_update: bool
) -> tuple[torch.Tensor, torch.Tensor]:
    """The reference for :meth:`learning.agents.ddpg.DDPG._gradient_step`: one DDPG step on rows ``idx``
    through autograd, any actor output. The actor ascends Q through detached critic weights, so one
    backward pass gives the critic's gradient from its TD loss and the actor's from -Q alone: the
    actor uses the critic from before this step's critic update, as the hand-written step does."""
    rows = torch.from_numpy(agent.buffer.sample_rows(idx)).to(agent.device)
    obs, act, rew, next_obs, discount = agent.buffer.split(rows)
    obs, next_obs = agent._norm(obs), agent._norm(next_obs)
    with torch.no_grad():
        target = rew + discount * agent.critic_target(next_obs, agent.actor_target(next_obs))
    critic_loss = torch.nn.functional.mse_loss(agent.critic(obs, act), target)
    z = agent.actor.net(obs)
    actor_loss = -agent.critic(obs, agent.actor.squash(z), agent.critic.net.frozen_params()).mean()
    if agent.config.preact_penalty > 0:
        actor_loss = actor_loss + agent.config.preact_penalty * z.square().mean()
    agent._grads.zero_()  # backward() adds into the parameters' .grad, views of this tensor
    (critic_loss + actor_loss).backward()
    for opt in agent.optimizers:
        opt.step()
    if soft_update:
        agent._soft_update()
    agent.gradient_steps += 1
    return critic_loss.detach(), actor_loss.detach()


def use_autograd(agent: DDPG) -> DDPG:
    """``agent`` with its gradient steps taken by :func:`autograd_gradient_step`."""
    agent._gradient_step = functools.partial(autograd_gradient_step, agent)  # type: ignore[method-assign]
    return agent


def record_sb3_models(monkeypatch) -> list:
    """Make ``learning.runs.peers`` build TD3 and TQC models that are appended to the returned list as they
    are made (the tests read a peer's SB3 model after its training stopped)."""
    from sb3_contrib import TQC
    from stable_baselines3 import TD3

    from learning.runs import peers

    models: list = []

    class RecordedTD3(TD3):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            models.append(self)

    class RecordedTQC(TQC):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            models.append(self)

    monkeypatch.setattr(peers, "TD3", RecordedTD3)
    monkeypatch.setattr(peers, "tqc_class", lambda: RecordedTQC)
    return models


def pool_workers(pid: int) -> list[int]:
    """The process pool's workers started by ``pid`` (found through /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmd = (stat.parent / "cmdline").read_bytes()
        except OSError:
            continue
        if int(fields[1]) == pid and b"spawn_main" in cmd and b"resource_tracker" not in cmd:
            out.append(int(stat.parent.name))
    return out
