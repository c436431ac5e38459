"""Train one run: validate everything, build the model, then create the run folder and train the schedule.

:func:`prepare` checks every input and builds the envs and the model without writing anything, so bad
input never leaves a run folder behind; :func:`run` creates the folder and trains; :func:`train` does
both. :func:`prepare_resume` rebuilds a run from its folder and its latest checkpoint, for :func:`run`
to continue it in the same folder.

Every file is written atomically, and one process at a time writes a run folder
(:class:`~sb3_cpesfa.experiment.locks.RunLock`). Training stops at the first non-finite number
(:class:`~sb3_cpesfa.common.safety.FiniteCheckCallback`; :class:`TrainingDiverged`, nothing saved), at
a failed write (:class:`WriteFailed`, e.g. a full disk) and cleanly at the first SIGINT/SIGTERM (a
checkpoint is saved). See ``docs/reliability.md``.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import inspect
import os
import shlex
import shutil
import signal
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from rich.console import Console
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.monitor import Monitor, ResultsWriter
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor

import sb3_cpesfa
from sb3_cpesfa.common.buffers import EnvContractError
from sb3_cpesfa.common.callbacks import TaskScheduleCallback
from sb3_cpesfa.common.safety import FiniteCheckCallback, NonFiniteError
from sb3_cpesfa.experiment.algos import (
    AlgoSpec,
    EnvFacts,
    check_action_space,
    check_record_algorithms,
    get_algo,
    keeps_policy_library,
    library_algo_names,
)
from sb3_cpesfa.experiment.checkpoints import (
    MONITOR_FILE,
    Checkpoint,
    RunCheckpointCallback,
    latest_checkpoint,
    list_checkpoints,
    prune_checkpoints,
    save_checkpoint,
    save_model,
    save_model_as,
)
from sb3_cpesfa.experiment.config import (
    RUN_MINIMUMS,
    ResolvedConfig,
    deep_merge,
    merge_hyperparams,
    model_kwargs,
    parse_hyperparams,
    resolve_config,
)
from sb3_cpesfa.experiment.env_specs import (
    EnvSpec,
    feature_dim,
    import_env_module,
    normalised_score,
    resolve_env,
    same_space,
    upper_bound,
)
from sb3_cpesfa.experiment.errors import (
    EXIT_INTERRUPTED,
    EXIT_TERMINATED,
    ConfigError,
    StoppedBeforeTraining,
    TrainingDiverged,
    WriteFailed,
)
from sb3_cpesfa.experiment.folders import (
    ARGS_FILE,
    COMMAND_FILE,
    CONFIG_FILE,
    MONITOR_PREFIX,
    config_change,
    create_run_folder,
    final_model_path,
    plain_config,
    read_yaml_mapping,
    run_args_file,
    write_text,
    write_yaml,
)
from sb3_cpesfa.experiment.interrupt import StopOnSignalCallback, StopSignals
from sb3_cpesfa.experiment.locks import LOCK_FILE, RunLock, is_locked, read_holder
from sb3_cpesfa.experiment.options import (
    RESUME_OPTIONS,
    TrainOptions,
    check_device,
    options_from_record,
    record_options,
)
from sb3_cpesfa.experiment.progress import RichProgressCallback
from sb3_cpesfa.experiment.schedule import TaskList, resolve_tasks
from sb3_cpesfa.experiment.values import check_seed, check_values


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
    :param run_folder: The run folder (set by :func:`run` for a new run, by :func:`prepare_resume`).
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


@dataclass(frozen=True)
class TaskResult:
    """
    The final evaluation of one task of the schedule.

    :param position: 0-based position in the schedule.
    :param task_id: Id in the env's task table (``None`` for a literal task).
    :param w: The task weights.
    :param mean: Mean evaluation return (``None`` without evaluation).
    :param std: Its standard deviation over episodes.
    :param upper_bound: The env's bound on the return (``None`` if it has none).
    :param score: ``mean / upper_bound`` (``None`` if not defined).
    """

    position: int
    task_id: int | None
    w: list[float]
    mean: float | None
    std: float | None
    upper_bound: float | None
    score: float | None


@dataclass(frozen=True)
class RunResult:
    """
    What a training run produced.

    :param run_folder: The run folder.
    :param model_path: The final model.
    :param tasks: The final evaluation of each task.
    :param timesteps: Env steps trained by this call (a resumed run counts from its checkpoint).
    :param wall_time_s: Seconds spent in ``learn``.
    :param interrupted: Whether training was stopped by SIGINT/SIGTERM before the end of the schedule
        (``model_path`` is then the checkpoint saved at that step).
    :param signal: The signal that came during training (``None`` if none); with ``interrupted`` false
        it came after the last step (during the final evaluation): the run is complete.
    """

    run_folder: Path
    model_path: Path
    tasks: list[TaskResult]
    timesteps: int
    wall_time_s: float
    interrupted: bool = False
    signal: int | None = None

    @property
    def exit_status(self) -> int:
        """The exit status of a process that ran it: 0, or after a signal 130 (SIGINT) or 143 (SIGTERM)."""
        if self.signal is None:
            return 0
        return EXIT_TERMINATED if self.signal == signal.SIGTERM else EXIT_INTERRUPTED

    @property
    def steps_per_second(self) -> float:
        """Training speed in env steps per second."""
        return self.timesteps / self.wall_time_s if self.wall_time_s > 0 else float("nan")


def _check_cli_settings(options: TrainOptions) -> dict[str, int]:
    settings = {}
    for key in ("steps_per_task", "eval_freq", "eval_episodes", "n_envs"):
        value = getattr(options, key)
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < RUN_MINIMUMS[key]:
            raise ConfigError(f"`{key}` must be an integer >= {RUN_MINIMUMS[key]}, got {value!r}.")
        settings[key] = int(value)
    return settings


def _check_divisible(config: ResolvedConfig, keys: tuple[str, ...] = ("steps_per_task", "eval_freq")) -> None:
    n_envs = config.run_setting("n_envs")
    for key in keys:
        if config.run_setting(key) % n_envs:
            raise ConfigError(
                f"{key}={config.run_setting(key)} must be a multiple of n_envs={n_envs}: "
                f"give `{key}` as one (or another `n_envs`)."
            )


def _check_options(options: TrainOptions) -> None:
    if isinstance(options.keep_checkpoints, bool) or options.keep_checkpoints < 1:
        raise ConfigError(f"`keep_checkpoints` must be an integer >= 1, got {options.keep_checkpoints!r}.")
    if options.num_threads is not None and (isinstance(options.num_threads, bool) or options.num_threads < 1):
        raise ConfigError(f"`num_threads` must be an integer >= 1, got {options.num_threads!r}.")
    if options.tensorboard_log is not None and importlib.util.find_spec("tensorboard") is None:
        raise ConfigError("`tensorboard_log` needs TensorBoard: pip install tensorboard.")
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
                f"`run_folder` {run_folder} is in use by {_holder(run_folder)}: choose another folder."
            )
        if run_folder.exists() and (not run_folder.is_dir() or _contents(run_folder)):
            raise ConfigError(
                f"`run_folder` {run_folder} exists and is not an empty folder: choose a new one."
            )
    if options.conf_file is not None and Path(options.conf_file).is_dir():
        raise ConfigError(f"`conf_file` {options.conf_file} is a folder: give a YAML file.")
    if options.conf_file is not None and not Path(options.conf_file).is_file():
        raise ConfigError(f"Config file not found: {options.conf_file}")


def _split_timesteps(options: TrainOptions, config: ResolvedConfig, n_tasks: int) -> ResolvedConfig:
    """``n_timesteps``: the schedule's length, as ``steps_per_task`` = n_timesteps / n_tasks."""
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
    _check_divisible(config)
    return config


