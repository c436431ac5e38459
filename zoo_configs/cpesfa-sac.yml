# CPeSFA-SAC (`cpesfa train --algo cpesfa-sac`), keyed by env id. Plain YAML: nothing is eval'd.
#
# From the paper's Table 2 (CPeSFA's hyperparameters per environment): gamma, learning_rate,
# batch_size (minibatch), the actor MLP([64, 64]) as net_arch.pi, the CPeSFA network MLP([256, 256])
# as net_arch.qf, the policy representation dim (repr_dim) and the OPR encoder MLP([32, 32]).
# Everything else is SB3 SAC's default (buffer_size, tau, learning_starts, train_freq, ent_coef, ...).
#
# steps_per_task, eval_freq and eval_episodes are NOT from the paper (it gives no step counts). They
# are starting values picked for a 2-core CPU from the measured training speed (CPeSFA-SAC on Reacher:
# roughly 25-40 env steps/s with these network sizes), so that the 9-task schedule takes about an hour
# on Reacher; they are not tuned. Replace them with values from measured learning curves.
# Only continuous-action envs: the discrete envs (Grid World, ReacherDiscrete) belong to cpesfa-discrete.

cpesfa/Reacher-v0:
  gamma: 0.95
  learning_rate: 0.001
  batch_size: 128
  policy_kwargs:
    net_arch:
      pi: [64, 64]
      qf: [256, 256]
    repr_dim: 16
    encoder_arch: [32, 32]
  # Not from the paper, see above: 200 episodes of 50 steps per task, an evaluation every 20 episodes.
  steps_per_task: 10000
  eval_freq: 1000
  eval_episodes: 5

cpesfa/PointMaze-v0:
  gamma: 0.99
  learning_rate: 0.001
  batch_size: 128
  policy_kwargs:
    net_arch:
      pi: [64, 64]
      qf: [256, 256]
    repr_dim: 32
    encoder_arch: [32, 32]
  # Not from the paper, see above: at least 25 episodes (800-step time limit) per task; twice Reacher's
  # steps per task because episodes are 16 times longer. Expect several hours for 9 tasks on 2 cores.
  steps_per_task: 20000
  eval_freq: 2000
  eval_episodes: 5
