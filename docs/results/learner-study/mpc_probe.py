"""Could a learnt model plan through the valley? (python mpc_probe.py RUN_DIR AGENT [SEEDS] [HORIZON] [OBJECTIVE])

Fits an ensemble of 5 dynamics models (s, a) -> s' - s (2 x 200 MLPs) to one FV-RS agent's replay
buffer (every transition it collected in training; cached in /tmp for the next call on the same buffer), then runs
model-predictive control with the cross-entropy method on that model (each member predicting a
share of the candidates, PETS's TS1) in the real noisy env, over SEEDS noise seeds (default 2),
planning HORIZON steps ahead (default 12): from the agent's stall (its tested policy for 150 steps,
as in diagnose_stall.py) for 80 steps, and (unless FVRS_MPC_SCENARIOS=1) from the start for 200.
OBJECTIVE ``fv`` (default) plans on the known FV-RS reward (gamma 0.9, no value at the horizon),
``dist`` on the box's distance to the goal (plus 0.2 x the finger's to the box), a direct objective
that tells whether the model supports pushing to the goal at all. Prints the box's final distance
to the goal, whether it reached the goal region, the discounted FV-RS return, and why the episode
ended early if it did (the box pushed off the table). FVRS_MPC="pop,iters,std" sets the search
(default 300,4,0.06), FVRS_MPC_KNOTS=k searches k piecewise-constant actions instead.

OBJECTIVE ``judge`` plans nothing: from the stall it plays HORIZON steps of three policies in the
real env (recovery_return.py's scripted push, the agent's policy, hovering) and prints their real
discounted FV-RS return beside the one the model predicts for the same actions (each member
separately), and where each puts the box: whether the model ranks the push that really returns more
above hovering. Not part of the package: it documents the idea in learner-study.md.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
from diagnose_stall import stalled_env
from recovery_return import scripted_push
from torch import nn

from learning.buffers import ReplayBuffer
from learning.policy import load_agent
from planning.plan import Plan
from sim.layout import EE_XY, OBJ_XY

GAMMA = 0.9
# The cross-entropy method's population, iterations and first standard deviation (env FVRS_MPC="pop,iters,std").
POP, ITERS, STD = (float(v) for v in os.environ.get("FVRS_MPC", "300,4,0.06").split(","))
POP, ITERS = int(POP), int(ITERS)
# With FVRS_MPC_KNOTS=k the planner searches k piecewise-constant actions, each held for horizon/k steps.
KNOTS = int(os.environ.get("FVRS_MPC_KNOTS", "0"))


class Ensemble(nn.Module):
    """E MLPs (s, a) -> normalised s' - s, all members in one batched matrix product per layer."""

    def __init__(self, members: int, inp: int, out: int, hidden: int = 200) -> None:
        super().__init__()
        dims = [inp, hidden, hidden, out]
        self.w = nn.ParameterList()
        self.b = nn.ParameterList()
        for i, o in zip(dims[:-1], dims[1:], strict=True):
            self.w.append(nn.Parameter(torch.randn(members, i, o) / np.sqrt(i)))
            self.b.append(nn.Parameter(torch.zeros(members, 1, o)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # x: members x batch x inp
        for k, (w, b) in enumerate(zip(self.w, self.b, strict=True)):
            x = torch.baddbmm(b, x, w)
            if k < len(self.w) - 1:
                x = torch.nn.functional.silu(x)
        return x


class Model:
    """The ensemble fitted to one buffer's (s, a, s') rows (inputs and steps normalised), with its
    held-out error printed; :meth:`step` predicts s' for a batch."""

    def __init__(self, buffer: ReplayBuffer, n: int, members: int = 5, steps: int = 4000) -> None:
        s, act, _, s2, _ = buffer.split(np.asarray(buffer.data[:n]))
        o, a = buffer.obs_dim, buffer.act_dim
        x = np.concatenate([s, act], 1)
        d = s2 - s
        self.x_mean, self.x_std = x.mean(0), x.std(0) + 1e-6
        self.d_mean, self.d_std = d.mean(0), d.std(0) + 1e-6
        xt = torch.as_tensor((x - self.x_mean) / self.x_std, dtype=torch.float32)
        dt = torch.as_tensor((d - self.d_mean) / self.d_std, dtype=torch.float32)
        n = len(xt)
        torch.manual_seed(0)  # the members' initial weights: one fit per buffer
        perm = np.random.default_rng(0).permutation(n)
        test, train = perm[: n // 10], perm[n // 10 :]
        self.net = Ensemble(members, o + a, o)
        opt = torch.optim.Adam(self.net.parameters(), lr=1e-3)
        g = np.random.default_rng(1)
        for _ in range(steps):
            idx = torch.as_tensor(g.choice(train, size=(members, 256)))
            loss = ((self.net(xt[idx]) - dt[idx]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            ti = torch.as_tensor(test)
            pred = self.net(xt[ti].expand(members, -1, -1)).mean(0).numpy() * self.d_std + self.d_mean
        err = np.abs(pred - d[test])
        moved = np.linalg.norm(d[test][:, OBJ_XY], axis=1) > 0.01
        print(
            f"model: {n} transitions, held-out mean abs error of the box's step {err[:, OBJ_XY].mean():.4f} "
            f"(on the {moved.sum()} steps that moved the box by > 1 cm: {err[moved][:, OBJ_XY].mean():.4f}, "
            f"their mean step {np.linalg.norm(d[test][moved][:, OBJ_XY], axis=1).mean():.4f})"
        )
        self.members = members

    @torch.no_grad()
    def step(self, s: np.ndarray, a: np.ndarray) -> np.ndarray:
        """s, a: batch x dim; each member predicts a share of the batch (PETS's TS1)."""
        x = (np.concatenate([s, a], 1) - self.x_mean) / self.x_std
        xt = torch.as_tensor(x, dtype=torch.float32)
        n = len(xt)
        per = -(-n // self.members)
        pad = per * self.members - n
        if pad:
            xt = torch.cat([xt, xt[:pad]])
        out = self.net(xt.view(self.members, per, -1)).reshape(-1, s.shape[1])[:n].numpy()
        return s + out * self.d_std + self.d_mean


class DistReward:
    """The box's distance to the goal (negated), and the finger's to the box: a direct objective
    that tells whether the model supports pushing at all."""

    def __init__(self, goal: np.ndarray) -> None:
        self.goal = goal

    def reward(self, s, a, x: np.ndarray) -> np.ndarray:
        return -np.linalg.norm(x[:, OBJ_XY] - self.goal[:2], axis=1) - 0.2 * np.linalg.norm(
            x[:, EE_XY] - x[:, OBJ_XY], axis=1
        )


def cem_action(model: Model, shaper, s: np.ndarray, mean: np.ndarray, horizon: int, rng) -> np.ndarray:
    pop, elites, iters, lim = POP, POP // 10, ITERS, 0.1
    std = np.full_like(mean, STD)
    disc = GAMMA ** np.arange(horizon)
    knots = KNOTS or horizon
    hold = -(-horizon // knots)
    mean = mean[::hold][:knots].copy()
    std = std[:knots]
    for _ in range(iters):
        acts = np.clip(mean + std * rng.standard_normal((pop, *mean.shape)), -lim, lim)
        acts = np.repeat(acts, hold, axis=1)[:, :horizon]
        x = np.repeat(s[None], pop, 0)
        ret = np.zeros(pop)
        for t in range(horizon):
            x = model.step(x, acts[:, t])
            ret += disc[t] * shaper.reward(None, None, x)
        top = acts[np.argsort(-ret)[:elites], ::hold]
        mean, std = top.mean(0), top.std(0) + 1e-3
    return np.repeat(mean, hold, axis=0)[:horizon]


def run_mpc(env, obs, model, objective, steps, horizon, rng, goal) -> tuple[float, bool, float, str]:
    """Plan and act for ``steps`` steps (or until the env ends the episode, e.g. the box left the
    table); returns the box's final distance to the goal, whether it reached the goal region, the
    discounted env reward and the env's truncation reason ("" if none)."""
    mean = np.zeros((horizon, 3))
    ret, disc, reached = 0.0, 1.0, False
    for _ in range(steps):
        mean = cem_action(model, objective, obs.astype(np.float64), mean, horizon, rng)
        obs, r, terminated, truncated, info = env.step(mean[0].astype(np.float32))
        ret, disc = ret + disc * float(r), disc * GAMMA
        reached |= bool(env.shaper.in_goal(obs))
        if terminated or truncated:
            return box_distance(obs, goal), reached, ret, info.get("truncation_reason", "")
        mean = np.concatenate([mean[1:], np.zeros((1, 3))])
    return box_distance(obs, goal), reached, ret, ""


def box_distance(obs: np.ndarray, goal: np.ndarray) -> float:
    """The box's horizontal distance to the goal."""
    return float(np.linalg.norm(obs[OBJ_XY] - goal[:2]))


def judge(model: Model, plan: Plan, agent, horizon: int) -> None:
    """The real and the model's discounted FV-RS return of three policies' first ``horizon`` actions
    from the stall (noise seed 1000), and the box's real and predicted distance to the goal."""
    goal = np.asarray(plan.scene.goal_position, dtype=np.float64)
    reach = plan.scene.push_reach[1]
    policies = {
        "scripted push": lambda o: scripted_push(o, goal[:2], reach),
        "policy": agent.act,
        "hover": lambda o: np.zeros(3, np.float32),
    }
    for name, act in policies.items():
        env, obs, _ = stalled_env(plan, agent)
        env.unwrapped.np_random = np.random.default_rng(1000)
        x = np.repeat(obs.astype(np.float64)[None], model.members, 0)  # one row per member
        real = predicted = 0.0
        for t in range(horizon):
            a = np.asarray(act(obs), np.float32)
            obs, r, *_ = env.step(a)
            x = model.step(x, np.repeat(a.astype(np.float64)[None], model.members, 0))
            real += GAMMA**t * float(r)
            predicted += GAMMA**t * float(np.mean(env.shaper.reward(None, None, x)))
        box = np.linalg.norm(x[:, OBJ_XY] - goal[:2], axis=1)
        print(
            f"{name:13s} over {horizon} steps: real return {real:.2f}, the model's {predicted:.2f}; box "
            f"{box_distance(obs, goal):.2f} from the goal, by the members {np.array2string(box, precision=2)}"
        )


def main(run: Path, index: int, seeds: int, horizon: int, objective: str) -> None:
    torch.set_num_threads(1)
    plan = Plan.load(run / "plan.npz")
    adir = run / "agents" / "fv" / f"{index:03d}"
    n = json.loads((adir / "status.json").read_text())["transitions"]
    t0 = time.time()
    cache = Path(f"/tmp/mpc_model_{run.name}_{index}_{n}.pt")  # a resumed run's buffer is fitted anew
    if cache.exists():
        model = torch.load(cache, weights_only=False)
    else:
        capacity = np.load(adir / "replay.npy", mmap_mode="r").shape[0]
        model = Model(ReplayBuffer(capacity, len(plan.layout), 3, path=adir / "replay.npy"), n)
        torch.save(model, cache)
    print(f"fit in {time.time() - t0:.0f} s")
    agent = load_agent(run, "fv", index)
    if objective == "judge":
        judge(model, plan, agent, horizon)
        return
    goal = np.asarray(plan.scene.goal_position, dtype=np.float64)
    scenarios = (("from the stall", 150, 80), ("from the start", 0, 200))
    for name, lead, steps in scenarios[: int(os.environ.get("FVRS_MPC_SCENARIOS", "2"))]:
        for seed in range(seeds):
            env, obs, _ = stalled_env(plan, agent, lead)
            start = box_distance(obs, goal)
            env.unwrapped.np_random = np.random.default_rng(1000 + seed)
            t0 = time.time()
            planner = env.shaper if objective == "fv" else DistReward(goal)
            rng = np.random.default_rng(seed)
            final, reached, ret, ended = run_mpc(env, obs, model, planner, steps, horizon, rng, goal)
            print(
                f"{name} (box {start:.2f} from the goal), seed {seed}: final distance {final:.3f}, "
                f"goal region reached {reached}, discounted return {ret:.2f}"
                f"{', episode ended: ' + ended if ended else ''} ({time.time() - t0:.0f} s)"
            )


if __name__ == "__main__":
    main(Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]) if len(sys.argv) > 3 else 2,
         int(sys.argv[4]) if len(sys.argv) > 4 else 12, sys.argv[5] if len(sys.argv) > 5 else "fv")  # fmt: skip