def _holder(folder: Path) -> str:
    record = read_holder(folder) or {}
    return (
        f"process {record.get('pid', '?')} on host {record.get('host', '?')} (lock file {folder / LOCK_FILE})"
    )


def _contents(folder: Path) -> list[Path]:
    """The entries of a folder, but a lock file that no live process holds."""
    return [p for p in folder.iterdir() if p.name != LOCK_FILE]


def _seed(options: TrainOptions, config: ResolvedConfig) -> int:
    seed = options.seed if options.seed is not None else config.hyperparams.get("seed")
    if seed is None:
        return int(np.random.default_rng().integers(2**31 - 1))
    return check_seed(seed)


def constructor_default(cls: type, name: str) -> Any:
    """
    :param cls: A class.
    :param name: A constructor parameter.
    :return: Its default in the first constructor of the MRO that has it (``None`` if none does).
    """
    for klass in cls.__mro__:
        init = vars(klass).get("__init__")
        if init is None or klass is object:
            continue
        param = inspect.signature(init).parameters.get(name)
        if param is not None and param.default is not inspect.Parameter.empty:
            return param.default
    return None


def _build_model(
    algo: AlgoSpec,
    config: ResolvedConfig,
    env: VecEnv,
    facts: EnvFacts,
    options: TrainOptions,
    seed: int,
    name: str,
    total_timesteps: int,
) -> BaseAlgorithm:
    kwargs = model_kwargs(algo, config, facts)
    policy = kwargs.pop("policy")
    check_values(algo.algo_class, algo.policy_class, kwargs)
    buffer_size = kwargs.get("buffer_size", constructor_default(algo.algo_class, "buffer_size"))
    if isinstance(buffer_size, int) and not isinstance(buffer_size, bool) and buffer_size > total_timesteps:
        kwargs["buffer_size"] = total_timesteps  # a larger buffer is never filled, but preallocated
    kwargs["seed"] = seed
    for key in ("device", "verbose"):
        if getattr(options, key) is not None:
            kwargs[key] = getattr(options, key)
    if options.tensorboard_log is not None:
        kwargs["tensorboard_log"] = os.path.join(options.tensorboard_log, name)  # as rl-zoo3
    try:
        return algo.algo_class(policy, env, **kwargs)
    except (
        TypeError,
        ValueError,
        KeyError,
        AssertionError,
        AttributeError,
        RuntimeError,
        ArithmeticError,
    ) as err:
        raise ConfigError(f"Cannot build {algo.name} with these hyperparameters: {err}") from err


