"""Stable-Baselines3 TD3 and TQC trained under the paper's protocol: the peers fvrs's agents are compared with.

A peer is an SB3 algorithm with SB3's own training loop, fitted to the protocol that
:mod:`learning.runs.training` runs for fvrs's agents (paper Sec. 5.2) by two pieces of SB3's and
Gymnasium's API, not by a loop of its own:

- :class:`RolloutLengthWrapper` truncates each training episode at a length drawn uniformly on
  1..300 from its own seeded generator; every episode starts at the env's fixed start (the
  envs never terminate in training), so SB3's episodes are the protocol's rollouts;
- :class:`ProtocolCallback` counts SB3's finished episodes, tests the deterministic policy
  every E rollouts with :func:`learning.runs.evaluation.evaluate` (the test code of fvrs's own
  agents: M episodes of up to 300 steps, noise on, ending at the goal) and stops training once
  the agent is consistently successful (d_a < 0.1) or at the rollout budget.

The methods (:data:`PEER_METHODS`): ``td3-her``, TD3 with SB3's ``HerReplayBuffer`` on the
goal-conditioned env (``sim.goal_env``; sparse reward, goals relabelled by the "future"
strategy, 4 per transition), ``td3-fv`` (``td3-pb``, ``td3-none``), TD3 on the env seen
through :class:`shaping.PlanShapingWrapper` with the plan's FV-RS (PB-RS, sparse) reward, and
the zoo-tuned HER peers ``tqc-her-zoo`` (sb3-contrib's TQC) and ``td3-her-zoo`` (TD3) with
rl-zoo3's tuned settings for the Fetch task of the same kind (:mod:`learning.runs.zoo`: gamma
0.95, batch 2048, tau 0.05, 3 x 512 networks, two critics; rl-zoo3 tunes only TQC for Fetch,
so ``td3-her-zoo`` is TD3 with the same settings).

Settings of the ``td3-*`` peers but the zoo's are SB3's defaults for TD3 (:func:`peer_settings`
reads back what ran; networks 400 x 300). For every TD3 peer the exploration noise is Gaussian of
standard deviation 0.1 in SB3's [-1, 1] action scale (SB3's default is none; SB3's documentation
and RL Zoo use 0.1 for TD3); TQC explores by its stochastic policy (entropy coefficient learnt, as
SB3's default and the zoo's). HER peers take random actions for the first 300 steps instead of
SB3's 100 (``HerReplayBuffer`` cannot sample before the first episode has ended). The replay
buffer holds every transition of the budget (SB3's and the zoo's 10^6, or fewer when the budget
has fewer), so it never drops one.
"""

from __future__ import annotations

import logging
import os
import random
import re
import shutil
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, cast

import gymnasium as gym
import numpy as np
from stable_baselines3 import TD3, HerReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import NormalActionNoise

from learning.runs.checkpoint import CheckpointError
from learning.runs.evaluation import EvalConfig, EvalRecord, consistently_successful, evaluate, scene_task
from learning.runs.training import TrainConfig, TrainingInterrupted, TrainResult
from shaping.rewards import Mode
from sim.errors import ConfigError

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class PeerMethod:
    """A peer: its SB3 algorithm, the shaping mode of its training env (None: HER on the goal-conditioned
    env, sparse reward) and whether its settings are rl-zoo3's tuned ones (:mod:`learning.runs.zoo`)
    rather than SB3's defaults."""

    algo: Literal["td3", "tqc"]
    mode: Mode | None
    zoo: bool = False


PEER_METHODS: dict[str, PeerMethod] = {
    "td3-her": PeerMethod("td3", None),
    "td3-fv": PeerMethod("td3", "fv"),
    "td3-pb": PeerMethod("td3", "pb"),
    "td3-none": PeerMethod("td3", "none"),
    "tqc-her-zoo": PeerMethod("tqc", None, zoo=True),
    "td3-her-zoo": PeerMethod("td3", None, zoo=True),
}


class RolloutLengthWrapper(gym.Wrapper):
    """End each episode after a number of steps drawn uniformly on ``min_steps..max_steps`` (inclusive).

    The length of each episode is drawn at ``reset`` from the wrapper's own generator, seeded
    by ``seed`` once (``reset(seed=...)`` seeds the wrapped env only), so the same seed gives
    the same lengths whatever the env does. The last step of an episode is *truncated*, not
    terminated: a learner bootstraps through it, as fvrs's DDPG does at a rollout's end.
    ``lengths`` lists the lengths drawn so far.
    """

    def __init__(
        self, env: gym.Env, min_steps: int = 1, max_steps: int = 300, seed: int | None = None
    ) -> None:
        super().__init__(env)
        if not 1 <= min_steps <= max_steps:
            raise ValueError(
                f"rollout lengths: need 1 <= min_steps <= max_steps, got {min_steps}..{max_steps}"
            )
        self.min_steps, self.max_steps = int(min_steps), int(max_steps)
        self._rng = np.random.default_rng(seed)
        self.lengths: list[int] = []
        self._left = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._left = int(self._rng.integers(self.min_steps, self.max_steps + 1))
        self.lengths.append(self._left)
        return obs, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._left -= 1
        return obs, reward, terminated, truncated or self._left <= 0, info

    def state(self) -> dict[str, Any]:
        """The generator's state, the lengths drawn and the steps left (for a checkpoint)."""
        return {"rng": self._rng.bit_generator.state, "lengths": list(self.lengths), "left": self._left}

    def load_state(self, st: dict[str, Any]) -> None:
        self._rng.bit_generator.state = st["rng"]
        self.lengths, self._left = [int(n) for n in st["lengths"]], int(st["left"])


