"""Throughput: SB3 SAC against CPeSFASAC with identical sizes on cpesfa/Reacher-v0.

Both use the paper's Table 2 sizes (actor [64, 64], critic [256, 256], batch 128, lr 1e-3), one
training env, one gradient step per env step, the same torch thread count. Runs alternate
(SAC, CPeSFA, SAC, CPeSFA, ...) so that drifts of the machine hit both; each run first warms up
(learning_starts plus a few hundred training steps, untimed), then times ``--steps`` env steps of
``learn``. Prints the median steps/s of each and the ratio CPeSFA / SAC.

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
from typing import Any

import gymnasium as gym
import torch as th
from stable_baselines3 import SAC

import sb3_cpesfa  # noqa: F401  (registers the environments)
from sb3_cpesfa import CPeSFASAC

SIZES = {"net_arch": {"pi": [64, 64], "qf": [256, 256]}}
COMMON: dict[str, Any] = {"learning_rate": 1e-3, "batch_size": 128, "gamma": 0.95, "learning_starts": 200}


def make(algo: str, seed: int, optimizer_kwargs: dict[str, Any]) -> SAC:
    """Build one of the two models with identical sizes."""
    env = gym.make("cpesfa/Reacher-v0")
    policy_kwargs = {**SIZES, "optimizer_kwargs": optimizer_kwargs}
    if algo == "sac":
        return SAC("MlpPolicy", env, policy_kwargs=policy_kwargs, seed=seed, **COMMON)
    return CPeSFASAC("MlpPolicy", env, policy_kwargs=policy_kwargs, seed=seed, **COMMON)


def steps_per_second(algo: str, steps: int, seed: int, optimizer_kwargs: dict[str, Any]) -> float:
    """Time ``steps`` env steps (each with one gradient step) after an untimed warm-up."""
    model = make(algo, seed, optimizer_kwargs)
    model.learn(500)
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--steps", type=int, default=2000, help="timed env steps per run")
    parser.add_argument("--repeats", type=int, default=5, help="runs of each algorithm (alternating)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads for both")
    parser.add_argument("--fused-adam", action="store_true", help="use Adam(fused=True) for both")
    parser.add_argument("--json", help="also write the measurement to this JSON file (for cpesfa report)")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    optimizer_kwargs = {"fused": True} if args.fused_adam else {}
    results: dict[str, list[float]] = {"sac": [], "cpesfa-sac": []}
    for repeat in range(args.repeats):
        for algo in results:
            results[algo].append(
                steps_per_second(algo, args.steps, seed=repeat, optimizer_kwargs=optimizer_kwargs)
            )
            print(f"run {repeat + 1}/{args.repeats} {algo:10s} {results[algo][-1]:7.1f} steps/s", flush=True)
    sac, cpesfa = (statistics.median(results[a]) for a in ("sac", "cpesfa-sac"))
    adam = "Adam(fused=True)" if args.fused_adam else "Adam (torch default)"
    print(f"\nmedian over {args.repeats} runs of {args.steps} steps, {args.threads} torch thread(s), {adam}:")
    print(f"  SB3 SAC     {sac:7.1f} steps/s")
    print(f"  CPeSFASAC   {cpesfa:7.1f} steps/s")
    print(f"  ratio       {cpesfa / sac:7.3f}")
    if args.json:
        record = {
            "runs": results,
            "median": {"sac": sac, "cpesfa-sac": cpesfa},
            "ratio": cpesfa / sac,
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
