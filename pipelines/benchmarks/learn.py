"""``fvrs bench learn``: fvrs's DDPG against Stable-Baselines3's DDPG on one core, same env and sizes.

Measured, each on one torch thread:

- ``fvrs_updates_per_s``: gradient steps per second of fvrs's DDPG (a full buffer, no env);
- ``fvrs_transitions_per_s``: training throughput of fvrs's loop: rollouts in the
  FV-shaped push env, then one gradient step per collected transition;
- ``sb3_transitions_per_s``: SB3's DDPG on the same wrapped env with the same
  network sizes, batch size, learning rates, gamma and tau and the same ratio of one
  gradient step per transition (``train_freq=1, gradient_steps=1``);
- ``ratio``: fvrs / SB3 transitions per second.

``--learner paper`` measures fvrs's default learner instead (``DDPGConfig.paper()``: 3 heads,
each taking two gradient steps per transition, goal replay, a LayerNorm critic, the actor's
penalty, so 6 gradient steps per transition) against SB3's DDPG with ``gradient_steps=6``, the
same work per transition; SB3's critic has no LayerNorm, which only fvrs pays for.

Only the schedule differs: fvrs takes a rollout's gradient steps after the rollout
(the paper's scheme), SB3 one after every step. Both exclude the first
``learning_starts`` transitions (no updates yet) from the timing. The losses and
optimiser maths are the same; fvrs computes its gradients with a hand-written
backward pass into preallocated tensors (checked against autograd in
tests/test_ddpg.py), keeps all parameters of actor and critic in one flat tensor
and steps them with one call of torch's fused Adam kernel (the soft target update
is one lerp); SB3 uses autograd and two Adam steps.
"""

from __future__ import annotations

import argparse
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from pipelines.options import count_value

if TYPE_CHECKING:
    from shaping import PlanShapingWrapper

NAME = "learn"
HELP = "DDPG gradient updates/s and training transitions/s, fvrs vs Stable-Baselines3, one core"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--hidden", default="64,64", help="hidden layer sizes of actor and critic (default 64,64)")
    p.add_argument("--batch-size", type=count_value, default=256, help="minibatch size (default 256)")
    p.add_argument(
        "--transitions",
        type=count_value,
        default=3000,
        help="timed training transitions per library (default 3000)",
    )
    p.add_argument(
        "--updates", type=count_value, default=2000, help="timed gradient steps for updates/s (default 2000)"
    )
    p.add_argument(
        "--learner",
        choices=["ddpg", "paper"],
        default="ddpg",
        help="ddpg: standard DDPG (one actor-critic) against SB3's DDPG, one gradient step per transition; "
        "paper: fvrs's default learner (`--preset paper`: 3 heads, LayerNorm critic, penalty: 6 gradient steps per "
        "transition) against SB3's DDPG with 6 gradient steps per transition (SB3 has no LayerNorm critic)",
    )
    p.add_argument("--skip-sb3", action="store_true", help="measure fvrs only")


def _env() -> PlanShapingWrapper:
    import sim
    from planning.handmade import straight_plan
    from shaping import PlanShapingWrapper
    from sim.scene import make_scene

    scene = make_scene("push", "paper")
    plan = straight_plan(scene)
    return PlanShapingWrapper(sim.make_env(scene, max_episode_steps=300), plan, mode="fv")


