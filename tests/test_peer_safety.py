"""SB3 peers' checkpoints run no code: ``fvrs bench peers --resume`` unpickles nothing from a comparison directory.

A peer's checkpoint (:class:`learning.runs.peers.PeerCheckpoint`) is ``state.pt`` (tensors and plain
values, read with ``torch.load(weights_only=True)``) and ``replay.npz`` (numpy arrays, read with
``allow_pickle=False``); SB3's own ``model.zip`` and ``replay.pkl``, which are pickles, are never
read. Every crafted file below would create a marker file if it were unpickled.
"""

from __future__ import annotations

import io
import json
import pickle
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("stable_baselines3")

from cli_helpers import fvrs_in_process  # noqa: E402
from learning_helpers import record_sb3_models  # noqa: E402

from learning.runs import checkpoint  # noqa: E402
from learning.runs.evaluation import EvalConfig  # noqa: E402
from learning.runs.peers import PeerSettings, train_peer  # noqa: E402
from learning.runs.training import TrainConfig  # noqa: E402
from planning.handmade import straight_plan  # noqa: E402
from sim.errors import FvrsError  # noqa: E402
from sim.scene import make_scene  # noqa: E402

SMALL = PeerSettings(
    td3_kwargs={"policy_kwargs": {"net_arch": [16, 16]}, "learning_starts": 20, "batch_size": 32}
)
TRAIN = TrainConfig(rollouts=8, max_rollout_steps=20)
EVAL = EvalConfig(every=2, episodes=1, max_steps=10)
OLD_ALGO_KEYS = {"num_timesteps", "episode_num", "n_updates"}  # what state.pt's "algo" held before


class _CreatesFile:
    """Unpickling this object creates a file: what a crafted checkpoint could do instead."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self):
        return (open, (str(self.path), "w"))


class _Stop(Exception):
    pass


@pytest.fixture(scope="module")
def plan():
    return straight_plan(make_scene("push", "easy"))


def _stop_after_6(plan, method: str, ckpt: Path) -> object:
    """Train ``method`` until its test at 6 rollouts, then stop it as a kill would: ``ckpt`` keeps the
    checkpoint after the test at 4. Returns the SB3 model as it was when stopped."""

    def stop(record) -> None:
        if record.rollouts == 6:
            raise _Stop

    with pytest.MonkeyPatch.context() as mp:
        models = record_sb3_models(mp)
        with pytest.raises(_Stop):
            train_peer(
                method, plan, seed=3, train=TRAIN, evaluation=EVAL, settings=SMALL, on_test=stop,
                checkpoint_dir=ckpt,
            )  # fmt: skip
    return models[-1]


@pytest.fixture(scope="module")
def stopped(plan, tmp_path_factory) -> tuple[Path, object]:
    """A stopped td3-fv agent's checkpoint directory and its SB3 model; tests copy the directory."""
    ckpt = tmp_path_factory.mktemp("stopped") / "000.ckpt"
    return ckpt, _stop_after_6(plan, "td3-fv", ckpt)


def _copy(stopped, tmp_path: Path) -> tuple[Path, Path]:
    """A copy of the stopped agent's checkpoint directory and its checkpoint folder."""
    ckpt = shutil.copytree(stopped[0], tmp_path / "000.ckpt")
    return ckpt, ckpt / "ckpt-000004"


def _resume(plan, ckpt: Path, settings: PeerSettings = SMALL):
    return train_peer(
        "td3-fv", plan, seed=3, train=TRAIN, evaluation=EVAL, settings=settings, checkpoint_dir=ckpt
    )


def _refused(plan, ckpt: Path, *names: str) -> str:
    """Resume from ``ckpt``: the FvrsError's message, checked to be one line naming every one of ``names``."""
    with pytest.raises(FvrsError) as e:
        _resume(plan, ckpt)
    message = str(e.value)
    assert "\n" not in message.strip(), message
    for name in names:
        assert name in message, message
    return message


