"""``fvrs bench shaping``: states per second of the batched FV-RS reward against a per-state Python loop,
and the cost of one state on the single-state path the env wrapper takes each step.

Both run in the same process on the same states (float32, as a replay buffer holds
them) and the same plan: a straight push plan for the paper's example, resampled to
L states. The single-state path (``RewardShaper.sparse_and_potential``, what
``PlanShapingWrapper.step`` calls) is timed per state against the batched API called on
one state (``sparse`` + ``shaping_potential``, what the wrapper called before). The loop is written the way the authors' code computes its reward: per
state, the Gaussian of the distance to every plan point (``np.linalg.norm``), its
``np.argmax``, the goal test. BLAS and OpenMP are pinned to one thread: with
``threadpoolctl`` when it is installed, otherwise by running the measurement in a
child process started with ``OMP_NUM_THREADS=OPENBLAS_NUM_THREADS=MKL_NUM_THREADS=1``
(numpy reads them only at import).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from pipelines.options import count_value, integer_at_least, seed_value

if TYPE_CHECKING:
    from planning.plan import Plan
    from shaping.rewards import RewardShaper

NAME = "shaping"
HELP = (
    "states/s of the batched FV-RS reward vs a per-state Python loop, and the single-state cost "
    "of the wrapper's per-step path (one thread)"
)

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--plan-length",
        type=integer_at_least(2),
        nargs="+",
        default=[32, 128],
        help="plan lengths L to measure",
    )
    p.add_argument("--batch", type=count_value, default=200_000, help="states per batched call")
    p.add_argument(
        "--loop-states", type=count_value, default=10_000, help="states timed with the per-state loop"
    )
    p.add_argument(
        "--single-states",
        type=count_value,
        default=20_000,
        help="states timed one at a time on the single-state path",
    )
    p.add_argument("--repeats", type=count_value, default=5, help="timed repeats; the best is reported")
    p.add_argument("--seed", type=seed_value, default=0, help="seed of the random states and plan queries")


def _bench_plan(L: int) -> Plan:
    from planning.handmade import straight_push_plan
    from planning.plan import Plan
    from sim.scene import make_scene

    base = straight_push_plan(make_scene("push", "paper"))
    t = np.linspace(0, len(base) - 1, L)
    states = np.stack(
        [np.interp(t, np.arange(len(base)), base.states[:, j]) for j in range(base.states.shape[1])], 1
    )
    # Resampled to L points, the steps no longer respect max_step; the benchmark never validates it.
    return Plan(states, base.scene)


def _loop_fv_reward(plan: Plan, states: np.ndarray, sigma: float = 0.2) -> np.ndarray:
    """The authors' style: per state, a Gaussian of the distance to every plan point, its argmax, the goal test."""
    from sim.layout import OBJ_POS

    idx = plan.compared_indices
    pts = plan.states[:, idx]
    goal = np.asarray(plan.scene.goal_position)
    tol = plan.scene.goal_tolerance
    L = len(plan)
    out = np.empty(len(states))
    for i, s in enumerate(states):
        if np.linalg.norm(s[OBJ_POS] - goal) < tol:
            out[i] = 1.0
            continue
        gauss = np.exp(-(np.linalg.norm(s[idx][None, :] - pts, axis=-1) ** 2) / 2 / sigma**2)
        k = int(np.argmax(gauss))
        out[i] = 0.5 * gauss[k] * (k + 1) / L
    return out


def _best_rate(fn: Callable[..., object], n: int, repeats: int) -> float:
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return n / best


