"""Train one run: validate everything, build the model, then create the run folder and train the schedule.

:func:`prepare` checks every input and builds the envs and the model without writing anything, so bad
input never leaves a run folder behind; :func:`run` creates the folder and trains; :func:`train` does
both.
"""

from __future__ import annotations

import importlib.util
import os
import shlex
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from rich.console import Console
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor

import sb3_cpesfa
from sb3_cpesfa.common.callbacks import TaskScheduleCallback
from sb3_cpesfa.common.io import atomic_write
from sb3_cpesfa.experiment.algos import AlgoSpec, EnvFacts, check_action_space, get_algo
from sb3_cpesfa.experiment.config import (
    RUN_MINIMUMS,
    ResolvedConfig,
    deep_merge,
    model_kwargs,
    parse_hyperparams,
    resolve_config,
)
from sb3_cpesfa.experiment.envs import EnvSpec, feature_dim, normalised_score, resolve_env, upper_bound
from sb3_cpesfa.experiment.errors import ConfigError
from sb3_cpesfa.experiment.folders import (
    ARGS_FILE,
    COMMAND_FILE,
    CONFIG_FILE,
    MONITOR_PREFIX,
    create_run_folder,
    write_text,
    write_yaml,
)
from sb3_cpesfa.experiment.progress import RichProgressCallback
from sb3_cpesfa.experiment.schedule import TaskList, resolve_tasks


