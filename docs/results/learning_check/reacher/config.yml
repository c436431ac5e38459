steps_per_task: 5000
eval_freq: 1000
eval_episodes: 5
n_envs: 1
policy: MlpPolicy
gamma: 0.95
learning_rate: 0.0003
batch_size: 256
target_entropy: 0
policy_kwargs:
  net_arch:
    pi: [64, 64]
    qf: [256, 256]
  repr_dim: 16
  encoder_arch: [32, 32]
