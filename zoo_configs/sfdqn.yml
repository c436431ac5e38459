# SF-DQN with GPI (`cpesfa train --algo sfdqn`), keyed by env id. Plain YAML: nothing is eval'd.
#
# From the paper's Table 4 (SF's hyperparameters): gamma, learning_rate, batch_size and the critic
# MLP([256, 256]) (net_arch). The DQN exploration/target settings are not in the paper: starting values
# that learned task 1 in sanity runs (Grid World: 12 of 14 by 15k steps). exploration_fraction is a
# fraction of the whole schedule (DQN's epsilon decays once per learn()): about a third of task 1.
# steps_per_task / eval_freq / eval_episodes are not from the paper: steps_per_task is read off measured
# learning curves of task 1 (docs/benchmarks.md), the same budget as cpesfa-discrete per env.

cpesfa/ReacherDiscrete-v0:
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
  steps_per_task: 5000  # measured learning curve, see docs/benchmarks.md
  eval_freq: 1000
  eval_episodes: 5

cpesfa/GridWorld-v0:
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
  steps_per_task: 30000
  eval_freq: 3000
  eval_episodes: 1
