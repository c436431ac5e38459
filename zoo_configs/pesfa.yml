# PeSFA (`cpesfa train --algo pesfa`), keyed by env id. Plain YAML: nothing is eval'd.
#
# From the paper's Table 3 (PeSFA's hyperparameters): gamma, learning_rate, batch_size, the PeSFA network
# MLP([256, 256]) (net_arch), the policy representation dim (repr_dim), the SPR encoder MLP([64, 64]) and
# decoder MLP([128, 128]). DQN exploration/target settings as for sfdqn (not in the paper).
# steps_per_task / eval_freq / eval_episodes are not from the paper: steps_per_task is read off measured
# learning curves of task 1 (docs/benchmarks.md), the same budget as cpesfa-discrete per env.

cpesfa/ReacherDiscrete-v0:
  gamma: 0.95
  learning_rate: 0.001
  batch_size: 128
  policy_kwargs:
    net_arch: [256, 256]
    repr_dim: 32
    encoder_arch: [64, 64]
    decoder_arch: [128, 128]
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
    repr_dim: 32
    encoder_arch: [64, 64]
    decoder_arch: [128, 128]
  train_freq: 1
  learning_starts: 500
  target_update_interval: 500
  exploration_fraction: 0.03
  exploration_final_eps: 0.05
  steps_per_task: 30000
  eval_freq: 3000
  eval_episodes: 1
