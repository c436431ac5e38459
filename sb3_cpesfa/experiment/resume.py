"""Resume a run in its own folder: :func:`resume_options` reads the options it started with from its
``args.yml``; :func:`prepare_resume` locks the folder, rebuilds the run
(:func:`~sb3_cpesfa.experiment.build.prepare`), checks that its config is unchanged and loads its
latest usable checkpoint, for :func:`~sb3_cpesfa.experiment.run.run` to continue it."""

from __future__ import annotations

import dataclasses
import os
import shlex
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.vec_env import VecEnv

from sb3_cpesfa.experiment.build import prepare
from sb3_cpesfa.experiment.checkpoints import MONITOR_FILE, Checkpoint, list_checkpoints
from sb3_cpesfa.experiment.config import merge_hyperparams
from sb3_cpesfa.experiment.env_specs import import_run_env_module, same_space
from sb3_cpesfa.experiment.errors import ConfigError
from sb3_cpesfa.experiment.folders import (
    ARGS_FILE,
    CONFIG_FILE,
    config_change,
    final_model_path,
    is_zoo_record,
    plain_config,
    read_run_args,
    read_yaml_mapping,
    run_args_file,
    write_yaml,
)
from sb3_cpesfa.experiment.locks import RunLock
from sb3_cpesfa.experiment.options import RESUME_OPTIONS, TrainOptions, options_from_record
from sb3_cpesfa.experiment.prepared import Experiment, close_envs
from sb3_cpesfa.experiment.saved_models import damage_of


def resume_options(
    run_folder: str | os.PathLike[str],
    command: Sequence[str] = (),
    changes: Mapping[str, Any] | None = None,
    hyperparams: Sequence[str] = (),
) -> TrainOptions:
    """
    The options a run was started with, from its ``<EnvName>/args.yml``.

    :param run_folder: The run folder.
    :param command: The command line of the resuming process.
    :param changes: New values of :data:`~sb3_cpesfa.experiment.options.RESUME_OPTIONS` (``device``,
        ``verbose``, ``num_threads``); the other options are the run's.
    :param hyperparams: ``key:value`` overrides after the run's own (a later one wins). They may only
        give back what the run trained with, e.g. a value the config files no longer give
        (``target_entropy:auto`` for a run from before that default changed): :func:`prepare_resume`
        refuses a config that differs from the run's ``config.yml``.
    :return: The options.
    :raises ConfigError: if the folder is not a run folder of ``cpesfa train`` (an rl-zoo3 run is not).
    :raises ValueError: if ``changes`` names another option.
    """
    changes = dict(changes or {})
    others = sorted(set(changes) - set(RESUME_OPTIONS))
    if others:
        raise ValueError(f"A resumed run takes {', '.join(others)} from its args.yml.")
    folder = Path(run_folder)
    args_file = run_args_file(folder) if folder.is_dir() else None
    if args_file is None:
        raise ConfigError(f"{folder} is not a run folder (no <EnvName>/{ARGS_FILE}).")
    data = read_yaml_mapping(args_file)
    if is_zoo_record(data):
        raise ConfigError(
            f"{folder} is a run of rl-zoo3 (python -m sb3_cpesfa.zoo train), which `resume` does not "
            "continue: it continues runs of cpesfa train. Train it again with python -m sb3_cpesfa.zoo "
            "train, or continue one of its models with rl-zoo3's -i MODEL.zip."
        )
    try:
        options = options_from_record(data, command)
    except (KeyError, TypeError, ValueError) as err:
        raise ConfigError(f"{args_file} is not a complete args.yml of a cpesfa run: {err!r}") from err
    import_run_env_module(read_run_args(args_file))  # its own env's module: found, or where it was
    merged = merge_hyperparams(options.hyperparams, hyperparams)
    return dataclasses.replace(options, **changes, hyperparams=merged)


