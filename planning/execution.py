"""Pure-planning baselines: a bank's plans executed by a controller in the noisy env, under the test protocol.

The paper's plans are approximate: made in a noise-free model, they are not meant to be executed in the
noisy simulation, and learning to execute them is the point of the plan-conditioned agents
(``shaping.plan_env``). How far a plan gets without learning is the baseline those agents must beat, so
this module runs the plans of a bank with controllers that need no training:

- **open loop** (``mode="open"``): the plan's end-effector displacements p_{t+1} - p_t at control step
  t, whatever is observed (``planning.replay.replay_open_loop``'s actions, here in the noisy scene);
  zero once the plan has ended;
- **closed loop** (``mode="closed"``, :class:`PlanTracker`): at control step t the proportional step
  ``gain * (p_{min(t+1, L-1)} - ee)`` from the *observed* end-effector position ``ee`` toward the plan's
  next waypoint, clipped to the action bounds; after the plan's end it holds the last waypoint. A noisy
  step that throws the end effector off is corrected at the next steps (as fast as the step limit lets
  it: the plans themselves move close to that limit), but the object is not observed: a push that went
  wrong is not repaired.

The action of every fvrs env is the end effector's 3-D displacement: the grasp of pick-and-place is not
commanded (the disk attaches when the end effector comes into its grasp region, ``sim.pick_place``), so
a pick-and-place plan is executed by its end-effector path alone, as ``replay_open_loop`` does. A Panda
plan is executed the same way, through the env's own IK control (its joints are not commanded).

:func:`execute_plans` runs each configuration of a bank in ``fvrs/PushPlan-v0`` (``sim.PLAN_ENV_IDS``
of the bank's task, ``order="cycle"``, not terminating on success), exactly as a learned policy's test
episodes run there (``learning.runs.evaluation.run_test_episodes``): success at the end is
``info["is_success"]`` at an episode's last step, success at any time ``info["is_success"]`` at any of
its steps, the distance the final ``info["distance"]``; the noise is the scene's (or ``noise_p``). One
seed drives the noise of every episode, so the same seed gives the same numbers.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Final

import numpy as np

from planning.plan import Plan
from sim.errors import ConfigError
from sim.layout import EE, GRASP, OBJ_POS, OBJ_XY

if TYPE_CHECKING:
    from planning.bank import PlanBank

logger = logging.getLogger(__name__)

MODES: Final = ("closed", "open", "lift", "replan")
MODE_LABELS: Final = {
    "closed": "closed loop",
    "open": "open loop",
    "lift": "closed loop, then lifted",
    "replan": "closed loop, replanning",
}
MODE_DESCRIPTIONS: Final = {
    "closed": "the end effector steered towards the plan's next end-effector position from its observed one",
    "open": "the plan's end-effector displacements replayed regardless of what happens",
    "lift": "the closed loop until the plan's end, then the end effector lifted clear of the box, out of the way "
    "of the noisy steps' random displacements",
    "replan": "the closed loop (lifted after the plan's end on push), planning again from the observed object "
    "when it strays from the plan or a grasp is missed (at most 5 times an episode)",
}
LIFT_HEIGHT: Final = 0.35  # m above the plan's last waypoint (sphere scenes; scaled for the Panda's)
LIFT_TASKS: Final = ("push", "panda-push")  # the tasks whose object is not held: lifting leaves it be
REPLAN_TASKS: Final = ("push", "pick-place")  # the tasks planned again mid-episode (the sphere's)
MAX_REPLANS: Final = 5  # planner calls per episode, at most (failed ones count)
REPLAN_COOLDOWN: Final = 10  # control steps between two planner calls, at least


def execution_modes(task: str) -> tuple[str, ...]:
    """The executor modes of ``task``: closed and open loop for every task, lift for push tasks
    (:data:`LIFT_TASKS`), replan for :data:`REPLAN_TASKS`."""
    return tuple(
        m for m in MODES if (m != "lift" or task in LIFT_TASKS) and (m != "replan" or task in REPLAN_TASKS)
    )


def in_mode_order(by_mode: dict[str, Any]) -> list[tuple[str, Any]]:
    """``by_mode``'s items in :data:`MODES`' order (closed, open, lift, replan)."""
    return sorted(by_mode.items(), key=lambda item: MODES.index(item[0]) if item[0] in MODES else len(MODES))


def check_mode(mode: str) -> str:
    """Return ``mode`` if it is an executor's mode, else a one-line ConfigError naming the choices."""
    if mode not in MODES:
        raise ConfigError(f"execution mode: expected one of {', '.join(MODES)}, got {mode!r}")
    return mode


