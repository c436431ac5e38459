"""A prepared run: :class:`Experiment` holds everything a run needs once its inputs are checked and its
envs and model are built, and the helpers that hand back what it holds (its envs, its folder's lock)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pathlib import Path

    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

    from sb3_cpesfa.experiment.algos import AlgoSpec
    from sb3_cpesfa.experiment.checkpoints import Checkpoint
    from sb3_cpesfa.experiment.config import ResolvedConfig
    from sb3_cpesfa.experiment.env_specs import EnvSpec
    from sb3_cpesfa.experiment.locks import RunLock
    from sb3_cpesfa.experiment.options import TrainOptions
    from sb3_cpesfa.experiment.schedule import TaskList


@dataclass
class Experiment:
    """
    A validated run, built but not started: nothing has been written yet.

    :param options: The inputs.
    :param algo: The algorithm.
    :param env: The env.
    :param tasks: The task list.
    :param config: The resolved hyperparameters.
    :param seed: The seed.
    :param model: The model, on the training envs.
    :param train_env: The training envs (not yet monitored).
    :param eval_env: The evaluation env.
    :param run_folder: The run folder (set by :func:`~sb3_cpesfa.experiment.run.run` for a new run, by
        :func:`~sb3_cpesfa.experiment.resume.prepare_resume`).
    :param resume_from: The checkpoint a resumed run continues from.
    :param lock: The run folder's lock while this process holds it.
    :param notes: Things the user should know (a stale lock taken over, a checkpoint skipped, ...).
    """

    options: TrainOptions
    algo: AlgoSpec
    env: EnvSpec
    tasks: TaskList
    config: ResolvedConfig
    seed: int
    model: BaseAlgorithm
    train_env: VecEnv
    eval_env: DummyVecEnv
    run_folder: Path | None = None
    resume_from: Checkpoint | None = None
    lock: RunLock | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def steps_per_task(self) -> int:
        """Env steps per task."""
        return self.config.run_setting("steps_per_task")

    @property
    def total_timesteps(self) -> int:
        """Env steps of the whole schedule."""
        return self.steps_per_task * len(self.tasks)


def close_envs(exp: Experiment) -> None:
    """
    Close the training and evaluation envs of an experiment whose model has not been given its
    monitored envs.

    :param exp: The experiment.
    """
    exp.train_env.close()
    exp.eval_env.close()


def close_training(exp: Experiment) -> None:
    """
    Close the envs of an experiment whose model trains on them: the model's env (the ``VecMonitor``,
    which closes the monitor file and the training envs) and the evaluation env.

    :param exp: The experiment.
    """
    env = exp.model.get_env()
    if env is not None:
        env.close()
    exp.eval_env.close()


def release_lock(exp: Experiment) -> None:
    """
    Release the run folder's lock if this process holds it (it never raises: a lock file that cannot be
    removed is left empty, with a note in ``exp.notes``).

    :param exp: The experiment.
    """
    if exp.lock is not None:
        note = exp.lock.release()
        exp.lock = None
        if note is not None:
            exp.notes.append(note)