class ProtocolCallback(BaseCallback):
    """The paper's protocol as an SB3 callback: count rollouts, test, stop.

    It tests the untrained policy when training starts (``evaluation.at_start``), then after
    every ``evaluation.every``-th finished training episode and after the last one of the
    budget (``train.rollouts``), each with :func:`learning.runs.evaluation.evaluate` on
    ``test_env`` (seeded by the caller); it stops SB3's ``learn`` at the budget, or at the
    first test with d_a < ``evaluation.success_distance`` when ``evaluation.halt_on_success``.
    The model must train on one env. ``on_test``, if given, is called with each test's
    :class:`EvalRecord` (e.g. to show progress). ``should_stop``, if given, is asked at each
    step: when it says so, training raises :class:`~learning.runs.training.TrainingInterrupted`
    (the checkpoint after the last test is what a restarted agent continues from).

    After training: ``history`` (the :class:`EvalRecord` of every test), ``rollouts`` and
    ``transitions`` (finished training episodes and their steps), ``rollouts_to_success`` and
    ``transitions_to_success`` (None if never consistently successful).
    """

    def __init__(
        self,
        test_env: gym.Env,
        train: TrainConfig,
        evaluation: EvalConfig,
        on_test: Callable[[EvalRecord], None] | None = None,
        checkpoint: PeerCheckpoint | None = None,
        should_stop: Callable[[], bool] | None = None,
    ) -> None:
        super().__init__()
        self.on_test = on_test
        self.should_stop = should_stop
        self.checkpoint = checkpoint
        self._save_pending = False
        # A success distance left to the task is the task's of the test env's scene.
        self.test_env, self.train_config = test_env, train
        self.eval_config = evaluation.for_task(scene_task(test_env))
        self.history: list[EvalRecord] = []
        self.rollouts = self.transitions = 0
        self.rollouts_to_success: int | None = None
        self.transitions_to_success: int | None = None
        self._episode_steps = 0
        self._halt = False

    def _init_callback(self) -> None:
        if self.training_env.num_envs != 1:
            raise ValueError(f"the protocol trains on one env, got {self.training_env.num_envs}")

    def _on_training_start(self) -> None:
        if self.eval_config.at_start and not self.history:
            # learn() cannot be stopped before its first step: _on_step stops it there.
            self._halt = self._test() and self.eval_config.halt_on_success

    def _on_rollout_start(self) -> None:
        # SB3 calls this before each step, after storing the previous one and training on it: the
        # first point after a test at which the model, its buffer and the RNGs are consistent.
        if self._save_pending and self.checkpoint is not None:
            self.checkpoint.save(self.model, self)
        self._save_pending = False

    def _on_step(self) -> bool:
        if self._halt:
            return False
        if self.should_stop is not None and self.should_stop():
            raise TrainingInterrupted(f"stopped after {self.rollouts} rollouts (on request)")
        self._episode_steps += 1
        if not bool(self.locals["dones"][0]):
            return True
        self.rollouts += 1
        self.transitions += self._episode_steps
        self._episode_steps = 0
        last = self.rollouts >= self.train_config.rollouts
        # SB3 stores and trains on a step after its callback has seen it, so a test here comes one
        # gradient step earlier than fvrs's agents' test after the same rollout.
        if self.rollouts % self.eval_config.every == 0 or last:
            if self._test() and self.eval_config.halt_on_success:
                return False
            self._save_pending = not last
        return not last

    def policy(self, obs: Any) -> np.ndarray:
        """The deterministic policy (obs -> action in the env's bounds) that is tested."""
        return self.model.predict(obs, deterministic=True)[0]

    def _test(self) -> bool:
        ev = self.eval_config
        d_a, rate, dists = evaluate(self.policy, self.test_env, ev.episodes, ev.max_steps)
        record = EvalRecord(self.rollouts, self.transitions, d_a, rate, dists)
        self.history.append(record)
        if self.on_test is not None:
            self.on_test(record)
        assert ev.success_distance is not None  # for_task set it
        success = consistently_successful(d_a, ev.success_distance)
        if success and self.rollouts_to_success is None:
            self.rollouts_to_success, self.transitions_to_success = self.rollouts, self.transitions
        logger.debug("rollout %d: d_a = %.3f", self.rollouts, d_a)
        return success