@dataclass
class TrainOptions:
    """
    The inputs of a training run, as the CLI's ``train`` takes them (``None``: from the config).

    :param algo: Algorithm name (``cpesfa list``).
    :param env: Env alias or id.
    :param tasks: Task spec of the env's table, e.g. ``"1-9"`` (default: all tasks).
    :param w: One literal task instead of ``tasks``, e.g. ``"1,0,0,0"``.
    :param steps_per_task: Env steps per task.
    :param eval_freq: Evaluate every this many env steps (0: only at the end of each task).
    :param eval_episodes: Episodes per evaluation.
    :param n_envs: Number of training envs.
    :param seed: Seed (``None``: a random one, recorded in ``args.yml``).
    :param log_folder: Root of the run folders.
    :param conf_file: Config file to use instead of ``zoo_configs/<algo>.yml``.
    :param hyperparams: ``key:value`` overrides.
    :param tensorboard_log: TensorBoard log folder.
    :param device: PyTorch device.
    :param save_freq: Save a checkpoint every this many env steps (<= 0: only at task ends).
    :param verbose: SB3 verbosity (1 prints SB3's logger tables).
    :param num_threads: PyTorch CPU threads (``torch.set_num_threads``; ``None``: PyTorch's default).
        1 is often fastest for these small networks, and lets runs share the cores.
    :param command: The command line, recorded in ``command.txt``.
    """

    algo: str = "cpesfa-sac"
    env: str = "reacher"
    tasks: str | None = None
    w: str | None = None
    steps_per_task: int | None = None
    eval_freq: int | None = None
    eval_episodes: int | None = None
    n_envs: int | None = None
    seed: int | None = None
    log_folder: str | os.PathLike[str] = "logs"
    conf_file: str | os.PathLike[str] | None = None
    hyperparams: Sequence[str] = ()
    tensorboard_log: str | None = None
    device: str | None = None
    save_freq: int = -1
    verbose: int | None = None
    num_threads: int | None = None
    command: Sequence[str] = field(default_factory=list)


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
    :param timesteps: Env steps trained.
    :param wall_time_s: Seconds spent in ``learn``.
    :param interrupted: Whether training was stopped by Ctrl-C (the model is saved anyway).
    """

    run_folder: Path
    model_path: Path
    tasks: list[TaskResult]
    timesteps: int
    wall_time_s: float
    interrupted: bool = False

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
            option = "--" + key.replace("_", "-")
            raise ConfigError(f"{option} must be an integer >= {RUN_MINIMUMS[key]}, got {value!r}.")
        settings[key] = int(value)
    return settings


def _check_divisible(config: ResolvedConfig) -> None:
    n_envs = config.run_setting("n_envs")
    for key in ("steps_per_task", "eval_freq"):
        if config.run_setting(key) % n_envs:
            raise ConfigError(f"{key}={config.run_setting(key)} must be a multiple of n_envs={n_envs}.")


def _check_options(options: TrainOptions) -> None:
    if options.num_threads is not None and (isinstance(options.num_threads, bool) or options.num_threads < 1):
        raise ConfigError(f"--num-threads must be an integer >= 1, got {options.num_threads!r}.")
    if options.tensorboard_log is not None and importlib.util.find_spec("tensorboard") is None:
        raise ConfigError("--tensorboard-log needs TensorBoard: pip install tensorboard.")
    if options.device is not None:
        try:
            th.device(options.device)
        except RuntimeError as err:
            raise ConfigError(f"Bad --device {options.device!r}: {err}") from err
    log_folder = Path(options.log_folder)
    if log_folder.exists() and not log_folder.is_dir():
        raise ConfigError(f"--log-folder {log_folder} exists and is not a folder.")
    existing = next(p for p in (log_folder.absolute(), *log_folder.absolute().parents) if p.exists())
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ConfigError(f"Cannot write the run folder under {log_folder}: {existing} is not writable.")
    if options.conf_file is not None and not Path(options.conf_file).is_file():
        raise ConfigError(f"Config file not found: {options.conf_file}")


def _seed(options: TrainOptions, config: ResolvedConfig) -> int:
    seed = options.seed if options.seed is not None else config.hyperparams.get("seed")
    if seed is None:
        return int(np.random.default_rng().integers(2**31 - 1))
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"The seed must be an integer >= 0, got {seed!r}.")
    return int(seed)


def _build_model(
    algo: AlgoSpec,
    config: ResolvedConfig,
    env: VecEnv,
    facts: EnvFacts,
    options: TrainOptions,
    seed: int,
    name: str,
) -> BaseAlgorithm:
    kwargs = model_kwargs(algo, config, facts)
    policy = kwargs.pop("policy")
    kwargs["seed"] = seed
    for key in ("device", "verbose"):
        if getattr(options, key) is not None:
            kwargs[key] = getattr(options, key)
    if options.tensorboard_log is not None:
        kwargs["tensorboard_log"] = os.path.join(options.tensorboard_log, name)  # as rl-zoo3
    try:
        return algo.algo_class(policy, env, **kwargs)
    except (TypeError, ValueError, KeyError, AssertionError, AttributeError) as err:
        raise ConfigError(f"Cannot build {algo.name} with these hyperparameters: {err}") from err


def prepare(options: TrainOptions) -> Experiment:
    """
    Check every input and build the envs and the model; write nothing.

    :param options: The inputs.
    :return: The experiment, ready for :func:`run`.
    :raises ConfigError: for any invalid input.
    """
    algo = get_algo(options.algo)
    env = resolve_env(options.env)
    if options.tasks is not None and options.w is not None:
        raise ConfigError("Give either --tasks or --w, not both.")
    _check_options(options)
    overrides = deep_merge(parse_hyperparams(options.hyperparams), _check_cli_settings(options))
    config = resolve_config(algo, env.env_id, options.conf_file, overrides)
    _check_divisible(config)
    seed = _seed(options, config)
    if options.num_threads is not None:
        th.set_num_threads(options.num_threads)
    train_env = DummyVecEnv([env.make for _ in range(config.run_setting("n_envs"))])
    try:
        facts = EnvFacts(feature_dim(train_env.envs[0]), train_env.observation_space, train_env.action_space)
        check_action_space(algo, env.env_id, facts.action_space)
        tasks = resolve_tasks(env, facts.feature_dim, options.tasks, options.w)
        model = _build_model(algo, config, train_env, facts, options, seed, env.name)
    except BaseException:
        train_env.close()
        raise
    eval_env = DummyVecEnv([lambda: Monitor(env.make())])
    eval_env.seed(seed)
    return Experiment(options, algo, env, tasks, config, seed, model, train_env, eval_env)


def save_model(model: BaseAlgorithm, path: Path) -> None:
    """
    ``model.save(path)``, atomically.

    :param model: The model.
    :param path: The zip file.
    """

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as handle:
            model.save(handle)

    atomic_write(path, write)


class _CheckpointCallback(BaseCallback):
    """Save ``rl_model_<steps>_steps.zip`` every ``save_freq`` env steps (rl-zoo3's names), atomically."""

    def __init__(self, save_freq: int, folder: Path) -> None:
        super().__init__()
        self.save_freq = save_freq
        self.folder = folder
        self._saved = 0

    def _on_step(self) -> bool:
        if self.num_timesteps // self.save_freq > self._saved:
            self._saved = self.num_timesteps // self.save_freq
            save_model(self.model, self.folder / f"rl_model_{self.num_timesteps}_steps.zip")
        return True


def _args_record(exp: Experiment) -> dict[str, Any]:
    options = exp.options
    return {
        "algo": exp.algo.name,
        "env": exp.env.env_id,
        "env_name": exp.env.name,
        "env_arg": options.env,
        "tasks": list(exp.tasks.ids),
        "task_weights": exp.tasks.weights.tolist(),
        "task_spec": options.tasks,
        "w": options.w,
        "steps_per_task": exp.steps_per_task,
        "eval_freq": exp.config.run_setting("eval_freq"),
        "eval_episodes": exp.config.run_setting("eval_episodes"),
        "n_envs": exp.config.run_setting("n_envs"),
        "total_timesteps": exp.total_timesteps,
        "seed": exp.seed,
        "log_folder": os.fspath(options.log_folder),
        "conf_file": None if exp.config.source is None else str(exp.config.source),
        "hyperparams": list(options.hyperparams),
        "tensorboard_log": options.tensorboard_log,
        "device": options.device,
        "save_freq": options.save_freq,
        "verbose": options.verbose,
        "num_threads": options.num_threads,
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
    exp: Experiment, folder: Path, schedule_ref: list[TaskScheduleCallback]
) -> Callable[[int], None]:
    def on_task_end(position: int) -> None:
        schedule = schedule_ref[0]
        done = schedule.evaluations_timesteps and schedule.evaluations_timesteps[-1] == schedule.num_timesteps
        if not done:
            schedule.evaluate()  # every task gets a final evaluation, whatever eval_freq is
        save_model(exp.model, folder / f"task_{position + 1}_{exp.env.name}.zip")

    return on_task_end


def run(exp: Experiment, console: Console | None = None, progress: bool = True) -> RunResult:
    """
    Create the run folder, record the config, and train the task schedule.

    :param exp: A prepared experiment.
    :param console: Where the live progress display draws (default: stderr).
    :param progress: Show the live progress display.
    :return: The run's result.
    """
    folder = create_run_folder(exp.options.log_folder, exp.algo.name, exp.env.name)
    config_folder = folder / exp.env.name
    write_yaml(config_folder / CONFIG_FILE, exp.config.hyperparams)
    write_yaml(config_folder / ARGS_FILE, _args_record(exp))
    write_text(config_folder / COMMAND_FILE, shlex.join(exp.options.command or ["cpesfa", "train"]) + "\n")
    model = exp.model
    model.set_env(VecMonitor(exp.train_env, filename=str(folder / MONITOR_PREFIX)))
    schedule_ref: list[TaskScheduleCallback] = []
    schedule = TaskScheduleCallback(
        exp.tasks.weights,
        exp.steps_per_task,
        eval_env=exp.eval_env,
        eval_freq=exp.config.run_setting("eval_freq"),
        n_eval_episodes=exp.config.run_setting("eval_episodes"),
        log_path=folder,
        on_task_end=_task_end_hook(exp, folder, schedule_ref),
    )
    schedule_ref.append(schedule)
    callbacks: list[BaseCallback] = [schedule]
    if exp.options.save_freq > 0:
        callbacks.append(_CheckpointCallback(exp.options.save_freq, folder))
    display = RichProgressCallback(schedule, exp.tasks, console) if progress else None
    if display is not None:
        callbacks.append(display)
    interrupted = False
    start = time.perf_counter()
    try:
        model.learn(exp.total_timesteps, callback=CallbackList(callbacks), tb_log_name=exp.algo.name)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        wall_time = time.perf_counter() - start
        if display is not None:
            display.on_training_end()
    model_path = folder / f"{exp.env.name}.zip"
    save_model(model, model_path)
    env = model.get_env()
    if env is not None:
        env.close()  # the VecMonitor: closes the monitor file and the training envs
    exp.eval_env.close()
    return RunResult(
        folder, model_path, _final_results(exp, schedule), model.num_timesteps, wall_time, interrupted
    )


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
