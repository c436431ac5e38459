# SF-SAC with GPI over one actor and one ψ network per task (`cpesfa train --algo sf-sac-gpi`), keyed by
# env id. Plain YAML: nothing is eval'd. The algorithm fixes policy_kwargs.repr_dim to 0.
#
# The peer keeps everything else equal to sf-sac.yml and cpesfa-sac.yml, so the values are the paper's Table 2
# (gamma, learning_rate, batch_size, actor MLP([64, 64]) as net_arch.pi, SF network MLP([256, 256]) as
# net_arch.qf); Table 4 (the SF baseline: same critic size, learning rate, batch and gamma) agrees.
# Everything else is SB3 SAC's default.
#
# steps_per_task, eval_freq and eval_episodes are NOT from the paper: the same starting values as
# cpesfa-sac.yml (Reacher: read off a measured learning curve; Point Maze: the least budget that
# learned task 1 in a measured curve; see there and docs/benchmarks.md), so the runs compare step for step.

cpesfa/Reacher-v0:
  gamma: 0.95
  learning_rate: 0.001
  batch_size: 128
  policy_kwargs:
    net_arch:
      pi: [64, 64]
      qf: [256, 256]
  # Not from the paper, see above.
  steps_per_task: 5000  # measured learning curve, see docs/benchmarks.md
  eval_freq: 1000
  eval_episodes: 5

cpesfa/PointMaze-v0:
  gamma: 0.99
  learning_rate: 0.001
  batch_size: 128
  policy_kwargs:
    net_arch:
      pi: [64, 64]
      qf: [256, 256]
  # Not from the paper, see above.
  steps_per_task: 20000
  eval_freq: 2000
  eval_episodes: 5
