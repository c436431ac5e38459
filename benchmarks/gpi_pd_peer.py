"""Outside peer: morl-baselines' GPI-PD (continuous actions) on the sequential Reacher tasks.

The measurement puts a published successor-feature/GPI method beside CPeSFA-SAC on our own tasks.
morl-baselines is an optional extra (``morl``), never a required dependency of the package; the agent,
its settings and its evaluation are :mod:`sb3_cpesfa.experiment.gpi_pd`'s (which ``cpesfa transfer
--gpi-pd`` uses too)::

    pip install -e ".[morl]"
    python benchmarks/gpi_pd_peer.py --seeds 0,1,2 --tasks 1-9 \\
        --steps-per-task 5000 --json docs/results/gpi_pd_peer.json

Protocol (see ``PROTOCOL`` below, also written into the JSON):

* agent: ``GPIPDContinuousAction`` (a w-conditioned TD3 actor and a vector critic ``Q(s, a, w)``
  in R^d), with the model-based part off (``dyna=False``), ``gradient_updates=1`` (one gradient step
  per env step), ``gamma=0.95``, ``learning_rate=1e-3``, ``batch_size=128``, ``net_arch=[256, 256]``
  (its default) and ``use_gpi=True`` (GPI action selection when acting greedily); everything else
  at the library's defaults (prioritised replay, two critics, policy delay 2, tau 0.005,
  ``learning_starts=100``);
* env: ``cpesfa/Reacher-v0`` through :class:`VectorRewardWrapper`, whose reward is ``info["phi"]``
  (float32, ``reward_space = Box(shape=(4,))``);
* schedule: tasks in spec order, ``steps_per_task`` env steps each through
  ``train_iteration(weight=w_k, weight_support=[w_1, ..., w_k])``; the replay buffer, the networks
  and the step counter carry over from task to task;
* evaluation: ``episodes`` deterministic episodes per task (``agent.eval``: the actor without
  noise, GPI over the weight support), the first reset seeded; score = mean return / the env's
  ``upper_bound(w)``. After training task k: its *end score* (GPI over w_1..w_k). Before training
  task k+1: its *jumpstart* (GPI over the weights seen, w_1..w_k; ``jumpstart_with_new_w`` also
  lets GPI use the actor conditioned on w_{k+1}). After all tasks: the *final* score of every task
  with GPI over all the weights seen.

Each seed runs in this one process, one after the other, on one torch thread; the JSON is written
again after every seed, so an interrupted run keeps the seeds it finished.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from outputs import add_force_argument, refuse_existing, script_provenance

import sb3_cpesfa  # noqa: F401  (registers the environments)
from sb3_cpesfa import tasks_from_spec
from sb3_cpesfa.experiment.gpi_pd import (
    AGENT_KWARGS,
    VectorRewardWrapper,
    evaluate_gpi_pd,
    make_agent,
    morl_baselines_available,
    train_task,
)
from sb3_cpesfa.experiment.gpi_pd import PROTOCOL as GPI_PD_PROTOCOL

ENV_ID = "cpesfa/Reacher-v0"

PROTOCOL = (
    GPI_PD_PROTOCOL
    + " End score of task k: after training task k, GPI over w_1..w_k. Jumpstart of task k+1: before "
    "training it, GPI over w_1..w_k. Final: after all tasks, GPI over all weights seen. One torch thread."
)


def make_env() -> VectorRewardWrapper:
    """A vector-reward ``cpesfa/Reacher-v0``."""
    return VectorRewardWrapper(gym.make(ENV_ID))


def evaluate(
    agent: Any, env: VectorRewardWrapper, w: np.ndarray, support: list[np.ndarray], episodes: int, seed: int
) -> dict[str, Any]:
    """
    Deterministic episodes of ``agent.eval`` on task ``w``, GPI over ``support``
    (:func:`~sb3_cpesfa.experiment.gpi_pd.evaluate_gpi_pd`).

    :param agent: A ``GPIPDContinuousAction``.
    :param env: The evaluation env.
    :param w: The task weights; the return of an episode is the sum of ``phi @ w``.
    :param support: The weight support GPI acts over.
    :param episodes: Number of episodes.
    :param seed: Seed of the first reset (later resets continue its random stream).
    :return: Mean return, its standard deviation, the upper bound and the score.
    """
    returns = evaluate_gpi_pd(agent, env, w, support, episodes, seed)
    bound = float(env.unwrapped.upper_bound(w))  # type: ignore[attr-defined]
    mean = float(np.mean(returns))
    return {
        "mean_return": mean,
        "std_return": float(np.std(returns)),
        "upper_bound": bound,
        "score": mean / bound,
    }


def run_seed(
    seed: int, task_ids: list[int], weights: np.ndarray, steps_per_task: int, episodes: int
) -> dict[str, Any]:
    """
    One independent run of the sequential schedule.

    :param seed: Seed of python, numpy, torch, the agent and the envs.
    :param task_ids: The task ids (for the JSON).
    :param weights: Their weights, shape (n_tasks, d), in training order.
    :param steps_per_task: Env steps of training per task.
    :param episodes: Evaluation episodes per task.
    :return: The JSON record of the seed.
    """
    env, eval_env = make_env(), make_env()
    agent = make_agent(env, seed)
    eval_seed = 10_000 + seed
    seen: list[np.ndarray] = []
    end_scores, jumpstarts, jumpstarts_new_w, task_seconds = [], [], [], []
    train_seconds = 0.0
    start = time.perf_counter()
    for index, w in enumerate(weights):
        if index > 0:
            jumpstarts.append(evaluate(agent, eval_env, w, list(seen), episodes, eval_seed))
            jumpstarts_new_w.append(evaluate(agent, eval_env, w, [*seen, w], episodes, eval_seed))
        seen.append(np.asarray(w, dtype=np.float64))
        tick = time.perf_counter()
        train_task(agent, env, seen[-1], seen, steps_per_task)
        spent = time.perf_counter() - tick
        train_seconds += spent
        task_seconds.append(spent)
        end_scores.append(evaluate(agent, eval_env, w, list(seen), episodes, eval_seed))
        print(
            f"seed {seed} task {task_ids[index]}: end score {end_scores[-1]['score']:.3f}"
            + (f", jumpstart {jumpstarts[-1]['score']:.3f}" if index > 0 else "")
            + f" ({spent:.0f} s, {steps_per_task / spent:.0f} steps/s)",
            flush=True,
        )
    final = [evaluate(agent, eval_env, w, list(seen), episodes, eval_seed) for w in weights]
    wall = time.perf_counter() - start
    final_scores = [r["score"] for r in final]
    print(
        f"seed {seed} final scores "
        + " ".join(f"{s:.3f}" for s in final_scores)
        + f" mean {np.mean(final_scores):.3f} min {np.min(final_scores):.3f}, wall {wall:.0f} s",
        flush=True,
    )
    steps = steps_per_task * len(weights)
    return {
        "seed": seed,
        "eval_seed": eval_seed,
        "task_ids": task_ids,
        "final": final,
        "final_scores": final_scores,
        "final_mean_score": float(np.mean(final_scores)),
        "final_min_score": float(np.min(final_scores)),
        "end_scores": [r["score"] for r in end_scores],
        "end": end_scores,
        "jumpstart_task_ids": task_ids[1:],
        "jumpstart_scores": [r["score"] for r in jumpstarts],
        "jumpstart": jumpstarts,
        "jumpstart_with_new_w_scores": [r["score"] for r in jumpstarts_new_w],
        "env_steps": steps,
        "gradient_steps": int(agent._n_updates),
        "train_seconds": train_seconds,
        "task_train_seconds": task_seconds,
        "wall_seconds": wall,
        "env_steps_per_second": steps / train_seconds,
    }


def summary(seeds: list[dict[str, Any]]) -> dict[str, Any]:
    """Means over the finished seeds of the final, end and jumpstart scores."""
    final = np.array([s["final_scores"] for s in seeds])
    end = np.array([s["end_scores"] for s in seeds])
    jump = np.array([s["jumpstart_scores"] for s in seeds])
    return {
        "n_seeds": len(seeds),
        "final_scores_mean_over_seeds": final.mean(axis=0).tolist(),
        "final_mean_score": float(final.mean()),
        "final_min_score_of_seed_means": float(final.mean(axis=0).min()),
        "end_scores_mean_over_seeds": end.mean(axis=0).tolist(),
        "jumpstart_scores_mean_over_seeds": jump.mean(axis=0).tolist() if jump.size else [],
        "env_steps_per_second_mean": float(np.mean([s["env_steps_per_second"] for s in seeds])),
    }


def parse_seeds(text: str) -> list[int]:
    """``"0,1,2"`` -> ``[0, 1, 2]``."""
    return [int(part) for part in text.split(",") if part.strip()]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", default="0,1,2", help="comma-separated seeds, run one after the other")
    parser.add_argument("--tasks", default="1-9", help="Reacher task spec, in training order")
    parser.add_argument("--steps-per-task", type=int, default=5000)
    parser.add_argument("--episodes", type=int, default=5, help="evaluation episodes per task")
    parser.add_argument("--json", type=Path, default=None, help="write the results here (after every seed)")
    add_force_argument(parser)
    args = parser.parse_args()
    refuse_existing(parser, args.force, args.json)
    if not morl_baselines_available():
        sys.exit(
            "morl-baselines is not installed: pip install 'sb3-cpesfa[morl]' (or pip install morl-baselines)."
        )
    os.environ.setdefault("WANDB_MODE", "disabled")
    th.set_num_threads(1)
    task_ids, weights = tasks_from_spec("reacher", args.tasks)
    header: dict[str, Any] = {
        "provenance": script_provenance(),
        "benchmark": "gpi_pd_peer",
        "env_id": ENV_ID,
        "protocol": PROTOCOL,
        "agent_kwargs": AGENT_KWARGS,
        "args": vars(args) | {"json": None if args.json is None else str(args.json)},
        "task_ids": task_ids,
        "task_weights": weights.tolist(),
        "morl_baselines_version": metadata.version("morl-baselines"),
        "torch_version": th.__version__,
        "torch_threads": th.get_num_threads(),
        "python": platform.python_version(),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
    }
    seeds: list[dict[str, Any]] = []
    for seed in parse_seeds(args.seeds):
        seeds.append(run_seed(seed, task_ids, weights, args.steps_per_task, args.episodes))
        if args.json is not None:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(header | {"seeds": seeds, "summary": summary(seeds)}, indent=1))
    result = summary(seeds)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
