# SF-SAC (`cpesfa train --algo sf_sac`): CPeSFA-SAC without the policy representation (repr_dim 0), the
# ablation of what OPR adds. Hyperparameters keyed by env id, in rl-baselines3-zoo's format
# (`python -m sb3_cpesfa.zoo train --algo sf_sac` reads it as it is). Plain YAML: nothing is eval'd.
#
# An entry lists only what is specific to its env, each value with its reason; everything else is
# CPeSFASAC's default. The entries are cpesfa_sac.yml's but for repr_dim, so that the comparison changes
# only the policy representation. An env this file does not name trains with the hyperparameters its env
# record gives this algorithm, else with the defaults (repr_dim 0 always).
# n_timesteps, policy and callback are rl_zoo3's: the callback trains the env's task table in sequence.
# The run settings of `cpesfa train` (steps_per_task, eval_freq, eval_episodes) are in the env records.

cpesfa/Reacher-v0:
  n_timesteps: 45000  # tasks 1-9 x steps_per_task 5000 (the env record)
  policy: MlpPolicy
  callback: sb3_cpesfa.zoo.TaskSchedule  # tasks 1-9 of the env's table in sequence
  gamma: 0.95  # the paper's Table 2 for Reacher (50-step episodes)
  # Not SB3's -dim(A) = -2, where the policy turns nearly deterministic and long runs collapse
  target_entropy: 0  # docs/benchmarks.md, "Stability on Reacher at the shipped settings"
  # The networks' sizes, stated in full so that a partial override (-params policy_kwargs:{...}) keeps the rest
  policy_kwargs:
    net_arch:
      pi: [64, 64]
      qf: [256, 256]
    repr_dim: 0  # fixed by sf_sac: no policy representation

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
    repr_dim: 0  # fixed by sf_sac: no policy representation