def _old_layout(folder: Path, model, replay=None, data: dict | None = None) -> None:
    """Turn ``folder`` into a peer checkpoint as fvrs wrote it before: ``state.pt`` with only counters, tests
    and RNG states beside SB3's ``model.zip`` and ``replay.pkl`` (from ``model``); ``replay`` replaces the
    pickled buffer, ``data`` entries of ``model.zip``'s data (each cloudpickled, as SB3 stores objects)."""
    state = checkpoint.load(folder / "state.pt")
    state["algo"] = {k: v for k, v in state["algo"].items() if k in OLD_ALGO_KEYS}
    for p in folder.iterdir():
        p.unlink()
    checkpoint.save(folder / "state.pt", state)
    model.save(folder / "model.zip")
    model.save_replay_buffer(folder / "replay.pkl")
    if replay is not None:
        (folder / "replay.pkl").write_bytes(pickle.dumps(replay))
    if data is not None:
        _serialize_into_zip(folder / "model.zip", data)


def _serialize_into_zip(path: Path, entries: dict) -> None:
    """Replace entries of an SB3 ``model.zip``'s ``data`` JSON by pickled objects (its ``:serialized:`` form)."""
    import base64

    with zipfile.ZipFile(path) as z:
        files = {name: z.read(name) for name in z.namelist()}
    data = json.loads(files["data"])
    for key, obj in entries.items():
        data[key] = {
            ":type:": "<class 'object'>",
            ":serialized:": base64.b64encode(pickle.dumps(obj)).decode(),
        }
    files["data"] = json.dumps(data).encode()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, content in files.items():
            z.writestr(name, content)
    path.write_bytes(buf.getvalue())


@pytest.mark.parametrize("method", ["td3-fv", "td3-her"])
def test_a_peer_checkpoint_holds_only_tensors_plain_values_and_numpy_arrays(plan, method, tmp_path):
    ckpt = tmp_path / "000.ckpt"
    _stop_after_6(plan, method, ckpt)
    folder = ckpt / "ckpt-000004"
    assert sorted(p.name for p in folder.iterdir()) == ["replay.npz", "state.pt"]  # no SB3 pickle
    torch.load(folder / "state.pt", weights_only=True)  # would raise on a pickled object
    with np.load(folder / "replay.npz", allow_pickle=False) as z:
        arrays = {name: z[name] for name in z.files}  # would raise on an object array
    assert {"actions", "rewards", "dones", "timeouts"} <= set(arrays)
    if method == "td3-her":  # HER's episode bookkeeping, without which it samples no relabelled goal
        assert {"ep_start", "ep_length", "_current_ep_start", "observations:desired_goal"} <= set(arrays)
        assert arrays["ep_length"].any()
    else:
        assert {"observations", "next_observations"} <= set(arrays)


def test_a_crafted_replay_pkl_of_the_old_format_is_refused_and_runs_no_code(plan, stopped, tmp_path):
    ckpt, folder = _copy(stopped, tmp_path)
    marker = tmp_path / "pwned"
    _old_layout(folder, stopped[1], replay=_CreatesFile(marker))
    message = _refused(plan, ckpt, str(folder))
    assert not marker.exists()  # nothing in the file was executed
    assert "refused" in message and "from scratch" in message


def test_a_crafted_model_zip_of_the_old_format_is_refused_and_runs_no_code(plan, stopped, tmp_path):
    ckpt, folder = _copy(stopped, tmp_path)
    marker = tmp_path / "pwned"
    _old_layout(folder, stopped[1], data={"_last_obs": _CreatesFile(marker)})
    _refused(plan, ckpt, str(folder), "refused")
    assert not marker.exists()


def test_old_format_files_left_beside_a_checkpoint_are_never_read(plan, stopped, tmp_path):
    ckpt, folder = _copy(stopped, tmp_path)
    marker = tmp_path / "pwned"
    stopped[1].save(folder / "model.zip")
    _serialize_into_zip(folder / "model.zip", {"_last_obs": _CreatesFile(marker)})
    (folder / "replay.pkl").write_bytes(pickle.dumps(_CreatesFile(marker)))
    result = _resume(plan, ckpt).result
    assert not marker.exists()
    assert [h.rollouts for h in result.history] == [0, 2, 4, 6, 8]  # it continued from the checkpoint


def test_a_replay_npz_that_needs_pickling_is_refused_and_runs_no_code(plan, stopped, tmp_path):
    ckpt, folder = _copy(stopped, tmp_path)
    marker = tmp_path / "pwned"
    with np.load(folder / "replay.npz") as z:
        arrays = {name: z[name] for name in z.files}
    arrays["rewards"] = np.array([_CreatesFile(marker)], dtype=object)
    with open(folder / "replay.npz", "wb") as f:
        np.savez(f, **arrays)
    _refused(plan, ckpt, str(folder / "replay.npz"), "refused")
    assert not marker.exists()
    (folder / "replay.npz").write_bytes(pickle.dumps(_CreatesFile(marker)))  # a bare pickle under the name
    _refused(plan, ckpt, str(folder / "replay.npz"))
    assert not marker.exists()