class PlanExecutor:
    """A controller that executes ``plan``'s end-effector path: ``__call__(obs) -> action``, one call per
    control step from :meth:`reset` on (the module docstring says what ``mode`` ``"closed"`` and
    ``"open"`` command).

    ``obs`` is an fvrs env's observation: the task env's state, or a plan-conditioned env's ``[state |
    plan encoding]``; only its end-effector columns (``sim.layout.EE``) are read, and only in closed loop.
    ``gain`` scales the closed loop's proportional step (1: the whole way to the next waypoint, as far as
    the step limit lets it). Actions are float32, within ``[-max_step, max_step]^3`` (the plan scene's
    step limit, the env's action bounds).
    """

    def __init__(self, plan: Plan, mode: str = "closed", gain: float = 1.0) -> None:
        if not isinstance(plan, Plan):
            raise ConfigError(f"plan: expected a Plan, got {type(plan).__name__}")
        self.mode = check_mode(mode)
        if mode in ("lift", "replan"):
            raise ConfigError(f"execution mode {mode}: make_executor makes its executor")
        if isinstance(gain, bool) or not isinstance(gain, int | float) or not 0.0 < float(gain) <= 10.0:
            raise ConfigError(f"gain: expected a number in (0, 10], got {gain!r}")
        self.gain = float(gain)
        self._track(plan)

    def _track(self, plan: Plan) -> None:
        """Execute ``plan`` from its start: the next call is its control step 0."""
        self.plan = plan
        self.max_step = float(plan.scene.control.max_step)
        self._path = np.asarray(plan.states[:, EE], dtype=np.float64)
        self._steps = np.diff(self._path, axis=0)
        self.t = 0

    @property
    def task(self) -> str:
        """The plan's task."""
        return self.plan.task

    def reset(self) -> None:
        """Start the plan again: the next call is control step 0."""
        self.t = 0

    def waypoint(self, t: int) -> np.ndarray:
        """The plan's end-effector position at index ``min(t, L - 1)`` (its last one after its end)."""
        return self._path[min(max(int(t), 0), len(self._path) - 1)]

    def check_env(self, env: Any) -> None:
        """A one-line ConfigError unless ``env`` (an fvrs env, under any wrappers) is of the plan's task."""
        scene = getattr(getattr(env, "unwrapped", env), "desc", None)
        task = getattr(scene, "task", None)
        if task != self.task:
            raise ConfigError(f"plan is for task {self.task!r}, the env is {task!r}")

    def __call__(self, obs: Any) -> np.ndarray:
        t, self.t = self.t, self.t + 1
        if self.mode == "open":
            step = self._steps[t] if t < len(self._steps) else np.zeros(3)
        else:
            state = np.asarray(obs, dtype=np.float64)
            if state.ndim != 1 or state.shape[0] < EE.stop:
                raise ConfigError(f"observation: expected a state vector, got shape {state.shape}")
            step = self.gain * (self.waypoint(t + 1) - state[EE])
        m = self.max_step
        return np.clip(step, -m, m).astype(np.float32)


