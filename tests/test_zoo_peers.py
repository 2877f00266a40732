"""The zoo-tuned SB3 peers: rl-zoo3's hyper-parameters read from the installed package, safely, and applied."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("sb3_contrib")
pytest.importorskip("rl_zoo3")

from learning.runs.evaluation import EvalConfig  # noqa: E402
from learning.runs.peers import train_peer  # noqa: E402
from learning.runs.training import TrainConfig  # noqa: E402
from learning.runs.zoo import ZOO_ENVS, ZOO_FILE, literal_call, zoo_settings  # noqa: E402
from planning.handmade import straight_plan  # noqa: E402
from sim.errors import ConfigError  # noqa: E402
from sim.scene import make_scene  # noqa: E402


def _zoo_file() -> Path:
    return Path(str(importlib.metadata.distribution("rl_zoo3").locate_file(ZOO_FILE)))


@pytest.mark.parametrize("task", sorted(ZOO_ENVS))
def test_the_settings_are_the_installed_zoo_files_as_rl_zoo3_itself_reads_them(task):
    import yaml

    entry = yaml.safe_load(_zoo_file().read_text())[ZOO_ENVS[task]]
    s = zoo_settings(task)
    assert s.source == f"rl_zoo3 {importlib.metadata.version('rl_zoo3')}, {ZOO_FILE}, {ZOO_ENVS[task]}"
    for key in ("batch_size", "gamma", "learning_rate", "tau"):
        assert s.kwargs[key] == entry[key], key
    # rl-zoo3 evaluates these strings; the file is the installed package's own, so eval may check the reader
    assert s.model_kwargs()["policy_kwargs"] == eval(entry["policy_kwargs"])  # noqa: S307
    assert s.her_kwargs() == eval(entry["replay_buffer_kwargs"])  # noqa: S307
    assert entry["replay_buffer_class"] == "HerReplayBuffer"
    assert s.model_kwargs()["policy_kwargs"]["net_arch"] == [512, 512, 512]  # the zoo's published networks


def test_zoo_expressions_are_read_as_literals_only():
    assert literal_call("dict(a=[1, 2], b=dict(c='x'), d=(1.5,))", "w") == {
        "a": [1, 2],
        "b": {"c": "x"},
        "d": [1.5],
    }
    for bad in ("__import__('os').system('true')", "dict(**x)", "dict(a=open('f'))", "dict(1)"):
        with pytest.raises(ConfigError, match="^w: expected dict"):
            literal_call(bad, "w")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("FetchPush-v1:\n  batch_size: 2\n  gamma: 0.9\n  learning_rate: 0.1\n  tau: 0.1\n  ent_coef: 0.1\n",
         "FetchPush-v1.ent_coef: a setting fvrs's zoo peers do not apply"),
        ("FetchPush-v1:\n  batch_size: 2\n  gamma: 0.9\n  learning_rate: 0.1\n", "FetchPush-v1: no tau"),
        ("FetchPush-v1:\n  batch_size: big\n  gamma: 0.9\n  learning_rate: 0.1\n  tau: 0.1\n",
         "FetchPush-v1.batch_size: expected a number"),
        ("FetchPush-v1:\n  policy: MlpPolicy\n", "FetchPush-v1.policy: expected 'MultiInputPolicy'"),
        ("FetchSlide-v1: {}\n", "no entry FetchPush-v1"),
        ("FetchPush-v1: [\n", "unreadable rl-zoo3 hyper-parameters"),
    ],
)  # fmt: skip
def test_a_zoo_file_fvrs_cannot_apply_fully_is_refused_naming_the_entry(tmp_path, text, message):
    path = tmp_path / "tqc.yml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message) as e:
        zoo_settings("push", path)
    assert str(e.value).startswith(str(path)) and "\n" not in str(e.value)


def test_a_task_without_a_zoo_entry_is_refused():
    with pytest.raises(ConfigError, match="no tuned Fetch entry stands for task 'panda-push'"):
        zoo_settings("panda-push")


@pytest.mark.parametrize(("method", "algorithm"), [("tqc-her-zoo", "TQC"), ("td3-her-zoo", "TD3")])
def test_a_zoo_peer_trains_with_the_zoo_settings_and_reports_them(method, algorithm):
    plan = straight_plan(make_scene("push", "easy"))
    out = train_peer(
        method,
        plan,
        seed=0,
        train=TrainConfig(rollouts=1, max_rollout_steps=20),
        evaluation=EvalConfig(every=1, episodes=1, max_steps=5, at_start=False),
    )
    s, zoo = out.settings, zoo_settings("push")
    assert s["algorithm"] == algorithm and s["tuned_settings"] == zoo.source
    assert s["net_arch"] == [512, 512, 512] and s["batch_size"] == 2048
    assert (s["gamma"], s["tau"], s["learning_rate"]) == (0.95, 0.05, 0.001)
    assert (s["her_n_sampled_goal"], s["her_goal_selection_strategy"]) == (4, "future")
    assert s["learning_starts"] == 20  # after the first episode: HerReplayBuffer samples only then
    if algorithm == "TQC":
        assert s["n_critics"] == 2 and s["ent_coef"] == "auto" and "action_noise_sigma" not in s
    else:
        assert s["action_noise_sigma"] == 0.1 and "n_critics" not in s
    assert out.result.rollouts == 1
