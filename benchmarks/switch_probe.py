"""What a saved model does on a new task before training on it: its actor and GPI over its library.

Loads a model saved at the end of a task (e.g. a run folder's ``task_8_<env>.zip``), sets the next
task's weights, and plays one episode from the env's first reset with each way of acting
(deterministic). Prints the return and length of each.

    python benchmarks/switch_probe.py RUN/task_8_cpesfa-GridWorld-v0.zip --env cpesfa/GridWorld-v0 \
        --w -1 1 -1 10
"""

from __future__ import annotations

import argparse
from typing import Any

import gymnasium as gym
import numpy as np

import sb3_cpesfa  # noqa: F401  (registers the environments)
from sb3_cpesfa.experiment.algos import algo_of_saved_model
from sb3_cpesfa.experiment.saved_models import read_saved_model


def episode(model: Any, env: gym.Env, w: np.ndarray, gpi: bool, seed: int) -> tuple[float, int]:
    """One deterministic episode on task ``w``; :return: its return and length."""
    obs, _ = env.reset(seed=seed)
    total, steps, done = 0.0, 0, False
    while not done:
        if gpi:
            action = model.gpi_predict(obs[None], w=w, deterministic=True)[0]
        else:
            action = model.predict(obs[None], deterministic=True)[0]
        obs, reward, terminated, truncated, _ = env.step(int(np.asarray(action).reshape(-1)[0]))
        total, steps, done = total + float(reward), steps + 1, terminated or truncated
    return total, steps


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("model", help="a saved model (.zip)")
    parser.add_argument("--env", required=True, help="the env id, e.g. cpesfa/GridWorld-v0")
    parser.add_argument("--w", type=float, nargs="+", required=True, help="the new task's weights")
    parser.add_argument("--seed", type=int, default=0, help="the env's reset seed")
    args = parser.parse_args()
    env = gym.make(args.env)
    w = np.asarray(args.w, dtype=np.float32)
    env.unwrapped.set_task(w)  # type: ignore[attr-defined]
    model: Any = algo_of_saved_model(read_saved_model(args.model)).algo_class.load(args.model)
    model.set_task(w)
    print(f"library: {len(model.policy_library)} policies")
    for name, gpi in (("actor", False), ("GPI", True)):
        total, steps = episode(model, env, w, gpi, args.seed)
        print(f"{name}: return {total:.1f} in {steps} steps")


if __name__ == "__main__":
    main()
