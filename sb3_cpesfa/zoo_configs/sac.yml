# SAC (`cpesfa train --algo sac`): SB3 SAC as it is, the naive baseline (its replay buffer keeps the
# rewards of the task each transition was collected on, so after a task switch it learns from stale
# rewards). Hyperparameters keyed by env id, in rl-baselines3-zoo's format (rl_zoo3's own `sac` reads it
# on the package's envs, as it is). Plain YAML: nothing is eval'd.
#
# An entry lists only what is specific to its env, each value with its reason; everything else is the
# algorithm's default. For `cpesfa train` that is SB3 SAC's with the paper's Table 2 learning rate 1e-3,
# batch 128 and network sizes (the values it gives CPeSFA-SAC; it lists none for its SAC baseline), so
# that the comparison changes only the critic; rl_zoo3 knows only SB3 SAC's own defaults, so an entry
# also states the Table 2 values it trains with. An env this file does not name trains with the
# hyperparameters its env record gives this algorithm, else with the defaults of `cpesfa train`.
# n_timesteps, policy and callback are rl_zoo3's: the callback trains the env's task table in sequence.
# The run settings of `cpesfa train` (steps_per_task, eval_freq, eval_episodes) are in the env records.

cpesfa/Reacher-v0:
  n_timesteps: 45000  # tasks 1-9 x steps_per_task 5000 (the env record)
  policy: MlpPolicy
  callback: sb3_cpesfa.zoo.TaskSchedule  # tasks 1-9 of the env's table in sequence
  gamma: 0.95  # the paper's Table 2 for Reacher (50-step episodes)
  # SB3's SAC defaults, not Table 2's 1e-3 and 128: those collapse in long runs (docs/benchmarks.md, "Stability on Reacher at the shipped settings")
  learning_rate: 0.0003
  batch_size: 256
  # Not SB3's -dim(A) = -2, where the policy turns nearly deterministic and long runs collapse
  target_entropy: 0  # docs/benchmarks.md, "Stability on Reacher at the shipped settings"
  # The networks' sizes, stated in full so that a partial override (-params policy_kwargs:{...}) keeps the rest
  policy_kwargs:
    net_arch:
      pi: [64, 64]
      qf: [256, 256]
    # Three Q heads, the minimum over them in the targets: SAC's Q has no clip like clip_psi_targets
    n_critics: 3

cpesfa/PointMaze-v0:
  n_timesteps: 180000  # tasks 1-9 x steps_per_task 20000 (the env record)
  policy: MlpPolicy
  callback: sb3_cpesfa.zoo.TaskSchedule  # tasks 1-9 of the env's table in sequence
  learning_rate: 0.001  # the paper's Table 2 for Point Maze
  batch_size: 128  # the paper's Table 2 for Point Maze
  # Correlated actions: independent ones barely move the ball; sigma 0.5 reached the goal more often than 0.3
  noise_type: ornstein-uhlenbeck  # docs/benchmarks.md, "Point Maze: what it takes"
  noise_std: 0.5
  n_steps: 10  # one-step TD targets do not carry the goal's reward back along the maze within the budget
  # The networks' sizes, stated in full so that a partial override (-params policy_kwargs:{...}) keeps the rest
  policy_kwargs:
    net_arch:
      pi: [64, 64]
      qf: [256, 256]
