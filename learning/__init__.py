"""fvrs.learning: DDPG and PPO agents, the paper's evaluation protocol, experiments and reports.

- :mod:`learning.ddpg` (:class:`DDPG`, :class:`DDPGConfig`), :mod:`learning.ppo` (:class:`PPO`, :class:`PPOConfig`);
- :mod:`learning.training`: one agent's resumable training loop (:func:`train_agent`, :class:`TrainConfig`);
- :mod:`learning.evaluation`: test episodes, d_a and consistent success (:class:`EvalConfig`);
- :mod:`learning.experiment`: A agents per strategy on a process pool or Ray (:func:`run_experiment`,
  :class:`ExperimentConfig`); :mod:`learning.executors`; :mod:`learning.rundir` (run-directory layout);
- :mod:`learning.results` (ranking, top quartile) and :mod:`learning.report` (figures and Markdown).
"""