class PeerCheckpoint:
    """An SB3 peer's checkpoint in ``directory``, written after each test, so that a stopped agent continues.

    A comparison directory is shared like a run directory, so a checkpoint holds no pickle (SB3's
    own ``model.save`` and ``save_replay_buffer`` write pickles, which run code when loaded) and
    resuming never unpickles anything. A checkpoint is a folder ``ckpt-<rollouts>/`` of two files:

    - ``state.pt`` (:mod:`learning.runs.checkpoint`: tensors and plain values, read with
      ``torch.load(weights_only=True)``): the policy's state dict (actor, critic and their
      targets), both optimisers' states, SB3's counters and last observation, the
      hyper-parameters the model was built with, the replay buffer's write position, the
      protocol's tests and counters, and every random state the training draws from (numpy's and
      torch's global generators, which SB3 samples minibatches, exploration noise and target noise
      from, Python's, the action space's, the training env's and its rollout lengths', the test
      env's);
    - ``replay.npz``: every array of SB3's replay buffer (for ``HerReplayBuffer`` also its
      episode starts and lengths), read with ``allow_pickle=False``.

    :meth:`load` restores them into a model built afresh from the peer's own settings (as
    :func:`train_peer` builds every peer), after checking that the checkpoint's hyper-parameters,
    networks and array shapes are that model's; anything else (a checkpoint of an older fvrs,
    which kept SB3's ``model.zip`` and ``replay.pkl``; a damaged or foreign file) is refused with
    a one-line :class:`~learning.runs.checkpoint.CheckpointError` naming the file. Old-format files
    left in a folder are never opened. ``current.json`` names the complete folder; it is replaced
    atomically after the folder is written, so a kill leaves the previous checkpoint or the new
    one. The continued agent repeats what the uninterrupted one does (``tests/test_peers.py``).
    """

    POINTER = "current.json"
    STATE = "state.pt"
    REPLAY = "replay.npz"
    FORMAT = "sb3-state-dicts-1"  # state.pt's algo.format; checkpoints of older fvrs have none

    def __init__(self, directory: str | Path, train_env: RolloutLengthWrapper, test_env: gym.Env) -> None:
        self.directory = Path(directory)
        self.train_env, self.test_env = train_env, test_env
        self.wall_before = 0.0  # wall time of the training invocations before this one (set by load)
        self._t0 = time.perf_counter()

    def _current(self) -> Path | None:
        return _current_checkpoint(self.directory)

    def exists(self) -> bool:
        """Whether ``directory`` holds a complete checkpoint (a CheckpointError if its pointer is bad)."""
        return self._current() is not None

    def save(self, model: Any, callback: ProtocolCallback) -> None:
        """Write the checkpoint of ``model`` and ``callback`` after the test just done, then point to it."""
        import torch

        from learning.runs import checkpoint, rundir

        folder = self.directory / f"ckpt-{callback.rollouts:06d}"
        shutil.rmtree(folder, ignore_errors=True)
        folder.mkdir(parents=True)
        replay = _save_replay(model.replay_buffer, folder / self.REPLAY)
        # SB3 samples from numpy's legacy global generator: its state is what must be kept.
        np_state = cast(tuple[Any, ...], np.random.get_state())  # noqa: NPY002
        state = {
            "algo": {
                "format": self.FORMAT,
                "hyper": _hyper_parameters(model),
                "policy": model.policy.state_dict(),
                "actor_optimizer": model.actor.optimizer.state_dict(),
                "critic_optimizer": model.critic.optimizer.state_dict(),
                **_entropy_state(model),
                "last_obs": model._last_obs,
                "last_episode_starts": model._last_episode_starts,
                "replay": replay,
                "num_timesteps": model.num_timesteps,
                "episode_num": model._episode_num,
                "n_updates": model._n_updates,
            },
            "loop": {
                "history": [h.to_dict() for h in callback.history],
                "rollouts": callback.rollouts,
                "transitions": callback.transitions,
                "rollouts_to_success": callback.rollouts_to_success,
                "transitions_to_success": callback.transitions_to_success,
                "wall_s": self.wall_before + time.perf_counter() - self._t0,
                "numpy": [np_state[0], np.asarray(np_state[1]), *np_state[2:]],
                "torch": torch.get_rng_state(),
                "python": random.getstate(),
                "action_space": model.action_space.np_random.bit_generator.state,
                "train_env": self.train_env.unwrapped.np_random.bit_generator.state,
                "lengths": self.train_env.state(),
                "test_env": self.test_env.unwrapped.np_random.bit_generator.state,
            },
        }
        checkpoint.save(folder / self.STATE, state)
        old = self._current()
        rundir.atomic_write_json(self.directory / self.POINTER, {"folder": folder.name})
        if old is not None and old != folder:
            shutil.rmtree(old, ignore_errors=True)
        logger.debug("%s: checkpoint after %d rollouts", self.directory, callback.rollouts)

    def load(self, model: Any, callback: ProtocolCallback) -> None:
        """Restore ``model`` (built as the checkpointed one was), its buffer, ``callback`` and the RNGs.

        Raises a one-line :class:`~learning.runs.checkpoint.CheckpointError` naming the file when a
        file is refused (it needs unpickling, or is of an older fvrs), unreadable, or does not
        fit ``model``.
        """
        from learning.runs import checkpoint

        folder = self._current()
        assert folder is not None
        path = folder / self.STATE
        st = checkpoint.load(path, agent=str(self.directory))
        _check_format(path, st, self.directory)
        algo, loop = st["algo"], st["loop"]
        try:
            self._restore(model, callback, folder, algo, loop)
        except CheckpointError:
            raise
        except (KeyError, IndexError, TypeError, ValueError, AttributeError, RuntimeError) as e:
            raise CheckpointError(
                f"{path}: a malformed SB3 peer checkpoint ({type(e).__name__}: {_one_line(e)})"
            ) from None
        logger.info("%s: resumed after %d rollouts", self.directory, callback.rollouts)

    def _restore(
        self, model: Any, callback: ProtocolCallback, folder: Path, algo: dict[str, Any], loop: dict[str, Any]
    ) -> None:
        import torch

        path = folder / self.STATE
        _check_same(path, "hyper", algo["hyper"], _hyper_parameters(model))
        modules = [
            ("policy", model.policy),
            ("actor_optimizer", model.actor.optimizer),
            ("critic_optimizer", model.critic.optimizer),
        ]
        if getattr(model, "ent_coef_optimizer", None) is not None:  # TQC's learnt entropy coefficient
            modules.append(("ent_coef_optimizer", model.ent_coef_optimizer))
            saved = algo["log_ent_coef"]
            if not isinstance(saved, torch.Tensor) or saved.shape != model.log_ent_coef.shape:
                raise CheckpointError(
                    f"{path}: algo.log_ent_coef: expected a tensor of shape {tuple(model.log_ent_coef.shape)}, "
                    f"found {saved!r}"
                )
            with torch.no_grad():
                model.log_ent_coef.copy_(saved)  # in place: the optimiser holds this tensor
        for name, target in modules:
            try:
                target.load_state_dict(algo[name])
            except (RuntimeError, ValueError, KeyError, TypeError, IndexError) as e:
                raise CheckpointError(
                    f"{path}: {name}: does not fit this peer's networks ({type(e).__name__}: {_one_line(e)})"
                ) from None
        _load_replay(model.replay_buffer, folder / self.REPLAY, algo["replay"], path)
        fresh = model.env.reset()  # the wrappers need a reset before a step; the state is the saved one below
        _check_observation(path, "last_obs", algo["last_obs"], fresh)
        _check_observation(path, "last_episode_starts", algo["last_episode_starts"], np.ones(1, dtype=bool))
        model._last_obs = algo["last_obs"]
        model._last_episode_starts = algo["last_episode_starts"]
        model.num_timesteps = int(algo["num_timesteps"])
        model._episode_num = int(algo["episode_num"])
        model._n_updates = int(algo["n_updates"])
        callback.history = [EvalRecord.from_dict(h) for h in loop["history"]]
        callback.rollouts, callback.transitions = int(loop["rollouts"]), int(loop["transitions"])
        callback.rollouts_to_success = loop["rollouts_to_success"]
        callback.transitions_to_success = loop["transitions_to_success"]
        self.wall_before = float(loop["wall_s"])
        self._t0 = time.perf_counter()
        numpy_state = loop["numpy"]
        kind, keys, pos, has_gauss, cached_gaussian = numpy_state
        np.random.set_state(  # noqa: NPY002
            (str(kind), np.asarray(keys, dtype=np.uint32), int(pos), int(has_gauss), float(cached_gaussian))
        )
        rng = loop["torch"]
        if not isinstance(rng, torch.Tensor) or rng.dtype != torch.uint8:
            raise CheckpointError(
                f"{path}: loop.torch: expected torch's RNG state (a uint8 tensor), found {rng!r}"
            )
        torch.set_rng_state(rng)
        random.setstate(_tuples(loop["python"]))
        model.action_space.np_random.bit_generator.state = loop["action_space"]
        self.train_env.unwrapped.np_random.bit_generator.state = loop["train_env"]
        self.train_env.load_state(loop["lengths"])
        self.test_env.unwrapped.np_random.bit_generator.state = loop["test_env"]

    def wall_s(self) -> float:
        """Wall time of this agent's training over every training invocation."""
        return self.wall_before + time.perf_counter() - self._t0

    def remove(self) -> None:
        shutil.rmtree(self.directory, ignore_errors=True)


