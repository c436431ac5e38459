"""Did a run find the goal while it trained? Per task: its training episodes that ended early, its entropy.

For envs whose episodes end at a goal (Grid World, Point Maze) an episode shorter than the time limit
reached it. For each run folder and each task of its schedule: the number of training episodes that
ended in the task (an episode counts for the task it ended in), how many of them were shorter than the
time limit, and, for the SAC family, the entropy coefficient of the model saved at the task's end
(``task_<k>_<EnvName>.zip``): a run that never found the goal shows no early episodes, whatever its
coefficient.

    python benchmarks/goal_episodes.py ../bench/zoo/grid-world/cpesfa_discrete/* --json out.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import torch as th
from outputs import add_force_argument, refuse_existing, script_provenance

from sb3_cpesfa.experiment.algos import get_algo
from sb3_cpesfa.experiment.env_specs import env_name
from sb3_cpesfa.experiment.run_data import RunData, load_run
from sb3_cpesfa.experiment.scores import episode_tasks


def time_limit(env_id: str) -> int:
    """
    :param env_id: A registered env id.
    :return: Its registered time limit (``max_episode_steps``).
    :raises ValueError: for an env registered without one.
    """
    limit = gym.spec(env_id).max_episode_steps
    if limit is None:
        raise ValueError(f"{env_id} has no registered time limit: no episode can be told to end early.")
    return int(limit)


def entropy_coefficient(model_path: Path, algo: str) -> float | None:
    """
    :param model_path: A saved model.
    :param algo: Its algorithm's name.
    :return: Its entropy coefficient (the learned one, or the fixed value), ``None`` for an algorithm
        without one or a missing file.
    """
    if not model_path.is_file():
        return None
    model = get_algo(algo).algo_class.load(model_path, device="cpu")
    log_coef = getattr(model, "log_ent_coef", None)
    if log_coef is not None:
        return float(th.exp(log_coef.detach()).item())
    coef = getattr(model, "ent_coef_tensor", None)
    return None if coef is None else float(coef.item())


def goal_episodes(folder: Path, run: RunData) -> list[dict[str, object]]:
    """
    :param folder: A run folder.
    :param run: Its data (:func:`~sb3_cpesfa.experiment.run_data.load_run`).
    :return: One row per task of its schedule: ``task`` (its id; a literal task: its position),
        ``episodes``, ``reached`` (episodes shorter than the time limit) and ``ent_coef``.
    """
    args = run.args
    limit = time_limit(args.env_id)
    task_of_episode = episode_tasks(run.episode_lengths, args.steps_per_task, len(args.task_weights))
    name = env_name(args.env_id)
    rows: list[dict[str, object]] = []
    for k, task_id in enumerate(args.task_ids):
        lengths = run.episode_lengths[task_of_episode == k]
        rows.append(
            {
                "task": k + 1 if task_id is None else task_id,
                "episodes": len(lengths),
                "reached": int((lengths < limit).sum()),
                "ent_coef": entropy_coefficient(folder / f"task_{k + 1}_{name}.zip", args.algo),
            }
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="Run folders.")
    parser.add_argument("--json", type=Path, help="Also write the rows here.")
    add_force_argument(parser)
    args = parser.parse_args()
    refuse_existing(parser, args.force, args.json)
    results = {}
    for folder in args.runs:
        run = load_run(folder)
        run_args = run.args
        rows = goal_episodes(folder, run)
        results[str(folder)] = {"algo": run_args.algo, "seed": run_args.seed, "tasks": rows}
        print(f"{folder}: {run_args.algo}, seed {run_args.seed}")
        for row in rows:
            coef = "—" if row["ent_coef"] is None else f"{row['ent_coef']:.4f}"
            reached = f"{row['reached']} of {row['episodes']} episodes reached the goal"
            print(f"  task {row['task']}: {reached}; ent_coef {coef}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(
            json.dumps({"provenance": script_provenance(), **results}, indent=1) + "\n", encoding="utf-8"
        )


if __name__ == "__main__":
    main()
