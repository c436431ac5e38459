# SAC with relabelling (`cpesfa train --algo sac_relabel`): SB3 SAC with the φ replay buffer
# (PhiReplayBuffer, set by the algorithm), whose rewards are recomputed for the current task: the strong
# baseline. Keyed by env id. Plain YAML: nothing is eval'd.
#
# The paper lists no hyperparameters for its SAC baseline; these are the values it uses for CPeSFA-SAC
# (Table 2: gamma, learning_rate, batch_size, actor MLP([64, 64]) as net_arch.pi, critic MLP([256, 256])
# as net_arch.qf), so the comparison changes only the critic. Everything else is SB3 SAC's default.
# Except on Reacher: learning_rate 3e-4 and batch_size 256, SB3's SAC defaults, and target_entropy 0,
# for every continuous algorithm (the paper's 1e-3 and 128 and SB3's entropy target collapse in long
# runs; docs/benchmarks.md, "The late collapse").
# The SAC baselines there also take three Q heads (n_critics 3): they have no clip of their targets.
# And on Point Maze: Ornstein-Uhlenbeck action noise (sigma 0.5) and 10-step TD targets, for every
# continuous algorithm (docs/benchmarks.md, "Point Maze: what it takes").
#
# rl-baselines3-zoo hyperparameter file (`-conf`, or `python -m sb3_cpesfa.zoo train --algo sac_relabel`):
# n_timesteps and policy as rl_zoo3 reads them; the callback trains the env's task table in sequence.
# The run settings (steps_per_task, eval_freq, eval_episodes) are in the env records (sb3_cpesfa.envs),
# not here. An env this file does not name trains with the hyperparameters its record gives this
# algorithm, else with the algorithm's defaults.

cpesfa/Reacher-v0:
  n_timesteps: 45000  # tasks 1-9 x steps_per_task 5000 (the env record)
  policy: MlpPolicy
  callback: sb3_cpesfa.zoo.TaskSchedule  # tasks 1-9 of the env's table in sequence
  gamma: 0.95
  # SB3's SAC defaults, not the paper's lr 1e-3 / batch 128: those collapse in long runs (docs/benchmarks.md)
  learning_rate: 0.0003
  batch_size: 256
  # Entropy target 0, not SB3's -dim(A) = -2: the policy stays less deterministic, so the replay data
  # keep a spread around the actor's actions (the late collapse follows a nearly deterministic policy)
  target_entropy: 0
  policy_kwargs:
    net_arch:
      pi: [64, 64]
      qf: [256, 256]
    # Three Q heads, the minimum over them in the targets: SAC's Q has no clip like clip_psi_targets
    n_critics: 3

cpesfa/PointMaze-v0:
  n_timesteps: 180000  # tasks 1-9 x steps_per_task 20000 (the env record)
  policy: MlpPolicy
  callback: sb3_cpesfa.zoo.TaskSchedule  # tasks 1-9 of the env's table in sequence
  gamma: 0.99
  learning_rate: 0.001
  batch_size: 128
  # Correlated exploration noise and 10-step targets, for every continuous algorithm: with SAC's own
  # noise and one-step targets the goal is not learned within the budget (docs/benchmarks.md, "Point Maze")
  noise_type: ornstein-uhlenbeck
  noise_std: 0.5
  n_steps: 10
  policy_kwargs:
    net_arch:
      pi: [64, 64]
      qf: [256, 256]