_FOLDER_NAME = re.compile(r"ckpt-[0-9]{6,}")  # the folders PeerCheckpoint.save writes
_KEY_SEP = ":"  # replay.npz names the arrays of a dict of observations "observations:<key>"
_BUFFER_COUNTERS = ("pos", "full")  # the buffer's scalars that change as it fills (the others are settings)


def _current_checkpoint(directory: Path) -> Path | None:
    """The complete checkpoint folder ``current.json`` in ``directory`` names, if any.

    The pointer must name a folder of ``directory`` as :meth:`PeerCheckpoint.save` names them: a
    crafted one pointing elsewhere (which a later save would also remove) is a CheckpointError.
    """
    pointer = directory / PeerCheckpoint.POINTER
    if not pointer.is_file():
        return None
    from learning.runs import rundir

    try:
        data = rundir.read_json(pointer)
    except (OSError, ValueError) as e:  # JSON and Unicode errors are ValueErrors
        raise CheckpointError(f"{pointer}: unreadable ({type(e).__name__}: {_one_line(e)})") from None
    name = data.get("folder") if isinstance(data, dict) else None
    if not isinstance(name, str) or not _FOLDER_NAME.fullmatch(name):
        raise CheckpointError(
            f"{pointer}: folder: expected the name of a checkpoint folder in {directory} (ckpt-NNNNNN), "
            f"found {name!r}"
        )
    folder = directory / name
    if folder.is_symlink():
        raise CheckpointError(f"{pointer}: folder: {folder} is a symbolic link, not a checkpoint folder")
    return folder if (folder / PeerCheckpoint.STATE).is_file() else None


def _check_format(path: Path, state: Any, directory: Path) -> None:
    """A CheckpointError unless ``state`` (``path``'s content) is a peer checkpoint of this fvrs's format."""
    algo = state.get("algo") if isinstance(state, dict) else None
    found = algo.get("format") if isinstance(algo, dict) else None
    if found is None:
        raise CheckpointError(
            f"{path}: an SB3 peer checkpoint of an older fvrs, which kept SB3's model.zip and replay.pkl "
            f"(pickles, which can run code): refused to load them; remove {directory} to train this "
            "agent again from scratch"
        )
    if found != PeerCheckpoint.FORMAT:
        raise CheckpointError(
            f"{path}: algo.format: expected {PeerCheckpoint.FORMAT!r}, found {found!r}; remove {directory} to "
            "train this agent again from scratch"
        )


def checkpointed_tests(directory: str | Path) -> list[EvalRecord]:
    """The tests a stopped peer's checkpoint in ``directory`` holds (empty without a checkpoint).

    A checkpoint that is not of this fvrs's format (an older fvrs's, with SB3's pickles) is a
    CheckpointError, as :meth:`PeerCheckpoint.load` would give, so a caller can refuse it before
    anything trains."""
    checkpointed = _checkpointed_result(Path(directory))
    return [] if checkpointed is None else checkpointed.history


def _checkpointed_result(directory: Path) -> TrainResult | None:
    """The protocol's result so far of the peer whose checkpoint is in ``directory`` (None without one): its
    tests, rollouts, transitions and wall time at its last test; a CheckpointError naming the file when the
    checkpoint is not of this fvrs's format or its loop is malformed."""
    from learning.runs import checkpoint

    folder = _current_checkpoint(directory)
    if folder is None:
        return None
    path = folder / PeerCheckpoint.STATE
    st = checkpoint.load(path, agent=str(directory))
    _check_format(path, st, directory)
    try:
        loop = st["loop"]
        return TrainResult(
            history=[EvalRecord.from_dict(h) for h in loop["history"]],
            rollouts=int(loop["rollouts"]),
            transitions=int(loop["transitions"]),
            rollouts_to_success=loop["rollouts_to_success"],
            transitions_to_success=loop["transitions_to_success"],
            wall_s=float(loop["wall_s"]),
        )
    except (KeyError, TypeError, ValueError) as e:
        raise CheckpointError(
            f"{path}: loop: expected the agent's tests and counts ({type(e).__name__}: {_one_line(e)})"
        ) from None


