"""fvrs.learning: agents, the paper's evaluation protocol, runs of many agents, and their reports.

Four subpackages, one job each:

- :mod:`learning.agents`: the algorithms. :mod:`~learning.agents.ddpg` (:class:`DDPG`) with its
  hyper-parameters :mod:`~learning.agents.ddpg_config` (:class:`DDPGConfig`), networks and
  hand-written gradient passes :mod:`~learning.agents.networks`, heads :mod:`~learning.agents.heads`,
  Hindsight Experience Replay :mod:`~learning.agents.her`, replay :mod:`~learning.agents.buffers`;
  :mod:`~learning.agents.ppo`; :mod:`~learning.agents.algorithms` (DDPG or PPO from a config);
  :mod:`~learning.runs.policy` (a trained agent's policy from its checkpoint);
  :mod:`~learning.runs.peers` (Stable-Baselines3 agents under fvrs's protocol). They import
  nothing from ``sim``: task knowledge arrives as arguments.
- :mod:`learning.runs`: training and running. :mod:`~learning.runs.training` (one agent's resumable
  loop, :class:`TrainConfig`), :mod:`~learning.runs.evaluation` (test episodes, d_a, consistent
  success), :mod:`~learning.runs.experiment` (:func:`run_experiment`: A agents per strategy) with
  :mod:`~learning.runs.experiment_config`, :mod:`~learning.runs.strategies`,
  :mod:`~learning.runs.agent_task`, :mod:`~learning.runs.executors` (process pool, Ray),
  :mod:`~learning.runs.progress`, :mod:`~learning.runs.run_setup`, :mod:`~learning.runs.rundir`,
  :mod:`~learning.runs.checkpoint`, :mod:`~learning.runs.provenance`, :mod:`~learning.runs.resources`.
- :mod:`learning.reports`: ranking and top quartile (:mod:`~learning.reports.results`), figures and
  Markdown (:mod:`~learning.reports.report`), the peer comparison's (:mod:`~learning.reports.peers`).
- :mod:`learning.config`: config files (:mod:`~learning.config.files`) and the checks every
  configuration field runs through (:mod:`~learning.config.validation`).
"""
