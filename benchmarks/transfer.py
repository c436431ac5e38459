"""Short transfer benchmark: Reacher tasks 1 -> 2 -> 5 -> 4, variants of CPeSFA-SAC, several seeds.

Variants: ``sf_loss`` vector / scalar / both with the OPR policy representation (cpesfa_sac), and
``sf_sac`` (no policy representation, vector loss). For each (variant, seed) one ordinary
TaskScheduleCallback run; prints, per task, the mean over seeds of the final evaluation return and
of the first evaluation after the switch to that task (the jumpstart), and writes the raw numbers
as JSON. Runs go in parallel, one per worker process.

    python benchmarks/transfer.py --steps-per-task 4000 --seeds 2 --workers 2 -o transfer.json
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from outputs import add_force_argument, refuse_existing, script_provenance
from stable_baselines3.common.monitor import Monitor

import sb3_cpesfa  # noqa: F401  (registers the environments)
from sb3_cpesfa import CPeSFASAC, TaskScheduleCallback, tasks_from_spec

VARIANTS: dict[str, dict[str, Any]] = {
    "cpesfa_sac/vector": {"sf_loss": "vector"},
    "cpesfa_sac/scalar": {"sf_loss": "scalar"},
    "cpesfa_sac/both": {"sf_loss": "both"},
    "sf_sac/vector": {"sf_loss": "vector", "policy_kwargs": {"repr_dim": 0}},
}


def run(
    variant: str, seed: int, spec: str, steps_per_task: int, eval_freq: int, episodes: int
) -> dict[str, Any]:
    """One run: the schedule of ``spec`` with evaluations every ``eval_freq`` steps."""
    th.set_num_threads(1)
    _, weights = tasks_from_spec("reacher", spec)
    model = CPeSFASAC("MlpPolicy", gym.make("cpesfa/Reacher-v0"), gamma=0.95, seed=seed, **VARIANTS[variant])
    schedule = TaskScheduleCallback(
        weights,
        steps_per_task,
        eval_env=Monitor(gym.make("cpesfa/Reacher-v0")),
        eval_freq=eval_freq,
        n_eval_episodes=episodes,
    )
    start = time.perf_counter()
    model.learn(schedule.total_timesteps, callback=schedule)
    return {
        "variant": variant,
        "seed": seed,
        "seconds": time.perf_counter() - start,
        "timesteps": schedule.evaluations_timesteps,
        "tasks": schedule.evaluations_tasks,
        "mean_returns": [float(np.mean(r)) for r in schedule.evaluations_results],
    }


def summarise(runs: list[dict[str, Any]], task_ids: list[int]) -> str:
    """Markdown table: per variant and task, mean over seeds of the first and final evaluation."""
    lines = [
        "| variant | " + " | ".join(f"task {t} first / final" for t in task_ids) + " | mean final |",
        "|---|" + "---|" * (len(task_ids) + 1),
    ]
    for variant in VARIANTS:
        mine = [r for r in runs if r["variant"] == variant]
        if not mine:
            continue
        cells, finals = [], []
        for index in range(len(task_ids)):
            first = [
                next(m for t, m in zip(r["tasks"], r["mean_returns"], strict=True) if t == index)
                for r in mine
            ]
            final = [
                [m for t, m in zip(r["tasks"], r["mean_returns"], strict=True) if t == index][-1]
                for r in mine
            ]
            finals.append(np.mean(final))
            cells.append(f"{np.mean(first):.1f} / {np.mean(final):.1f}")
        lines.append(f"| {variant} | " + " | ".join(cells) + f" | {np.mean(finals):.1f} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--tasks", default="1,2,5,4")
    parser.add_argument("--steps-per-task", type=int, default=4000)
    parser.add_argument("--eval-freq", type=int, default=500)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--variants", default=",".join(VARIANTS))
    parser.add_argument("-o", "--output", type=Path, default=None, help="write the raw runs as JSON here")
    add_force_argument(parser)
    args = parser.parse_args()
    refuse_existing(parser, args.force, args.output)
    task_ids, _ = tasks_from_spec("reacher", args.tasks)
    jobs = [(v, s) for s in range(args.seeds) for v in args.variants.split(",")]
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        futures = [
            pool.submit(run, v, s, args.tasks, args.steps_per_task, args.eval_freq, args.eval_episodes)
            for v, s in jobs
        ]
        runs = [f.result() for f in futures]
    wall = time.perf_counter() - start
    table = summarise(runs, task_ids)
    print(table)
    print(f"\n{len(runs)} runs, {args.steps_per_task} steps per task, wall time {wall:.0f} s")
    if args.output is not None:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(
            json.dumps(
                {
                    "provenance": script_provenance(),
                    "args": vars(args) | {"output": str(args.output)},
                    "runs": runs,
                    "wall_seconds": wall,
                    "table": table,
                },
                indent=1,
            )
        )


if __name__ == "__main__":
    main()