def stopped_peer(
    method: str,
    plan: Any,
    checkpoint_dir: str | Path,
    *,
    index: int = 0,
    seed: int = 0,
    train: TrainConfig | None = None,
    evaluation: EvalConfig | None = None,
    settings: PeerSettings | None = None,
) -> PeerOutcome | None:
    """Agent ``index`` of peer ``method`` as far as it has trained, read from its checkpoint in
    ``checkpoint_dir`` (written after each test by :func:`train_peer` with the same arguments, while it
    trains or after it was stopped): its tests, rollouts, transitions and wall time up to its last test,
    and the settings it trains with (its model built as :func:`train_peer` builds it, not trained). None
    when there is no checkpoint (the agent has not tested yet, or has finished)."""
    so_far = _checkpointed_result(Path(checkpoint_dir))
    if so_far is None:
        return None
    peer = check_method(method)
    train = train or TrainConfig()
    evaluation = evaluation or EvalConfig()
    settings = settings or PeerSettings()
    seeds = peer_seeds(seed, index)
    model, train_env, test_env, sigma, source = _peer_model(peer, plan, train, evaluation, settings, seeds)
    try:
        return PeerOutcome(method, index, so_far, peer_settings(model, settings, sigma, source), seeds)
    finally:
        train_env.close()
        test_env.close()


def _one_line(e: BaseException) -> str:
    """``e``'s message on one line (torch's state-dict errors take several), at most 300 characters."""
    text = " ".join(str(e).split())
    return text if len(text) <= 300 else text[:297] + "..."


def _hyper_parameters(model: Any) -> dict[str, Any]:
    """What a checkpoint records of how ``model`` (TD3 or TQC) was built, so that it is loaded only into a model
    built the same."""
    out: dict[str, Any] = {
        "policy": type(model.policy).__name__,
        "replay_buffer": type(model.replay_buffer).__name__,
        "learning_rate": float(model.learning_rate) if not callable(model.learning_rate) else "schedule",
        "buffer_size": int(model.buffer_size),
        "learning_starts": int(model.learning_starts),
        "batch_size": int(model.batch_size),
        "tau": float(model.tau),
        "gamma": float(model.gamma),
        "train_freq": f"{model.train_freq.frequency} {model.train_freq.unit.value}",
        "gradient_steps": int(model.gradient_steps),
    }
    if isinstance(model, TD3):
        out["policy_delay"] = int(model.policy_delay)
        out["target_policy_noise"] = float(model.target_policy_noise)
        out["target_noise_clip"] = float(model.target_noise_clip)
    else:  # TQC
        out["n_critics"] = int(model.critic.n_critics)
        out["n_quantiles"] = int(model.critic.n_quantiles)
        out["top_quantiles_to_drop_per_net"] = int(model.top_quantiles_to_drop_per_net)
        out["ent_coef"] = str(model.ent_coef)
        out["target_entropy"] = float(model.target_entropy)
    return out


def _entropy_state(model: Any) -> dict[str, Any]:
    """TQC's learnt entropy coefficient and its optimiser's state, for a checkpoint (nothing for TD3)."""
    if getattr(model, "ent_coef_optimizer", None) is None:
        return {}
    return {
        "log_ent_coef": model.log_ent_coef.detach().clone(),
        "ent_coef_optimizer": model.ent_coef_optimizer.state_dict(),
    }


def _check_same(path: Path, where: str, saved: Any, built: dict[str, Any]) -> None:
    """A CheckpointError naming ``path`` and the field unless the checkpoint's ``saved`` values are ``built``."""
    if not isinstance(saved, dict):
        raise CheckpointError(f"{path}: {where}: expected a table of values, found {type(saved).__name__}")
    for key in sorted(set(saved) | set(built)):
        if saved.get(key) != built.get(key):
            raise CheckpointError(
                f"{path}: {where}.{key}: this peer is built with {built.get(key)!r}, the checkpoint's agent "
                f"was trained with {saved.get(key)!r}"
            )


def _buffer_arrays(buffer: Any) -> dict[str, np.ndarray]:
    """Every array of an SB3 replay buffer by name (a dict of observations gives ``observations:<key>``).

    They are the buffer's own arrays, not copies. A buffer that holds Python objects is a
    ConfigError: a checkpoint would need pickling to keep them.
    """
    out: dict[str, np.ndarray] = {}
    for name, value in vars(buffer).items():
        if isinstance(value, np.ndarray):
            found = {name: value}
        elif isinstance(value, dict) and value and all(isinstance(v, np.ndarray) for v in value.values()):
            found = {f"{name}{_KEY_SEP}{k}": v for k, v in value.items()}
        else:
            continue
        for key, arr in found.items():
            if arr.dtype.hasobject:
                # HerReplayBuffer keeps the env's info dicts only with copy_info_dict; otherwise this array
                # holds the empty dicts its constructor made, as a fresh buffer's does.
                if name == "infos" and not getattr(buffer, "copy_info_dict", False):
                    continue
                raise ConfigError(
                    f"{type(buffer).__name__}.{key} holds Python objects, which a peer checkpoint cannot keep "
                    "without pickling (HerReplayBuffer: leave copy_info_dict off)"
                )
            out[key] = arr
    return out


def _buffer_settings(buffer: Any) -> dict[str, Any]:
    """The buffer's plain settings (sizes, flags, HER's strategy), checked on load against the built one."""
    import enum

    out: dict[str, Any] = {}
    for name, value in vars(buffer).items():
        if name in _BUFFER_COUNTERS:
            continue
        if isinstance(value, enum.Enum):
            out[name] = value.name
        elif type(value) in (int, float, bool, str):
            out[name] = value
    return out


def _save_replay(buffer: Any, path: Path) -> dict[str, Any]:
    """Write every array of ``buffer`` to ``path`` (``.npz``, no pickle); its record for ``state.pt``."""
    from sim.atomic_file import atomic_open

    arrays = _buffer_arrays(buffer)
    with atomic_open(path, "wb") as f:
        np.savez(f, allow_pickle=False, **arrays)
    return {"pos": int(buffer.pos), "full": bool(buffer.full), "settings": _buffer_settings(buffer)}


