"""Outside peer: morl-baselines' GPI-PD (continuous actions) on the sequential Reacher tasks.

The measurement puts a published successor-feature/GPI method beside CPeSFA-SAC on our own tasks.
morl-baselines is an optional benchmark extra and never a dependency of the package; install it in
its own virtual environment together with this checkout::

    python3 -m venv ../peer-venv
    ../peer-venv/bin/pip install torch morl-baselines
    ../peer-venv/bin/pip install -e .
    ../peer-venv/bin/python benchmarks/gpi_pd_peer.py --seeds 0,1,2 --tasks 1-9 \\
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
import random
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
import torch as th
from outputs import add_force_argument, refuse_existing

import sb3_cpesfa  # noqa: F401  (registers the environments)
from sb3_cpesfa import tasks_from_spec

ENV_ID = "cpesfa/Reacher-v0"

#: The agent's settings that differ from morl-baselines' defaults (or that the protocol pins).
AGENT_KWARGS: dict[str, Any] = {
    "learning_rate": 1e-3,
    "gamma": 0.95,
    "batch_size": 128,
    "net_arch": [256, 256],
    "gradient_updates": 1,
    "dyna": False,
    "use_gpi": True,
    "log": False,
}

PROTOCOL = (
    "morl-baselines GPIPDContinuousAction, dyna=False (no model-based rollouts), gradient_updates=1 "
    "(one gradient step per env step), gamma=0.95, learning_rate=1e-3, batch_size=128, "
    "net_arch=[256,256], use_gpi=True (GPI action selection), log=False; other settings at the "
    "library defaults (per=True, num_q_nets=2, delay_policy_update=2, tau=0.005, learning_starts=100, "
    "policy_noise=0.2). Tasks trained in order, steps_per_task env steps each with "
    "train_iteration(weight=w_k, weight_support=[w_1..w_k]); buffer, networks and step counter carry "
    "over. Evaluation: `episodes` deterministic episodes per task (actor without noise, GPI over the "
    "weight support, critic dropout off while evaluating), first reset seeded with the eval seed; "
    "score = mean return / env.unwrapped.upper_bound(w). End score of task k: after training task k, "
    "GPI over w_1..w_k. Jumpstart of task k+1: before training it, GPI over w_1..w_k. Final: after all "
    "tasks, GPI over all weights seen. One torch thread."
)


class VectorRewardWrapper(gym.Wrapper):
    """
    MO-Gymnasium view of an SF task env: the reward is the feature vector ``info["phi"]``.

    morl-baselines reads ``env.unwrapped.reward_space``, so the wrapper sets it on the wrapped env
    as well as on itself. The scalar reward of the current task stays in ``info["scalar_reward"]``.

    :param env: An env of this package (it returns ``info["phi"]`` and has ``phi_dim``).
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        dim = int(env.unwrapped.phi_dim)  # type: ignore[attr-defined]
        self.reward_space = gym.spaces.Box(low=-np.inf, high=np.inf, shape=(dim,), dtype=np.float32)
        env.unwrapped.reward_space = self.reward_space  # type: ignore[attr-defined]

    def step(self, action: Any) -> tuple[Any, np.ndarray, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        scalar: SupportsFloat = reward
        info = dict(info, scalar_reward=float(scalar))
        return obs, np.asarray(info["phi"], dtype=np.float32), terminated, truncated, info


def make_env() -> VectorRewardWrapper:
    """A vector-reward ``cpesfa/Reacher-v0``."""
    return VectorRewardWrapper(gym.make(ENV_ID))


def evaluate(agent: Any, env: VectorRewardWrapper, w: np.ndarray, episodes: int, seed: int) -> dict[str, Any]:
    """
    Deterministic episodes of ``agent.eval`` on task ``w``.

    The critics' dropout is switched off while evaluating (GPI reads ``q_nets[0]``) and back on after.

    :param agent: A ``GPIPDContinuousAction`` whose weight support is already set.
    :param env: The evaluation env.
    :param w: The task weights; the return of an episode is the sum of ``phi @ w``.
    :param episodes: Number of episodes.
    :param seed: Seed of the first reset (later resets continue its random stream).
    :return: Mean return, its standard deviation, the upper bound and the score.
    """
    env.unwrapped.set_task(w)  # type: ignore[attr-defined]
    for net in agent.q_nets:
        net.eval()
    returns = []
    try:
        for episode in range(episodes):
            obs, _ = env.reset(seed=seed if episode == 0 else None)
            done, total = False, 0.0
            while not done:
                action = agent.eval(np.asarray(obs, dtype=np.float32), w.astype(np.float32))
                obs, _, terminated, truncated, info = env.step(action)
                total += float(np.asarray(info["phi"], dtype=np.float64) @ w)
                done = terminated or truncated
            returns.append(total)
    finally:
        for net in agent.q_nets:
            net.train()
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
    from morl_baselines.multi_policy.gpi_pd.gpi_pd_continuous_action import GPIPDContinuousAction

    random.seed(seed)
    np.random.seed(seed)
    th.manual_seed(seed)
    env, eval_env = make_env(), make_env()
    env.reset(seed=seed)
    env.action_space.seed(seed)
    agent = GPIPDContinuousAction(env, seed=seed, device="cpu", **AGENT_KWARGS)
    eval_seed = 10_000 + seed
    seen: list[np.ndarray] = []
    end_scores, jumpstarts, jumpstarts_new_w, task_seconds = [], [], [], []
    train_seconds = 0.0
    start = time.perf_counter()
    for index, w in enumerate(weights):
        if index > 0:
            agent.set_weight_support(list(seen))
            jumpstarts.append(evaluate(agent, eval_env, w, episodes, eval_seed))
            agent.set_weight_support([*seen, w])
            jumpstarts_new_w.append(evaluate(agent, eval_env, w, episodes, eval_seed))
        seen.append(np.asarray(w, dtype=np.float64))
        env.unwrapped.set_task(w)  # type: ignore[attr-defined]  # the vector reward does not depend on it
        tick = time.perf_counter()
        agent.train_iteration(
            total_timesteps=steps_per_task,
            weight=np.asarray(w, dtype=np.float64),
            weight_support=list(seen),
            change_weight_every_episode=False,
            eval_env=None,
            reset_num_timesteps=False,
        )
        spent = time.perf_counter() - tick
        train_seconds += spent
        task_seconds.append(spent)
        end_scores.append(evaluate(agent, eval_env, w, episodes, eval_seed))
        print(
            f"seed {seed} task {task_ids[index]}: end score {end_scores[-1]['score']:.3f}"
            + (f", jumpstart {jumpstarts[-1]['score']:.3f}" if index > 0 else "")
            + f" ({spent:.0f} s, {steps_per_task / spent:.0f} steps/s)",
            flush=True,
        )
    agent.set_weight_support(list(seen))
    final = [evaluate(agent, eval_env, w, episodes, eval_seed) for w in weights]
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
    try:
        import morl_baselines  # noqa: F401
    except ImportError:
        sys.exit(
            "morl-baselines is not installed. It is an optional benchmark extra, never a dependency of "
            "sb3-cpesfa: pip install morl-baselines into a separate venv (with torch and `pip install -e .` "
            "of this checkout) and run this script with that venv's python."
        )
    os.environ.setdefault("WANDB_MODE", "disabled")
    th.set_num_threads(1)
    task_ids, weights = tasks_from_spec("reacher", args.tasks)
    header: dict[str, Any] = {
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
