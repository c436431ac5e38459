"""One algorithm on Point Maze tasks, at the package's settings plus overrides: what it takes to learn it.

Builds the model as ``cpesfa train`` configures it (the package's zoo config for
``cpesfa/PointMaze-v0`` merged with ``-params``, e.g. ``noise_type:ornstein-uhlenbeck noise_std:0.5
n_steps:10``), trains ``--tasks`` in sequence for ``--steps`` each with ``--eval-episodes``
deterministic evaluation episodes every ``--eval-freq`` steps, and reports the evaluation returns, the
training episodes that reached the goal (an episode shorter than the 800-step limit ended there) and
the final entropy coefficient.

    python benchmarks/point_maze_probe.py --algo sac --tasks 1 --steps 20000 \\
        -params noise_type:ornstein-uhlenbeck noise_std:0.5 n_steps:10 --json probe.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
from outputs import add_force_argument, refuse_existing, script_provenance
from stable_baselines3.common.monitor import Monitor

import sb3_cpesfa  # noqa: F401  (registers the environments)
from sb3_cpesfa import TaskScheduleCallback, task_table
from sb3_cpesfa.envs.point_maze import POINT_MAZE_HORIZON
from sb3_cpesfa.experiment.algos import EnvFacts, get_algo
from sb3_cpesfa.experiment.config import model_kwargs, resolve_config
from sb3_cpesfa.experiment.env_specs import phi_dim

ENV_ID = "cpesfa/PointMaze-v0"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--algo", default="cpesfa_sac")
    parser.add_argument("--tasks", default="1", help="task numbers of the table, comma-separated")
    parser.add_argument("--steps", type=int, default=20_000, help="env steps per task")
    parser.add_argument("--eval-freq", type=int, default=2_000)
    parser.add_argument("--eval-episodes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("-params", "--hyperparams", nargs="*", default=[], help="key:value overrides")
    parser.add_argument("--json", type=Path, default=None)
    add_force_argument(parser)
    args = parser.parse_args()
    refuse_existing(parser, args.force, args.json)
    th.set_num_threads(1)
    algo = get_algo(args.algo)
    config = resolve_config(algo, ENV_ID, overrides=args.hyperparams)
    env = gym.make(ENV_ID)
    kwargs = model_kwargs(algo, config, EnvFacts(phi_dim(env), env.observation_space, env.action_space))
    policy = kwargs.pop("policy")
    model = algo.algo_class(policy, Monitor(env), seed=args.seed, **kwargs)
    weights = [task_table("objects")[int(k) - 1] for k in args.tasks.split(",")]
    schedule = TaskScheduleCallback(
        weights,
        args.steps,
        eval_env=Monitor(gym.make(ENV_ID)),
        eval_freq=args.eval_freq,
        n_eval_episodes=args.eval_episodes,
    )
    start = time.perf_counter()
    model.learn(schedule.total_timesteps, callback=schedule)
    monitor = model.get_env().envs[0]  # type: ignore[union-attr]
    lengths = monitor.get_episode_lengths()
    log_ent_coef = getattr(model, "log_ent_coef", None)
    result = {
        "algo": args.algo,
        "hyperparams": args.hyperparams,
        "tasks": args.tasks,
        "steps_per_task": args.steps,
        "seed": args.seed,
        "timesteps": [int(t) for t in schedule.evaluations_timesteps],
        "eval_mean_returns": [float(np.mean(r)) for r in schedule.evaluations_results],
        "bounds": [float(env.unwrapped.upper_bound(w)) for w in weights],  # type: ignore[attr-defined]
        "train_episodes": len(lengths),
        "train_episodes_reaching_goal": [i for i, n in enumerate(lengths) if n < POINT_MAZE_HORIZON],
        "final_ent_coef": None if log_ent_coef is None else float(th.exp(log_ent_coef.detach()).item()),
        "seconds": time.perf_counter() - start,
    }
    print(json.dumps(result))
    if args.json is not None:
        args.json.write_text(json.dumps({"provenance": script_provenance(), **result}, indent=1) + "\n")


if __name__ == "__main__":
    main()