def prepare(options: TrainOptions) -> Experiment:
    """
    Check every input and build the envs and the model; write nothing.

    :param options: The inputs.
    :return: The experiment, ready for :func:`run`.
    :raises ConfigError: for any invalid input.
    """
    algo = get_algo(options.algo)
    env = resolve_env(import_env_module(options.env))
    if options.tasks is not None and options.w is not None:
        raise ConfigError("Give either `tasks` or `w`, not both.")
    _check_options(options)
    overrides = deep_merge(parse_hyperparams(options.hyperparams), _check_cli_settings(options))
    config = resolve_config(algo, env.env_id, options.conf_file, overrides)
    # (with n_timesteps, steps_per_task is known and checked once the tasks are)
    _check_divisible(
        config, ("eval_freq",) if options.n_timesteps is not None else ("steps_per_task", "eval_freq")
    )
    seed = _seed(options, config)
    device = config.hyperparams.get("device")
    if device is not None and options.device is None:  # (the option, checked above, wins)
        if not isinstance(device, str):
            raise ConfigError(f"Bad value for hyperparameter device: expected a string, got {device!r}.")
        check_device(device, "hyperparameter device")
    if options.num_threads is not None:
        th.set_num_threads(options.num_threads)
    train_env = DummyVecEnv([env.make for _ in range(config.run_setting("n_envs"))])
    try:
        facts = EnvFacts(feature_dim(train_env.envs[0]), train_env.observation_space, train_env.action_space)
        check_action_space(algo, env.env_id, facts.action_space)
        check_record_algorithms(env.env_id)
        tasks = resolve_tasks(env, facts.feature_dim, options.tasks, options.w)
        config = _split_timesteps(options, config, len(tasks))
        total = config.run_setting("steps_per_task") * len(tasks)
        model = _build_model(algo, config, train_env, facts, options, seed, env.name, total)
        if options.eval_gpi and not keeps_policy_library(model):
            raise ConfigError(
                f"`eval_gpi` needs an algorithm with a policy library ({', '.join(library_algo_names())}); "
                f"this {algo.name} model keeps none ({algo.summary}). Train without `eval_gpi`."
            )
    except BaseException:
        train_env.close()
        raise
    eval_env = DummyVecEnv([lambda: Monitor(env.make())])
    eval_env.seed(seed)
    return Experiment(options, algo, env, tasks, config, seed, model, train_env, eval_env)


def resolved_options(exp: Experiment) -> TrainOptions:
    """
    :param exp: A prepared experiment.
    :return: Its options with what :func:`prepare` resolved filled in (the algorithm's registry name,
        the run settings, the seed, the config file; ``n_timesteps`` as ``steps_per_task``): what
        ``args.yml`` records, so that a resume repeats the run exactly.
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


def _args_record(exp: Experiment) -> dict[str, Any]:
    """``args.yml``: rl-zoo3's keys (which :func:`~sb3_cpesfa.experiment.folders.read_run_args` and
    rl-zoo3's scripts read) and the resolved options (:func:`record_options`, read by a resume)."""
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
        "sb3_cpesfa_version": sb3_cpesfa.__version__,
    }


