"""RL Baselines3 Zoo's tuned hyper-parameters for HER on Fetch, read from the installed ``rl_zoo3`` package.

rl-zoo3 (Raffin, *RL Baselines3 Zoo*, https://github.com/DLR-RM/rl-baselines3-zoo) publishes the
settings with which SB3's agents solve the Gymnasium-Robotics Fetch tasks: TQC (from sb3-contrib)
with ``HerReplayBuffer`` in ``rl_zoo3/hyperparams/tqc.yml``, entries ``FetchPush-v1`` (batch 2048)
and ``FetchPickAndPlace-v1`` (which inherits them). :func:`zoo_settings` reads the entry of a fvrs
task from the file of the installed package, never from a copy typed in here, and turns it into
keyword arguments of an SB3 model. The file is parsed with ``yaml.safe_load``; its Python
expressions (``"dict(net_arch=[512, 512, 512], n_critics=2)"``), which rl-zoo3 passes to ``eval``,
are read by :func:`literal_call` as literals only, so nothing in the file runs.

What the protocol fixes instead of the zoo (the same for every method a comparison trains):
the training length (the zoo's ``n_timesteps``: the protocol's rollout budget), the buffer size
(the zoo's 10^6, or the budget's transitions when fewer: it never fills either way) and when
learning starts (after the first episode, as ``HerReplayBuffer`` needs).
"""

from __future__ import annotations

import ast
import importlib.metadata
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sim.errors import ConfigError, MissingDependencyError

# fvrs task -> the Fetch task of rl-zoo3 whose tuned settings stand for it (the same robot task:
# push a box, pick and place an object, to a goal, with a sparse reward)
ZOO_ENVS = {"push": "FetchPush-v1", "pick-place": "FetchPickAndPlace-v1"}
ZOO_FILE = "rl_zoo3/hyperparams/tqc.yml"
# entries the protocol sets for every method (see the module's docstring), or that name what the peer is
PROTOCOL_KEYS = ("n_timesteps", "buffer_size", "learning_starts")
CHECKED_KEYS = {"policy": "MultiInputPolicy", "replay_buffer_class": "HerReplayBuffer"}
# entries passed on to the model as keyword arguments (anything else in an entry is refused, not dropped)
MODEL_KEYS = ("batch_size", "gamma", "learning_rate", "tau", "policy_kwargs", "replay_buffer_kwargs")


@dataclass(frozen=True)
class ZooSettings:
    """One rl-zoo3 entry: where it came from and the model's keyword arguments it gives."""

    env_id: str
    source: str  # "rl_zoo3 <version>, rl_zoo3/hyperparams/tqc.yml, FetchPush-v1"
    kwargs: dict[str, Any]

    def her_kwargs(self) -> dict[str, Any]:
        """``HerReplayBuffer``'s keyword arguments (goal selection strategy, goals per transition)."""
        return dict(self.kwargs.get("replay_buffer_kwargs", {}))

    def model_kwargs(self) -> dict[str, Any]:
        """The model's keyword arguments but the replay buffer's."""
        return {k: v for k, v in self.kwargs.items() if k != "replay_buffer_kwargs"}


def zoo_settings(task: str, path: str | Path | None = None) -> ZooSettings:
    """The zoo's tuned TQC+HER settings of ``task`` (push or pick-place) from the installed rl_zoo3's
    ``tqc.yml`` (or ``path``); a ConfigError naming the file and the entry when it lacks or garbles them,
    a MissingDependencyError when rl_zoo3 is not installed."""
    if task not in ZOO_ENVS:
        raise ConfigError(
            f"rl-zoo3 settings: no tuned Fetch entry stands for task {task!r} (there are for "
            f"{', '.join(ZOO_ENVS)})"
        )
    env_id = ZOO_ENVS[task]
    if path is None:
        try:
            dist = importlib.metadata.distribution("rl_zoo3")
        except importlib.metadata.PackageNotFoundError:
            raise MissingDependencyError(
                "the zoo-tuned peers read their hyper-parameters from rl_zoo3's files: "
                "pip install -e '.[peers]' (or pip install rl_zoo3 sb3-contrib)"
            ) from None
        path = Path(str(dist.locate_file(ZOO_FILE)))
        source = f"rl_zoo3 {dist.version}, {ZOO_FILE}, {env_id}"
    else:
        source = f"{path}, {env_id}"
    entry = _entry(Path(path), env_id)
    kwargs: dict[str, Any] = {}
    for key, value in entry.items():
        where = f"{path}: {env_id}.{key}"
        if key in PROTOCOL_KEYS:
            continue
        if key in CHECKED_KEYS:
            if value != CHECKED_KEYS[key]:
                raise ConfigError(f"{where}: expected {CHECKED_KEYS[key]!r}, found {value!r}")
            continue
        if key not in MODEL_KEYS:
            raise ConfigError(
                f"{where}: a setting fvrs's zoo peers do not apply (they apply {', '.join(MODEL_KEYS)})"
            )
        kwargs[key] = (
            literal_call(value, where) if isinstance(value, str) and key.endswith("_kwargs") else value
        )
    for key in ("batch_size", "gamma", "learning_rate", "tau"):
        if key not in kwargs:
            raise ConfigError(f"{path}: {env_id}: no {key}")
        if isinstance(kwargs[key], bool) or not isinstance(kwargs[key], int | float):
            raise ConfigError(f"{path}: {env_id}.{key}: expected a number, found {kwargs[key]!r}")
    return ZooSettings(env_id, source, kwargs)


def _entry(path: Path, env_id: str) -> dict[str, Any]:
    import yaml

    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
        what = " ".join(str(e).split())
        raise ConfigError(
            f"{path}: unreadable rl-zoo3 hyper-parameters ({type(e).__name__}: {what})"
        ) from None
    entry = data.get(env_id) if isinstance(data, dict) else None
    if not isinstance(entry, dict):
        raise ConfigError(f"{path}: no entry {env_id} (the zoo's tuned settings of that task)")
    return entry


def literal_call(text: str, where: str) -> Any:
    """The value of a zoo expression such as ``"dict(net_arch=[512, 512], n_critics=2)"``: Python literals
    and ``dict(key=value, ...)`` of literals, nothing else (a ConfigError naming ``where`` otherwise)."""
    try:
        tree = ast.parse(text.strip(), mode="eval")
        return _literal(tree.body)
    except (SyntaxError, ValueError) as e:
        raise ConfigError(f"{where}: expected dict(...) of literals, found {text!r} ({e})") from None


def _literal(node: ast.expr) -> Any:
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict":
        if node.args or any(k.arg is None for k in node.keywords):
            raise ValueError("dict() takes keyword arguments only here")
        return {str(k.arg): _literal(k.value) for k in node.keywords}
    if isinstance(node, ast.List | ast.Tuple):
        return [_literal(e) for e in node.elts]
    return ast.literal_eval(node)
