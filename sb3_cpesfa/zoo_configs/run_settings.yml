# Run settings of `cpesfa train` per env id: how long each task of a schedule runs and how often it is
# evaluated. They are settings of the run, not of the model, so they are kept apart from the hyperparameter
# files beside this one (which rl_zoo3 passes to the algorithm's constructor). The same for every algorithm,
# so that runs of different algorithms compare step for step; `--steps-per-task`, `--eval-freq`,
# `--eval-episodes` (or the same keys in a `-conf` file or `-params`) override them.
#
# None of these numbers is from the paper (it gives no step counts):
# - Reacher: 5000 steps per task (100 episodes of 50 steps), from the measured learning curve of task 1
#   (benchmarks/learning_curve.py, seed 0, docs/benchmarks.md): score 0.65 at 1000 steps, 0.95 at 2000,
#   level (0.95-0.98) from 4000 on; 5000 leaves margin for the harder tasks 5-9. An evaluation every
#   20 episodes.
# - Point Maze: 20000, a starting value sized from the measured speed (64 env steps/s with
#   --num-threads 1): at least 25 episodes (800-step time limit) per task.
# - Grid World: 30000; the env and the deterministic policy are deterministic, so one evaluation
#   episode says it all.
# The hyperparameter files' n_timesteps (for rl_zoo3) are the env's 9 tasks x steps_per_task;
# tests/test_zoo.py checks that the two agree.

cpesfa/Reacher-v0:
  steps_per_task: 5000
  eval_freq: 1000
  eval_episodes: 5

cpesfa/ReacherDiscrete-v0:
  steps_per_task: 5000
  eval_freq: 1000
  eval_episodes: 5

cpesfa/PointMaze-v0:
  steps_per_task: 20000
  eval_freq: 2000
  eval_episodes: 5

cpesfa/GridWorld-v0:
  steps_per_task: 30000
  eval_freq: 3000
  eval_episodes: 1