class PlanTracker(PlanExecutor):
    """The closed-loop :class:`PlanExecutor`: it tracks the plan's end-effector path from the observed
    end-effector position."""

    def __init__(self, plan: Plan, gain: float = 1.0) -> None:
        super().__init__(plan, "closed", gain)


def lift_height(plan: Plan, lift: float | None = None) -> float:
    """How far the lifting trackers raise the end effector after ``plan``'s end: ``lift`` (m) checked, or
    :data:`LIFT_HEIGHT` at the plan scene's scale; a one-line ConfigError for a task whose object is held
    (not in :data:`LIFT_TASKS`)."""
    if plan.task not in LIFT_TASKS:
        raise ConfigError(
            f"lift: a {plan.task} plan's object is held to its end (never released), lifting would carry it "
            f"off its goal; the mode is for {', '.join(LIFT_TASKS)}"
        )
    from sim.panda_scene import length_scale

    height = LIFT_HEIGHT * length_scale(plan.task) if lift is None else lift
    if isinstance(height, bool) or not isinstance(height, int | float) or not 0.0 <= float(height) <= 10.0:
        raise ConfigError(f"lift: expected a height in [0, 10] m, got {lift!r}")
    return float(height)


class LiftingTracker(PlanTracker):
    """:class:`PlanTracker` until the plan's end, then up: its waypoints after the plan's last one rise
    straight up from it, one step limit per control step, to ``lift`` above it (:func:`lift_height`), where
    they stay. For push tasks only (:data:`LIFT_TASKS`); ``mode`` is ``"lift"``."""

    def __init__(self, plan: Plan, gain: float = 1.0, lift: float | None = None) -> None:
        super().__init__(plan, gain)
        self.mode = "lift"
        self.lift = lift_height(plan, lift)

    def waypoint(self, t: int) -> np.ndarray:
        """The plan's end-effector position at index ``t``; after the plan's end, its last one raised by
        ``min(lift, (t - L + 1) * max_step)``."""
        last = len(self._path) - 1
        if t <= last or not self.lift:
            return super().waypoint(t)
        raised = self._path[last].copy()
        raised[2] += min(self.lift, (int(t) - last) * self.max_step)
        return raised


