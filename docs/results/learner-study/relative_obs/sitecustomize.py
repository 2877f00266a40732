"""Run U of the learner study (not part of the package): DDPG sees [obs | ee - object].

With this directory on PYTHONPATH and FVRS_RELOBS=1, every Python process (fvrs's spawned
workers included) patches learning.ddpg.DDPG so that its networks and replay buffer see the
push state with the end effector's position relative to the box appended (13 numbers instead
of 10); the env, the plan and the shaped reward are unchanged. How run U was made:

    FVRS_RELOBS=1 PYTHONPATH=docs/results/learner-study/relative_obs fvrs train --plan push-paper.npz \
        --strategies fv --agents 4 --rollouts 300 --eval-every 20 --workers 1 --seed 100
"""

import os

if os.environ.get("FVRS_RELOBS"):
    import numpy as np

    import learning.ddpg as _d

    _D = _d.DDPG

    def _aug(o):
        o = np.asarray(o, dtype=np.float32)
        return np.concatenate([o, o[..., 0:3] - o[..., 3:6]], axis=-1)

    _init, _act, _store = _D.__init__, _D.act, _D.store

    def __init__(self, obs_dim, *a, **k):
        _init(self, obs_dim + 3, *a, **k)

    def act(self, obs):
        return _act(self, _aug(obs))

    def store(self, obs, actions, returns, next_obs, discount):
        return _store(self, _aug(obs), actions, returns, _aug(next_obs), discount)

    _D.__init__, _D.act, _D.store = __init__, act, store
