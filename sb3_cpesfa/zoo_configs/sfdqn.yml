# SF-DQN with GPI (`cpesfa train --algo sfdqn`): hyperparameters keyed by env id, in rl-baselines3-zoo's
# format (`python -m sb3_cpesfa.zoo train --algo sfdqn` reads it as it is). Plain YAML: nothing is eval'd.
#
# An entry lists only what is specific to its env, each value with its reason; everything else is SFDQN's
# default (the package's recommended settings). An env this file does not name trains with the
# hyperparameters its env record gives this algorithm, else with the defaults.
# n_timesteps, policy and callback are rl_zoo3's: the callback trains the env's task table in sequence.
# The run settings of `cpesfa train` (steps_per_task, eval_freq, eval_episodes) are in the env records.

cpesfa/ReacherDiscrete-v0:
  n_timesteps: 45000  # tasks 1-9 x steps_per_task 5000 (the env record)
  policy: MlpPolicy
  callback: sb3_cpesfa.zoo.TaskSchedule  # tasks 1-9 of the env's table in sequence
  gamma: 0.95  # the paper's Table 4 (SF's hyperparameters) for Reacher
  # Not in the paper: DQN settings that learned task 1 in sanity runs (45-47 of 50; docs/benchmarks.md)
  train_freq: 1  # a gradient step per env step (DQN's default: 4)
  learning_starts: 500  # (DQN's default: 100)
  target_update_interval: 500  # (DQN's default: 10000)
  # 3% of the schedule's steps (1350 of 45000), from every task's first step (exploration_restart)
  exploration_fraction: 0.03
  # The networks' sizes, stated in full so that a partial override (-params policy_kwargs:{...}) keeps the rest
  policy_kwargs:
    net_arch: [256, 256]

cpesfa/GridWorld-v0:
  n_timesteps: 270000  # tasks 1-9 x steps_per_task 30000 (the env record)
  policy: MlpPolicy
  callback: sb3_cpesfa.zoo.TaskSchedule  # tasks 1-9 of the env's table in sequence
  gamma: 0.9  # the paper's Table 4 (SF's hyperparameters) for Grid World
  # Not in the paper: DQN settings that learned task 1 in sanity runs (12 of 14 by 15k steps)
  train_freq: 1  # a gradient step per env step (DQN's default: 4)
  learning_starts: 500  # (DQN's default: 100)
  target_update_interval: 500  # (DQN's default: 10000)
  # 3% of the schedule's steps (8100 of 270000), from every task's first step (exploration_restart)
  exploration_fraction: 0.03
  # The networks' sizes, stated in full so that a partial override (-params policy_kwargs:{...}) keeps the rest
  policy_kwargs:
    net_arch: [256, 256]

cpesfa/PointMazeDiscrete-v0:
  n_timesteps: 180000  # tasks 1-9 x steps_per_task 20000 (the env record)
  policy: MlpPolicy
  callback: sb3_cpesfa.zoo.TaskSchedule  # tasks 1-9 of the env's table in sequence
  gamma: 0.99  # the paper's Table 4 (SF's hyperparameters) for Point Maze
  # Not in the paper: the DQN settings of the other envs (this env has no sanity runs of its own)
  train_freq: 1  # a gradient step per env step (DQN's default: 4)
  learning_starts: 500  # (DQN's default: 100)
  target_update_interval: 500  # (DQN's default: 10000)
  # 3% of the schedule's steps (5400 of 180000), from every task's first step (exploration_restart)
  exploration_fraction: 0.03
  # The networks' sizes, stated in full so that a partial override (-params policy_kwargs:{...}) keeps the rest
  policy_kwargs:
    net_arch: [256, 256]