def _load_replay(buffer: Any, path: Path, record: Any, state_path: Path) -> None:
    """Fill ``buffer`` (built as the checkpointed one was) from ``path`` and its ``record`` in ``state_path``."""
    pos, full = _replay_position(buffer, record, state_path)
    expected = _buffer_arrays(buffer)
    with _open_replay(path) as z:
        names = set(z.files)
        missing, extra = sorted(set(expected) - names), sorted(names - set(expected))
        if missing:
            raise CheckpointError(
                f"{path}: no array {missing[0]!r}; the {type(buffer).__name__} needs {', '.join(sorted(expected))}"
            )
        if extra:
            raise CheckpointError(
                f"{path}: an array {extra[0]!r} that the {type(buffer).__name__} does not have "
                f"(it has {', '.join(sorted(expected))})"
            )
        for name, target in expected.items():
            # In place: the buffer keeps the arrays it was built with.
            np.copyto(target, _replay_array(z, name, target, path))
    buffer.pos, buffer.full = pos, full


def _replay_position(buffer: Any, record: Any, state_path: Path) -> tuple[int, bool]:
    """The write position and full flag ``state_path`` records of ``buffer``, checked with its settings."""
    if not isinstance(record, dict):
        raise CheckpointError(
            f"{state_path}: replay: expected a table of values, found {type(record).__name__}"
        )
    _check_same(state_path, "replay.settings", record.get("settings"), _buffer_settings(buffer))
    pos, full = record.get("pos"), record.get("full")
    if type(pos) is not int or not 0 <= pos < buffer.buffer_size or type(full) is not bool:
        raise CheckpointError(
            f"{state_path}: replay: expected a write position in 0..{buffer.buffer_size - 1} and a full flag, "
            f"found pos {pos!r}, full {full!r}"
        )
    return pos, full


# What reading a damaged replay.npz raises (beside ValueError, numpy's refusal of a pickle among others).
_UNREADABLE = (OSError, EOFError, KeyError, zipfile.BadZipFile)


def _open_replay(path: Path) -> Any:
    """``replay.npz`` opened without pickles (an ``NpzFile``); a CheckpointError naming it otherwise."""
    try:
        loaded = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise CheckpointError(f"{path} is missing; it holds the checkpoint's replay buffer") from None
    except ValueError as e:  # numpy's refusal of a pickle, among others
        raise _replay_error(path, e) from None
    except _UNREADABLE as e:
        raise CheckpointError(f"{path} is unreadable ({type(e).__name__}: {_one_line(e)})") from None
    if not isinstance(loaded, np.lib.npyio.NpzFile):
        raise CheckpointError(
            f"{path}: expected an .npz archive of the replay buffer's arrays, found one array"
        )
    return loaded


def _replay_array(z: Any, name: str, target: np.ndarray, path: Path) -> np.ndarray:
    """Array ``name`` of the open ``replay.npz`` ``z``, of ``target``'s dtype and shape; a CheckpointError otherwise."""
    try:
        arr = z[name]
    except ValueError as e:  # an object array: numpy refuses it without allow_pickle
        raise _replay_error(path, e) from None
    except _UNREADABLE as e:
        raise CheckpointError(
            f"{path}: array {name!r} is unreadable ({type(e).__name__}: {_one_line(e)})"
        ) from None
    if arr.shape != target.shape or arr.dtype != target.dtype:
        raise CheckpointError(
            f"{path}: {name}: expected {target.dtype} of shape {target.shape}, found {arr.dtype} "
            f"of shape {arr.shape}"
        )
    return arr


def _replay_error(path: Path, e: ValueError) -> CheckpointError:
    if "pickle" in str(e).lower():
        return CheckpointError(
            f"{path} holds pickled objects (code or Python objects), not only arrays; refused to load it"
        )
    return CheckpointError(f"{path} is unreadable ({type(e).__name__}: {_one_line(e)})")


def _check_observation(path: Path, name: str, saved: Any, like: Any) -> None:
    """A CheckpointError unless ``saved`` has the structure, shapes and dtypes of the observation ``like``."""

    def shape(x: Any) -> Any:
        if isinstance(x, dict):
            return {k: shape(v) for k, v in x.items()}
        return (x.dtype.str, x.shape) if isinstance(x, np.ndarray) else type(x).__name__

    if shape(saved) != shape(like):
        raise CheckpointError(f"{path}: algo.{name}: expected {shape(like)}, found {shape(saved)}")


def _tuples(x: Any) -> Any:
    """``x`` with its lists turned back into tuples (Python's RNG state after a round trip)."""
    return tuple(_tuples(v) for v in x) if isinstance(x, list | tuple) else x


@dataclass
class PeerSettings:
    """What a peer changes from SB3's TD3 defaults (everything else is SB3's)."""

    action_noise_sigma: float = field(
        default=0.1,
        metadata={
            "help": "std of the Gaussian exploration noise in SB3's [-1, 1] action scale (SB3's default: "
            "no noise; its docs and RL Zoo use 0.1 for TD3)"
        },
    )
    her_n_sampled_goal: int = field(default=4, metadata={"help": "HER: relabelled goals per transition (k)"})
    her_goal_selection_strategy: str = field(
        default="future", metadata={"help": "HER: future, final or episode"}
    )
    sigma: float | None = field(
        default=None,
        metadata={"help": "FV-RS / PB-RS sigma of the plan's potential (default: the task's, as fvrs's)"},
    )
    td3_kwargs: dict[str, Any] = field(
        default_factory=dict,
        metadata={
            "help": "further keyword arguments of SB3's TD3 (e.g. policy_kwargs); SB3's defaults otherwise"
        },
    )


@dataclass
class PeerOutcome:
    """One trained peer: its protocol result, the SB3 settings that ran and its seeds."""

    method: str
    index: int
    result: TrainResult
    settings: dict[str, Any]
    seeds: dict[str, int]

    def to_dict(self) -> dict[str, Any]:
        return {
            "method": self.method,
            "index": self.index,
            **self.result.to_dict(),
            "settings": self.settings,
            "seeds": self.seeds,
        }


def peer_seeds(seed: int, index: int) -> dict[str, int]:
    """Agent ``index``'s seeds, from ``SeedSequence(seed, spawn_key=(index,))`` as fvrs's agents' are:
    ``sb3`` (SB3's ``seed=``: torch, numpy, the action space and the training env's noise),
    ``lengths`` (the rollout lengths) and ``test`` (the test env's noise)."""
    children = np.random.SeedSequence(seed, spawn_key=(index,)).spawn(3)
    return {
        name: int(c.generate_state(1)[0])
        for name, c in zip(("sb3", "lengths", "test"), children, strict=True)
    }


