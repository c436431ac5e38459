steps_per_task: 5000
eval_freq: 1000
eval_episodes: 5
n_envs: 1
policy: MlpPolicy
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