class ReplanningTracker(LiftingTracker):
    """:class:`LiftingTracker` (for a pick-and-place plan the :class:`PlanTracker`: ``lift`` 0) that plans
    again when the object strays from its plan (the module docstring): ``threshold`` (m; default the
    scene's goal tolerance) is how far the object's centre may lie from the plan's object at the tracker's
    waypoint, ``max_replans`` and ``cooldown`` bound the planner calls, and ``seed`` seeds them (call n's
    plan seed is ``planning.bank.plan_seed(seed, n)``), so the same seed and observations give the same
    plans. A held disk (pick-and-place) is never planned for again; one the plan holds by now but the
    end effector does not (a missed grasp) is. :attr:`replans` and :attr:`failed_replans` count this
    episode's planner calls. ``mode`` is ``"replan"``; for :data:`REPLAN_TASKS` only."""

    def __init__(
        self,
        plan: Plan,
        gain: float = 1.0,
        *,
        seed: int = 0,
        threshold: float | None = None,
        max_replans: int = MAX_REPLANS,
        cooldown: int = REPLAN_COOLDOWN,
    ) -> None:
        if not isinstance(plan, Plan):
            raise ConfigError(f"plan: expected a Plan, got {type(plan).__name__}")
        if plan.task not in REPLAN_TASKS:
            raise ConfigError(f"replan: plans are made again for {', '.join(REPLAN_TASKS)}, not {plan.task}")
        self._held = plan.task not in LIFT_TASKS  # pick-and-place: a grasp flag in the state, no lift
        PlanTracker.__init__(self, plan, gain)  # LiftingTracker's own would refuse a held object's plan
        self.lift = 0.0 if self._held else lift_height(plan)
        limit = float(plan.scene.goal_tolerance) if threshold is None else threshold
        if isinstance(limit, bool) or not isinstance(limit, int | float) or not float(limit) > 0.0:
            raise ConfigError(f"replan: threshold must be a positive distance in m, got {threshold!r}")
        for name, value in (("max_replans", max_replans), ("cooldown", cooldown), ("seed", seed)):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
                raise ConfigError(f"replan: {name} must be a whole number >= 0, got {value!r}")
        self.mode = "replan"
        self.seed, self.threshold = int(seed), float(limit)
        self.max_replans, self.cooldown = int(max_replans), int(cooldown)
        self._first = plan
        self.reset()

    def reset(self) -> None:
        """Start the first plan again, with no planner call made."""
        self._track(self._first)
        self.replans = self.failed_replans = 0
        self._since = self.cooldown  # steps since the last planner call: the first may come at once

    def __call__(self, obs: Any) -> np.ndarray:
        state = np.asarray(obs, dtype=np.float64)
        dim = self.plan.states.shape[1]  # the task's state: a plan-conditioned env's encoding follows it
        if state.ndim == 1 and state.shape[0] >= dim and self._strayed(state[:dim]):
            self._replan(state[:dim])
        self._since += 1
        return super().__call__(obs)

    def _strayed(self, state: np.ndarray) -> bool:
        """Whether a planner call is due: calls left, the cooldown past, the object neither at the goal nor
        held, and either farther than ``threshold`` from the plan's object at the tracker's waypoint or (a
        missed grasp) not held where the plan holds it."""
        if self.replans + self.failed_replans >= self.max_replans or self._since < self.cooldown:
            return False
        scene = self.plan.scene
        if np.linalg.norm(state[OBJ_POS] - np.asarray(scene.goal_position)) < scene.goal_tolerance:
            return False
        planned = self.plan.states[min(self.t, len(self.plan) - 1)]
        if self._held and state[GRASP] > 0.5:
            return False
        missed = self._held and planned[GRASP] > 0.5
        return bool(missed or np.linalg.norm(state[OBJ_XY] - planned[OBJ_XY]) > self.threshold)

    def _replan(self, state: np.ndarray) -> None:
        """Plan from ``state``'s end effector and object; track the new plan, or keep the current one."""
        from planning.bank import plan_configuration, plan_seed

        seed = plan_seed(self.seed, self.replans + self.failed_replans)
        self._since = 0
        scene = self._scene_from(state)
        plan, reason, _ = (None, "the observed state is no valid scene", 0.0) if scene is None else (
            plan_configuration(scene, seed)
        )  # fmt: skip
        if plan is None:
            self.failed_replans += 1
            logger.debug("replan at step %d of the plan: none (%s)", self.t, reason)
            return
        self.replans += 1
        self._track(plan)

    def _scene_from(self, state: np.ndarray) -> Any:
        """The plan's scene from ``state``'s end effector and object (the end effector inside the workspace and
        raised, a step limit at a time, until it is clear of the object), or None when there is none."""
        import dataclasses

        scene = self.plan.scene
        ws = scene.workspace
        ee = np.clip(state[EE], [ws.x[0], ws.y[0], ws.z[0]], [ws.x[1], ws.y[1], ws.z[1]])
        while ee[2] <= ws.z[1]:
            example = dataclasses.replace(
                scene.example,
                ee_start=tuple(float(v) for v in ee),
                object_start=tuple(float(v) for v in state[OBJ_XY]),
            )
            candidate = dataclasses.replace(scene, example=example)
            try:
                candidate.validate()
                return candidate
            except ConfigError:
                ee[2] += self.max_step
        return None


def make_executor(plan: Plan, mode: str = "closed", gain: float = 1.0, seed: int = 0) -> PlanExecutor:
    """The executor of ``mode`` (:data:`MODES`) for ``plan``: a :class:`LiftingTracker` for ``"lift"``, a
    :class:`ReplanningTracker` (its planner calls seeded with ``seed``) for ``"replan"``, else a
    :class:`PlanExecutor` of that mode."""
    if check_mode(mode) == "lift":
        return LiftingTracker(plan, gain)
    if mode == "replan":
        return ReplanningTracker(plan, gain, seed=seed)
    return PlanExecutor(plan, mode, gain)


