"""What the policy library buys: forgetting, policy-level generalisation and the jumpstart, per run folder.

For every run folder given (``cpesfa benchmark`` or ``cpesfa train`` output of an algorithm with a
policy library: cpesfa-sac, cpesfa-discrete, sf-sac-gpi), from the final model and the task-end models
``task_<k>_<EnvName>.zip``:

* **forgetting**: the final model's score on every task of the schedule, acting with its current actor
  and acting by GPI over its library (``cpesfa eval`` and ``cpesfa eval --gpi``);
* **policy-level generalisation**: for each library policy i (trained for w_i), the final critic's
  ``ψ(s0, a0, χ_i)ᵀ[w_i, 1]`` against the discounted return that policy i measures on w_i, and, beside
  it, the same error of each task-end model's own critic for its own actor (what the critic knew when
  the actor was current). A soft critic values the *stochastic* policy with its entropy bonus, so also
  the plain part ``ψ(s0, a0, χ_i)[:d]ᵀw_i`` (the entropy part left out) against the discounted return
  of episodes that sample their actions from policy i (``plain_error``);
* **jumpstart**: the score on task k+1 of the model at the end of task k, before any training on k+1,
  with its actor and by GPI (zero-shot transfer).

Scores are return / the env's upper bound. Every episode is deterministic, the first of each task
seeded (``--seed``), as in ``cpesfa eval``. A run of an algorithm without a policy library (sfdqn, whose
``predict`` is already GPI over its per-task ψ, or sf-sac, pesfa) gets the measurements of its own
``predict`` only: the final model on every task and the jumpstart, recorded as the actor's (``"gpi"``
entries are ``null``). Prints a table (mean over runs, 95% bootstrap CI: :func:`evaluation_summary`) and
writes everything as JSON, the summary with it::

    python benchmarks/library_eval.py bench/library/cpesfa-sac/* --json docs/results/library/cpesfa-sac.json
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from outputs import add_force_argument, refuse_existing, script_provenance

import sb3_cpesfa  # noqa: F401  (registers the environments)
from sb3_cpesfa.experiment.algos import algo_of_saved_model
from sb3_cpesfa.experiment.env_specs import resolve_env, set_env_task, upper_bound
from sb3_cpesfa.experiment.evaluate import evaluate_model
from sb3_cpesfa.experiment.folders import find_args_file, read_run_args
from sb3_cpesfa.experiment.saved_models import read_saved_model
from sb3_cpesfa.experiment.scores import summarise


def _scores(path: Path, n_episodes: int, seed: int, gpi: bool, w: list[float] | None = None) -> list[float]:
    result = evaluate_model(path, w=w, n_episodes=n_episodes, seed=seed, gpi=gpi)
    return [float(task.score) for task in result.tasks if task.score is not None]


def _own_critic_error(path: Path, w: list[float], n_episodes: int, seed: int) -> float:
    """|Q(s0, a0) - discounted return| of a task-end model's own critic for its own actor on w."""
    task = evaluate_model(path, w=w, n_episodes=n_episodes, seed=seed).tasks[0]
    assert task.estimation_error is not None
    return abs(float(task.estimation_error))


def _library_episodes(
    model: Any, env: Any, index: int, w: np.ndarray, n_episodes: int, seed: int, plain: bool
) -> tuple[float, float]:
    """
    Episodes of library policy ``index`` on w: the mean over episodes of the final critic's estimate at
    (s0, a0) and the mean measured discounted return. ``plain=False``: deterministic episodes, the soft
    value ``ψ(s0, a0, χ_i)ᵀ[w, 1]``; ``plain=True``: actions sampled from the policy, the plain part
    ``ψ[:d]ᵀw`` (min over heads in both).
    """
    gamma = float(model.gamma)
    estimates, returns = [], []
    for episode in range(n_episodes):
        obs, _ = env.reset(seed=seed if episode == 0 else None)
        discounted, discount, done, step = 0.0, 1.0, False, 0
        while not done:
            action, _ = model.library_predict(obs, index, deterministic=not plain)
            if step == 0 and plain:
                psi = model.library_psi(obs[None], action[None])[0, index]  # (heads, d+1)
                estimates.append(float((psi[:, :-1] @ w).min()))
            elif step == 0:
                estimates.append(float(model.library_q_values(obs[None], action[None], w=w)[0, index]))
            obs, reward, terminated, truncated, _ = env.step(action)
            discounted += discount * float(reward)
            discount *= gamma
            done, step = terminated or truncated, step + 1
        returns.append(discounted)
    return float(np.mean(estimates)), float(np.mean(returns))