@pytest.mark.parametrize("damage", ["missing", "truncated", "resized", "array left out"])
def test_a_damaged_replay_npz_is_one_line_naming_the_file(plan, stopped, tmp_path, damage):
    ckpt, folder = _copy(stopped, tmp_path)
    path = folder / "replay.npz"
    if damage == "missing":
        path.unlink()
    elif damage == "truncated":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    else:
        with np.load(path) as z:
            arrays = {name: z[name] for name in z.files}
        if damage == "resized":
            arrays["actions"] = arrays["actions"][:-1]
        else:
            del arrays["timeouts"]
        np.savez(path, **arrays)
    message = _refused(plan, ckpt, str(path))
    if damage == "resized":
        assert "actions" in message and "shape" in message
    if damage == "array left out":
        assert "timeouts" in message


def test_a_checkpoint_of_other_networks_is_one_line_naming_state_pt(plan, stopped, tmp_path):
    ckpt, folder = _copy(stopped, tmp_path)
    wider = PeerSettings(td3_kwargs={**SMALL.td3_kwargs, "policy_kwargs": {"net_arch": [8, 8]}})
    with pytest.raises(FvrsError) as e:
        _resume(plan, ckpt, wider)
    message = str(e.value)
    assert "\n" not in message.strip() and str(folder / "state.pt") in message, message


def test_a_checkpoint_of_other_hyper_parameters_is_one_line_naming_the_field(plan, stopped, tmp_path):
    ckpt, folder = _copy(stopped, tmp_path)
    other = PeerSettings(td3_kwargs={**SMALL.td3_kwargs, "batch_size": 16})
    with pytest.raises(FvrsError) as e:
        _resume(plan, ckpt, other)
    message = str(e.value)
    assert "\n" not in message.strip() and str(folder / "state.pt") in message, message
    assert "batch_size" in message and "32" in message and "16" in message


@pytest.mark.parametrize("pointer", ["outside", "malformed", "not a folder name"])
def test_a_pointer_to_a_folder_outside_the_checkpoint_directory_is_refused(plan, stopped, tmp_path, pointer):
    ckpt, folder = _copy(stopped, tmp_path)
    elsewhere = shutil.copytree(folder, tmp_path / "elsewhere")
    text = {
        "outside": json.dumps({"folder": str(elsewhere)}),
        "malformed": '{"folder": ',
        "not a folder name": json.dumps({"folder": "../000.ckpt/ckpt-000004"}),
    }[pointer]
    (ckpt / "current.json").write_text(text)
    _refused(plan, ckpt, str(ckpt / "current.json"))
    assert elsewhere.is_dir() and (folder / "state.pt").is_file()  # neither used nor removed


def _short_first_rollout_seed(plan) -> int:
    """A seed whose agent 0 first rolls out at most 100 steps: SB3's default TD3 (learning_starts 100)
    takes no gradient step with its 400 x 300 networks before its first checkpoint."""
    import sim
    from learning.runs.peers import RolloutLengthWrapper, peer_seeds

    for seed in range(100):
        env = RolloutLengthWrapper(sim.make_env(plan.scene), seed=peer_seeds(seed, 0)["lengths"])
        env.reset()
        env.close()
        if env.lengths[0] <= 100:
            return seed
    raise AssertionError("no seed below 100 draws a first rollout of at most 100 steps")


