"""Learning curve of one algorithm on one task: how many steps until the evaluation return levels off.

Used to choose the ``steps_per_task`` defaults of ``zoo_configs/`` (see docs/benchmarks.md).

    python benchmarks/learning_curve.py --env cpesfa/Reacher-v0 --task 1 --steps 20000 --eval-freq 1000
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
from sb3_cpesfa import CPeSFASAC, TaskScheduleCallback, task_table
from sb3_cpesfa.envs import ENV_FAMILIES


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env", default="cpesfa/Reacher-v0")
    parser.add_argument("--task", type=int, default=1)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--eval-freq", type=int, default=1_000)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--gamma", type=float, default=0.95)
    parser.add_argument("--repr-dim", type=int, default=16)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("-o", "--output", type=Path, default=None)
    add_force_argument(parser)
    args = parser.parse_args()
    refuse_existing(parser, args.force, args.output)
    th.set_num_threads(1)
    w = task_table(ENV_FAMILIES[args.env])[args.task - 1]
    model = CPeSFASAC(
        "MlpPolicy",
        gym.make(args.env),
        gamma=args.gamma,
        seed=args.seed,
        policy_kwargs={"repr_dim": args.repr_dim},
    )
    schedule = TaskScheduleCallback(
        [w],
        args.steps,
        eval_env=Monitor(gym.make(args.env)),
        eval_freq=args.eval_freq,
        n_eval_episodes=args.eval_episodes,
    )
    start = time.perf_counter()
    model.learn(schedule.total_timesteps, callback=schedule)
    seconds = time.perf_counter() - start
    bound = gym.make(args.env).get_wrapper_attr("upper_bound")(w)
    means = [float(np.mean(r)) for r in schedule.evaluations_results]
    print(f"{args.env} task {args.task} w={w.tolist()} bound {bound:.2f}")
    print(f"{seconds:.0f} s for {args.steps} steps")
    for step, mean in zip(schedule.evaluations_timesteps, means, strict=True):
        print(f"  step {step:7d}  mean return {mean:8.2f}  score {mean / bound:6.3f}")
    if args.output is not None:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        payload = {
            "provenance": script_provenance(),
            "args": {k: str(v) for k, v in vars(args).items()},
            "bound": bound,
            "seconds": seconds,
            "timesteps": schedule.evaluations_timesteps,
            "mean_returns": means,
        }
        args.output.write_text(json.dumps(payload, indent=1))


if __name__ == "__main__":
    main()