def _final_results(exp: Experiment, schedule: TaskScheduleCallback) -> list[TaskResult]:
    bound_env = exp.eval_env.envs[0]
    results = []
    for position, (task_id, w) in enumerate(zip(exp.tasks.ids, exp.tasks.weights, strict=True)):
        returns = [
            r
            for r, k in zip(schedule.evaluations_results, schedule.evaluations_tasks, strict=True)
            if k == position
        ]
        bound = upper_bound(bound_env, w)
        mean = float(np.mean(returns[-1])) if returns else None
        std = float(np.std(returns[-1])) if returns else None
        score = None if mean is None else normalised_score(mean, bound)
        results.append(TaskResult(position, task_id, w.tolist(), mean, std, bound, score))
    return results


def _task_end_hook(
    exp: Experiment, folder: Path, schedule_ref: list[TaskScheduleCallback], saved_at: dict[Path, int]
) -> Callable[[int], None]:
    def on_task_end(position: int) -> None:
        schedule = schedule_ref[0]
        done = schedule.evaluations_timesteps and schedule.evaluations_timesteps[-1] == schedule.num_timesteps
        if not done:
            schedule.evaluate()  # every task gets a final evaluation, whatever eval_freq is
        path = folder / f"task_{position + 1}_{exp.env.name}.zip"
        save_model(exp.model, path)
        saved_at[path] = exp.model.num_timesteps

    return on_task_end


def _monitor(exp: Experiment, folder: Path) -> VecMonitor:
    filename = str(folder / MONITOR_PREFIX)
    if exp.resume_from is None:
        return VecMonitor(exp.train_env, filename=filename)
    monitor = VecMonitor(exp.train_env)  # SB3's VecMonitor always truncates: append to the file ourselves
    header: dict[str, float | str] = {"t_start": monitor.t_start, "env_id": exp.env.env_id}
    monitor.results_writer = ResultsWriter(filename, header=header, override_existing=False)
    return monitor


def last_good_model(folder: Path) -> Path | None:
    """
    :param folder: A run folder.
    :return: Its latest checkpoint's model, else its latest task-end model, else ``None``.
    """
    checkpoint = latest_checkpoint(folder)
    if checkpoint is not None:
        return checkpoint.model_path
    task_models = sorted(folder.glob("task_*_*.zip"), key=lambda path: path.stat().st_mtime)
    return task_models[-1] if task_models else None


def _close(exp: Experiment) -> None:
    env = exp.model.get_env()
    if env is not None:
        env.close()  # the VecMonitor: closes the monitor file and the training envs
    exp.eval_env.close()


def _release(exp: Experiment) -> None:
    if exp.lock is not None:
        exp.lock.release()
        exp.lock = None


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


def _truncate_monitor(exp: Experiment, folder: Path) -> None:
    """Drop the monitor rows written after the checkpoint a run resumes from."""
    size = getattr(exp.model, "monitor_bytes", None)
    monitor = folder / MONITOR_FILE
    if isinstance(size, int) and monitor.is_file() and monitor.stat().st_size > size:
        os.truncate(monitor, size)
        exp.notes.append(f"Dropped the rows of {monitor} written after the checkpoint.")


def _create_folder(exp: Experiment) -> Path:
    """Create (or take the empty ``--run-folder``), lock it and write the run's config files."""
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
    if _contents(folder):
        lock.release()
        raise ConfigError(
            f"`run_folder` {folder} is not empty any more (another run wrote there): choose a new one."
        )
    exp.lock, exp.run_folder = lock, folder
    config_folder = folder / exp.env.name
    try:
        write_yaml(config_folder / CONFIG_FILE, exp.config.hyperparams)
        write_yaml(config_folder / ARGS_FILE, _args_record(exp))
        write_text(config_folder / COMMAND_FILE, shlex.join(options.command or ["cpesfa", "train"]) + "\n")
    except OSError as err:
        shutil.rmtree(folder if created else config_folder, ignore_errors=True)
        _release(exp)
        if not created:
            (folder / LOCK_FILE).unlink(missing_ok=True)
        exp.run_folder = None
        raise ConfigError(
            f"Cannot write the run folder {folder}: {err.strerror or err}. Nothing was kept; free some "
            "space or choose another `log_folder`."
        ) from err
    return folder


