"""The checks of a run's options that need no env or model: the run settings given as options, the
output folders, the config file, the schedule's length and the seed. Each failure is a
:class:`~sb3_cpesfa.experiment.errors.ConfigError` naming the parameter."""

from __future__ import annotations

import dataclasses
import importlib.util
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sb3_cpesfa.common.value_ranges import is_integer
from sb3_cpesfa.experiment.config import RUN_MINIMUMS, ResolvedConfig
from sb3_cpesfa.experiment.errors import ConfigError
from sb3_cpesfa.experiment.locks import LOCK_FILE, is_locked, read_holder
from sb3_cpesfa.experiment.options import TrainOptions, check_device
from sb3_cpesfa.experiment.values import check_seed

if TYPE_CHECKING:
    pass


def check_run_settings(options: TrainOptions) -> dict[str, int]:
    """
    :param options: The inputs.
    :return: The run settings given as options (``steps_per_task``, ``eval_freq``, ``eval_episodes``,
        ``n_envs``), by name, as ints.
    :raises ConfigError: for one that is not an integer at or above its minimum.
    """
    settings = {}
    for key in ("steps_per_task", "eval_freq", "eval_episodes", "n_envs"):
        value = getattr(options, key)
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < RUN_MINIMUMS[key]:
            raise ConfigError(f"`{key}` must be an integer >= {RUN_MINIMUMS[key]}, got {value!r}.")
        settings[key] = int(value)
    return settings


def check_divisible(config: ResolvedConfig, keys: tuple[str, ...] = ("steps_per_task", "eval_freq")) -> None:
    """
    :param config: The resolved config.
    :param keys: The run settings that must be multiples of ``n_envs``.
    :raises ConfigError: for one that is not.
    """
    n_envs = config.run_setting("n_envs")
    for key in keys:
        if config.run_setting(key) % n_envs:
            raise ConfigError(
                f"{key}={config.run_setting(key)} must be a multiple of n_envs={n_envs}: "
                f"give `{key}` as one (or another `n_envs`)."
            )


#: SB3's verbosity levels: 0 no output, 1 info (its logger's tables), 2 debug.
VERBOSITY_LEVELS: tuple[int, ...] = (0, 1, 2)


def check_verbose(verbose: object) -> None:
    """
    :param verbose: An SB3 verbosity given as an option (``None``: the config's).
    :raises ConfigError: unless it is ``None`` or one of SB3's levels, 0, 1 or 2.
    """
    if verbose is None:
        return
    if not is_integer(verbose) or verbose not in VERBOSITY_LEVELS:
        raise ConfigError(
            f"`verbose` must be 0 (no output), 1 (info: SB3's log tables) or 2 (debug), got {verbose!r}."
        )


def check_options(options: TrainOptions) -> None:
    """
    Check the options that the config does not give: checkpoints, threads, TensorBoard, the device,
    the log and run folders (writable, a new run folder empty and not in use) and the config file.

    :param options: The inputs.
    :raises ConfigError: for the first invalid one.
    """
    if isinstance(options.keep_checkpoints, bool) or options.keep_checkpoints < 1:
        raise ConfigError(f"`keep_checkpoints` must be an integer >= 1, got {options.keep_checkpoints!r}.")
    if options.num_threads is not None and (isinstance(options.num_threads, bool) or options.num_threads < 1):
        raise ConfigError(f"`num_threads` must be an integer >= 1, got {options.num_threads!r}.")
    check_verbose(options.verbose)
    if options.tensorboard_log is not None and importlib.util.find_spec("tensorboard") is None:
        raise ConfigError(
            "`tensorboard_log` needs TensorBoard: pip install tensorboard, or the package's tb extra "
            '(pip install "sb3-cpesfa[tb]").'
        )
    if options.device is not None:
        check_device(options.device)
    log_folder = Path(options.log_folder)
    if log_folder.exists() and not log_folder.is_dir():
        raise ConfigError(f"`log_folder` {log_folder} exists and is not a folder.")
    existing = next(p for p in (log_folder.absolute(), *log_folder.absolute().parents) if p.exists())
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ConfigError(f"Cannot write the run folder under {log_folder}: {existing} is not writable.")
    if options.run_folder is not None:
        run_folder = Path(options.run_folder)
        if run_folder.is_dir() and is_locked(run_folder):
            raise ConfigError(
                f"`run_folder` {run_folder} is in use by {folder_holder(run_folder)}: choose another folder."
            )
        if run_folder.exists() and (not run_folder.is_dir() or folder_contents(run_folder)):
            raise ConfigError(
                f"`run_folder` {run_folder} exists and is not an empty folder: choose a new one."
            )
    if options.conf_file is not None and Path(options.conf_file).is_dir():
        raise ConfigError(f"`conf_file` {options.conf_file} is a folder: give a YAML file.")
    if options.conf_file is not None and not Path(options.conf_file).is_file():
        raise ConfigError(f"Config file not found: {options.conf_file}")


def split_timesteps(options: TrainOptions, config: ResolvedConfig, n_tasks: int) -> ResolvedConfig:
    """
    ``n_timesteps``: the schedule's length, as ``steps_per_task`` = n_timesteps / n_tasks.

    :param options: The inputs.
    :param config: The resolved config.
    :param n_tasks: The number of tasks of the schedule.
    :return: The config, with ``steps_per_task`` from ``n_timesteps`` when that is given.
    :raises ConfigError: if both are given, or ``n_timesteps`` does not split evenly over the tasks.
    """
    if options.n_timesteps is None:
        return config
    total = options.n_timesteps
    if options.steps_per_task is not None:
        raise ConfigError("Give either `n_timesteps` or `steps_per_task`, not both.")
    if isinstance(total, bool) or not isinstance(total, (int, np.integer)) or total < n_tasks:
        raise ConfigError(
            f"`n_timesteps` must be an integer >= the number of tasks ({n_tasks}), got {total!r}."
        )
    if total % n_tasks:
        raise ConfigError(f"`n_timesteps` {total} must be a multiple of the number of tasks ({n_tasks}).")
    config = dataclasses.replace(
        config, hyperparams={**config.hyperparams, "steps_per_task": int(total) // n_tasks}
    )
    check_divisible(config)
    return config


def resolve_seed(options: TrainOptions, config: ResolvedConfig) -> int:
    """
    :param options: The inputs.
    :param config: The resolved config.
    :return: The option's seed, else the config's, else a random one.
    :raises ConfigError: for a seed that is not valid.
    """
    seed = options.seed if options.seed is not None else config.hyperparams.get("seed")
    if seed is None:
        return int(np.random.default_rng().integers(2**31 - 1))
    return check_seed(seed)


def folder_holder(folder: Path) -> str:
    """
    :param folder: A locked run folder.
    :return: Who holds its lock, in words.
    """
    record = read_holder(folder) or {}
    return (
        f"process {record.get('pid', '?')} on host {record.get('host', '?')} (lock file {folder / LOCK_FILE})"
    )


def folder_contents(folder: Path) -> list[Path]:
    """
    :param folder: A folder.
    :return: Its entries, but a lock file that no live process holds.
    """
    return [p for p in folder.iterdir() if p.name != LOCK_FILE]
