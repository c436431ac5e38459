"""Run folders in rl-zoo3's layout: ``<log_folder>/<algo>/<EnvName>_<N>/`` and the files in them.

A run folder holds ``<EnvName>.zip`` (the final model), ``task_<k>_<EnvName>.zip`` (the model at the
end of the k-th task of the schedule), ``evaluations.npz``, ``0.monitor.csv`` and
``<EnvName>/config.yml``, ``<EnvName>/args.yml``, ``<EnvName>/command.txt``,
``<EnvName>/provenance.json`` (the commit, CPU, threads and versions it started with); with ``--save-freq`` or
after an interrupt also checkpoints ``rl_model_<N>_steps.zip`` and ``rl_model_replay_buffer_<N>_steps.pkl``
(:mod:`~sb3_cpesfa.experiment.checkpoints`), and while a process writes it, its lock ``cpesfa.lock``
(:mod:`~sb3_cpesfa.experiment.locks`). Every file but the monitor log is written atomically.

Run folders that rl-zoo3 wrote (``python -m sb3_cpesfa.zoo train``) read the same: their ``args.yml`` and
``config.yml`` are rl-zoo3's, and the task schedule is that of their ``sb3_cpesfa.zoo.TaskSchedule``
callback (:func:`read_run_args`).
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from sb3_cpesfa.common.io import atomic_write
from sb3_cpesfa.env_records import env_task_family
from sb3_cpesfa.experiment.config import load_yaml, yaml_problem
from sb3_cpesfa.experiment.env_specs import import_env_package
from sb3_cpesfa.experiment.errors import ConfigError
from sb3_cpesfa.tasks import task_table, tasks_from_spec

ARGS_FILE = "args.yml"
CONFIG_FILE = "config.yml"
COMMAND_FILE = "command.txt"
#: The run's ``provenance`` block (:func:`~sb3_cpesfa.experiment.provenance.provenance`), written when
#: the run starts: the commit, the CPU, the threads and the versions it trains with.
PROVENANCE_FILE = "provenance.json"
#: ``Monitor`` file prefix: SB3 writes ``0.monitor.csv``.
MONITOR_PREFIX = "0"


def run_id(folder: Path, env_name: str) -> int | None:
    """
    :param folder: A folder.
    :param env_name: The env name of the runs.
    :return: ``N`` if the folder is named ``<env_name>_<N>``, else ``None``.
    """
    match = re.fullmatch(re.escape(env_name) + r"_(\d+)", folder.name)
    return int(match.group(1)) if match else None


def latest_run_id(algo_folder: Path, env_name: str) -> int:
    """
    :param algo_folder: ``<log_folder>/<algo>``.
    :param env_name: The env name.
    :return: The largest ``N`` of the runs there (0 if none), as rl-zoo3's ``get_latest_run_id``.
    """
    if not algo_folder.is_dir():
        return 0
    ids = [run_id(path, env_name) for path in algo_folder.iterdir() if path.is_dir()]
    return max((i for i in ids if i is not None), default=0)


def create_run_folder(log_folder: str | os.PathLike[str], algo: str, env_name: str) -> Path:
    """
    Create a new run folder ``<log_folder>/<algo>/<env_name>_<N>`` with the next free ``N``; never
    reuses an existing folder, even when another run starts at the same time.

    :param log_folder: The log folder.
    :param algo: The algorithm's CLI name.
    :param env_name: The env name (:func:`~sb3_cpesfa.experiment.env_specs.env_name`).
    :return: The new, empty folder.
    """
    algo_folder = Path(log_folder) / algo
    algo_folder.mkdir(parents=True, exist_ok=True)
    n = latest_run_id(algo_folder, env_name) + 1
    while True:
        folder = algo_folder / f"{env_name}_{n}"
        try:
            os.makedirs(folder, exist_ok=False)
        except FileExistsError:
            n += 1
            continue
        return folder


def check_output(path: str | os.PathLike[str], parameter: str, folder: bool = False) -> Path:
    """
    Check, before any work, that an output file (or folder) can be written: it is not of the other
    kind, and its nearest existing ancestor is a folder this process may write in.

    :param path: The output.
    :param parameter: The parameter that named it, for messages (e.g. ``"output"``).
    :param folder: Whether the output is a folder (created if missing) rather than a file.
    :return: The path.
    :raises ConfigError: if it cannot be written.
    """
    out = Path(path)
    if folder and out.exists() and not out.is_dir():
        raise ConfigError(f"`{parameter}` {out} is a file; give a folder.")
    if not folder and out.is_dir():
        raise ConfigError(f"`{parameter}` {out} is a folder; give a file name.")
    start = out if folder else out.parent
    existing = next(p for p in (start.absolute(), *start.absolute().parents) if p.exists())
    if not existing.is_dir():
        raise ConfigError(f"Cannot write `{parameter}` {out}: {existing} is a file, not a folder.")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ConfigError(
            f"Cannot write `{parameter}` {out}: {existing} is not writable; choose another path."
        )
    return out


def write_yaml(path: Path, data: Mapping[str, Any]) -> None:
    """
    Write a mapping as plain YAML (safe types only), atomically.

    :param path: The file.
    :param data: The data.
    """
    text = yaml.safe_dump(dict(data), sort_keys=False, default_flow_style=None)
    atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def write_text(path: Path, text: str) -> None:
    """
    Write a text file atomically.

    :param path: The file.
    :param text: Its content.
    """
    atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def read_yaml_mapping(path: Path) -> dict[str, Any]:
    """
    :param path: A YAML file holding a mapping.
    :return: The mapping.
    :raises ConfigError: for a missing or invalid file.
    """
    try:
        data = load_yaml(path.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise ConfigError(f"File not found: {path}") from err
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path} is not valid YAML: {yaml_problem(err)}.") from err
    if not isinstance(data, dict):
        raise ConfigError(f"{path} must hold a mapping.")
    return data


def plain_config(hyperparams: Mapping[str, Any]) -> dict[str, Any]:
    """
    :param hyperparams: Hyperparameters as a run would write them to its ``config.yml``.
    :return: The same, as that file reads back (YAML types: lists, plain numbers), to compare with it.
    """
    return dict(yaml.safe_load(yaml.safe_dump(dict(hyperparams), sort_keys=False)) or {})


#: A key a config leaves out, with no constructor default to stand for it.
_UNSET = object()


def _differing_keys(
    found: Mapping[str, Any], expected: Mapping[str, Any], fill: Mapping[str, Any]
) -> list[str]:
    def value(config: Mapping[str, Any], key: str) -> Any:
        return config[key] if key in config else fill.get(key, _UNSET)

    keys = [*expected, *(k for k in found if k not in expected)]
    return [key for key in keys if value(found, key) != value(expected, key)]


def config_differences(
    found: Mapping[str, Any], expected: Mapping[str, Any], defaults: Mapping[str, Any] | None = None
) -> str:
    """
    :param found: A run's ``config.yml``.
    :param expected: What it would hold now (:func:`plain_config`).
    :param defaults: The algorithm's constructor defaults
        (:meth:`~sb3_cpesfa.experiment.algos.AlgoSpec.constructor_defaults`): a key one side leaves out
        counts as its default, so that a run made before a config set a key to SB3's own value (or
        after one stopped setting it) is the same run.
    :return: The keys whose values differ, with both values (``learning_starts: 50 in the run, 60 now``);
        empty when none differ.
    """
    fill = plain_config(defaults or {})

    def text(config: Mapping[str, Any], key: str) -> str:
        if key in config:
            return str(config[key])
        return f"(unset: {fill[key]})" if key in fill else "(unset)"

    return "; ".join(
        f"{key}: {text(found, key)} in the run, {text(expected, key)} now"
        for key in _differing_keys(found, expected, fill)
    )


def restoring_hyperparams(
    found: Mapping[str, Any], expected: Mapping[str, Any], defaults: Mapping[str, Any] | None = None
) -> list[str]:
    """
    The ``key:value`` overrides (``-params``) that give a run's own values back where its config and
    today's differ (:func:`config_differences`), for the keys whose run value is a scalar (text, a
    number, a boolean, ``None``): e.g. ``["target_entropy:auto"]`` for a run made before a default
    changed. Mappings and lists are left out: their plain form need not read back as the same object.

    :param found: A run's ``config.yml``.
    :param expected: What it would hold now.
    :param defaults: The algorithm's constructor defaults.
    :return: The overrides, in the order of :func:`config_differences`.
    """
    fill = plain_config(defaults or {})
    items = []
    for key in _differing_keys(found, expected, fill):
        run_value = found[key] if key in found else fill.get(key, _UNSET)
        if run_value is None or isinstance(run_value, (str, int, float, bool)):
            items.append(f"{key}:{flow_text(run_value)}")
    return items


def flow_text(value: Any) -> str:
    """
    :param value: A plain YAML value (as a ``config.yml`` holds).
    :return: It as one line of YAML flow style, as ``-params`` takes it (``auto``, ``0``, ``[64, 64]``).
    """
    return str(yaml.safe_dump(value, default_flow_style=True, width=10**6).removesuffix("\n...\n").strip())


def config_change(
    found: Mapping[str, Any], expected: Mapping[str, Any], defaults: Mapping[str, Any] | None = None
) -> tuple[str, list[str]]:
    """
    One comparison of a run's config with today's, for a refusal to go on with it: what differs and what
    gives the run its own values back.

    :param found: A run's ``config.yml``.
    :param expected: What it would hold now.
    :param defaults: The algorithm's constructor defaults.
    :return: :func:`config_differences` (empty when the run is the same) and
        :func:`restoring_hyperparams`.
    """
    differences = config_differences(found, expected, defaults)
    return differences, restoring_hyperparams(found, expected, defaults) if differences else []


def find_args_file(model_path: Path) -> Path | None:
    """
    The ``args.yml`` of the run a model belongs to: in the model's folder or its parent, directly or
    in a sub-folder (``<EnvName>/args.yml``).

    :param model_path: A model zip.
    :return: The file, or ``None`` if there is none.
    """
    for folder in (model_path.parent, model_path.parent.parent):
        direct = folder / ARGS_FILE
        if direct.is_file():
            return direct
        nested = sorted(folder.glob(f"*/{ARGS_FILE}"))
        if len(nested) == 1:
            return nested[0]
    return None


def run_args_file(run_folder: Path) -> Path | None:
    """
    :param run_folder: A run folder.
    :return: Its ``<EnvName>/args.yml`` (``None`` if the folder is not a run folder).
    """
    nested = sorted(run_folder.glob(f"*/{ARGS_FILE}"))
    return nested[0] if len(nested) == 1 else None


def final_model_path(run_folder: Path, env_name: str) -> Path:
    """
    :param run_folder: A run folder.
    :param env_name: The env's file name (``cpesfa-Reacher-v0``).
    :return: Where its final model is (``<EnvName>.zip``), there or not.
    """
    return run_folder / f"{env_name}.zip"


def final_model_file(run_folder: Path) -> Path:
    """
    The final model of a run folder, for commands that take a model zip or a run folder.

    :param run_folder: A run folder (``<EnvName>/args.yml`` in it).
    :return: Its ``<EnvName>.zip``.
    :raises ConfigError: for a folder that is not a run folder, or a run without a final model (one
        still training, interrupted or, for an rl-zoo3 run, stopped by an error), naming the models it has.
    """
    args = run_args_file(run_folder)
    if args is None:
        raise ConfigError(
            f"{run_folder} is a folder, not a model zip, and not a run folder (no <EnvName>/{ARGS_FILE}): "
            "give a model zip or a run folder."
        )
    model = final_model_path(run_folder, args.parent.name)
    if model.is_file():
        return model
    others = sorted(path.name for path in run_folder.glob("*.zip"))
    if is_zoo_record(read_yaml_mapping(args)):
        found = (
            f"its models: {', '.join(others)}; give one of them as a zip"
            if others
            else "it holds no model: leave it out, or remove it"
        )
        raise ConfigError(
            f"{run_folder} is an rl-zoo3 run without its final model {model.name}, which rl-zoo3 saves when "
            f"training ends: the run is still training or stopped by an error (a run that failed at its "
            f"start leaves such a folder); {found}."
        )
    found = f"its models: {', '.join(others)}" if others else "it holds no model yet"
    raise ConfigError(
        f"{run_folder} has no final model {model.name} (the run is still training or was interrupted; "
        f"training with `resume` set to it completes it): {found}. Give one of them as a zip."
    )


def find_run_folders(paths: Iterable[str | os.PathLike[str]]) -> list[Path]:
    """
    Expand paths to run folders: a run folder stays itself; a folder holding run folders (a log folder
    or ``<log_folder>/<algo>``) gives the runs in it.

    :param paths: Run folders or folders holding them.
    :return: The run folders, in the order given (sorted within an expanded folder), each once (a run
        given twice, or also through a folder holding it, is counted once).
    :raises ConfigError: for a missing path, a file, or a folder without any run.
    """
    runs: list[Path] = []
    for item in paths:
        path = Path(item)
        if path.exists() and not path.is_dir():
            raise ConfigError(f"{path} is a file, not a run folder: give the folder of a run (or of runs).")
        if not path.is_dir():
            raise ConfigError(f"Run folder not found: {path}")
        if run_args_file(path) is not None:
            runs.append(path)
            continue
        found = sorted({args.parent.parent for args in path.glob(f"*/*/{ARGS_FILE}")})
        found += sorted({args.parent.parent for args in path.glob(f"*/*/*/{ARGS_FILE}")})
        if not found:
            raise ConfigError(f"{path} is not a run folder (no <EnvName>/{ARGS_FILE}) and holds none.")
        runs.extend(found)
    unique: dict[Path, Path] = {}
    for path in runs:
        unique.setdefault(path.resolve(), path)
    return list(unique.values())


@dataclass(frozen=True)
class RunArgs:
    """
    What ``args.yml`` records about a run: enough to rebuild its env, algorithm and task list.

    :param path: The ``args.yml`` file.
    :param algo: The algorithm's CLI name.
    :param env_id: The env id.
    :param task_ids: Task ids of the schedule (``None`` for a literal ``--w`` task).
    :param task_weights: Task weights of the schedule, one row per task.
    :param steps_per_task: Env steps per task.
    :param seed: The run's seed.
    :param hyperparams: The ``-params`` overrides it was trained with, as given (``key:value``).
    :param env_arg: The env as it was given (``env_arg``; e.g. Gymnasium's ``module:EnvId``), ``None``
        where the file does not record it (rl-zoo3's, earlier versions').
    :param env_entry_point: The env's Gymnasium entry point when the run trained (``module:name``;
        :func:`~sb3_cpesfa.experiment.env_specs.env_source`), ``None`` where not recorded.
    :param env_module_folder: The folder that held the env's module (the one ``env_arg`` names, else
        the entry point's), ``None`` where not recorded.
    :param from_zoo: Whether rl-zoo3 wrote the run (``python -m sb3_cpesfa.zoo train``,
        :func:`is_zoo_record`).
    """

    path: Path
    algo: str
    env_id: str
    task_ids: tuple[int | None, ...]
    task_weights: tuple[tuple[float, ...], ...]
    steps_per_task: int
    seed: int | None
    hyperparams: tuple[str, ...] = ()
    env_arg: str | None = None
    env_entry_point: str | None = None
    env_module_folder: str | None = None
    from_zoo: bool = False

    @property
    def run_folder(self) -> Path:
        """The run folder (``args.yml`` lies in its ``<EnvName>/`` sub-folder)."""
        return self.path.parent.parent


#: The callback of the package's hyperparameter files that trains a task schedule under rl-zoo3.
ZOO_SCHEDULE_CALLBACK = "sb3_cpesfa.zoo.TaskSchedule"


def zoo_schedule_kwargs(callback: object) -> dict[str, Any] | None:
    """The keyword arguments of the TaskSchedule entry of an rl-zoo3 ``callback`` hyperparameter."""
    for entry in callback if isinstance(callback, list) else [callback]:
        if entry == ZOO_SCHEDULE_CALLBACK:
            return {}
        if isinstance(entry, dict) and ZOO_SCHEDULE_CALLBACK in entry:
            return dict(entry[ZOO_SCHEDULE_CALLBACK] or {})
    return None


def _zoo_run_args(path: Path, data: Mapping[str, Any]) -> RunArgs:
    """An rl-zoo3 run's ``args.yml`` and ``config.yml`` as :class:`RunArgs`; the modules of its
    ``gym_packages`` are imported (as rl_zoo3's scripts do), for the env records they register."""
    for module in data.get("gym_packages") or []:
        import_env_package(str(module))
    config_file = path.parent / CONFIG_FILE
    config = read_yaml_mapping(config_file) if config_file.is_file() else {}
    env_id = str(data["env"])
    schedule = zoo_schedule_kwargs(config.get("callback"))
    if schedule is None:
        raise ConfigError(
            f"{path} is an rl-zoo3 run without the {ZOO_SCHEDULE_CALLBACK} callback, so its tasks are not "
            "recorded: give the env and tasks (`env`, `tasks` or `w`)."
        )
    try:
        total = int(data.get("n_timesteps") or -1)
        if total <= 0:
            total = int(config["n_timesteps"])
        if schedule.get("w") is not None:
            weights = tuple(tuple(float(x) for x in row) for row in schedule["w"])
            ids: tuple[int | None, ...] = (None,) * len(weights)
        else:
            family = env_task_family(env_id)
            if family is None:
                raise ConfigError(f"{path}: {env_id} has no task table and the schedule gives no w.")
            spec = schedule.get("tasks") or f"1-{len(task_table(family))}"
            task_ids, table = tasks_from_spec(family, str(spec))
            ids, weights = tuple(task_ids), tuple(tuple(float(x) for x in row) for row in table)
        steps = int(schedule.get("steps_per_task") or total // len(ids))
        seed = None if data.get("seed") is None else int(data["seed"])
    except (KeyError, TypeError, ValueError) as err:
        what = f"no {err}" if isinstance(err, KeyError) else str(err)
        run = path.parent.parent
        raise ConfigError(
            f"{path} is not a complete rl-zoo3 args.yml/config.yml of a schedule ({what}): a run that "
            f"failed at its start leaves such a folder; leave {run} out, or remove it."
        ) from err
    algo = str(data["algo"]).replace("-", "_")
    return RunArgs(path, algo, env_id, ids, weights, steps, seed, from_zoo=True)


def is_zoo_record(data: Mapping[str, Any]) -> bool:
    """
    :param data: The content of a run's ``args.yml``.
    :return: Whether rl-zoo3 wrote it (``python -m sb3_cpesfa.zoo train``: rl_zoo3's options, among them
        ``n_timesteps``), not ``cpesfa train`` (which records the task weights).
    """
    return "task_weights" not in data and {"algo", "env", "n_timesteps"} <= set(data)


#: The ``args.yml`` entries of where a run's env came from (text each, or absent).
_ENV_TEXT_KEYS = ("env_arg", "env_entry_point", "env_module_folder")


def read_run_args(path: Path) -> RunArgs:
    """
    :param path: An ``args.yml`` written by a training run of ``cpesfa train`` or of rl-zoo3.
    :return: Its content.
    :raises ConfigError: for a missing, invalid or incomplete file.
    """
    data = read_yaml_mapping(path)
    if is_zoo_record(data):
        return _zoo_run_args(path, data)
    missing = [key for key in ("algo", "env", "tasks", "task_weights", "steps_per_task") if key not in data]
    if missing:
        raise ConfigError(f"{path} is not an args.yml of a cpesfa run: it lacks {', '.join(missing)}.")
    try:
        weights = tuple(tuple(float(x) for x in row) for row in data["task_weights"])
        ids = tuple(None if task_id is None else int(task_id) for task_id in data["tasks"])
        steps = int(data["steps_per_task"])
        seed = None if data.get("seed") is None else int(data["seed"])
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{path} is corrupt: {err}") from err
    if len(ids) != len(weights) or not weights or len({len(row) for row in weights}) != 1:
        raise ConfigError(f"{path} is corrupt: its tasks and task_weights do not match.")
    overrides = data.get("hyperparams") or []
    if not isinstance(overrides, list):
        raise ConfigError(f"{path} is corrupt: hyperparams is not a list.")
    # "cpesfa-sac" in the runs of earlier versions is "cpesfa_sac"
    algo = str(data["algo"]).replace("-", "_")
    text = {key: value if isinstance(value := data.get(key), str) else None for key in _ENV_TEXT_KEYS}
    return RunArgs(
        path,
        algo,
        str(data["env"]),
        ids,
        weights,
        steps,
        seed,
        tuple(str(h) for h in overrides),
        text["env_arg"],
        text["env_entry_point"],
        text["env_module_folder"],
    )
