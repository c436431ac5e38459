# SAC (`cpesfa train --algo sac`): SB3 SAC as is, keyed by env id. Its replay buffer keeps the rewards
# of the task each transition was collected on, so after a task switch it learns from stale rewards:
# the naive baseline. Plain YAML: nothing is eval'd.
#
# The paper lists no hyperparameters for its SAC baseline; these are the values it uses for CPeSFA-SAC
# (Table 2: gamma, learning_rate, batch_size, actor MLP([64, 64]) as net_arch.pi, critic MLP([256, 256])
# as net_arch.qf), so the comparison changes only the critic. Everything else is SB3 SAC's default.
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