def _library_errors(path: Path, env_id: str, n_episodes: int, seed: int) -> list[dict[str, float]]:
    """
    Per library policy: the final critic's estimate at (s0, a0) and that policy's measured return,
    twice: acting deterministically against the soft value (``error``), and sampling from the policy
    (the policy the critic values) against the plain value, the entropy part left out (``plain_error``).
    """
    spec = algo_of_saved_model(read_saved_model(path))
    model: Any = spec.algo_class.load(path, device="cpu")
    env = resolve_env(env_id).make()
    env.action_space.seed(seed)
    th.manual_seed(seed)  # the sampled actions of the stochastic episodes
    out = []
    try:
        for i, entry in enumerate(model.policy_library):
            w = np.asarray(entry.task, dtype=np.float64)
            set_env_task(env, w)
            estimate, measured = _library_episodes(model, env, i, w, n_episodes, seed, plain=False)
            plain, sampled = _library_episodes(model, env, i, w, n_episodes, seed, plain=True)
            out.append(
                {
                    "estimate": estimate,
                    "discounted_return": measured,
                    "error": abs(estimate - measured),
                    "plain_estimate": plain,
                    "stochastic_discounted_return": sampled,
                    "plain_error": abs(plain - sampled),
                }
            )
    finally:
        env.close()
    return out


def _has_library(path: Path) -> bool:
    """Whether the model can act by GPI over a policy library (``cpesfa eval --gpi`` accepts it)."""
    spec = algo_of_saved_model(read_saved_model(path))
    if not callable(getattr(spec.algo_class, "gpi_predict", None)):
        return False
    model: Any = spec.algo_class.load(path, device="cpu")
    return bool(getattr(model, "keeps_library", False)) and len(model.policy_library) > 0


def evaluate_run(folder: Path, n_episodes: int, seed: int) -> dict[str, Any]:
    """All measurements of one run folder (see the module docstring)."""
    args_file = find_args_file(next(folder.glob("*.zip")))
    assert args_file is not None, f"no args.yml in {folder}"
    run = read_run_args(args_file)
    env_name = run.env_id.replace("/", "-")
    final = folder / f"{env_name}.zip"
    weights = [list(w) for w in run.task_weights]
    n_tasks = len(weights)
    task_models = [folder / f"task_{k + 1}_{env_name}.zip" for k in range(n_tasks)]
    env = resolve_env(run.env_id).make()
    bounds = [upper_bound(env, np.asarray(w)) for w in weights]
    env.close()
    has_library = _has_library(final)
    jump_actor, jump_gpi = [], []
    for k in range(n_tasks - 1):
        jump_actor.append(_scores(task_models[k], n_episodes, seed, gpi=False, w=weights[k + 1])[0])
        if has_library:
            jump_gpi.append(_scores(task_models[k], n_episodes, seed, gpi=True, w=weights[k + 1])[0])
    return {
        "folder": os.path.relpath(folder),
        "algo": run.algo,
        "env": run.env_id,
        "tasks": list(run.task_ids),
        "upper_bounds": bounds,
        "final_actor": _scores(final, n_episodes, seed, gpi=False),
        "final_gpi": _scores(final, n_episodes, seed, gpi=True) if has_library else None,
        "library": _library_errors(final, run.env_id, n_episodes, seed) if has_library else [],
        "own_critic_error": [
            _own_critic_error(task_models[k], weights[k], n_episodes, seed) for k in range(n_tasks)
        ],
        "jumpstart_actor": jump_actor,
        "jumpstart_gpi": jump_gpi if has_library else None,
    }


