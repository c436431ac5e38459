steps_per_task: 5000
eval_freq: 1000
eval_episodes: 5
n_envs: 1
policy: MlpPolicy
gamma: 0.95
target_entropy: 0
policy_kwargs:
  net_arch:
    pi: [64, 64]
    qf: [256, 256]
  repr_dim: 16
  encoder_arch: [32, 32]
actor_chi_grad: false
batch_size: 256
buffer_size: 1000000
clip_psi_targets: true
compile_update: auto
ent_coef: auto
gpi_collect_steps: 0
gradient_steps: 1
learning_rate: 0.0003
learning_starts: 100
library_batch: 1
library_size: 16
library_snapshot_freq: 0
library_train_freq: 2
library_training: true
n_steps: 1
optimize_memory_usage: false
sde_sample_freq: -1
sf_loss: both
stats_window_size: 100
target_update_interval: 1
tau: 0.005
train_freq: 1
use_sde: false
use_sde_at_warmup: false
