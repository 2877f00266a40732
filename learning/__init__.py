"""fvrs.learning: DDPG and PPO agents, the paper's evaluation protocol, experiments and reports.

- :mod:`learning.ddpg` (:class:`DDPG`), its hyper-parameters :mod:`learning.ddpg_config` (:class:`DDPGConfig`),
  its networks and hand-written gradient passes :mod:`learning.networks`, its heads :mod:`learning.heads`
  (:class:`HeadsDDPG`); :mod:`learning.ppo` (:class:`PPO`, :class:`PPOConfig`);
- :mod:`learning.her`: the strategy ``her``, DDPG with Hindsight Experience Replay (:class:`HindsightDDPG`);
- :mod:`learning.training`: one agent's resumable training loop (:func:`train_agent`, :class:`TrainConfig`);
- :mod:`learning.evaluation`: test episodes, d_a and consistent success (:class:`EvalConfig`);
- :mod:`learning.experiment`: A agents per strategy on a process pool or Ray (:func:`run_experiment`);
  its parts, one job each: :mod:`learning.experiment_config` (:class:`ExperimentConfig`, reading a run's
  ``config.json``), :mod:`learning.strategies` (``fv``, ``pb[K=50]``, ``her`` strings),
  :mod:`learning.algorithms` (DDPG or PPO from the config), :mod:`learning.agent_task` (train one agent),
  :mod:`learning.executors` (process pool, Ray), :mod:`learning.progress` (progress from the run's files),
  :mod:`learning.run_setup` (create or resume a run directory), :mod:`learning.rundir` (run-directory layout);
- :mod:`learning.policy`: a trained agent's policy from its checkpoint;
- :mod:`learning.results` (ranking, top quartile) and :mod:`learning.report` (figures and Markdown).
"""