@dataclass(frozen=True)
class PlanExecutionOutcome:
    """What :func:`execute_plans` measured, one entry per episode in the order run (configuration after
    configuration of the bank, ``episodes_per_config`` rounds): the bank index of its configuration, the
    object's final distance to the goal, success at its end and at any step, its steps, how many of them
    were noisy, the end effector's largest distance from the plan's (time-indexed) path, ``max_t
    |ee_t - p_{min(t, L-1)}|`` (of the plan tracked at step t), and the plans made again (``"replan"``).
    The rates and ``d_a`` are those of ``learning.runs.evaluation.EpisodeOutcome``."""

    mode: str
    configs: list[int]
    distances: list[float]
    success: list[bool]
    success_any: list[bool]
    steps: list[int] = field(default_factory=list)
    noisy_steps: list[int] = field(default_factory=list)
    max_ee_deviation: list[float] = field(default_factory=list)
    replans: list[int] = field(default_factory=list)  # plans made again mid-episode (mode replan; else 0)
    wall_s: float = field(default=0.0, compare=False)  # seconds, this machine's

    def __len__(self) -> int:
        return len(self.distances)

    @property
    def d_a(self) -> float:
        """The mean final object-goal distance (m)."""
        return float(np.mean(self.distances)) if self.distances else float("nan")

    @property
    def success_rate(self) -> float:
        """The fraction of episodes that ended in the goal region."""
        return sum(self.success) / max(len(self.success), 1)

    @property
    def success_any_rate(self) -> float:
        """The fraction of episodes in the goal region at any step."""
        return sum(self.success_any) / max(len(self.success_any), 1)

    def summary(self) -> str:
        """One line: the mode, the episodes, the rates, d_a, the plans made again (``"replan"``) and the time."""
        again = f", {sum(self.replans)} plan(s) made again" if self.mode == "replan" else ""
        return (
            f"{MODE_LABELS[self.mode]}: {len(self)} episode(s), success at the end {self.success_rate:.2f}, at any "
            f"time {self.success_any_rate:.2f}, d_a {self.d_a:.3f} m{again}, {self.wall_s:.1f} s"
        )


def bank_plans(bank: PlanBank | str | os.PathLike | Sequence[Plan]) -> tuple[list[Plan], str]:
    """``bank``'s planned configurations (:func:`planning.bank.planned_configurations`; a bank file is read
    once) and their one task; a one-line ConfigError for a bank of no plan or of several tasks' plans."""
    from planning.bank import planned_configurations

    plans, _ = planned_configurations(bank)
    tasks = sorted({p.task for p in plans})
    if len(tasks) != 1:
        raise ConfigError(f"bank: plans of several tasks ({', '.join(tasks)}); execute one task's at a time")
    return plans, tasks[0]


