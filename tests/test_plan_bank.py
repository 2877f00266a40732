"""Plan banks: the same seed gives the same plans on any number of workers, failures are recorded and the
bank goes on, the file round-trips exactly, and a malformed file is one line of error."""

from __future__ import annotations

import dataclasses
import json
import zipfile

import numpy as np
import pytest
from cli_helpers import fvrs_in_process

from planning import plan_scene
from planning.bank import BANK_VERSION, BankError, PlanBank, is_bank_file, make_bank, plan_seed
from sim.atomic_file import temporary_files
from sim.errors import ConfigError
from sim.scene import Workspace, make_scene
from sim.task_family import sample_scenes


@pytest.fixture(scope="module")
def bank() -> PlanBank:
    return make_bank("push", 3, seed=5, workers=1)


@pytest.fixture(scope="module")
def bank_file(bank, tmp_path_factory):
    return bank.save(tmp_path_factory.mktemp("bank") / "bank.npz")


def _unplannable_push_scene():
    """A valid scene the planner refuses: the box 0.1 m inside a workspace that stops 0.16 m short of
    where the end effector must stand to push it back."""
    scene = make_scene("push", None, ee_start=(0.0, 0.8, 0.09), object_start=(0.9, 0.0), goal=(0.0, 0.0))
    scene = dataclasses.replace(scene, workspace=Workspace(x=(-1.0, 1.0), y=(-1.0, 1.0)))
    scene.validate()
    return scene


def _rewrite(src, dst, meta=None, drop=(), arrays=None):
    """Copy the bank file ``src`` to ``dst``, its metadata changed by ``meta``, arrays ``drop``ped or changed by
    ``arrays``."""
    with np.load(src, allow_pickle=False) as z:
        out = {k: np.array(z[k]) for k in z.files if k not in drop}
    if meta is not None:
        m = json.loads(str(out["bank"]))
        meta(m)
        out["bank"] = np.array(json.dumps(m))
    if arrays is not None:
        arrays(out)
    np.savez(dst, **out)
    return dst


def test_the_bank_holds_one_plan_per_configuration_with_seeds_from_the_bank_seed(bank):
    assert len(bank) == 3 and not bank.failures and len(bank.plans) == 3
    scenes = sample_scenes("push", 3, seed=5)
    for i, (entry, scene) in enumerate(zip(bank.entries, scenes)):
        assert entry.index == i and entry.scene == scene and entry.seed == plan_seed(5, i)
        assert entry.plan is not None and entry.plan.seed == entry.seed and entry.time_s > 0
    seeds = {plan_seed(s, i) for s in range(3) for i in range(50)}
    assert len(seeds) == 150 and all(0 <= s < 2**31 for s in seeds)
    expected = np.random.SeedSequence(5).spawn(3)[2].generate_state(1, np.uint32)[0] >> 1
    assert plan_seed(5, 2) == int(expected)


def test_a_bank_plan_is_the_plan_of_its_scene_and_seed(bank):
    entry = bank.entries[1]
    again = plan_scene(entry.scene, seed=entry.seed)
    assert np.array_equal(again.states, entry.plan.states) and again.phases == entry.plan.phases


@pytest.mark.slow
def test_the_same_seed_gives_the_same_bank_on_two_workers(bank, tmp_path):
    other = make_bank("push", 3, seed=5, workers=2)
    assert other.workers == 2
    a, b = bank.arrays(), other.arrays()
    for key in ("states", "offsets"):
        assert np.array_equal(a[key], b[key])
    ma, mb = json.loads(str(a["bank"])), json.loads(str(b["bank"]))
    for ea, eb in zip(ma["entries"], mb["entries"]):
        assert (ea["scene"], ea["seed"], ea["length"], ea["plan"]["phases"]) == (
            eb["scene"],
            eb["seed"],
            eb["length"],
            eb["plan"]["phases"],
        )
    assert make_bank("push", 1, seed=6, workers=1).entries[0].scene != bank.entries[0].scene


