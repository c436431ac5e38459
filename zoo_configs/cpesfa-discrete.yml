# CPeSFA-Discrete (`cpesfa train --algo cpesfa-discrete`), keyed by env id. Plain YAML: nothing is eval'd.
#
# From the paper's Table 2: gamma, learning_rate, batch_size, the actor MLP([64, 64]) (net_arch.pi), the
# CPeSFA network MLP([256, 256]) (net_arch.qf), repr_dim and the OPR encoder MLP([32, 32]).
# target_entropy_ratio is not in the paper: 0.98 (Christodoulou 2019) on Reacher; 0.3 on Grid World,
# where the 0.98 default reached a return of 1 (of 14) in 30k steps of task 1 while 0.3 reached 12 by
# 6k steps (one seed, measured while writing the algorithm).
# steps_per_task / eval_freq / eval_episodes are not from the paper: steps_per_task is read off measured
# learning curves of task 1 (docs/benchmarks.md).

cpesfa/ReacherDiscrete-v0:
  gamma: 0.95
  learning_rate: 0.001
  batch_size: 128
  target_entropy_ratio: 0.98
  policy_kwargs:
    net_arch:
      pi: [64, 64]
      qf: [256, 256]
    repr_dim: 16
    encoder_arch: [32, 32]
  steps_per_task: 5000  # measured learning curve, see docs/benchmarks.md
  eval_freq: 1000
  eval_episodes: 5

cpesfa/GridWorld-v0:
  gamma: 0.9
  learning_rate: 0.001
  batch_size: 128
  target_entropy_ratio: 0.3
  policy_kwargs:
    net_arch:
      pi: [64, 64]
      qf: [256, 256]
    repr_dim: 48
    encoder_arch: [32, 32]
  steps_per_task: 30000
  eval_freq: 3000
  eval_episodes: 1  # the env and the deterministic policy are deterministic: one episode says it all