def check_method(method: str) -> PeerMethod:
    """What peer ``method`` is; a ConfigError naming the methods if unknown."""
    if method not in PEER_METHODS:
        raise ConfigError(f"unknown peer method {method!r}: expected one of {', '.join(PEER_METHODS)}")
    return PEER_METHODS[method]


def _peer_model(
    method: PeerMethod,
    plan: Any,
    train: TrainConfig,
    evaluation: EvalConfig,
    settings: PeerSettings,
    seeds: dict[str, int],
) -> tuple[Any, Any, Any, float | None, str | None]:
    """:func:`train_peer`'s SB3 model, its training and test envs, the shaped reward's width (None for
    HER) and where its tuned settings came from (None: SB3's defaults)."""
    import sim
    from shaping import PlanShapingWrapper

    mode = method.mode
    her = mode is None

    base = sim.make_env(
        plan.scene,
        terminate_on_success=False,
        max_episode_steps=train.max_rollout_steps,
        goal_conditioned=her,
    )
    # Never full within the budget, so it learns as SB3's default 10^6 would, without allocating (for HER:
    # filling) 10^6 rows up front.
    kwargs: dict[str, Any] = {"buffer_size": min(1_000_000, train.rollouts * train.max_rollout_steps)}
    her_kwargs = {
        "n_sampled_goal": settings.her_n_sampled_goal,
        "goal_selection_strategy": settings.her_goal_selection_strategy,
    }
    source = None
    if method.zoo:
        from learning.runs.zoo import zoo_settings

        zoo = zoo_settings(plan.task)
        kwargs.update(zoo.model_kwargs())
        her_kwargs.update(zoo.her_kwargs())
        source = zoo.source
    sigma = None  # the shaped reward's width, as its shaper resolved it (the task's unless given)
    if mode is None:
        kwargs["replay_buffer_class"] = HerReplayBuffer
        kwargs["replay_buffer_kwargs"] = her_kwargs
        # SB3's HerReplayBuffer cannot sample before an episode has ended (a RuntimeError says so and
        # recommends this): random actions until then, instead of SB3's default of 100 steps.
        kwargs["learning_starts"] = train.max_rollout_steps
    else:
        gamma = float(settings.td3_kwargs.get("gamma", 0.99))  # SB3's default; PB-RS's gamma~ follows it
        base = PlanShapingWrapper(base, plan, mode=mode, sigma=settings.sigma, gamma=gamma)
        sigma = base.shaper.sigma
    train_env = RolloutLengthWrapper(
        base, train.min_rollout_steps, train.max_rollout_steps, seed=seeds["lengths"]
    )
    test_env = sim.make_env(
        plan.scene, terminate_on_success=True, max_episode_steps=evaluation.max_steps, goal_conditioned=her
    )
    test_env.reset(seed=seeds["test"])
    act_dim = int(np.prod(train_env.action_space.shape or ()))
    if method.algo == "td3" and settings.action_noise_sigma > 0:
        kwargs["action_noise"] = NormalActionNoise(
            np.zeros(act_dim), np.full(act_dim, settings.action_noise_sigma)
        )
    kwargs.update(settings.td3_kwargs)
    algo = TD3
    if method.algo == "tqc":
        algo = tqc_class()
    model = algo(
        "MultiInputPolicy" if her else "MlpPolicy",
        train_env,
        seed=seeds["sb3"],
        device="cpu",
        verbose=0,
        **kwargs,
    )
    return model, train_env, test_env, sigma, source


def tqc_class() -> Any:
    """sb3-contrib's TQC; a MissingDependencyError saying what to install when it is not there."""
    from sim.errors import MissingDependencyError

    try:
        from sb3_contrib import TQC
    except ImportError:
        raise MissingDependencyError(
            "the tqc-her-zoo peer is sb3-contrib's TQC: pip install -e '.[peers]' (or pip install sb3-contrib)"
        ) from None
    return TQC


def train_peer(
    method: str,
    plan: Any,
    *,
    index: int = 0,
    seed: int = 0,
    train: TrainConfig | None = None,
    evaluation: EvalConfig | None = None,
    settings: PeerSettings | None = None,
    on_test: Callable[[EvalRecord], None] | None = None,
    checkpoint_dir: str | Path | None = None,
    should_stop: Callable[[], bool] | None = None,
    result_file: str | Path | None = None,
) -> PeerOutcome:
    """Train agent ``index`` of peer ``method`` on ``plan``'s scene under the paper's protocol.

    ``train`` gives the rollout budget and the range of rollout lengths, ``evaluation`` the
    tests (both as for fvrs's agents); one ``seed`` drives everything (:func:`peer_seeds`).
    The ``td3-fv``/``-pb``/``-none`` peers are shaped with ``plan``; ``td3-her`` uses only its
    scene. ``on_test`` is called with each test's :class:`EvalRecord`. Runs on the CPU.

    ``checkpoint_dir``: where the agent keeps a :class:`PeerCheckpoint` after each test; if one is
    there, training continues from it (and the folder is removed once the agent has finished).
    ``should_stop``: see :class:`ProtocolCallback`. ``result_file``: where the outcome is written
    (:meth:`PeerOutcome.to_dict`, JSON) once the agent has finished, before its checkpoint is removed.
    """
    peer = check_method(method)
    train = train or TrainConfig()
    evaluation = evaluation or EvalConfig()
    train.validate()
    evaluation.validate()
    settings = settings or PeerSettings()
    seeds = peer_seeds(seed, index)
    model, train_env, test_env, sigma, source = _peer_model(peer, plan, train, evaluation, settings, seeds)
    ckpt = PeerCheckpoint(checkpoint_dir, train_env, test_env) if checkpoint_dir is not None else None
    callback = ProtocolCallback(test_env, train, evaluation, on_test, ckpt, should_stop)
    resumed = ckpt is not None and ckpt.exists()
    if resumed:
        assert ckpt is not None
        ckpt.load(model, callback)
    t0 = time.perf_counter()
    # An upper bound: the callback stops learn() at the budget's last rollout, or at success.
    model.learn(
        train.rollouts * train.max_rollout_steps + 1, callback=callback, reset_num_timesteps=not resumed
    )
    wall = ckpt.wall_s() if ckpt is not None else time.perf_counter() - t0
    result = TrainResult(
        history=callback.history,
        rollouts=callback.rollouts,
        transitions=callback.transitions,
        rollouts_to_success=callback.rollouts_to_success,
        transitions_to_success=callback.transitions_to_success,
        wall_s=wall,
    )
    out = PeerOutcome(method, index, result, peer_settings(model, settings, sigma, source), seeds)
    train_env.close()
    test_env.close()
    if result_file is not None:
        from learning.runs import rundir

        rundir.atomic_write_json(result_file, out.to_dict())
    if ckpt is not None:
        ckpt.remove()
    return out


