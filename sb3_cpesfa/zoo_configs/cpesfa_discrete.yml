# CPeSFA-Discrete (`cpesfa train --algo cpesfa_discrete`), keyed by env id. Plain YAML: nothing is eval'd.
#
# From the paper's Table 2: gamma, learning_rate, batch_size, the actor MLP([64, 64]) (net_arch.pi), the
# CPeSFA network MLP([256, 256]) (net_arch.qf), repr_dim and the OPR encoder MLP([32, 32]).
# target_entropy_ratio is not in the paper: 0.98 (Christodoulou 2019) on Reacher; 0.7 on Grid World.
# There the 0.98 default reached a return of 1 (of 14) in 30k steps of task 1 while 0.3 reached 12 by 6k
# steps (one seed, measured while writing the algorithm), so 0.3 shipped first; over 5 seeds of task 1
# (10k steps) 0.3 reached the goal in 2 and 0.7 in 4, and over tasks 1-9 (10k steps each) 0.7 found the
# goal in every run by task 2 (seeds 0-4, end score 0.790 [0.756, 0.809]; seeds 0-2 0.779) where 0.3
# never found it in one run of three (seeds 0-2, 0.588 [0.196, 0.796]) (docs/benchmarks.md, "Grid
# World at 10000 steps per task").
# rl-baselines3-zoo hyperparameter file (`-conf`, or `python -m sb3_cpesfa.zoo train --algo cpesfa_discrete`):
# n_timesteps and policy as rl_zoo3 reads them; the callback trains the env's task table in sequence.
# The run settings (steps_per_task, eval_freq, eval_episodes) are in the env records (sb3_cpesfa.envs),
# not here. An env this file does not name trains with the hyperparameters its record gives this
# algorithm, else with the algorithm's defaults.

cpesfa/ReacherDiscrete-v0:
  n_timesteps: 45000  # tasks 1-9 x steps_per_task 5000 (the env record)
  policy: MlpPolicy
  callback: sb3_cpesfa.zoo.TaskSchedule  # tasks 1-9 of the env's table in sequence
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

cpesfa/GridWorld-v0:
  n_timesteps: 270000  # tasks 1-9 x steps_per_task 30000 (the env record)
  policy: MlpPolicy
  callback: sb3_cpesfa.zoo.TaskSchedule  # tasks 1-9 of the env's table in sequence
  gamma: 0.9
  learning_rate: 0.001
  batch_size: 128
  target_entropy_ratio: 0.7
  policy_kwargs:
    net_arch:
      pi: [64, 64]
      qf: [256, 256]
    repr_dim: 48
    encoder_arch: [32, 32]