#: The runs x tasks measurements of an evaluation, by the key its summary gives them.
MEASURES = ("final_actor", "final_gpi", "jumpstart_actor", "jumpstart_gpi", "library_error",
            "library_plain_error", "own_critic_error")  # fmt: skip


def measure_matrix(runs: list[dict[str, Any]], key: str) -> list[list[float]] | None:
    """
    :param runs: The runs of one evaluation (the ``runs`` of its JSON).
    :param key: One of :data:`MEASURES`.
    :return: Its runs x tasks matrix, or ``None`` when a run lacks it (no library, or not recorded).
    """
    rows: list[Any]
    if key.startswith("library_"):
        field = key[len("library_") :]
        rows = [[entry.get(field) for entry in run["library"]] for run in runs]
    else:
        rows = [run.get(key) for run in runs]
    if any(not row or any(x is None for x in row) for row in rows):
        return None
    return rows


def evaluation_summary(runs: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """
    The statistics this script prints, of each measure of :data:`MEASURES` the runs hold: the mean over
    runs of each run's mean over tasks with its 95% bootstrap CI, the mean over runs of each task and
    the lowest and highest of those.

    :param runs: The runs of one evaluation.
    :return: By measure: ``mean``, ``ci``, ``per_task``, ``lowest`` and ``highest``.
    """
    found = {}
    for key in MEASURES:
        matrix = measure_matrix(runs, key)
        if matrix is None:
            continue
        stat = summarise(np.asarray(matrix, dtype=float))
        per_task = np.asarray(matrix, dtype=float).mean(axis=0)
        found[key] = {
            "mean": stat.mean,
            "ci": None if stat.ci is None else list(stat.ci),
            "per_task": per_task.tolist(),
            "lowest": float(per_task.min()),
            "highest": float(per_task.max()),
        }
    return found


def _line(name: str, entry: dict[str, Any] | None, runs: int) -> str:
    if entry is None:
        return f"  {name:<34}     n/a"
    ci = "" if entry["ci"] is None else f" [{entry['ci'][0]:.3f}, {entry['ci'][1]:.3f}]"
    return f"  {name:<34} {entry['mean']:7.3f}{ci}  (min over tasks {entry['lowest']:.3f}, {runs} runs)"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path, help="Run folders.")
    parser.add_argument("-n", "--n-episodes", type=int, default=5, help="Episodes per evaluation.")
    parser.add_argument("--seed", type=int, default=0, help="Seed of each evaluation's first reset.")
    parser.add_argument("--json", type=Path, help="Write the measurements here.")
    add_force_argument(parser)
    args = parser.parse_args()
    refuse_existing(parser, args.force, args.json)
    th.set_num_threads(1)
    runs = [evaluate_run(folder, args.n_episodes, args.seed) for folder in args.folders]
    summary = evaluation_summary(runs)
    print(f"{runs[0]['algo']} on {runs[0]['env']}, tasks {runs[0]['tasks']}:")
    acting = "current actor" if runs[0]["final_gpi"] is not None else "its predict"  # SF-DQN's is GPI
    for key, name in (
        ("final_actor", f"final model, {acting}"),
        ("final_gpi", "final model, GPI"),
        ("jumpstart_actor", f"jumpstart, {acting} of task k on k+1"),
        ("jumpstart_gpi", "jumpstart, GPI after task k on k+1"),
        ("library_error", "|psi(s0,a0,chi_i)^T w_i - G_i| final"),
        ("library_plain_error", "plain part, sampled episodes, final"),
        ("own_critic_error", "|Q(s0,a0) - G| own critic at task end"),
    ):
        print(_line(name, summary.get(key), len(runs)))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(
            json.dumps(
                {
                    "provenance": script_provenance(),
                    "n_episodes": args.n_episodes,
                    "seed": args.seed,
                    "runs": runs,
                    "summary": summary,
                },
                indent=1,
            )
        )


if __name__ == "__main__":
    main()