def test_a_saved_bank_loads_back_exactly(bank, bank_file):
    assert is_bank_file(bank_file)
    loaded = PlanBank.load(bank_file)
    assert (loaded.task, loaded.seed, loaded.family, len(loaded)) == ("push", 5, bank.family, 3)
    for a, b in zip(bank.entries, loaded.entries):
        assert (a.index, a.scene, a.seed, a.status, a.reason) == (
            b.index,
            b.scene,
            b.seed,
            b.status,
            b.reason,
        )
        assert np.array_equal(a.plan.states, b.plan.states) and a.plan.states.dtype == b.plan.states.dtype
        assert a.plan.metadata() == b.plan.metadata()
    assert loaded.summary_lines() == bank.summary_lines()
    with np.load(bank_file, allow_pickle=False) as z:
        assert z["offsets"].tolist() == [0, *np.cumsum([len(p) for p in bank.plans]).tolist()]


def test_a_configuration_the_planner_refuses_is_recorded_and_the_others_planned(tmp_path):
    good = sample_scenes("push", 2, seed=0)
    done = []
    bank = make_bank(
        "push", seed=0, workers=1, scenes=[good[0], _unplannable_push_scene(), good[1]],
        progress=lambda d, n, e: done.append((d, n, e.index, e.status)),
    )  # fmt: skip
    assert done == [(1, 3, 0, "ok"), (2, 3, 1, "failed"), (3, 3, 2, "ok")]
    (failure,) = bank.failures
    assert failure.index == 1 and failure.plan is None and "no feasible push sequence" in failure.reason
    assert "\n" not in failure.reason and len(bank.plans) == 2 and bank.family is None
    lines = bank.summary_lines()
    assert "2 planned, 1 failed" in lines[0] and lines[-1].startswith(
        "failures: 1 x no feasible push sequence"
    )
    loaded = PlanBank.load(bank.save(tmp_path / "b.npz"))
    assert [e.status for e in loaded.entries] == ["ok", "failed", "ok"]
    assert loaded.failures[0].reason == failure.reason and loaded.failures[0].scene == failure.scene


def test_a_bank_without_a_plan_saves_and_loads(tmp_path):
    bank = make_bank("push", seed=0, workers=1, scenes=[_unplannable_push_scene()])
    loaded = PlanBank.load(bank.save(tmp_path / "none.npz"))
    assert loaded.plans == [] and len(loaded.failures) == 1 and loaded.failures[0].seed == plan_seed(0, 0)
    assert "0 planned, 1 failed" in loaded.summary_lines()[0]


def test_a_panda_bank_keeps_its_joint_trajectories(tmp_path):
    bank = make_bank("panda-pick-place", 1, seed=0, workers=1)
    loaded = PlanBank.load(bank.save(tmp_path / "panda.npz"))
    a, b = bank.plans[0], loaded.plans[0]
    assert np.array_equal(a.joint_velocities, b.joint_velocities) and a.joint_trajectory == b.joint_trajectory


def test_bad_requests_are_one_line_errors():
    with pytest.raises(ConfigError, match="workers: expected an integer >= 1"):
        make_bank("push", 1, workers=0)
    with pytest.raises(ConfigError, match="unknown task 'stack'"):
        make_bank("stack", 1)
    with pytest.raises(ConfigError, match="seed: expected an integer >= 0, got -1"):
        make_bank("push", 1, seed=-1)
    with pytest.raises(ConfigError, match="scene 0 is of task 'push'"):
        make_bank("pick-place", scenes=sample_scenes("push", 1, seed=0))


def _one_line_error(capsys, path) -> str:
    code, out, err = fvrs_in_process(capsys, "plan-check", str(path))
    assert code == 2, (out, err)
    assert err.count("\n") == 1 and err.startswith("fvrs plan-check: error: ") and "Traceback" not in err
    return err


