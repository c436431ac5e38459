"""The options of a training run: :class:`TrainOptions` is their one definition.

Everything else is derived from its fields: the options of ``cpesfa train`` (the CLI's ``train``
signature spells each field out for its help text, and a test checks that the two agree), the run's
``args.yml`` (:func:`record_options`), resuming a run from it (:func:`options_from_record`) and the
jobs of ``cpesfa benchmark``, which travel to their process as plain data (:func:`plain_options`,
:func:`options_from_plain`).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sb3_cpesfa.experiment.errors import ConfigError


@dataclass
class TrainOptions:
    """
    The inputs of a training run (``None``: from the config). ``cpesfa train`` has one option per field,
    in this order and with these defaults.

    :param algo: Algorithm name (``cpesfa list``).
    :param env: Env alias or id.
    :param tasks: Task spec of the env's table, e.g. ``"1-9"`` (default: all tasks).
    :param w: Literal tasks instead of ``tasks``: one (``"1,0,0,0"``) or a sequence of them.
    :param steps_per_task: Env steps per task.
    :param n_timesteps: Env steps of the whole schedule instead of ``steps_per_task`` (rl-zoo3's
        ``-n``): split evenly over the tasks.
    :param seed: Seed (``None``: a random one, recorded in ``args.yml``).
    :param log_folder: Root of the run folders.
    :param run_folder: This exact run folder (new or empty) instead of the next free
        ``<log_folder>/<algo>/<EnvName>_<N>`` (``cpesfa benchmark`` names its runs so).
    :param eval_freq: Evaluate every this many env steps (0: only at the end of each task).
    :param eval_episodes: Episodes per evaluation.
    :param eval_gpi: At every evaluation, also act by GPI over the model's policy library
        (``gpi_predict``) for the same number of episodes, after the actor's; ``evaluations.npz``
        records them as ``results_gpi`` and ``cpesfa report`` shows them as the algorithm's GPI row.
        Needs an algorithm with a policy library. It does not change training.
    :param conf_file: Config file to use instead of the package's ``zoo_configs/<algo>.yml``.
    :param hyperparams: ``key:value`` overrides.
    :param tensorboard_log: TensorBoard log folder.
    :param device: PyTorch device.
    :param save_freq: Save a checkpoint (model, replay buffer, schedule position) every this many env
        steps (<= 0: none; the model alone is still saved at each task end).
    :param keep_checkpoints: How many of the latest checkpoints to keep while the run goes on (a
        finished run keeps its last one).
    :param n_envs: Number of training envs.
    :param verbose: SB3 verbosity (1 prints SB3's logger tables).
    :param num_threads: PyTorch CPU threads (``torch.set_num_threads``; ``None``: leave PyTorch's
        setting as it is). One thread is often fastest for these small networks, and lets runs share
        the cores.
    :param command: The command line, recorded in ``command.txt`` (not an option of ``cpesfa train``).
    """

    algo: str = "cpesfa_sac"
    env: str = "reacher"
    tasks: str | None = None
    w: str | Sequence[str] | None = None
    steps_per_task: int | None = None
    n_timesteps: int | None = None
    seed: int | None = None
    log_folder: str | os.PathLike[str] = Path("logs")
    run_folder: str | os.PathLike[str] | None = None
    eval_freq: int | None = None
    eval_episodes: int | None = None
    eval_gpi: bool = False
    conf_file: str | os.PathLike[str] | None = None
    hyperparams: Sequence[str] = ()
    tensorboard_log: str | None = None
    device: str | None = None
    save_freq: int = -1
    keep_checkpoints: int = 2
    n_envs: int | None = None
    verbose: int | None = None
    num_threads: int | None = 1
    command: Sequence[str] = field(default_factory=list)


#: The options that a resumed run takes from the call that resumes it; its ``args.yml`` gives the others.
RESUME_OPTIONS: tuple[str, ...] = ("device", "verbose", "num_threads")
#: The fields that ``args.yml`` does not record: the command line is in ``command.txt``, and
#: ``n_timesteps`` is resolved into ``steps_per_task`` (``args.yml``'s ``n_timesteps`` is rl-zoo3's:
#: the length of the whole schedule).
NOT_RECORDED: tuple[str, ...] = ("n_timesteps", "command")
#: The ``args.yml`` keys of options whose own name rl-zoo3 uses for the resolved value (``env``: the
#: env id, ``tasks``: the task ids).
RECORD_KEYS: Mapping[str, str] = {"env": "env_arg", "tasks": "task_spec"}
#: The options that ``args.yml`` must hold: the run's resolved values (a resume repeats the run).
REQUIRED_IN_RECORD: tuple[str, ...] = (
    "algo",
    "steps_per_task",
    "eval_freq",
    "eval_episodes",
    "n_envs",
    "seed",
)


def check_device(device: str, name: str = "`device`") -> None:
    """
    Check a PyTorch device name before anything is built: a malformed name, or CUDA asked for on a
    machine without it (or MPS), is an error (SB3 would silently fall back to the CPU for ``"cuda"``, and the
    run's records would say ``cuda``). ``"auto"`` is always valid: SB3 picks CUDA when there is one.

    :param device: E.g. ``"auto"``, ``"cpu"``, ``"cuda"``, ``"cuda:1"``.
    :param name: What the device was given as, for the message (``-params device:cuda``: the
        hyperparameter).
    :raises ConfigError: naming the problem and what to give instead.
    """
    if device == "auto":
        return
    import torch as th  # here, not at the top: the CLI reads options without importing PyTorch

    try:
        parsed = th.device(device)
    except (RuntimeError, TypeError) as err:
        raise ConfigError(f"Bad {name} {device!r}: {err}") from err
    if parsed.type == "mps" and not th.backends.mps.is_available():
        raise ConfigError(f"{name} {device!r}: MPS is not available here. Give 'cpu' or 'auto'.")
    if parsed.type == "cuda":
        if not th.cuda.is_available():
            raise ConfigError(
                f"{name} {device!r}: CUDA is not available here (PyTorch {th.__version__}, "
                f"built for CUDA: {th.version.cuda or 'no'}). Give 'cpu' or 'auto', or install a CUDA "
                "build of PyTorch."
            )
        if parsed.index is not None and parsed.index >= th.cuda.device_count():
            raise ConfigError(
                f"{name} {device!r}: this machine has {th.cuda.device_count()} CUDA device(s) "
                f"(cuda:0 to cuda:{th.cuda.device_count() - 1})."
            )


def option_names() -> list[str]:
    """:return: The names of the fields of :class:`TrainOptions`, in order."""
    return [f.name for f in dataclasses.fields(TrainOptions)]


def _plain(value: Any) -> Any:
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if isinstance(value, Sequence) and not isinstance(value, str):
        return [_plain(item) for item in value]
    return value


def plain_options(options: TrainOptions) -> dict[str, Any]:
    """
    :param options: Options.
    :return: Each field as plain JSON/YAML data (paths as strings, sequences as lists), by name.
    """
    return {name: _plain(getattr(options, name)) for name in option_names()}


def options_from_plain(data: Mapping[str, Any]) -> TrainOptions:
    """
    The inverse of :func:`plain_options`.

    :param data: Plain values by field name (missing fields take their defaults).
    :return: The options.
    :raises ConfigError: for a name that is not a field.
    """
    unknown = sorted(set(data) - set(option_names()))
    if unknown:
        raise ConfigError(f"Unknown train options: {', '.join(unknown)}.")
    return TrainOptions(**data)


def record_options(options: TrainOptions) -> dict[str, Any]:
    """
    :param options: A run's resolved options (the config's values filled in).
    :return: What ``args.yml`` records of them: every field but :data:`NOT_RECORDED`, under its
        :data:`RECORD_KEYS` name.
    """
    plain = plain_options(options)
    return {RECORD_KEYS.get(name, name): plain[name] for name in option_names() if name not in NOT_RECORDED}


def options_from_record(data: Mapping[str, Any], command: Sequence[str] = ()) -> TrainOptions:
    """
    The inverse of :func:`record_options`: the options an ``args.yml`` recorded.

    :param data: The ``args.yml`` mapping (an ``args.yml`` without ``env_arg``, of an earlier version,
        gives its ``env``).
    :param command: The command line of the resuming process.
    :return: The options (a field the file lacks takes its default).
    :raises KeyError: if it lacks one of :data:`REQUIRED_IN_RECORD`.
    :raises ValueError: if one of them is null.
    """
    missing = [name for name in REQUIRED_IN_RECORD if name not in data]
    if missing:
        raise KeyError(", ".join(missing))
    null = [name for name in REQUIRED_IN_RECORD if data[name] is None]
    if null:
        raise ValueError(f"null {', '.join(null)}")
    values = {
        name: data[key]
        for name in option_names()
        if name not in NOT_RECORDED and (key := RECORD_KEYS.get(name, name)) in data
    }
    values["env"] = data.get("env_arg") or data["env"]
    values["hyperparams"] = list(values.get("hyperparams") or [])
    return TrainOptions(**values, command=list(command))