def _load_checkpoint(exp: Experiment, checkpoint: Checkpoint, device: str) -> BaseAlgorithm:
    """Load a checkpoint's model and replay buffer; raise ``ValueError`` naming what is wrong."""
    needs_buffer = issubclass(exp.algo.algo_class, OffPolicyAlgorithm)
    if needs_buffer and checkpoint.buffer_path is None:
        missing = checkpoint.model_path.with_name(f"rl_model_replay_buffer_{checkpoint.steps}_steps.pkl")
        raise ValueError(f"its replay buffer {missing.name} is missing")
    try:
        spaces = _space_updates(checkpoint.model_path, exp.train_env)
        model = exp.algo.algo_class.load(
            checkpoint.model_path, env=exp.train_env, device=device, custom_objects=spaces
        )
    except (
        Exception
    ) as err:  # a truncated zip, a corrupt pickle, a wrong file: not loadable, whatever the type
        cause = damage_of(err) or err  # (SB3 words a damaged zip as "Error: the file ... wasn't a zip-file")
        why = str(cause).removeprefix("Error: ")
        raise ValueError(
            f"{checkpoint.model_path.name} cannot be loaded ({type(cause).__name__}: {why})"
        ) from err
    if checkpoint.buffer_path is not None:
        try:
            model.load_replay_buffer(checkpoint.buffer_path)  # type: ignore[attr-defined]
        except Exception as err:
            name = checkpoint.buffer_path.name
            raise ValueError(f"{name} cannot be loaded ({type(err).__name__}: {err})") from err
    return model


def _space_updates(path: Path, env: VecEnv) -> dict[str, Any]:
    """
    SB3 ``load``'s ``custom_objects`` for a checkpoint whose spaces differ from the env's only in
    dtype (runs checkpointed before the package's envs moved from float64 to float32 observations):
    the env's spaces, which SB3's check then accepts; none for a checkpoint whose spaces match.

    :param path: The checkpoint's model zip.
    :param env: The training env the run resumes with.
    """
    data, _, _ = load_from_zip_file(path, load_data=True, device="cpu")
    updates: dict[str, Any] = {}
    for key in ("observation_space", "action_space"):
        saved, current = (data or {}).get(key), getattr(env, key)
        if saved is not None and saved != current and same_space(saved, current):
            updates[key] = current
    return updates


def _set_aside(checkpoint: Checkpoint) -> list[Path]:
    """Rename an unusable checkpoint's files to ``<name>.unusable`` (kept, but no longer a checkpoint)."""
    moved = []
    for path in (checkpoint.model_path, checkpoint.buffer_path):
        if path is not None and path.exists():
            target = path.with_name(path.name + ".unusable")
            os.replace(path, target)
            moved.append(target)
    return moved


def _record_hyperparams(args_file: Path, hyperparams: list[str], notes: list[str]) -> None:
    """Record in ``args.yml`` the ``hyperparams`` that rebuilt a resumed run's config (those given on
    resume gave back its own values), so that the next resume needs them no more."""
    record = read_yaml_mapping(args_file)
    if list(record.get("hyperparams") or []) == hyperparams:
        return
    write_yaml(args_file, {**record, "hyperparams": hyperparams})
    notes.append(
        f"{args_file.name} now records -params {shlex.join(hyperparams)}: they give the run's own config."
    )


def remove_temporary_files(folder: Path) -> list[Path]:
    """
    Delete the temporary files of interrupted atomic writes (``.<name>.<random>.tmp``, left by a
    ``kill -9`` during a save) in a run folder and its config sub-folder. Call it holding the lock.

    :param folder: A run folder.
    :return: The files deleted.
    """
    removed = []
    for path in [*folder.glob(".*.tmp"), *folder.glob("*/.*.tmp")]:
        if path.is_file():
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed


def truncate_monitor(exp: Experiment, folder: Path) -> None:
    """
    Drop the monitor rows written after the checkpoint a run resumes from, with a note.

    :param exp: A resumed experiment.
    :param folder: Its run folder.
    """
    size = getattr(exp.model, "monitor_bytes", None)
    monitor = folder / MONITOR_FILE
    if isinstance(size, int) and monitor.is_file() and monitor.stat().st_size > size:
        os.truncate(monitor, size)
        exp.notes.append(f"Dropped the rows of {monitor} written after the checkpoint.")


