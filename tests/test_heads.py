"""Bootstrapped DDPG (``--ddpg.heads K``): heads share one buffer, explore one per rollout, test the best."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from cli_helpers import TINY_TRAIN_ARGS, fvrs_in_process
from learning_helpers import short_push_plan
from point_env import PointReachEnv, train_and_act, train_point_reaching

from learning.agents.ddpg import DDPG
from learning.agents.ddpg_config import DDPGConfig
from learning.agents.heads import HeadsDDPG
from learning.agents.her import HindsightDDPG
from learning.runs import rundir
from learning.runs.agent_task import make_goal_env
from learning.runs.training import collect_rollout

torch.set_num_threads(1)


def _heads(seed: int = 0, heads: int = 3, **kw) -> HeadsDDPG:
    torch.manual_seed(seed)
    cfg = DDPGConfig(heads=heads, **{"learning_starts": 10, "batch_size": 16, **kw})
    return HeadsDDPG(3, 3, 0.1, cfg, rng=np.random.default_rng(seed))


def test_heads_share_one_buffer_and_each_head_learns_from_every_rollout():
    a = _heads(7)
    torch.manual_seed(7)
    single = DDPG(3, 3, 0.1, DDPGConfig(learning_starts=10, batch_size=16))
    # Head 0 is built first: a single-head agent of the same seed has its initial weights.
    for p, q in zip(a.heads[0].actor.parameters(), single.actor.parameters(), strict=True):
        assert torch.equal(p, q)
    assert not torch.equal(a.heads[0].actor.net.layers[0].weight, a.heads[1].actor.net.layers[0].weight)
    with pytest.raises(ValueError, match="one actor-critic; heads=2 is learning.agents.heads.HeadsDDPG"):
        DDPG(3, 3, 0.1, DDPGConfig(heads=2))
    before = [[p.clone() for p in h.actor.parameters()] for h in a.heads]
    env = PointReachEnv()
    env.reset(seed=0)
    train_and_act(a, env, 4)
    assert all(h.buffer is a.buffer for h in a.heads) and len(a.buffer) == 60
    steps = [h.gradient_steps for h in a.heads]
    assert steps[0] > 0 and len(set(steps)) == 1 and a.gradient_steps == 3 * steps[0]
    for h, b in zip(a.heads, before, strict=True):
        assert not all(torch.equal(p, q) for p, q in zip(h.actor.parameters(), b, strict=True))


def test_each_rollout_explores_with_one_head_and_the_tests_use_the_highest_valued_head():
    a = _heads(1, epsilon=0.0)
    env = PointReachEnv()
    env.reset(seed=0)
    explorers = []
    for _ in range(30):
        o = np.array([0.05, -0.1, 0.2], np.float32)
        # epsilon 0: the exploring head's own action
        np.testing.assert_array_equal(a.explore(o), a.heads[a.explorer].act(o))
        explorer = a.explorer
        r = collect_rollout(env, a, 12)
        a.observe_rollout(r)
        stats = a.update(len(r["rewards"]))
        assert stats["explorer"] == explorer  # the head that explored the rollout, logged with it
        explorers.append(a.explorer)
        start = r["obs"][0]
        values = [h.value(start) for h in a.heads]
        assert a.tested == int(np.argmax(values)) and stats["head"] == a.tested
        np.testing.assert_array_equal(a.act(o), a.heads[a.tested].act(o))
    assert set(explorers) == {0, 1, 2}  # drawn uniformly per rollout


@pytest.mark.parametrize(
    "kw",
    [{}, {"buffer_epochs": 1.0}],
    ids=["uniform", "buffer-passes"],
)
def test_bootstrap_masks_keep_each_head_to_its_own_rows(kw):
    a = _heads(5, bootstrap_p=0.5, **kw)
    drawn: list[set[int]] = [set() for _ in a.heads]
    for h, seen in zip(a.heads, drawn, strict=True):
        step = h._gradient_step

        def record(idx, *args, _step=step, _seen=seen, **kwargs):
            _seen.update(int(i) for i in idx)
            return _step(idx, *args, **kwargs)

        h._gradient_step = record
    env = PointReachEnv()
    env.reset(seed=0)
    train_and_act(a, env, 5)
    n = len(a.buffer)
    masks = [h.sample_mask[:n] for h in a.heads]
    for m, seen in zip(masks, drawn, strict=True):
        assert 0.3 < m.mean() < 0.7  # each transition kept with probability 0.5
        assert seen and seen <= set(np.flatnonzero(m).tolist())  # only the head's own rows
    assert not np.array_equal(masks[0], masks[1]) and not np.array_equal(masks[1], masks[2])
    if "buffer_epochs" in kw:  # a pass covers exactly the head's rows
        assert drawn[0] == set(np.flatnonzero(masks[0]).tolist())


def test_bootstrap_masks_need_heads():
    from sim.errors import ConfigError

    with pytest.raises(ConfigError, match="bootstrap-p.*needs heads > 1"):
        DDPGConfig(bootstrap_p=0.5).validate()
    DDPGConfig(bootstrap_p=0.5, heads=2).validate()
    assert all(h.sample_mask is None for h in _heads(0).heads)  # p = 1: every head trains on every row


def test_heads_learn_point_reaching_to_consistent_success():
    result = train_point_reaching(_heads(0, heads=2, batch_size=256, learning_starts=256))
    assert result.rollouts_to_success is not None, [h.d_a for h in result.history]
    assert result.history[0].d_a > 0.3


def test_heads_with_her_store_each_rollout_relabelled_as_hindsight_ddpg_does():
    env = make_goal_env(short_push_plan().scene)
    obs_dim = int(env.observation_space.shape[0])
    cfg = DDPGConfig(heads=2, learning_starts=5)
    heads = HeadsDDPG(obs_dim, 3, 0.1, cfg, rng=np.random.default_rng(4), her=(env.columns, 2))
    single = HindsightDDPG(
        obs_dim, 3, 0.1, env.columns, 2, DDPGConfig(learning_starts=5), rng=np.random.default_rng(4)
    )
    env.reset(seed=0)
    rollout = collect_rollout(env, single, 6)
    heads.observe_rollout(rollout)
    single.observe_rollout(rollout)
    assert heads.rows_per_transition == 3 and len(heads.buffer) == 18
    assert heads.buffer.capacity == single.buffer.capacity and heads.config.learning_starts == 15
    np.testing.assert_array_equal(heads.buffer.data[:18], single.buffer.data[:18])
    env.close()


def test_fvrs_train_with_heads_resumes_with_every_strategy(tmp_path, capsys):
    plan = short_push_plan().save(tmp_path / "short.npz")
    out = tmp_path / "run"
    code, _, err = fvrs_in_process(
        capsys, "train", "--plan", str(plan), "--strategies", "fv,her", "--agents", "1", "--workers", "1",
        "--rollouts", "2", "--eval-every", "1", "--ddpg.heads", "2", "--out", str(out), "--no-progress",
        *TINY_TRAIN_ARGS,
    )  # fmt: skip
    assert code == 0, err
    assert json.loads((out / "config.json").read_text())["ddpg"]["heads"] == 2
    code, _, err = fvrs_in_process(
        capsys, "train", "--resume", "--out", str(out), "--rollouts", "4", "--no-progress"
    )
    assert code == 0, err
    for strategy in ("fv", "her"):
        adir = rundir.agent_dir(out, strategy, 0)
        assert rundir.read_json(adir / rundir.DONE)["rollouts"] == 4
        lines = [json.loads(x) for x in (adir / rundir.METRICS).read_text().splitlines()]
        assert [r["rollouts"] for r in lines if r["type"] == "rollout"] == [1, 2, 3, 4]