def run(exp: Experiment, console: Console | None = None, progress: bool = True) -> RunResult:
    """
    Create and lock the run folder (or take a resumed run's, locked by :func:`prepare_resume`), record
    the config, and train the task schedule.

    The first SIGINT or SIGTERM stops training at the next env step and saves a checkpoint (model,
    replay buffer, schedule position) at that step; a second one acts at once (SIGINT raises
    ``KeyboardInterrupt`` and nothing more is saved). A signal that comes after the last step (during
    the final evaluation) lets the run finish: the final model is written. One that comes while the run
    is being set up (its folder created, its envs wrapped) stops it before its first step
    (:class:`~sb3_cpesfa.experiment.errors.StoppedBeforeTraining`; a new run's folder is removed again).
    A non-finite number stops training without saving anything more; so does a failed write.

    :param exp: A prepared experiment (:func:`prepare` or :func:`prepare_resume`).
    :param console: Where the live progress display draws (default: stderr).
    :param progress: Show the live progress display.
    :return: The run's result.
    :raises ConfigError: if the run folder cannot be created or another process holds it (nothing kept),
        or the env breaks the SF task contract while training (no valid ``info["phi"]``; a new run's
        folder is removed unless a model was saved before).
    :raises TrainingDiverged: at a non-finite loss, φ, reward, gradient or parameter.
    :raises WriteFailed: when a file of the run cannot be written (e.g. a full disk).
    :raises StoppedBeforeTraining: at a signal before the first step.
    """
    # From here on the first signal only sets a flag: one during the set-up stops the run before its
    # first step (a new run's folder removed again), one during the final saves lets them finish.
    signals = StopSignals()
    given = exp.options.run_folder
    existed = given is not None and Path(given).exists()  # an empty --run-folder: kept, emptied again
    with signals:
        try:
            if exp.resume_from is None:
                folder = _create_folder(exp)
            else:
                assert exp.run_folder is not None, "a resumed experiment knows its run folder"
                folder = exp.run_folder
                _truncate_monitor(exp, folder)
        except BaseException:
            _release(exp)
            _close_envs(exp)
            raise
        try:
            return _train_in(exp, folder, console, progress, signals)
        except StoppedBeforeTraining:
            _release(exp)
            _discard_new_run(exp, folder, existed)
            raise
        except EnvContractError as err:
            _release(exp)
            kept = list(folder.glob("*.zip"))  # a model saved before the env broke the contract stays
            if not kept:
                _discard_new_run(exp, folder, existed)
            where = f"; the run folder {folder} keeps what was saved before" if kept else ""
            raise ConfigError(f"{err} (at step {exp.model.num_timesteps}{where})") from err
        finally:
            _release(exp)


def _discard_new_run(exp: Experiment, folder: Path, existed: bool) -> None:
    """Remove what a new run wrote in its folder (the folder too, unless the user gave it, empty)."""
    if exp.resume_from is not None:
        return
    for entry in folder.iterdir() if existed else [folder]:
        shutil.rmtree(entry) if entry.is_dir() else entry.unlink()
    exp.run_folder = None


def _close_envs(exp: Experiment) -> None:
    exp.train_env.close()
    exp.eval_env.close()