def prepare_resume(options: TrainOptions, run_folder: str | os.PathLike[str]) -> Experiment:
    """
    Lock a run folder, rebuild the run from :func:`resume_options` and load its latest usable
    checkpoint (model with its optimizers and schedule position, and replay buffer), for
    :func:`~sb3_cpesfa.experiment.run.run` to continue in the same folder (it releases the lock).

    A checkpoint that cannot be loaded (truncated, corrupt) or lacks its replay buffer is skipped for
    the one before it, with a note, and its files are renamed to ``<name>.unusable``; temporary files of
    interrupted saves are deleted. ``hyperparams`` given on resume (:func:`resume_options`) that give
    the run's config back are recorded in its ``args.yml``, with a note.

    :param options: The run's options (:func:`resume_options`; ``device``, ``num_threads`` and
        ``verbose`` may be changed).
    :param run_folder: The run folder.
    :return: The experiment.
    :raises ConfigError: if another process holds the folder, it has no usable checkpoint, its config
        changed, or it is finished.
    """
    folder = Path(run_folder)
    lock = RunLock(folder).acquire()
    try:
        return _prepare_resume_locked(options, folder, lock)
    except BaseException:
        lock.release()
        raise


def _check_resumable(exp: Experiment, folder: Path) -> list[Checkpoint]:
    """
    :return: The checkpoints of an unfinished run folder whose config is the experiment's.
    :raises ConfigError: if the run is finished, has no checkpoint, or its config changed.
    """
    final = final_model_path(folder, exp.env.name)
    if final.is_file():
        raise ConfigError(f"{folder} is finished (its final model {final.name} exists): nothing to resume.")
    checkpoints = list_checkpoints(folder)
    if not checkpoints:
        raise ConfigError(
            f"{folder} has no checkpoint to resume from (rl_model_<N>_steps.zip: train with "
            "`save_freq`, or interrupt with Ctrl-C)."
        )
    differences, restore = config_change(
        read_yaml_mapping(folder / exp.env.name / CONFIG_FILE),
        plain_config(exp.config.hyperparams),
        exp.algo.constructor_defaults(),
    )
    if differences:
        hint = (
            f" To resume it as it trained, give its values back: -params {shlex.join(restore)}"
            if restore
            else ""
        )
        raise ConfigError(
            f"The config of {folder} changed since it started ({differences}: {CONFIG_FILE} "
            f"against what {exp.config.source or 'the defaults'} and its `hyperparams` give now).{hint}"
        )
    return checkpoints


def _load_latest(
    exp: Experiment, folder: Path, checkpoints: list[Checkpoint], device: str
) -> tuple[BaseAlgorithm, Checkpoint, list[tuple[Checkpoint, str]]]:
    """
    :return: The model of the latest checkpoint that loads, that checkpoint, and each later one that
        did not load with why.
    :raises ConfigError: if none loads.
    """
    problems: list[tuple[Checkpoint, str]] = []
    for checkpoint in reversed(checkpoints):
        try:
            return _load_checkpoint(exp, checkpoint, device), checkpoint, problems
        except ValueError as err:
            problems.append((checkpoint, str(err)))
    found = "; ".join(f"step {c.steps}: {why}" for c, why in problems)
    raise ConfigError(
        f"{folder} has no usable checkpoint ({found}). Restore the missing files, or start a new run."
    )


def _prepare_resume_locked(options: TrainOptions, folder: Path, lock: RunLock) -> Experiment:
    notes = [] if lock.note is None else [lock.note]
    # The run folder is this one, locked by this process: not a new run's folder to check as empty.
    exp = prepare(dataclasses.replace(options, run_folder=None))
    try:
        checkpoints = _check_resumable(exp, folder)
        model, checkpoint, problems = _load_latest(exp, folder, checkpoints, options.device or "auto")
    except BaseException:
        close_envs(exp)
        raise
    for bad, why in problems:
        moved = ", ".join(p.name for p in _set_aside(bad))
        notes.append(f"Skipped the checkpoint at step {bad.steps}: {why} (kept as {moved}).")
    if problems:
        notes.append(f"Resuming from the checkpoint at step {checkpoint.steps} instead.")
    removed = remove_temporary_files(folder)
    if removed:
        notes.append(f"Deleted {len(removed)} temporary file(s) of interrupted saves.")
    _record_hyperparams(folder / exp.env.name / ARGS_FILE, list(options.hyperparams), notes)
    if options.verbose is not None:
        model.verbose = options.verbose
    model.set_random_seed(exp.seed + model.num_timesteps)  # new RNG streams, reproducible per resume step
    exp.model = model
    exp.run_folder = folder
    exp.resume_from = checkpoint
    exp.lock = lock
    exp.notes = notes
    return exp
