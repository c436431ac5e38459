# CPeSFA-SAC (`cpesfa train --algo cpesfa-sac`), keyed by env id. Plain YAML: nothing is eval'd.
#
# From the paper's Table 2 (CPeSFA's hyperparameters per environment): gamma, learning_rate,
# batch_size (minibatch), the actor MLP([64, 64]) as net_arch.pi, the CPeSFA network MLP([256, 256])
# as net_arch.qf, the policy representation dim (repr_dim) and the OPR encoder MLP([32, 32]).
# Everything else is SB3 SAC's default (buffer_size, tau, learning_starts, train_freq, ent_coef, ...).
#
# steps_per_task, eval_freq and eval_episodes are NOT from the paper (it gives no step counts).
# Reacher: 5000, from the measured learning curve of task 1 (benchmarks/learning_curve.py, seed 0,
# docs/benchmarks.md): score 0.65 at 1000 steps, 0.95 at 2000, level (0.95-0.98) from 4000 on; 5000
# leaves margin for the harder tasks 5-9. Point Maze: 20000 is a starting value sized from the measured
# speed (64 env steps/s with --num-threads 1), not from a learning curve yet.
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
  # 100 episodes of 50 steps per task, an evaluation every 20 episodes; see above.
  steps_per_task: 5000  # measured learning curve, see docs/benchmarks.md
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
  # steps per task because episodes are 16 times longer.
  steps_per_task: 20000
  eval_freq: 2000
  eval_episodes: 5
