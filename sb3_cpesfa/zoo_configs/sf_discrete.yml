# SF-Discrete (`cpesfa train --algo sf_discrete`): CPeSFA-Discrete without the policy representation
# (repr_dim 0), the ablation of what OPR adds to the discrete family. Hyperparameters keyed by env id, in
# rl-baselines3-zoo's format (`python -m sb3_cpesfa.zoo train --algo sf_discrete` reads it as it is).
# Plain YAML: nothing is eval'd.
#
# An entry lists only what is specific to its env, each value with its reason; everything else is
# CPeSFADiscreteSAC's default. The entries are cpesfa_discrete.yml's but for repr_dim, so that the
# comparison changes only the policy representation. An env this file does not name trains with the
# hyperparameters its env record gives this algorithm, else with the defaults (repr_dim 0 always).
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
    repr_dim: 0  # fixed by sf_discrete: no policy representation

cpesfa/GridWorld-v0:
  n_timesteps: 270000  # tasks 1-9 x steps_per_task 30000 (the env record)
  policy: MlpPolicy
  callback: sb3_cpesfa.zoo.TaskSchedule  # tasks 1-9 of the env's table in sequence
  gamma: 0.9  # the paper's Table 2 for Grid World
  target_entropy_ratio: 0.7  # cpesfa_discrete.yml's value and reason: the two differ only in repr_dim
  # The networks' sizes, stated in full so that a partial override (-params policy_kwargs:{...}) keeps the rest
  policy_kwargs:
    net_arch:
      pi: [64, 64]
      qf: [256, 256]
    repr_dim: 0  # fixed by sf_discrete: no policy representation

cpesfa/PointMazeDiscrete-v0:
  n_timesteps: 180000  # tasks 1-9 x steps_per_task 20000 (the env record)
  policy: MlpPolicy
  callback: sb3_cpesfa.zoo.TaskSchedule  # tasks 1-9 of the env's table in sequence
  gamma: 0.99  # the paper's Table 2 for Point Maze
  target_entropy_ratio: 0.7  # cpesfa_discrete.yml's value and reason: the two differ only in repr_dim
  # The networks' sizes, stated in full so that a partial override (-params policy_kwargs:{...}) keeps the rest
  policy_kwargs:
    net_arch:
      pi: [64, 64]
      qf: [256, 256]
    repr_dim: 0  # fixed by sf_discrete: no policy representation
