# PeSFA (`cpesfa train --algo pesfa`), keyed by env id. Plain YAML: nothing is eval'd.
#
# From the paper's Table 3 (PeSFA's hyperparameters): gamma, learning_rate, batch_size, the PeSFA network
# MLP([256, 256]) (net_arch), the policy representation dim (repr_dim), the SPR encoder MLP([64, 64]) and
# decoder MLP([128, 128]). DQN exploration/target settings as for sfdqn (not in the paper).
# rl-baselines3-zoo hyperparameter file (`-conf`, or `python -m sb3_cpesfa.zoo train --algo pesfa`):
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

cpesfa/GridWorld-v0:
  n_timesteps: 270000  # tasks 1-9 x steps_per_task 30000 (the env record)
  policy: MlpPolicy
  callback: sb3_cpesfa.zoo.TaskSchedule  # tasks 1-9 of the env's table in sequence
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
