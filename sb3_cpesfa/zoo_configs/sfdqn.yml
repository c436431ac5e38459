# SF-DQN with GPI (`cpesfa train --algo sfdqn`), keyed by env id. Plain YAML: nothing is eval'd.
#
# From the paper's Table 4 (SF's hyperparameters): gamma, learning_rate, batch_size and the critic
# MLP([256, 256]) (net_arch). The DQN exploration/target settings are not in the paper: starting values
# that learned task 1 in sanity runs (Grid World: 12 of 14 by 15k steps). exploration_fraction is a
# fraction of the whole schedule's steps; with exploration_restart (the default) epsilon decays over
# that many steps again from every task's first step (docs/algorithm.md).
# rl-baselines3-zoo hyperparameter file (`-conf`, or `python -m sb3_cpesfa.zoo train --algo sfdqn`):
# n_timesteps and policy as rl_zoo3 reads them; the callback trains the env's task table in sequence.
# The run settings (steps_per_task, eval_freq, eval_episodes) are in the env records (sb3_cpesfa.envs),
# not here. An env this file does not name trains with the hyperparameters its record gives this
# algorithm, else with the algorithm's defaults.

cpesfa/ReacherDiscrete-v0:
  n_timesteps: 45000  # tasks 1-9 x steps_per_task 5000 (the env record)
  policy: MlpPolicy
  callback: sb3_cpesfa.zoo.TaskSchedule  # tasks 1-9 of the env's table in sequence
  gamma: 0.95
  learning_rate: 0.001
  batch_size: 128
  policy_kwargs:
    net_arch: [256, 256]
  train_freq: 1
  learning_starts: 500
  target_update_interval: 500
  exploration_fraction: 0.03
  exploration_final_eps: 0.05

cpesfa/GridWorld-v0:
  n_timesteps: 270000  # tasks 1-9 x steps_per_task 30000 (the env record)
  policy: MlpPolicy
  callback: sb3_cpesfa.zoo.TaskSchedule  # tasks 1-9 of the env's table in sequence
  gamma: 0.9
  learning_rate: 0.001
  batch_size: 128
  policy_kwargs:
    net_arch: [256, 256]
  train_freq: 1
  learning_starts: 500
  target_update_interval: 500
  exploration_fraction: 0.03
  exploration_final_eps: 0.05
