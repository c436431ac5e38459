# CPeSFA-Discrete (`cpesfa train --algo cpesfa_discrete`): hyperparameters keyed by env id, in
# rl-baselines3-zoo's format (`python -m sb3_cpesfa.zoo train --algo cpesfa_discrete` reads it as it is).
# Plain YAML: nothing is eval'd.
#
# An entry lists only what is specific to its env, each value with its reason; everything else is
# CPeSFADiscreteSAC's default (the package's recommended settings). An env this file does not name trains
# with the hyperparameters its env record gives this algorithm, else with the defaults.
# n_timesteps, policy and callback are rl_zoo3's: the callback trains the env's task table in sequence.
# The run settings of `cpesfa train` (steps_per_task, eval_freq, eval_episodes) are in the env records.

cpesfa/ReacherDiscrete-v0:
  n_timesteps: 45000  # tasks 1-9 x steps_per_task 5000 (the env record)
  policy: MlpPolicy
  callback: sb3_cpesfa.zoo.TaskSchedule  # tasks 1-9 of the env's table in sequence
  gamma: 0.95  # the paper's Table 2 for Reacher (50-step episodes)
  # The networks' sizes, stated in full so that a partial override (-params policy_kwargs:{...}) keeps the rest
  policy_kwargs:
    net_arch:
      pi: [64, 64]
      qf: [256, 256]
    repr_dim: 16
    encoder_arch: [32, 32]

cpesfa/GridWorld-v0:
  n_timesteps: 270000  # tasks 1-9 x steps_per_task 30000 (the env record)
  policy: MlpPolicy
  callback: sb3_cpesfa.zoo.TaskSchedule  # tasks 1-9 of the env's table in sequence
  gamma: 0.9  # the paper's Table 2 for Grid World
  # All 5 runs found the goal by task 2 (0.3: one run of 3 never did; the default 0.98: a return of 1 of 14 in task 1)
  target_entropy_ratio: 0.7  # docs/benchmarks.md, "Grid World at 10000 steps per task"
  # The networks' sizes, stated in full so that a partial override (-params policy_kwargs:{...}) keeps the rest
  policy_kwargs:
    net_arch:
      pi: [64, 64]
      qf: [256, 256]
    repr_dim: 48  # the paper's Table 2 for this env
    encoder_arch: [32, 32]

cpesfa/PointMazeDiscrete-v0:
  n_timesteps: 180000  # tasks 1-9 x steps_per_task 20000 (the env record)
  policy: MlpPolicy
  callback: sb3_cpesfa.zoo.TaskSchedule  # tasks 1-9 of the env's table in sequence
  gamma: 0.99  # the paper's Table 2 for Point Maze
  target_entropy_ratio: 0.7  # Grid World's value and reason: the goal must be found by the policy's entropy
  # The networks' sizes, stated in full so that a partial override (-params policy_kwargs:{...}) keeps the rest
  policy_kwargs:
    net_arch:
      pi: [64, 64]
      qf: [256, 256]
    repr_dim: 32  # the paper's Table 2 for Point Maze
    encoder_arch: [32, 32]