def run(args: argparse.Namespace) -> dict[str, Any]:
    import torch

    from learning.agents.ddpg import DDPG
    from learning.agents.ddpg_config import DDPGConfig
    from learning.agents.heads import HeadsDDPG
    from learning.runs.training import collect_rollout

    torch.set_num_threads(1)
    hidden = tuple(int(h) for h in args.hidden.split(","))
    make_config = DDPGConfig.paper if args.learner == "paper" else DDPGConfig
    cfg = make_config(
        actor_hidden=hidden, critic_hidden=hidden, batch_size=args.batch_size, learning_starts=args.batch_size
    )
    steps = int(round(cfg.heads * cfg.updates_per_transition))  # gradient steps per transition, all heads

    def make_agent() -> DDPG | HeadsDDPG:
        if cfg.heads > 1:
            return HeadsDDPG(10, 3, 0.1, cfg, rng=np.random.default_rng(0))
        return DDPG(10, 3, 0.1, cfg, rng=np.random.default_rng(0))

    learner = f"default learner ({cfg.heads} heads, LayerNorm critic)" if args.learner == "paper" else "DDPG"
    compared = (
        f"{learner} training transitions/s, actor and critic {hidden}, batch {args.batch_size}, {steps} "
        "gradient step(s) per transition, same env, lr, gamma, tau, one torch thread; fvrs: updates after each "
        f"rollout, hand-written backward pass; SB3: DDPG, {steps} update(s) after every env step, autograd"
    )
    print(f"compared: {compared}")
    out: dict[str, Any] = {
        "learner": args.learner,
        "hidden": list(hidden),
        "batch_size": args.batch_size,
        "updates_per_transition": float(steps),
        "compared": compared,
    }

    # Gradient steps per second on a buffer of random transitions.
    torch.manual_seed(0)
    agent = make_agent()
    n = 5000
    rng = np.random.default_rng(1)
    agent.store(  # store: a head of the default learner draws its bootstrap mask here
        rng.normal(size=(n, 10)),
        rng.uniform(-0.1, 0.1, (n, 3)),
        rng.random(n),
        rng.normal(size=(n, 10)),
        np.full(n, cfg.gamma),  # discount of the bootstrap value: no terminal rows
    )
    agent.update(50)
    done, t = agent.gradient_steps, time.perf_counter()
    agent.update(max(1, args.updates // steps))  # for that many transitions: about args.updates steps
    out["fvrs_updates_per_s"] = (agent.gradient_steps - done) / (time.perf_counter() - t)

    # Training throughput: rollouts + the learner's `steps` gradient steps per collected transition.
    env = _env()
    env.reset(seed=0)
    agent = make_agent()
    while len(agent.buffer) < cfg.learning_starts:
        agent.observe_rollout(collect_rollout(env, agent, 300))
    done, t = 0, time.perf_counter()
    lengths = np.random.default_rng(2)
    while done < args.transitions:
        r = collect_rollout(env, agent, int(lengths.integers(1, 301)))
        agent.observe_rollout(r)
        agent.update(len(r["rewards"]))
        done += len(r["rewards"])
    out["fvrs_transitions_per_s"] = done / (time.perf_counter() - t)
    print(
        f"fvrs {learner} {hidden}: {out['fvrs_updates_per_s']:.0f} updates/s, "
        f"{out['fvrs_transitions_per_s']:.0f} transitions/s"
    )

    if not args.skip_sb3:
        from stable_baselines3 import DDPG as SB3DDPG

        model = SB3DDPG(
            "MlpPolicy",
            _env(),
            learning_rate=cfg.actor_lr,
            buffer_size=100_000,
            learning_starts=cfg.learning_starts,
            batch_size=cfg.batch_size,
            tau=cfg.tau,
            gamma=cfg.gamma,
            train_freq=1,
            gradient_steps=steps,
            policy_kwargs={"net_arch": list(hidden)},
            device="cpu",
            seed=0,
        )
        model.learn(cfg.learning_starts + 50)
        t = time.perf_counter()
        model.learn(args.transitions, reset_num_timesteps=False)
        out["sb3_transitions_per_s"] = args.transitions / (time.perf_counter() - t)
        out["ratio"] = out["fvrs_transitions_per_s"] / out["sb3_transitions_per_s"]
        print(
            f"SB3 DDPG {hidden}, {steps} step(s) per transition: {out['sb3_transitions_per_s']:.0f} "
            f"transitions/s; ratio {out['ratio']:.2f}"
        )
    return out
