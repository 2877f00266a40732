"""Plan-conditioned tasks: every episode a configuration of the task family and its plan, FV-RS of that plan.

``fvrs/PushPlan-v0``, ``fvrs/PickPlacePlan-v0``, ``fvrs/PandaPushPlan-v0`` and
``fvrs/PandaPickPlacePlan-v0`` (registered by ``import sim``) are :class:`PlanConditionedEnv` of their
task: the plan-conditioned MDP of Learning to Execute (Schubert et al. 2021) built from fvrs's
tasks.

- **Configurations and plans.** ``bank``: a plan bank (a ``fvrs plan-bank`` file, a
  :class:`~planning.bank.PlanBank` or a list of plans of the task); each reset draws one of its
  planned configurations uniformly with the env's generator (``order="cycle"``: one after another,
  so that N episodes cover a bank of N once). Without a bank the env plans on the fly: it draws
  ``configs`` configurations from the task's family (``sim.task_family``) with ``seed``, and plans
  configuration i (``planning.plan_scene``, its seed ``planning.bank.plan_seed(seed, i)``, as
  ``fvrs plan-bank`` would) the first time it is drawn, then keeps the plan. A configuration the
  planner cannot solve is skipped (drawn again), with a warning.
- **Observation**: ``[state | plan encoding]``, float32: the task env's state followed by the
  episode's plan, resampled at 16 points (:func:`shaping.plan_set.encode_plan`, whose docstring
  says why this encoding). :attr:`PlanConditionedEnv.plan_columns` is where the encoding lies.
- **Reward**: FV-RS of the episode's plan with the Gaussian potential (paper Sec. 5.2): 1 in the
  goal region of that configuration, else Phi_FV(s') of its plan. ``info`` is the task env's, plus
  ``plan_index`` (the configuration's index in the bank), ``sparse_reward`` and ``potential``.
- **Reset options**: ``{"config": i}`` picks configuration i of the bank; ``{"plan": plan}``
  runs one plan of this task, of any configuration (how a trained universal policy executes a new
  task, ``fvrs execute``).

The inner task env is built for each new configuration (about 3 ms for the sphere's scenes, 0.2 s
for the Panda's) and shares the outer env's generator, so one seed drives the configuration draws
and the noise, and a checkpoint of ``env.unwrapped.np_random`` restores both.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any, Final

import gymnasium as gym
import numpy as np

from planning.plan import Plan
from shaping.plan_set import ENCODING_POINTS, encode_plan
from shaping.rewards import RewardShaper, sigma_value
from sim.errors import ConfigError

logger = logging.getLogger(__name__)

ORDERS: Final = ("random", "cycle")
ON_THE_FLY_CONFIGS: Final = 100


def load_plans(bank: Any, task: str) -> tuple[list[Plan], list[int]]:
    """The planned configurations of ``bank`` (a bank file's path, a PlanBank or plans) and their indices;
    a ConfigError unless they are all ``task``'s (:func:`planning.bank.planned_configurations`)."""
    from planning.bank import planned_configurations

    plans, indices = planned_configurations(bank)
    tasks = sorted({p.task for p in plans})
    if tasks != [task]:
        raise ConfigError(f"bank: plans of {', '.join(tasks)}, but this env is the {task} task")
    return plans, indices


def _compared(task: str) -> tuple[int, ...]:
    """The compared coordinates' indices in ``task``'s state (``sim.layout.COMPARED``)."""
    from sim.layout import compared_indices
    from sim.panda_layout import PANDA_TASKS, panda_compared_indices

    return panda_compared_indices(task) if task in PANDA_TASKS else compared_indices(task)


class ConfigurationsEnv(gym.Env):
    """A task whose episodes each start one configuration of a bank (or of the task family, planned on the
    fly): the draws, the inner task env of each configuration and the reset options. Subclasses say what
    an episode observes and earns (:class:`PlanConditionedEnv`: its plan and FV-RS; :class:`GoalFamilyEnv`:
    its goal and the sparse reward)."""

    task: str = ""
    goal_conditioned: bool = False  # whether the inner task env is the goal-conditioned one (sim.goal_env)
    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(
        self,
        bank: Any = None,
        *,
        configs: int = ON_THE_FLY_CONFIGS,
        seed: int = 0,
        order: str = "random",
        noise_p: float | None = None,
        terminate_on_success: bool = False,
        render_mode: str | None = None,
    ) -> None:
        if order not in ORDERS:
            raise ConfigError(f"order: expected one of {', '.join(ORDERS)}, got {order!r}")
        self.order = order
        self.noise_p = noise_p
        self.terminate_on_success = bool(terminate_on_success)
        self.render_mode = render_mode
        self._plans: list[Plan | None]
        if bank is None:
            from sim.task_family import sample_scenes

            self._scenes = sample_scenes(self.task, configs, seed)
            self._plans = [None] * len(self._scenes)
            self.config_indices = list(range(len(self._scenes)))
            self._bank_seed: int | None = seed
        else:
            plans, self.config_indices = load_plans(bank, self.task)
            self._plans = list(plans)
            self._scenes = [p.scene for p in plans]
            self._bank_seed = None
        self._unsolvable: set[int] = set()
        self._next = 0
        self._inner: Any = None
        self._inner_key: Any = None
        self._index = -1
        self._current: Plan | None = None

    # -- configurations ---------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._scenes)

    def plan_of(self, i: int) -> Plan | None:
        """Configuration i's plan (planned now when on the fly; None if the planner cannot solve it)."""
        plan = self._plans[i]
        if plan is None and self._bank_seed is not None:
            from planning.bank import plan_configuration, plan_seed

            plan, reason, _ = plan_configuration(self._scenes[i], plan_seed(self._bank_seed, i))
            if plan is None:
                logger.warning("configuration %d: no plan (%s); it is skipped", i, reason)
                self._unsolvable.add(i)
            self._plans[i] = plan
        return plan

    def _draw(self) -> int:
        unsolvable = self._unsolvable
        if len(unsolvable) == len(self._scenes):
            raise ConfigError(
                f"{self.task}: the planner solved none of the {len(self._scenes)} configurations"
            )
        while True:
            if self.order == "cycle":
                i, self._next = self._next, (self._next + 1) % len(self._scenes)
            else:
                i = int(self.np_random.integers(len(self._scenes)))
            if i not in unsolvable and self.plan_of(i) is not None:
                return i

    def _inner_env(self, scene: Any) -> Any:
        key = id(scene)
        if self._inner is None or self._inner_key != key:
            import sim

            if self._inner is not None:
                self._inner.close()
            kwargs: dict[str, Any] = {
                "terminate_on_success": self.terminate_on_success,
                "disable_env_checker": True,
            }
            if self.noise_p is not None:
                import dataclasses

                scene = dataclasses.replace(scene, noise_p=float(self.noise_p))
            if self.render_mode is not None:
                kwargs["render_mode"] = self.render_mode
            env = sim.make_env(scene, goal_conditioned=self.goal_conditioned, **kwargs)
            self._inner, self._inner_key = env.unwrapped, key
        return self._inner

    # -- Gymnasium API -----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        """Draw a configuration (or take ``options``' ``config`` or ``plan``) and start its episode."""
        super().reset(seed=seed)
        opts = dict(options or {})
        plan, index = self._episode_plan(opts.pop("plan", None), opts.pop("config", None))
        if opts:
            raise ValueError(f"unknown reset option(s) {', '.join(sorted(opts))}: expected config or plan")
        inner = self._inner_env(plan.scene)
        inner._np_random = self.np_random  # one generator: configuration draws and noise
        obs, info = inner.reset()
        self.desc = plan.scene
        self._current, self._index = plan, index
        info["plan_index"] = index
        return self._begin(plan, index, obs, info), info

    def _begin(self, plan: Plan, index: int, obs: Any, info: dict) -> Any:
        """This episode's first observation from the inner env's ``obs`` (``info`` may gain entries)."""
        raise NotImplementedError

    def _episode_plan(self, plan: Any, config: Any) -> tuple[Plan, int]:
        if plan is not None:
            if not isinstance(plan, Plan) or plan.task != self.task:
                raise ValueError(
                    f"reset option 'plan': expected a plan of the {self.task} task, got {plan!r}"
                )
            return plan, -1
        if config is not None:
            if (
                isinstance(config, bool)
                or not isinstance(config, int | np.integer)
                or not 0 <= config < len(self)
            ):
                raise ValueError(
                    f"reset option 'config': expected an index in 0..{len(self) - 1}, got {config!r}"
                )
            found = self.plan_of(int(config))
            if found is None:
                raise ValueError(f"reset option 'config': configuration {config} has no plan")
            return found, int(config)
        i = self._draw()
        found = self.plan_of(i)
        assert found is not None
        return found, i

    @property
    def plan(self) -> Plan:
        """This episode's plan."""
        if self._current is None:
            raise RuntimeError("no episode yet: call reset()")
        return self._current

    @property
    def plans(self) -> Sequence[Plan | None]:
        """The configurations' plans (None where not planned yet, or unsolvable)."""
        return list(self._plans)

    def render(self) -> np.ndarray | None:
        return None if self._inner is None else self._inner.render()

    def close(self) -> None:
        if self._inner is not None:
            self._inner.close()
            self._inner = None


class PlanConditionedEnv(ConfigurationsEnv):
    """A task whose episodes each follow one configuration's plan (the module docstring)."""

    def __init__(
        self,
        bank: Any = None,
        *,
        configs: int = ON_THE_FLY_CONFIGS,
        seed: int = 0,
        order: str = "random",
        noise_p: float | None = None,
        terminate_on_success: bool = False,
        sigma: float | None = None,
        points: int = ENCODING_POINTS,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(
            bank,
            configs=configs,
            seed=seed,
            order=order,
            noise_p=noise_p,
            terminate_on_success=terminate_on_success,
            render_mode=render_mode,
        )
        self.sigma = sigma_value(sigma, self.task)
        self.points = int(points)
        self._shapers: dict[int, RewardShaper] = {}
        self._episode: tuple[RewardShaper, np.ndarray] | None = None
        self._build_spaces(self._inner_env(self._scenes[0]))

    def _build_spaces(self, inner: Any) -> None:
        state = inner.observation_space
        comp = np.asarray(
            self._plans[0].compared_indices if self._plans[0] is not None else _compared(self.task)
        )
        low = np.concatenate([state.low, np.tile(state.low[comp], self.points)])
        high = np.concatenate([state.high, np.tile(state.high[comp], self.points)])
        self.state_dim = int(state.shape[0])
        self.plan_columns = slice(self.state_dim, len(low))
        self.observation_space = gym.spaces.Box(
            low.astype(np.float32), high.astype(np.float32), dtype=np.float32
        )
        self.action_space = inner.action_space
        self.state_space = state

    def _shaper(self, i: int, plan: Plan) -> RewardShaper:
        if i < 0:  # a plan given as a reset option
            return RewardShaper(plan, "fv", sigma=self.sigma)
        if i not in self._shapers:
            self._shapers[i] = RewardShaper(plan, "fv", sigma=self.sigma)
        return self._shapers[i]

    def _begin(self, plan: Plan, index: int, obs: Any, info: dict) -> np.ndarray:
        shaper = self._shaper(index, plan)
        self._episode = (shaper, encode_plan(plan, self.points))
        sparse, phi = shaper.sparse_and_potential(np.asarray(obs, dtype=np.float64))
        info.update(sparse_reward=sparse, potential=phi)
        return self._obs(obs)

    def follow(self, plan: Plan, state: Any) -> np.ndarray:
        """Follow ``plan`` for the rest of the episode (a plan made again mid-episode, by
        ``planning.execution.ReplanningTracker``): from the next step on the reward is FV-RS of ``plan``
        and the observation holds its encoding; returns the observation of the current ``state`` (the
        task's state, as the last observation began) with it. ``plan`` must be of the episode's task."""
        if self._episode is None:
            raise RuntimeError("call reset() before follow()")
        if not isinstance(plan, Plan) or plan.task != self.task:
            raise ConfigError(f"follow: expected a plan of the {self.task} task, got {plan!r}")
        self._current = plan
        self._episode = (RewardShaper(plan, "fv", sigma=self.sigma), encode_plan(plan, self.points))
        return self._obs(np.asarray(state)[: self.state_dim])

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        if self._episode is None:
            raise RuntimeError("call reset() before step()")
        state, _, terminated, truncated, info = self._inner.step(action)
        shaper = self._episode[0]
        sparse, phi = shaper.sparse_and_potential(np.asarray(state, dtype=np.float64))
        info.update(plan_index=self._index, sparse_reward=sparse, potential=phi)
        return self._obs(state), (1.0 if sparse else phi), terminated, truncated, info

    def _obs(self, state: np.ndarray) -> np.ndarray:
        assert self._episode is not None
        return np.concatenate([np.asarray(state, dtype=np.float32), self._episode[1]])


class GoalFamilyEnv(ConfigurationsEnv):
    """The configurations of a bank as a goal-conditioned task (Gymnasium-Robotics' GoalEnv convention): each
    episode starts a configuration and observes ``{"observation", "achieved_goal", "desired_goal"}`` with
    its goal, for the sparse reward; no plan is observed or rewarded (the plan only marks a configuration
    the planner solved, so that HER and the plan-conditioned agents see the same tasks). ``compute_reward``
    is the tasks' sparse reward (one goal tolerance for the whole family)."""

    goal_conditioned = True

    def __init__(
        self,
        bank: Any = None,
        *,
        configs: int = ON_THE_FLY_CONFIGS,
        seed: int = 0,
        order: str = "random",
        noise_p: float | None = None,
        terminate_on_success: bool = False,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(
            bank,
            configs=configs,
            seed=seed,
            order=order,
            noise_p=noise_p,
            terminate_on_success=terminate_on_success,
            render_mode=render_mode,
        )
        inner = self._inner_env(self._scenes[0])
        tolerances = {float(s.goal_tolerance) for s in self._scenes}
        if len(tolerances) != 1:
            raise ConfigError(f"bank: configurations with different goal tolerances {sorted(tolerances)}")
        self.goal_tolerance = tolerances.pop()
        self.achieved_goal_columns = inner.achieved_goal_columns
        self.observation_space = inner.observation_space
        self.action_space = inner.action_space
        self.state_space = inner.state_space
        self._started = False

    def _begin(self, plan: Plan, index: int, obs: Any, info: dict) -> Any:
        self._started = True
        return obs

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        obs, reward, terminated, truncated, info = self._inner.step(action)
        info["plan_index"] = self._index
        return obs, reward, terminated, truncated, info

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any = None) -> np.ndarray:
        """The sparse reward of ``achieved_goal`` for ``desired_goal`` ((..., 3) arrays, broadcast)."""
        from sim.goal_env import sparse_goal_reward

        del info
        return sparse_goal_reward(achieved_goal, desired_goal, self.goal_tolerance)


RESIDUAL_SCALE: Final = 0.25  # the policy's share of the action bounds in TrackerResidual
RESIDUAL_REWARDS: Final = ("fv", "goal")  # TrackerResidual's rewards: FV-RS of the plan, or the goal's alone
RESIDUAL_FEATURES: Final = (
    4  # TrackerResidual's observation columns after the env's: progress, tracker action
)


class _TrackerWrapper(gym.Wrapper):
    """A wrapper of a :class:`PlanConditionedEnv` that can run the closed-loop tracker of each episode's plan
    (:class:`planning.execution.PlanTracker`; ``tracker="lift"``: the one that lifts the end effector
    after the plan's end, :class:`planning.execution.LiftingTracker`; ``"replan"``: the one that plans
    again, :class:`planning.execution.ReplanningTracker`) on the latest observation: :meth:`_tracks` says, at each
    reset, whether this episode's tracker runs; :meth:`_tracker_action` is its action, :meth:`_step` steps
    the env and keeps the observation."""

    def __init__(self, env: gym.Env, tracker: str = "closed") -> None:
        super().__init__(env)
        if not isinstance(env.unwrapped, PlanConditionedEnv):
            raise ConfigError(
                f"{type(self).__name__}: expected a plan-conditioned env (fvrs/PushPlan-v0 and the others)"
            )
        if tracker not in ("closed", "lift", "replan"):
            raise ConfigError(
                f"{type(self).__name__}: tracker must be closed, lift or replan, got {tracker!r}"
            )
        self.tracker_mode = tracker
        self._tracker: Any = None
        self._obs: Any = None

    def _tracks(self) -> bool:
        return True

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        from planning.execution import make_executor

        obs, info = self.env.reset(seed=seed, options=options)
        inner: Any = self.env.unwrapped
        # A replanning tracker's planner calls are seeded from the env's generator, so the seed drives them too.
        seed = int(inner.np_random.integers(2**31)) if self.tracker_mode == "replan" else 0
        self._tracker = make_executor(inner.plan, self.tracker_mode, seed=seed) if self._tracks() else None
        self._obs = obs
        return obs, info

    def _tracker_action(self) -> np.ndarray:
        return self._tracker(self._obs)

    def _step(self, executed: np.ndarray) -> tuple[Any, float, bool, bool, dict]:
        obs, reward, terminated, truncated, info = self.env.step(executed)
        self._obs = obs
        return obs, float(reward), terminated, truncated, info


class TrackerResidual(_TrackerWrapper):
    """Residual learning on the plan tracker: the action taken is the closed-loop tracker's of the episode's
    plan (:class:`planning.execution.PlanTracker`: towards the plan's next end-effector position) plus
    ``scale`` times the policy's action, clipped to the action bounds. Over a :class:`PlanConditionedEnv`:
    the reward is its own; ``info["tracker_action"]`` is the tracker's part. A zero policy executes the
    plan closed loop; the agent learns the corrections that the plan, made without noise, lacks.

    The observation is the env's ``[state | plan encoding]`` followed by what the tracker will do
    (:data:`RESIDUAL_FEATURES` columns): its progress along the plan, ``min(t, L - 1) / (L - 1)`` for the
    step ``t`` about to be taken, and its action at that step over the step limit (in [-1, 1]). The
    tracker is time-indexed (it heads for waypoint ``t + 1``), so without them the same state and plan
    call for different actions at different times, which the agent's critic cannot tell apart.

    ``scale`` (default :data:`RESIDUAL_SCALE`): at 1 the residuals of a young actor were as large as the
    tracker's steps (0.09 of 0.1 on average after 250 rollouts of the push bank run) and held-out success
    at the end fell from the tracker's 26 % to 3 %; a quarter keeps the tracker in charge. ``tracker``:
    ``"closed"`` (:class:`planning.execution.PlanTracker`), ``"lift"``
    (:class:`planning.execution.LiftingTracker`, push tasks) or ``"replan"``
    (:class:`planning.execution.ReplanningTracker`, whose new plans the env follows). ``reward``:
    ``"fv"`` (the env's, FV-RS of the plan followed) or ``"goal"`` (the sparse reward alone, 1 in the goal
    region and 0 elsewhere: the tracker already follows the plan, so the correction is rewarded only for
    what the task asks)."""

    def __init__(
        self, env: gym.Env, scale: float = RESIDUAL_SCALE, tracker: str = "closed", reward: str = "fv"
    ) -> None:
        if not 0 < scale <= 1:
            raise ConfigError(f"TrackerResidual: scale must lie in (0, 1], got {scale!r}")
        if reward not in RESIDUAL_REWARDS:
            raise ConfigError(
                f"TrackerResidual: reward must be one of {', '.join(RESIDUAL_REWARDS)}, got {reward!r}"
            )
        super().__init__(env, tracker)
        self.scale = float(scale)
        self.reward = reward
        space = env.action_space
        assert isinstance(space, gym.spaces.Box)
        self._low, self._high = space.low, space.high
        inner = env.observation_space
        assert isinstance(inner, gym.spaces.Box)
        low = np.concatenate([inner.low, np.array([0.0, -1.0, -1.0, -1.0], dtype=np.float32)])
        high = np.concatenate([inner.high, np.ones(RESIDUAL_FEATURES, dtype=np.float32)])
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self._base = np.zeros(3, dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        obs, info = super().reset(seed=seed, options=options)
        return self._observe(obs), info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        if self._tracker is None:
            raise RuntimeError("call reset() before step()")
        base = self._base
        total = np.clip(base + self.scale * np.asarray(action, dtype=np.float32), self._low, self._high)
        obs, reward, terminated, truncated, info = self._step(total)
        info["tracker_action"] = base
        if self.reward == "goal":
            reward = float(info["sparse_reward"])
        return self._observe(obs), reward, terminated, truncated, info

    def _observe(self, obs: np.ndarray) -> np.ndarray:
        """``obs`` with the tracker's progress and its action at the coming step, which it computes now (a
        replanning tracker that made a new plan: the env follows it, and ``obs`` holds its encoding)."""
        self._base = self._tracker_action()
        inner: Any = self.env.unwrapped
        if self._tracker.plan is not inner.plan:
            obs = inner.follow(self._tracker.plan, obs)
        last = max(len(self._tracker.plan) - 1, 1)
        progress = min(max(self._tracker.t - 1, 0), last) / last
        extra = np.concatenate([[progress], self._base / self._tracker.max_step]).astype(np.float32)
        return np.concatenate([np.asarray(obs, dtype=np.float32), extra])


class TrackerDemonstrations(_TrackerWrapper):
    """Demonstrations from the plan tracker in a training env: each episode, with probability ``share`` (drawn
    with the env's generator), the closed-loop tracker of the episode's plan
    (:class:`planning.execution.PlanTracker`) acts instead of the policy; ``info["executed_action"]`` is the
    action taken, which the training loop stores (:func:`learning.runs.training.collect_rollout`), and
    ``info["demonstration"]`` says whether the episode is one. Off-policy agents learn from the tracker's
    transitions as from their own, with their FV-RS rewards: in the noisy push scene the tracker takes the
    box into the goal region in about 7 of 10 episodes, goal visits a young agent lacks. Over a
    :class:`PlanConditionedEnv`; tests run without it."""

    def __init__(self, env: gym.Env, share: float) -> None:
        super().__init__(env)
        if not 0.0 <= share <= 1.0:
            raise ConfigError(f"TrackerDemonstrations: share must lie in [0, 1], got {share!r}")
        self.share = float(share)

    def _tracks(self) -> bool:
        return bool(self.env.unwrapped.np_random.random() < self.share)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        obs, info = super().reset(seed=seed, options=options)
        info["demonstration"] = self._tracker is not None
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        demo = self._tracker is not None
        executed = self._tracker_action() if demo else np.asarray(action, dtype=np.float32)
        obs, reward, terminated, truncated, info = self._step(executed)
        info["executed_action"] = executed
        info["demonstration"] = demo
        return obs, reward, terminated, truncated, info


class PushPlanEnv(PlanConditionedEnv):
    """``fvrs/PushPlan-v0``: push with each episode's plan in the observation and FV-RS of it as the reward."""

    task = "push"


class PickPlacePlanEnv(PlanConditionedEnv):
    """``fvrs/PickPlacePlan-v0``: pick-and-place, plan-conditioned."""

    task = "pick-place"


class PandaPushPlanEnv(PlanConditionedEnv):
    """``fvrs/PandaPushPlan-v0``: the Panda push, plan-conditioned."""

    task = "panda-push"


class PandaPickPlacePlanEnv(PlanConditionedEnv):
    """``fvrs/PandaPickPlacePlan-v0``: the Panda pick-and-place, plan-conditioned."""

    task = "panda-pick-place"


class PushGoalFamilyEnv(GoalFamilyEnv):
    """``fvrs/PushGoalFamily-v0``: push, a configuration of the family each episode, goal-conditioned."""

    task = "push"


class PickPlaceGoalFamilyEnv(GoalFamilyEnv):
    """``fvrs/PickPlaceGoalFamily-v0``: pick-and-place, a configuration each episode, goal-conditioned."""

    task = "pick-place"


class PandaPushGoalFamilyEnv(GoalFamilyEnv):
    """``fvrs/PandaPushGoalFamily-v0``: the Panda push, goal-conditioned over configurations."""

    task = "panda-push"


class PandaPickPlaceGoalFamilyEnv(GoalFamilyEnv):
    """``fvrs/PandaPickPlaceGoalFamily-v0``: the Panda pick-and-place, goal-conditioned over configurations."""

    task = "panda-pick-place"