def test_bench_peers_resume_refuses_a_crafted_sb3_checkpoint_in_one_line_and_runs_no_code(
    plan, stopped, tmp_path, capsys, monkeypatch
):
    from pipelines.benchmarks import peers as bench_peers

    ckpt = tmp_path / "cmp" / "peers" / "td3-fv" / "000.ckpt"
    poll = bench_peers._PeerLines.poll

    def poll_then_stop(self) -> None:
        poll(self)
        if (ckpt / "current.json").is_file():
            raise KeyboardInterrupt  # a Ctrl-C once the agent (in a pool worker) has its first checkpoint

    # fvrs's own agents are not this test's: the comparison trains only the SB3 peer
    monkeypatch.setattr(bench_peers, "_train_fvrs", lambda cfg, args: Path(cfg.out))
    monkeypatch.setattr(bench_peers, "_fvrs_methods", lambda run_dir, source: {})
    monkeypatch.setattr(bench_peers._PeerLines, "poll", poll_then_stop)
    out = tmp_path / "cmp"
    # a budget the agent cannot finish within the second the executor takes to see its first checkpoint
    args = ["bench", "peers", "push", "--example", "easy", "--agents", "1", "--rollouts", "20", "--eval-every", "1",
            "--test-episodes", "1", "--peers", "td3-fv", "--workers", "1",
            "--seed", str(_short_first_rollout_seed(plan)), "--out", str(out)]  # fmt: skip
    code, _, err = fvrs_in_process(capsys, *args)
    assert code == 130, err
    monkeypatch.setattr(bench_peers._PeerLines, "poll", poll)
    folder = ckpt / json.loads((ckpt / "current.json").read_text())["folder"]
    marker = tmp_path / "pwned"
    _old_layout(folder, stopped[1], replay=_CreatesFile(marker))  # SB3's files of a model like the agent's

    code, _, err = fvrs_in_process(capsys, "bench", "peers", "--resume", "--out", str(out), "--workers", "1")
    assert not marker.exists()
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert str(folder) in err and "refused" in err

    # The comparison's JSON files are plain JSON; a malformed one is one line naming it, not a traceback.
    shutil.rmtree(out / "peers" / "td3-fv" / "000.ckpt")
    (out / "peers" / "td3-fv" / "000.json").write_text('{"method": "td3-fv", "history": 3}')
    code, _, err = fvrs_in_process(capsys, "bench", "peers", "--resume", "--out", str(out), "--workers", "1")
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert str(out / "peers" / "td3-fv" / "000.json") in err and "remove it" in err
    (out / "peers" / "options.json").write_text('{"options": ')
    code, _, err = fvrs_in_process(capsys, "bench", "peers", "--resume", "--out", str(out), "--workers", "1")
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert str(out / "peers" / "options.json") in err


# -- fvrs's own agents, loaded for `fvrs video` (learning.runs.policy) ------------------------------------------
@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    """One finished fv agent of a tiny run; tests copy it before damaging it."""
    from learning_helpers import short_push_plan, tiny_config

    from learning.runs.experiment import run_experiment

    base = tmp_path_factory.mktemp("run")
    plan_file = short_push_plan().save(base / "short.npz")
    return run_experiment(tiny_config(plan_file, base / "run", strategies=("fv",), agents=1, workers=1))


def test_a_policy_is_loaded_without_unpickling_its_checkpoint(finished_run, tmp_path):
    from learning.runs import rundir
    from learning.runs.policy import load_policy

    run = shutil.copytree(finished_run, tmp_path / "run")
    marker = tmp_path / "pwned"
    torch.save({"algo": _CreatesFile(marker), "loop": {}}, rundir.agent_dir(run, "fv", 0) / rundir.CHECKPOINT)
    with pytest.raises(FvrsError, match="refused"):
        load_policy(run, "fv", 0)
    assert not marker.exists()


def test_a_policy_checkpoint_of_other_networks_is_one_line_naming_it(finished_run, tmp_path):
    from learning.runs import rundir
    from learning.runs.policy import load_policy

    run = shutil.copytree(finished_run, tmp_path / "run")
    path = rundir.agent_dir(run, "fv", 0) / rundir.CHECKPOINT
    load_policy(run, "fv", 0)  # the run's own checkpoint loads
    state = checkpoint.load(path)

    def widen_first_weights(tree) -> bool:  # a network's first weight matrix, one row wider
        items = tree.items() if isinstance(tree, dict) else enumerate(tree) if isinstance(tree, list) else []
        for key, value in items:
            if key != "optimizers" and isinstance(value, torch.Tensor) and value.dim() == 2:
                tree[key] = torch.zeros(value.shape[0] + 1, value.shape[1])
                return True
            if key != "optimizers" and widen_first_weights(value):
                return True
        return False

    assert widen_first_weights(state["algo"])
    checkpoint.save(path, state)
    with pytest.raises(FvrsError) as e:
        load_policy(run, "fv", 0)
    message = str(e.value)
    assert "\n" not in message and str(path) in message and "agent fv #0" in message, message