def execute_plans(
    bank: PlanBank | str | os.PathLike | Sequence[Plan],
    mode: str = "closed",
    *,
    episodes_per_config: int = 1,
    max_steps: int = 300,
    seed: int = 0,
    noise_p: float | None = None,
    gain: float = 1.0,
) -> PlanExecutionOutcome:
    """Execute every planned configuration of ``bank`` (a :class:`~planning.bank.PlanBank`, a bank file or
    a list of plans of one task) with the executor of ``mode`` (:func:`make_executor`, and ``gain``), in order,
    ``episodes_per_config`` rounds, each episode ``max_steps`` control steps in the noisy env (the test
    protocol of the module docstring). ``noise_p`` overrides the scenes' noise probability; ``seed``
    seeds the env's generator once, at the first episode, and so every episode's noise, and (``"replan"``)
    episode i's planner calls with ``planning.bank.plan_seed(seed, i)``."""
    from planning.bank import plan_seed

    check_mode(mode)
    for name, value in (("episodes_per_config", episodes_per_config), ("max_steps", max_steps)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
            raise ConfigError(f"{name}: expected a positive integer, got {value!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ConfigError(f"seed: expected a non-negative integer, got {seed!r}")
    if noise_p is not None and not (isinstance(noise_p, int | float) and 0.0 <= float(noise_p) <= 1.0):
        raise ConfigError(f"noise_p: expected a probability in [0, 1], got {noise_p!r}")
    plans, task = bank_plans(bank)

    import gymnasium as gym

    import sim  # SAPIEN is heavy, and registers the plan-conditioned envs

    t0 = time.perf_counter()
    env = gym.make(
        sim.PLAN_ENV_IDS[task],
        bank=plans,
        order="cycle",
        noise_p=noise_p,
        terminate_on_success=False,
        max_episode_steps=int(max_steps),
    )
    inner: Any = env.unwrapped  # a shaping.plan_env.PlanConditionedEnv
    rows: list[tuple[int, float, bool, bool, int, int, float, int]] = []
    n_configs = len(inner)
    try:
        episodes = n_configs * int(episodes_per_config)
        for episode in range(episodes):
            obs, info = env.reset(seed=int(seed) if episode == 0 else None)
            plan = inner.plan
            executor = make_executor(plan, mode, gain, seed=plan_seed(int(seed), episode))
            executor.check_env(env)
            rows.append(_run_episode(env, executor, obs, info, int(max_steps)))
            logger.debug(
                "%s loop: configuration %d: final distance %.3f m, success %s (at any time %s)",
                mode,
                rows[-1][0],
                rows[-1][1],
                rows[-1][2],
                rows[-1][3],
            )
    finally:
        env.close()
    columns = list(zip(*rows, strict=True))
    outcome = PlanExecutionOutcome(
        mode=mode,
        configs=[int(x) for x in columns[0]],
        distances=[float(x) for x in columns[1]],
        success=[bool(x) for x in columns[2]],
        success_any=[bool(x) for x in columns[3]],
        steps=[int(x) for x in columns[4]],
        noisy_steps=[int(x) for x in columns[5]],
        max_ee_deviation=[float(x) for x in columns[6]],
        replans=[int(x) for x in columns[7]],
        wall_s=time.perf_counter() - t0,
    )
    logger.info("%s plans of %d configuration(s): %s", task, n_configs, outcome.summary())
    return outcome


def _run_episode(
    env: Any, executor: PlanExecutor, obs: Any, info: dict, max_steps: int
) -> tuple[int, float, bool, bool, int, int, float, int]:
    """One test episode from its first ``obs`` and ``info``, as ``run_test_episodes`` runs it: (its
    configuration's index, final distance, success at the end, at any step, steps, noisy steps, largest
    end-effector deviation from the plan's path, plans made again)."""
    state_dim = env.unwrapped.state_dim
    reached = bool(info.get("is_success", False))
    deviation = float(np.linalg.norm(np.asarray(obs[EE], dtype=np.float64) - executor.waypoint(0)))
    steps = noisy = 0
    for t in range(max_steps):
        obs, _, terminated, truncated, info = env.step(executor(obs[:state_dim]))
        steps, noisy = steps + 1, noisy + bool(info.get("noise", False))
        reached = reached or bool(info.get("is_success", False))
        ee = np.asarray(obs[EE], dtype=np.float64)
        deviation = max(deviation, float(np.linalg.norm(ee - executor.waypoint(t + 1))))
        if terminated or truncated:
            break
    index = int(info.get("plan_index", -1))
    return (
        index,
        float(info["distance"]),
        bool(info.get("is_success", False)),
        reached,
        steps,
        noisy,
        deviation,
        int(getattr(executor, "replans", 0)),
    )
