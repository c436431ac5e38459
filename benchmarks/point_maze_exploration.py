"""How far random actions carry the Point Maze ball: uncorrelated against temporally correlated noise.

No learning: ``--episodes`` episodes of ``cpesfa/PointMaze-v0`` (800 steps each, task 1) acting with

* ``uniform``: an independent uniform action in [-1, 1]^2 every step (what SAC's warm-up and an
  untrained Gaussian policy do);
* ``ar(beta)``: an AR(1) process ``a_t = clip(beta a_{t-1} + sqrt(1 - beta^2) N(0, 1))``, for each
  ``--betas``;
* ``ou(sigma)``: SB3's ``OrnsteinUhlenbeckActionNoise`` of that sigma (its defaults theta 0.15, dt 0.01:
  it correlates like beta = 0.9985), clipped to the bounds and reset every episode, for each
  ``--ou-sigmas`` (what ``noise_type: ornstein-uhlenbeck`` adds to a policy's actions).

Reports the fraction of episodes that reach the goal, the mean number of distinct 1 m cells visited and
the mean return.

    python benchmarks/point_maze_exploration.py --episodes 30 --betas 0.9,0.98,0.995 --ou-sigmas 0.3,0.5
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from outputs import add_force_argument, refuse_existing, script_provenance
from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise

from sb3_cpesfa.envs.point_maze import SFPointMazeEnv


def rollouts(env: SFPointMazeEnv, kind: str, value: float, episodes: int, seed: int) -> dict[str, float]:
    """
    :param env: The env.
    :param kind: ``"uniform"``, ``"ar"`` or ``"ou"``.
    :param value: beta of ``"ar"``, sigma of ``"ou"``.
    :param episodes: Episodes to run (reset seeds ``seed``, ``seed + 1``, ...).
    :param seed: The first reset seed, and the seed of the action noise.
    :return: ``goal_fraction``, ``mean_cells``, ``mean_return``.
    """
    rng = np.random.default_rng(seed)
    np.random.seed(seed)  # SB3's noise draws from the global generator
    ou = OrnsteinUhlenbeckActionNoise(np.zeros(2), np.full(2, value))
    goals, cells, returns = 0, [], []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        action = np.zeros(2)
        ou.reset()
        seen: set[tuple[int, int]] = set()
        total = 0.0
        for _ in range(env.max_steps):
            if kind == "uniform":
                action = rng.uniform(-1.0, 1.0, 2)
            elif kind == "ar":
                action = np.clip(value * action + np.sqrt(1.0 - value**2) * rng.normal(size=2), -1.0, 1.0)
            else:
                action = np.clip(ou(), -1.0, 1.0)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            seen.add((int(np.floor(obs[0])), int(np.floor(obs[1]))))
            if terminated or truncated:
                goals += int(terminated)
                break
        cells.append(len(seen))
        returns.append(total)
    return {
        "goal_fraction": goals / episodes,
        "mean_cells": float(np.mean(cells)),
        "mean_return": float(np.mean(returns)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--betas", default="0.9,0.98,0.995", help="AR(1) coefficients, comma-separated")
    parser.add_argument("--ou-sigmas", default="0.5", help="sigmas of SB3's OU noise, comma-separated")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None)
    add_force_argument(parser)
    args = parser.parse_args()
    refuse_existing(parser, args.force, args.json)
    if args.episodes < 1:
        parser.error("--episodes must be positive")
    env = SFPointMazeEnv()
    kinds: dict[str, tuple[str, float]] = {"uniform": ("uniform", 0.0)}
    kinds.update({f"ar({beta})": ("ar", float(beta)) for beta in args.betas.split(",")})
    kinds.update({f"ou({sigma})": ("ou", float(sigma)) for sigma in args.ou_sigmas.split(",")})
    rows = {name: rollouts(env, *spec, args.episodes, args.seed) for name, spec in kinds.items()}
    print("| actions | episodes reaching the goal | distinct cells visited | mean return |")
    print("|---|---|---|---|")
    for name, row in rows.items():
        print(f"| {name} | {row['goal_fraction']:.2f} | {row['mean_cells']:.1f} | {row['mean_return']:.2f} |")
    print(f"\n{args.episodes} episodes of 800 steps each, task 1, reset seeds {args.seed}..")
    if args.json is not None:
        args.json.write_text(
            json.dumps({"provenance": script_provenance(), "episodes": args.episodes, "rows": rows}, indent=1)
            + "\n"
        )


if __name__ == "__main__":
    main()