def _train_in(
    exp: Experiment, folder: Path, console: Console | None, progress: bool, signals: StopSignals
) -> RunResult:
    model = exp.model
    try:
        model.set_env(_monitor(exp, folder))  # force_reset: the first step resets the envs (resumed too)
    except OSError as err:
        _close_envs(exp)
        raise WriteFailed(err, folder, last_good_model(folder)) from err
    schedule_ref: list[TaskScheduleCallback] = []
    saved_at: dict[Path, int] = {}  # task-end models written by this process, and their step
    on_task_end = _task_end_hook(exp, folder, schedule_ref, saved_at)
    schedule = TaskScheduleCallback(
        exp.tasks.weights,
        exp.steps_per_task,
        eval_env=exp.eval_env,
        eval_freq=exp.config.run_setting("eval_freq"),
        n_eval_episodes=exp.config.run_setting("eval_episodes"),
        log_path=folder,
        eval_gpi=exp.options.eval_gpi,
        on_task_end=on_task_end,
    )
    schedule_ref.append(schedule)
    # The finite check first: a non-finite step must not reach a task-end save or a checkpoint.
    finite_check = FiniteCheckCallback()
    callbacks: list[BaseCallback] = [finite_check, schedule, StopOnSignalCallback(signals)]
    checkpoints = None
    if exp.options.save_freq > 0:
        checkpoints = RunCheckpointCallback(exp.options.save_freq, folder, exp.options.keep_checkpoints)
        callbacks.append(checkpoints)
    display = RichProgressCallback(schedule, exp.tasks, console) if progress else None
    if display is not None:
        callbacks.append(display)
    remaining = exp.total_timesteps - model.num_timesteps
    if signals.signum is not None:
        _close(exp)
        raise StoppedBeforeTraining(signals.signum, folder if exp.resume_from is not None else None)
    start = time.perf_counter()
    wall_time = 0.0
    try:
        try:
            model.learn(
                remaining,
                callback=CallbackList(callbacks),
                tb_log_name=exp.algo.name,
                reset_num_timesteps=exp.resume_from is None,
            )
        finally:
            wall_time = time.perf_counter() - start
            finite_check.on_training_end()  # unhooks the optimizers, also when learn raised
            if display is not None:
                display.on_training_end()
        complete = model.num_timesteps >= exp.total_timesteps
        if complete:
            if remaining <= 0:  # resumed at the last step: only the final evaluation and saves were left
                on_task_end(len(exp.tasks) - 1)
            if checkpoints is not None:
                checkpoints.flush()
            model_path = final_model_path(folder, exp.env.name)
            last_task = folder / f"task_{len(exp.tasks)}_{exp.env.name}.zip"
            same = saved_at.get(last_task) == model.num_timesteps  # nothing trained since: the same model
            save_model_as(model, model_path, last_task if same else None)
            # Finished: earlier checkpoints were fallbacks for an interrupted run; the last one stays.
            prune_checkpoints(folder, 1)
        else:  # stopped by a signal before the end
            model_path = save_checkpoint(model, folder, exp.options.keep_checkpoints).model_path
    except NonFiniteError as err:
        _close(exp)
        raise TrainingDiverged(str(err), folder, last_good_model(folder)) from err
    except OSError as err:
        _close(exp)
        raise WriteFailed(err, folder, last_good_model(folder)) from err
    except BaseException:  # a second Ctrl-C: stop at once, save nothing more
        _close(exp)
        raise
    _close(exp)
    trained = model.num_timesteps - (0 if exp.resume_from is None else exp.resume_from.steps)
    return RunResult(
        folder,
        model_path,
        _final_results(exp, schedule),
        trained,
        wall_time,
        not complete,
        signals.signum,
    )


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
    :raises ConfigError: if the folder is not a run folder.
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
    try:
        options = options_from_record(data, command)
    except (KeyError, TypeError, ValueError) as err:
        raise ConfigError(f"{args_file} is not a complete args.yml of a cpesfa run: {err!r}") from err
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
        raise ValueError(
            f"{checkpoint.model_path.name} cannot be loaded ({type(err).__name__}: {err})"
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


def prepare_resume(options: TrainOptions, run_folder: str | os.PathLike[str]) -> Experiment:
    """
    Lock a run folder, rebuild the run from :func:`resume_options` and load its latest usable
    checkpoint (model with its optimizers and schedule position, and replay buffer), for :func:`run` to
    continue in the same folder (:func:`run` releases the lock).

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


def _prepare_resume_locked(options: TrainOptions, folder: Path, lock: RunLock) -> Experiment:
    notes = [] if lock.note is None else [lock.note]
    # The run folder is this one, locked by this process: not a new run's folder to check as empty.
    exp = prepare(dataclasses.replace(options, run_folder=None))
    try:
        final = final_model_path(folder, exp.env.name)
        if final.is_file():
            raise ConfigError(
                f"{folder} is finished (its final model {final.name} exists): nothing to resume."
            )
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
        problems: list[tuple[Checkpoint, str]] = []
        for checkpoint in reversed(checkpoints):
            try:
                model = _load_checkpoint(exp, checkpoint, options.device or "auto")
                break
            except ValueError as err:
                problems.append((checkpoint, str(err)))
        else:
            found = "; ".join(f"step {c.steps}: {why}" for c, why in problems)
            raise ConfigError(
                f"{folder} has no usable checkpoint ({found}). Restore the missing files, or start a new run."
            )
    except BaseException:
        _close_envs(exp)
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


def train(options: TrainOptions, console: Console | None = None, progress: bool = True) -> RunResult:
    """
    :func:`prepare` then :func:`run`.

    :param options: The inputs.
    :param console: Where the live progress display draws.
    :param progress: Show the live progress display.
    :return: The run's result.
    :raises ConfigError: for invalid input (before anything is written).
    """
    return run(prepare(options), console, progress)
