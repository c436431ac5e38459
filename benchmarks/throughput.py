"""Throughput: SB3 SAC against CPeSFASAC with identical sizes on cpesfa/Reacher-v0.

Both use the paper's Table 2 sizes (actor [64, 64], critic [256, 256], batch 128, lr 1e-3), one
training env, one gradient step per env step, the same torch thread count. Each repeat builds both
models (seed = the repeat's index), warms both up (learning_starts plus a few hundred training steps,
untimed), then times ``--steps`` env steps of ``learn`` for each, alternating between the two every
``--block`` steps (SAC first in even blocks, CPeSFA first in odd ones): a machine whose speed drifts
over seconds then slows both alike. Prints each repeat's steps/s and ratio, the median steps/s of each
algorithm and the median of the repeats' ratios CPeSFA / SAC.

    python benchmarks/throughput.py --steps 2000 --repeats 5 --json docs/results/throughput.json

``--json`` writes the measurement for ``cpesfa report --throughput`` (its figure and table).
"""

from __future__ import annotations

import argparse
import json
import platform
import shlex
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import torch as th
from stable_baselines3 import SAC

import sb3_cpesfa  # noqa: F401  (registers the environments)
from sb3_cpesfa import CPeSFASAC

SIZES = {"net_arch": {"pi": [64, 64], "qf": [256, 256]}}
ALGOS = ("sac", "cpesfa_sac")
COMMON: dict[str, Any] = {"learning_rate": 1e-3, "batch_size": 128, "gamma": 0.95, "learning_starts": 200}


def make(algo: str, seed: int, optimizer_kwargs: dict[str, Any]) -> SAC:
    """Build a model (``sac``, ``cpesfa_sac`` or ``sf_sac``) with the identical sizes."""
    env = gym.make("cpesfa/Reacher-v0")
    policy_kwargs = {**SIZES, "optimizer_kwargs": optimizer_kwargs}
    if algo == "sac":
        return SAC("MlpPolicy", env, policy_kwargs=policy_kwargs, seed=seed, **COMMON)
    if algo == "sf_sac":  # the ablation without a policy representation
        policy_kwargs["repr_dim"] = 0
    return CPeSFASAC("MlpPolicy", env, policy_kwargs=policy_kwargs, seed=seed, **COMMON)


def interleaved_seconds(
    models: dict[str, SAC], run: Callable[[SAC, int], object], total: int, block: int
) -> dict[str, float]:
    """
    Time ``run(model, n)`` for ``total`` units (env steps, gradient steps) of every model, taken in
    turns of ``block`` units with the order reversed every other turn: a machine whose speed drifts
    over seconds then slows all models alike.

    :return: Seconds per model.
    """
    elapsed = dict.fromkeys(models, 0.0)
    names = list(models)
    for k, done in enumerate(range(0, total, block)):
        n = min(block, total - done)
        for name in names if k % 2 == 0 else names[::-1]:
            start = time.perf_counter()
            run(models[name], n)
            elapsed[name] += time.perf_counter() - start
    return elapsed


def steps_per_second(steps: int, block: int, seed: int, optimizer_kwargs: dict[str, Any]) -> dict[str, float]:
    """
    One repeat: both models warmed up untimed, then ``steps`` env steps (each with one gradient step)
    of each, timed in alternating blocks.

    :return: Steps/s per algorithm.
    """
    models = {algo: make(algo, seed, optimizer_kwargs) for algo in ALGOS}
    for model in models.values():
        model.learn(500)
    elapsed = interleaved_seconds(
        models, lambda model, n: model.learn(n, reset_num_timesteps=False), steps, block
    )
    return {algo: steps / seconds for algo, seconds in elapsed.items()}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--steps", type=int, default=2000, help="timed env steps per run")
    parser.add_argument("--repeats", type=int, default=5, help="repeats (each: both algorithms, new models)")
    parser.add_argument("--block", type=int, default=250, help="env steps of one algorithm before switching")
    parser.add_argument("--threads", type=int, default=1, help="torch threads for both")
    parser.add_argument("--fused-adam", action="store_true", help="use Adam(fused=True) for both")
    parser.add_argument("--json", help="also write the measurement to this JSON file (for cpesfa report)")
    args = parser.parse_args()
    if args.steps < 1 or args.repeats < 1 or args.block < 1:
        parser.error("--steps, --repeats and --block must be positive")
    th.set_num_threads(args.threads)
    optimizer_kwargs = {"fused": True} if args.fused_adam else {}
    results: dict[str, list[float]] = {algo: [] for algo in ALGOS}
    ratios = []
    for repeat in range(args.repeats):
        run = steps_per_second(args.steps, args.block, seed=repeat, optimizer_kwargs=optimizer_kwargs)
        for algo in ALGOS:
            results[algo].append(run[algo])
        ratios.append(run["cpesfa_sac"] / run["sac"])
        print(
            f"run {repeat + 1}/{args.repeats}  SAC {run['sac']:6.1f}  CPeSFA-SAC {run['cpesfa_sac']:6.1f}"
            f" steps/s  ratio {ratios[-1]:.3f}",
            flush=True,
        )
    sac, cpesfa = (statistics.median(results[a]) for a in ALGOS)
    ratio = statistics.median(ratios)
    adam = "Adam(fused=True)" if args.fused_adam else "Adam (torch default)"
    print(
        f"\nmedian over {args.repeats} runs of {args.steps} steps in blocks of {args.block}, "
        f"{args.threads} torch thread(s), {adam}:"
    )
    print(f"  SB3 SAC     {sac:7.1f} steps/s")
    print(f"  CPeSFASAC   {cpesfa:7.1f} steps/s")
    print(f"  ratio       {ratio:7.3f}  (median of the runs' ratios)")
    if args.json:
        record = {
            "runs": results,
            "median": {"sac": sac, "cpesfa_sac": cpesfa},
            "ratio": ratio,
            "ratios": ratios,
            "block": args.block,
            "threads": args.threads,
            "steps": args.steps,
            "repeats": args.repeats,
            "fused_adam": args.fused_adam,
            "command": shlex.join(["python", "benchmarks/throughput.py", *sys.argv[1:]]),
            "machine": f"{platform.processor() or platform.machine()}, torch {th.__version__}",
        }
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump(record, handle, indent=2)
            handle.write("\n")


if __name__ == "__main__":
    main()