PROGRESS_FILE = "progress.json"  # in a training peer's checkpoint directory: its tests so far


def run_peer_task(
    method: str,
    index: int,
    plan: str,
    seed: int,
    train: dict[str, Any],
    evaluation: dict[str, Any],
    checkpoint_dir: str,
    result_file: str,
    should_stop: Callable[[], bool] | None = None,
    threads: int = 1,
) -> dict[str, Any]:
    """The executors' task of one SB3 peer agent (:mod:`learning.runs.executors`, job kind ``peer``), on
    ``threads`` torch threads (the executors' workers start with one).

    :func:`train_peer` of plain data: ``plan`` is the plan file, ``train`` and ``evaluation`` the
    fields of a :class:`~learning.runs.training.TrainConfig` and an
    :class:`~learning.runs.evaluation.EvalConfig`. It continues from the checkpoint in
    ``checkpoint_dir`` if one is there, writes the outcome to ``result_file`` and returns it. While
    it trains, :data:`PROGRESS_FILE` in ``checkpoint_dir`` holds its tests (:func:`read_peer_progress`).
    """
    import torch

    from planning.plan import Plan

    torch.set_num_threads(threads)
    if should_stop is not None and should_stop():
        raise TrainingInterrupted(f"{checkpoint_dir}: not started (stopping)")
    progress = _ProgressWriter(Path(checkpoint_dir) / PROGRESS_FILE, checkpointed_tests(checkpoint_dir))
    outcome = train_peer(
        method,
        Plan.load(plan),
        index=index,
        seed=seed,
        train=TrainConfig(**train),
        evaluation=EvalConfig(**evaluation),
        on_test=progress.add,
        checkpoint_dir=checkpoint_dir,
        should_stop=should_stop,
        result_file=result_file,
    )
    return outcome.to_dict()


@dataclass(frozen=True)
class PeerProgress:
    """What a training peer's :data:`PROGRESS_FILE` says: ``start`` (a new value each time the agent
    starts), ``resumed_after`` (the rollouts of the checkpoint it continued from, None if it started
    afresh) and its ``tests`` so far as (rollouts, d_a), the checkpoint's among them."""

    start: str
    resumed_after: int | None
    tests: tuple[tuple[int, float], ...]


class _ProgressWriter:
    """Writes a peer's :data:`PROGRESS_FILE` when it starts and after each of its tests."""

    def __init__(self, path: Path, resumed: list[EvalRecord]) -> None:
        self.path = path
        self.start = f"{os.getpid()}-{time.time_ns()}"
        self.resumed_after = resumed[-1].rollouts if resumed else None
        self.tests = [[r.rollouts, float(r.d_a)] for r in resumed]
        self._write()

    def add(self, record: EvalRecord) -> None:
        self.tests.append([record.rollouts, float(record.d_a)])
        self._write()

    def _write(self) -> None:
        from learning.runs import rundir

        state = {"start": self.start, "resumed_after": self.resumed_after, "tests": self.tests}
        rundir.atomic_write_json(self.path, state)


def read_peer_progress(checkpoint_dir: str | Path) -> PeerProgress | None:
    """The :data:`PROGRESS_FILE` of the peer training with ``checkpoint_dir``; None when there is none
    (not started, finished) or it cannot be read (it only serves to show progress)."""
    from learning.runs import rundir

    try:
        d = rundir.read_json(Path(checkpoint_dir) / PROGRESS_FILE)
        resumed = d["resumed_after"]
        return PeerProgress(
            str(d["start"]),
            None if resumed is None else int(resumed),
            tuple((int(r), float(d_a)) for r, d_a in d["tests"]),
        )
    except (OSError, ValueError, KeyError, TypeError):
        return None


def peer_settings(
    model: Any, settings: PeerSettings, sigma: float | None, source: str | None = None
) -> dict[str, Any]:
    """The settings an SB3 model really ran with, read back from it (for the report); ``sigma``: the
    shaped reward's width (``None`` for HER, which learns from the sparse reward); ``source``: where its
    tuned settings came from (None: SB3's defaults)."""
    import stable_baselines3

    policy = model.policy
    out: dict[str, Any] = {"algorithm": type(model).__name__, "sb3_version": stable_baselines3.__version__}
    if source is not None:
        out["tuned_settings"] = source
    out.update(
        {
            "net_arch": list(policy.net_arch) if isinstance(policy.net_arch, list) else policy.net_arch,
            "activation": policy.activation_fn.__name__,
            **_hyper_parameters(model),
        }
    )
    if isinstance(model, TD3):
        out["action_noise_sigma"] = settings.action_noise_sigma
    buffer = model.replay_buffer
    if isinstance(buffer, HerReplayBuffer):
        out["her_n_sampled_goal"] = int(buffer.n_sampled_goal)
        out["her_goal_selection_strategy"] = buffer.goal_selection_strategy.name.lower()
    else:
        out["sigma"] = sigma
    return out