def _truncate(src, dst):
    dst.write_bytes(src.read_bytes()[: src.stat().st_size // 2])
    return dst


def _set(key, value):
    return lambda m: m.update({key: value})


def _entry(i, key, value):
    return lambda m: m["entries"][i].update({key: value})


def _rows(a):
    a["states"] = a["states"][:-1]
    a["offsets"][-1] -= 1


def _jump(a):
    a["states"][5, 0] += 1.0  # a step of more than 0.1


MALFORMED = {
    "truncated": (lambda src, dst: _truncate(src, dst), "unreadable plan bank"),
    "no offsets": (lambda s, d: _rewrite(s, d, drop=("offsets",)), "lacks the array\\(s\\) offsets"),
    "newer version": (
        lambda s, d: _rewrite(s, d, meta=_set("version", BANK_VERSION + 1)),
        f"bank format version {BANK_VERSION + 1} is newer than this fvrs reads",
    ),
    "no version": (
        lambda s, d: _rewrite(s, d, meta=_set("version", None)),
        "version must be a positive integer",
    ),
    "another format": (
        lambda s, d: _rewrite(s, d, meta=_set("format", "x")),
        "not a plan bank \\(format 'x'",
    ),
    "entries missing": (
        lambda s, d: _rewrite(s, d, meta=_set("configs", 4)),
        "says 4 configurations but lists 3",
    ),
    "rows missing": (lambda s, d: _rewrite(s, d, arrays=_rows), "configuration 2: field length: expected"),
    "wrong seed": (
        lambda s, d: _rewrite(s, d, meta=_entry(1, "seed", 3)),
        "configuration 1: the plan's seed .* is not the configuration's 3",
    ),
    "bad status": (
        lambda s, d: _rewrite(s, d, meta=_entry(0, "status", "?")),
        "field status: expected ok or failed",
    ),
    "bad plan": (lambda s, d: _rewrite(s, d, arrays=_jump), "configuration 0: end-effector step 4->5 moves"),
    "json": (
        lambda s, d: _rewrite(s, d, arrays=lambda a: a.update(bank=np.array("{"))),
        "metadata is not valid JSON",
    ),
}


@pytest.mark.parametrize("case", list(MALFORMED))
def test_a_malformed_bank_is_a_one_line_error(case, bank_file, tmp_path):
    make, message = MALFORMED[case]
    path = make(bank_file, tmp_path / "bad.npz")
    with pytest.raises(BankError, match=message):
        PlanBank.load(path)


@pytest.mark.parametrize("case", ["truncated", "no offsets", "newer version"])
def test_plan_check_names_a_malformed_bank_in_one_line(case, bank_file, tmp_path, capsys):
    make, message = MALFORMED[case]
    err = _one_line_error(capsys, make(bank_file, tmp_path / "bad.npz"))
    assert "bad.npz" in err and (message.split("\\")[0] in err)


def test_plan_check_summarises_a_bank(bank_file, capsys):
    code, out, err = fvrs_in_process(capsys, "plan-check", str(bank_file))
    assert code == 0 and not err
    assert out.startswith(f"{bank_file}: valid plan bank (3 plans)")
    assert "3 planned, 0 failed" in out and "plan lengths L = " in out
    code, _, err = fvrs_in_process(capsys, "plan-check", str(bank_file), "--replay")
    assert code == 2 and err.count("\n") == 1 and "is a plan bank" in err


def test_plan_check_executes_a_bank_s_plans_in_the_noisy_env(bank_file, capsys):
    from planning.execution import execute_plans

    code, out, err = fvrs_in_process(capsys, "plan-check", str(bank_file), "--execute", "closed", "--seed", "2",
                                     "--episodes", "2")  # fmt: skip
    assert code == 0, err
    expected = execute_plans(bank_file, "closed", seed=2, episodes_per_config=2)
    assert f"closed loop: 6 episode(s), success at the end {expected.success_rate:.2f}" in out
    assert f"d_a {expected.d_a:.3f} m is" in out and "the paper's success criterion" in out
    code, _, err = fvrs_in_process(capsys, "plan-check", str(bank_file), "--episodes", "2")
    assert code == 2 and err.count("\n") == 1 and "--execute, which is not given" in err
    code, out, err = fvrs_in_process(
        capsys, "plan-check", str(bank_file), "--execute", "open", "--noise", "0"
    )
    assert code == 0, err
    quiet = execute_plans(bank_file, "open", noise_p=0.0)
    assert f"success at the end {quiet.success_rate:.2f}" in out and quiet.noisy_steps == [0, 0, 0]
    code, _, err = fvrs_in_process(capsys, "plan-check", str(bank_file), "--execute", "open", "--noise", "2")
    assert code == 2 and err.count("\n") == 1 and "noise_p" in err


def test_fvrs_plan_bank_writes_the_bank_and_prints_its_summary(tmp_path, capsys):
    out_file = tmp_path / "sub" / "bank.npz"
    code, out, err = fvrs_in_process(
        capsys,
        "plan-bank",
        "pick-place",
        "--configs",
        "2",
        "--seed",
        "4",
        "-o",
        str(out_file),
        "--workers",
        "1",
    )
    assert code == 0, err
    lines = out.splitlines()
    assert "2 planned, 0 failed" in lines[0] and "median" in lines[0] and lines[-1] == f"wrote {out_file}"
    bank = PlanBank.load(out_file)
    assert [e.scene for e in bank.entries] == sample_scenes("pick-place", 2, seed=4)
    assert temporary_files(out_file.parent) == []


def test_fvrs_plan_bank_noise_sets_every_scene_s_noise_and_leaves_the_plans_alone(tmp_path, capsys):
    out_file = tmp_path / "noisy.npz"
    code, _, err = fvrs_in_process(capsys, "plan-bank", "push", "--configs", "2", "--seed", "4", "--noise", "0.3",
                                   "-o", str(out_file), "--workers", "1")  # fmt: skip
    assert code == 0, err
    noisy, quiet = PlanBank.load(out_file), make_bank("push", 2, seed=4, workers=1)
    assert [p.scene.noise_p for p in noisy.plans] == [0.3, 0.3] and quiet.plans[0].scene.noise_p == 0.1
    for a, b in zip(noisy.plans, quiet.plans, strict=True):
        np.testing.assert_array_equal(a.states, b.states)  # the plans are noise-free either way
    code, _, err = fvrs_in_process(capsys, "plan-bank", "push", "--configs", "1", "--noise", "1.5",
                                   "-o", str(tmp_path / "bad.npz"))  # fmt: skip
    assert code == 2 and err.count("\n") == 1 and "noise: expected a probability in [0, 1], got 1.5" in err
    assert not (tmp_path / "bad.npz").exists()


def test_fvrs_plan_bank_leaves_no_file_when_it_cannot_write(tmp_path, capsys, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    code, _, err = fvrs_in_process(
        capsys, "plan-bank", "push", "--configs", "1", "-o", str(blocker / "b.npz")
    )
    assert code == 2 and err.count("\n") == 1 and "is not a directory" in err

    def disk_full(f, **arrays):
        f.write(b"PK\x03\x04 half an archive")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(np, "savez_compressed", disk_full)
    out_file = tmp_path / "bank.npz"
    code, out, err = fvrs_in_process(
        capsys, "plan-bank", "push", "--configs", "1", "-o", str(out_file), "--workers", "1"
    )
    assert code == 2 and err.count("\n") == 1 and "No space left on device" in err, err
    assert not out_file.exists() and temporary_files(tmp_path) == [] and "wrote" not in out


def test_a_plan_file_is_no_bank_and_a_bank_no_plan_file(bank_file, tmp_path, capsys):
    plan_file = PlanBank.load(bank_file).plans[0].save(tmp_path / "plan.npz")
    assert not is_bank_file(plan_file) and not is_bank_file(tmp_path / "missing.npz")
    with pytest.raises(BankError, match="lacks the array\\(s\\) bank, offsets"):
        PlanBank.load(plan_file)
    with zipfile.ZipFile(bank_file) as z:
        assert z.namelist()[0] == "bank.npy"
    code, out, _ = fvrs_in_process(capsys, "plan-check", str(plan_file))
    assert code == 0 and "valid plan" in out and "valid plan bank" not in out
