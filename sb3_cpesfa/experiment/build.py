"""Build a run without writing anything: :func:`prepare` checks every input, resolves the config, the
tasks and the seed, and builds the training and evaluation envs and the model (:func:`build_model`),
so that bad input never leaves a run folder behind."""

from __future__ import annotations

import inspect
import os
from typing import Any

import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from sb3_cpesfa.experiment.algos import (
    AlgoSpec,
    EnvFacts,
    check_action_space,
    check_record_algorithms,
    get_algo,
    keeps_policy_library,
    library_algo_names,
)
from sb3_cpesfa.experiment.config import (
    ResolvedConfig,
    deep_merge,
    model_kwargs,
    parse_hyperparams,
    resolve_config,
)
from sb3_cpesfa.experiment.env_specs import import_env_module, phi_dim, resolve_env
from sb3_cpesfa.experiment.errors import ConfigError
from sb3_cpesfa.experiment.input_checks import (
    check_divisible,
    check_options,
    check_run_settings,
    resolve_seed,
    split_timesteps,
)
from sb3_cpesfa.experiment.options import TrainOptions, check_device
from sb3_cpesfa.experiment.prepared import Experiment
from sb3_cpesfa.experiment.schedule import resolve_tasks
from sb3_cpesfa.experiment.values import check_values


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


def build_model(
    algo: AlgoSpec,
    config: ResolvedConfig,
    env: VecEnv,
    facts: EnvFacts,
    options: TrainOptions,
    seed: int,
    name: str,
    total_timesteps: int,
) -> BaseAlgorithm:
    """
    Build the model of a run from its resolved config and options.

    A replay buffer larger than the schedule is cut to its length (it would never fill, but is
    allocated in full). The options' ``device`` and ``verbose`` override the config's; a TensorBoard
    log goes to ``<tensorboard_log>/<EnvName>``, as rl-zoo3's.

    :param algo: The algorithm.
    :param config: The resolved config.
    :param env: The training envs.
    :param facts: What the config's values may depend on (``phi_dim``, the spaces).
    :param options: The inputs.
    :param seed: The seed.
    :param name: The env's name.
    :param total_timesteps: Env steps of the whole schedule.
    :return: The model.
    :raises ConfigError: for a value the checks or the constructor refuse (a ``TypeError`` or
        ``ValueError`` of the constructor); any other exception of the constructor propagates as it is.
    """
    kwargs = model_kwargs(algo, config, facts)
    policy = kwargs.pop("policy")
    check_values(algo.algo_class, algo.policy_class, kwargs)
    buffer_size = kwargs.get("buffer_size", constructor_default(algo.algo_class, "buffer_size"))
    if isinstance(buffer_size, int) and not isinstance(buffer_size, bool) and buffer_size > total_timesteps:
        kwargs["buffer_size"] = total_timesteps
    kwargs["seed"] = seed
    for key in ("device", "verbose"):
        if getattr(options, key) is not None:
            kwargs[key] = getattr(options, key)
    if options.tensorboard_log is not None:
        kwargs["tensorboard_log"] = os.path.join(options.tensorboard_log, name)
    try:
        return algo.algo_class(policy, env, **kwargs)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"Cannot build {algo.name} with these hyperparameters: {err}") from err


def prepare(options: TrainOptions) -> Experiment:
    """
    Check every input and build the envs and the model; write nothing.

    :param options: The inputs.
    :return: The experiment, ready for :func:`~sb3_cpesfa.experiment.run.run`.
    :raises ConfigError: for any invalid input.
    """
    algo = get_algo(options.algo)
    env = resolve_env(import_env_module(options.env))
    if options.tasks is not None and options.w is not None:
        raise ConfigError("Give either `tasks` or `w`, not both.")
    check_options(options)
    overrides = deep_merge(parse_hyperparams(options.hyperparams), check_run_settings(options))
    config = resolve_config(algo, env.env_id, options.conf_file, overrides)
    # (with n_timesteps, steps_per_task is known and checked once the tasks are)
    check_divisible(
        config, ("eval_freq",) if options.n_timesteps is not None else ("steps_per_task", "eval_freq")
    )
    seed = resolve_seed(options, config)
    device = config.hyperparams.get("device")
    if device is not None and options.device is None:  # (the option, checked above, wins)
        if not isinstance(device, str):
            raise ConfigError(f"Bad value for hyperparameter device: expected a string, got {device!r}.")
        check_device(device, "hyperparameter device")
    if options.num_threads is not None:
        th.set_num_threads(options.num_threads)
    train_env = DummyVecEnv([env.make for _ in range(config.run_setting("n_envs"))])
    try:
        facts = EnvFacts(phi_dim(train_env.envs[0]), train_env.observation_space, train_env.action_space)
        check_action_space(algo, env.env_id, facts.action_space)
        check_record_algorithms(env.env_id)
        tasks = resolve_tasks(env, facts.phi_dim, options.tasks, options.w)
        config = split_timesteps(options, config, len(tasks))
        total = config.run_setting("steps_per_task") * len(tasks)
        model = build_model(algo, config, train_env, facts, options, seed, env.name, total)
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