def measure(
    lengths: list[int], batch: int, loop_states: int, repeats: int, seed: int, single_states: int = 20_000
) -> dict[str, Any]:
    """Measure, for each plan length, batched (matmul and broadcast nearest point), loop and single-state rates."""
    from shaping.rewards import RewardShaper

    rng = np.random.default_rng(seed)
    rows = []
    for L in lengths:
        plan = _bench_plan(L)
        base = plan.states[rng.integers(0, L, batch)]
        states = (base + rng.normal(scale=0.2, size=base.shape)).astype(np.float32)
        row: dict[str, Any] = {"L": L}
        for method in ("matmul", "broadcast"):
            sh = RewardShaper(plan, mode="fv", method=method)
            sh.reward(None, None, states[:1000])  # warm-up
            n = batch if method == "matmul" else min(batch, 50_000)
            row[f"batched_{method}_states_per_s"] = _best_rate(
                lambda sh=sh, x=states[:n]: sh.reward(None, None, x), n, repeats
            )
        sh = RewardShaper(plan, mode="fv")
        few = states[:loop_states]
        want = _loop_fv_reward(plan, few)
        # The same function measured.
        np.testing.assert_allclose(sh.reward(None, None, few), want, rtol=1e-9, atol=1e-300)
        row["loop_states_per_s"] = _best_rate(
            lambda plan=plan, few=few: _loop_fv_reward(plan, few), len(few), repeats
        )
        row["batched_states_per_s"] = max(
            row["batched_matmul_states_per_s"], row["batched_broadcast_states_per_s"]
        )
        row["ratio"] = row["batched_states_per_s"] / row["loop_states_per_s"]
        row.update(_single_state_costs(sh, states[:single_states], repeats))
        rows.append(row)
    return {"rows": rows}


def _single_state_costs(sh: RewardShaper, states: np.ndarray, repeats: int) -> dict[str, float]:
    """Microseconds per state of the single-state path and of the batched API called on one state."""
    few = states[: max(1, len(states) // 10)]  # the batched API is ~10x slower per call
    pairs = [sh.sparse_and_potential(s) for s in few]
    want = [(float(sh.sparse(s)), float(sh.shaping_potential(s))) for s in few]
    if pairs != want:  # same function measured, bit for bit
        raise AssertionError("the single-state path disagrees with the batched API")

    def single(x: np.ndarray = states) -> None:
        for s in x:
            sh.sparse_and_potential(s)

    def batched_one(x: np.ndarray = few) -> None:
        for s in x:
            sh.sparse(s)
            sh.shaping_potential(s)

    single_us = 1e6 / _best_rate(single, len(states), repeats)
    batched_us = 1e6 / _best_rate(batched_one, len(few), repeats)
    return {
        "single_state_us": single_us,
        "batched_api_single_state_us": batched_us,
        "single_state_speedup": batched_us / single_us,
    }


def _measure_in_child(args: argparse.Namespace) -> dict[str, Any]:
    env = dict(os.environ, **{v: "1" for v in _THREAD_VARS})
    code = (
        "import json, sys; from pipelines.benchmarks.shaping import measure; "
        f"print(json.dumps(measure({list(args.plan_length)!r}, {args.batch}, {args.loop_states}, "
        f"{args.repeats}, {args.seed}, {args.single_states})))"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"benchmark child failed:\n{out.stderr}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def run(args: argparse.Namespace) -> dict[str, Any]:
    try:
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1):
            result = measure(
                list(args.plan_length),
                args.batch,
                args.loop_states,
                args.repeats,
                args.seed,
                args.single_states,
            )
        pinned = "threadpoolctl (1 thread)"
    except ImportError:
        result = _measure_in_child(args)
        pinned = "child process with " + "=".join(_THREAD_VARS) + "=1"
    print(
        f"FV-RS reward (Gaussian potential, sigma 0.2), push states (10-D, 6 compared), float32 input; threads: {pinned}"
    )
    print(f"{'L':>5} {'batched matmul':>16} {'batched broadcast':>18} {'per-state loop':>16} {'ratio':>8}")
    for r in result["rows"]:
        print(
            f"{r['L']:>5} {r['batched_matmul_states_per_s']:>14.3g}/s {r['batched_broadcast_states_per_s']:>16.3g}/s "
            f"{r['loop_states_per_s']:>14.3g}/s {r['ratio']:>7.0f}x"
        )
    print("single state (PlanShapingWrapper.step's path: sparse reward and potential of one float32 state)")
    print(f"{'L':>5} {'single-state path':>18} {'batched API, 1 state':>21} {'speed-up':>9}")
    for r in result["rows"]:
        print(
            f"{r['L']:>5} {r['single_state_us']:>15.2f} us {r['batched_api_single_state_us']:>18.2f} us "
            f"{r['single_state_speedup']:>8.1f}x"
        )
    goal_met = all(
        r["batched_states_per_s"] >= 1e6 and r["ratio"] >= 100 for r in result["rows"] if r["L"] <= 128
    )
    print(f"goal (>= 1e6 states/s and >= 100x the loop for L <= 128): {'met' if goal_met else 'NOT met'}")
    return {**result, "threads": pinned, "batch": args.batch, "goal_met": goal_met}
