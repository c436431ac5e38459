"""A new run's folder: :func:`create_folder` creates (or takes the empty ``run_folder``), locks it and
writes the run's records (``config.yml`` of
:func:`~sb3_cpesfa.experiment.config.recorded_hyperparams`, ``args.yml`` of :func:`resolved_options`,
``command.txt``);
:func:`discard_new_run` removes them again when the run stops before it trained."""

from __future__ import annotations

import dataclasses
import json
import shlex
import shutil
from pathlib import Path
from typing import Any

import sb3_cpesfa
from sb3_cpesfa.experiment.config import recorded_hyperparams
from sb3_cpesfa.experiment.env_specs import env_source
from sb3_cpesfa.experiment.errors import ConfigError
from sb3_cpesfa.experiment.folders import (
    ARGS_FILE,
    COMMAND_FILE,
    CONFIG_FILE,
    PROVENANCE_FILE,
    create_run_folder,
    write_text,
    write_yaml,
)
from sb3_cpesfa.experiment.input_checks import folder_contents
from sb3_cpesfa.experiment.locks import LOCK_FILE, RunLock
from sb3_cpesfa.experiment.options import TrainOptions, record_options
from sb3_cpesfa.experiment.prepared import Experiment, release_lock
from sb3_cpesfa.experiment.provenance import provenance


def resolved_options(exp: Experiment) -> TrainOptions:
    """
    :param exp: A prepared experiment.
    :return: Its options with what :func:`~sb3_cpesfa.experiment.build.prepare` resolved filled in
        (the algorithm's registry name, the run settings, the seed, the config file; ``n_timesteps`` as
        ``steps_per_task``): what ``args.yml`` records, so that a resume repeats the run exactly.
    """
    return dataclasses.replace(
        exp.options,
        algo=exp.algo.name,
        steps_per_task=exp.steps_per_task,
        n_timesteps=None,
        eval_freq=exp.config.run_setting("eval_freq"),
        eval_episodes=exp.config.run_setting("eval_episodes"),
        n_envs=exp.config.run_setting("n_envs"),
        seed=exp.seed,
        conf_file=None if exp.config.source is None else exp.config.source.absolute(),
    )


def args_record(exp: Experiment) -> dict[str, Any]:
    """
    :param exp: A prepared experiment.
    :return: Its ``args.yml``: rl-zoo3's keys (which
        :func:`~sb3_cpesfa.experiment.folders.read_run_args` and rl-zoo3's scripts read) and the
        resolved options (:func:`~sb3_cpesfa.experiment.options.record_options`, read by a resume), and
        where the env's code lies (:func:`~sb3_cpesfa.experiment.env_specs.env_source`, for the
        messages of a later command that cannot find it).
    """
    record = record_options(resolved_options(exp))
    return {
        "algo": record.pop("algo"),
        "env": exp.env.env_id,
        "env_name": exp.env.name,
        "tasks": list(exp.tasks.ids),
        "task_weights": exp.tasks.weights.tolist(),
        **record,
        "total_timesteps": exp.total_timesteps,
        "n_timesteps": exp.total_timesteps,
        "env_kwargs": None,  # rl-zoo3's enjoy reads it
        **env_source(exp.env.env_id, exp.options.env),
        "sb3_cpesfa_version": sb3_cpesfa.__version__,
    }


def create_folder(exp: Experiment) -> Path:
    """
    Create the next free run folder (or take the empty ``run_folder``), lock it and write the run's
    config files; the experiment then holds the folder and its lock.

    :param exp: A prepared new run.
    :return: The run folder.
    :raises ConfigError: if another run wrote to the folder first, or the files cannot be written
        (nothing is kept).
    """
    options = exp.options
    created = True
    if options.run_folder is None:
        folder = create_run_folder(options.log_folder, exp.algo.name, exp.env.name)
    else:
        folder = Path(options.run_folder)
        created = not folder.exists()
        folder.mkdir(parents=True, exist_ok=True)  # new or empty: checked by prepare()
    lock = RunLock(folder).acquire()  # another process that got there first keeps its folder
    if lock.note is not None:
        exp.notes.append(lock.note)
    if folder_contents(folder):
        lock.release()
        raise ConfigError(
            f"`run_folder` {folder} is not empty any more (another run wrote there): choose a new one."
        )
    exp.lock, exp.run_folder = lock, folder
    config_folder = folder / exp.env.name
    try:
        write_yaml(config_folder / CONFIG_FILE, recorded_hyperparams(exp.algo, exp.config.hyperparams))
        write_yaml(config_folder / ARGS_FILE, args_record(exp))
        command = options.command or ["cpesfa", "train"]
        write_text(config_folder / COMMAND_FILE, shlex.join(command) + "\n")
        block = provenance(command, threads=options.num_threads)  # the threads are set later
        write_text(config_folder / PROVENANCE_FILE, json.dumps({"provenance": block}, indent=2) + "\n")
    except OSError as err:
        shutil.rmtree(folder if created else config_folder, ignore_errors=True)
        release_lock(exp)
        if not created:
            (folder / LOCK_FILE).unlink(missing_ok=True)
        exp.run_folder = None
        raise ConfigError(
            f"Cannot write the run folder {folder}: {err.strerror or err}. Nothing was kept; free some "
            "space or choose another `log_folder`."
        ) from err
    return folder


def discard_new_run(exp: Experiment, folder: Path, existed: bool) -> None:
    """
    Remove what a new run wrote in its folder (the folder too, unless the user gave it, empty); a
    resumed run keeps its folder as it is.

    :param exp: The experiment.
    :param folder: Its run folder.
    :param existed: Whether the folder existed before the run (an empty ``run_folder``).
    """
    if exp.resume_from is not None:
        return
    for entry in folder.iterdir() if existed else [folder]:
        shutil.rmtree(entry) if entry.is_dir() else entry.unlink()
    exp.run_folder = None
