"""rl-baselines3-zoo with the package's algorithms (as sbx does it): ``python -m sb3_cpesfa.zoo SCRIPT ...``.

``SCRIPT`` is one of rl_zoo3's ``train``, ``enjoy``, ``plot_train``, ``plot_from_file``, ``all_plots``, with
rl_zoo3's own options. Before running it, this module adds the package's algorithms to rl_zoo3's
``ALGOS`` (:data:`ZOO_ALGOS`), registers the package's envs (and MO-Gymnasium's, if installed), and for
``train`` of one of them (or on an env with an env record) without ``-conf`` gives rl_zoo3 the package's
hyperparameter file ``zoo_configs/<algo>.yml``; for an env record that the file does not name (an env
of ``--gym-packages`` added with :func:`~sb3_cpesfa.env_records.register_env`), a copy of the file with
an entry for it, as ``cpesfa train`` would resolve it. Those files name :class:`TaskSchedule` as their
``callback``, so an rl_zoo3 run trains the env's task table in sequence, ``n_timesteps / n_tasks`` steps
per task, and rl_zoo3's ``EvalCallback`` follows the task. ``train -optimize`` searches the package's
algorithms with the hyperparameter samplers of :mod:`sb3_cpesfa.zoo_samplers`; ``train`` and ``enjoy``
run with one PyTorch thread unless ``--num-threads`` is given. Needs the ``zoo`` extra (rl_zoo3).

Example::

    python -m sb3_cpesfa.zoo train --algo cpesfa_sac --env cpesfa/Reacher-v0 --eval-freq 1000
    python -m sb3_cpesfa.zoo enjoy --algo cpesfa_sac --env cpesfa/Reacher-v0 -f logs --no-render
    python -m sb3_cpesfa.zoo train --algo cpesfa_sac --env cpesfa/Reacher-v0 -optimize --n-trials 50
"""

from __future__ import annotations

import importlib.util
import logging
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_cpesfa.common.callbacks import TaskScheduleCallback
from sb3_cpesfa.cpesfa_discrete import CPeSFADiscreteSAC
from sb3_cpesfa.cpesfa_sac import CPeSFASAC
from sb3_cpesfa.env_records import ENV_RECORDS, env_task_family
from sb3_cpesfa.pesfa import PeSFA
from sb3_cpesfa.sac_relabel import SACRelabel
from sb3_cpesfa.sfdqn import SFDQN
from sb3_cpesfa.sfgpi_sac import SFGPISAC
from sb3_cpesfa.tasks import task_table, tasks_from_spec, validate_task

#: The entries this module adds to rl_zoo3's ``ALGOS``. ``sf_sac`` and ``sf_discrete`` are CPeSFA-SAC
#: and CPeSFA-Discrete whose hyperparameter files set ``policy_kwargs.repr_dim: 0``; ``sac`` is rl_zoo3's
#: own (with the package's ``sac.yml`` on the package's envs); ``sac_relabel`` is
#: :class:`~sb3_cpesfa.sac_relabel.SACRelabel`.
ZOO_ALGOS: dict[str, type[BaseAlgorithm]] = {
    "sac_relabel": SACRelabel,
    "cpesfa_sac": CPeSFASAC,
    "sf_sac": CPeSFASAC,
    "sf_sac_gpi": SFGPISAC,
    "cpesfa_discrete": CPeSFADiscreteSAC,
    "sf_discrete": CPeSFADiscreteSAC,
    "sfdqn": SFDQN,
    "pesfa": PeSFA,
}
#: rl_zoo3's scripts that :func:`main` runs.
SCRIPTS = ("train", "enjoy", "plot_train", "plot_from_file", "all_plots")


class ScheduleError(Exception):
    """
    A :class:`TaskSchedule` that does not fit its run: :func:`main` prints it as one ``Error:`` line.
    Not a ``ValueError``: rl_zoo3's hyperparameter search prunes a trial that raises one (as a sampled
    value that diverged), and a schedule that does not fit fails every trial alike.
    """


class _ScheduleErrorLog(logging.Filter):
    """Leaves out Optuna's log of a trial that failed on a :class:`ScheduleError` (with its traceback):
    :func:`main` reports that error as its one line."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not (record.exc_info and isinstance(record.exc_info[1], ScheduleError))


class TaskSchedule(TaskScheduleCallback):
    """
    :class:`~sb3_cpesfa.common.callbacks.TaskScheduleCallback` for a hyperparameter file's ``callback``
    entry: the env and the length of ``learn()`` (rl_zoo3's ``n_timesteps``) give the schedule, so the
    file names it without run settings. It does not evaluate itself: rl_zoo3's ``EvalCallback`` does,
    and follows the task.

    :param tasks: Task spec of the env's table, e.g. ``"1-9"`` (default: every task of the table).
    :param w: Literal task weights instead, one list per task (for an env without a table).
    :param steps_per_task: Env steps per task (default: ``n_timesteps`` split evenly over the tasks).
    :param verbose: 1 prints each switch.
    :raises ValueError: for both ``tasks`` and ``w``.
    :raises ScheduleError: at the start of training, for a schedule that does not fit the env or the number
        of timesteps.
    """

    def __init__(
        self,
        tasks: str | None = None,
        w: Sequence[Sequence[float]] | None = None,
        steps_per_task: int | None = None,
        verbose: int = 0,
    ) -> None:
        if tasks is not None and w is not None:
            raise ValueError("Give either tasks or w, not both.")
        super().__init__([[1.0]], 1, verbose=verbose)  # the schedule is set when training starts
        self.task_spec = tasks
        self.literal_tasks = w
        self.requested_steps_per_task = steps_per_task

    def _init_callback(self) -> None:
        env_id = self.training_env.get_attr("spec")[0].id
        self.fit_schedule(env_id, self.model._total_timesteps - self.model.num_timesteps)
        try:
            super()._init_callback()
        except ValueError as err:
            raise ScheduleError(f"The TaskSchedule callback does not fit the run on {env_id}: {err}") from err

    def fit_schedule(self, env_id: str, total: int) -> None:
        """
        Set the schedule of a run: the task weights, and the steps per task (given, else ``total`` split
        evenly over the tasks).

        :param env_id: The env's id.
        :param total: The run's env steps (rl_zoo3's ``n_timesteps``).
        :raises ScheduleError: for tasks that do not fit the env, a ``steps_per_task`` below 1, or a length
            that the tasks do not split evenly (without ``steps_per_task``).
        """
        try:
            weights = self._weights(env_id)
            self._set_schedule(weights, 1)
        except ValueError as err:
            raise ScheduleError(f"The TaskSchedule callback's tasks do not fit {env_id}: {err}") from err
        steps, n_tasks = self.requested_steps_per_task, len(weights)
        if steps is None and total % n_tasks:
            below, above = total // n_tasks * n_tasks, (total // n_tasks + 1) * n_tasks
            raise ScheduleError(
                f"n_timesteps {total} is not a multiple of the {n_tasks} tasks of the schedule: "
                f"give -n {above}{f' or {below}' if below else ''}, or the callback's steps_per_task."
            )
        try:
            self._set_schedule(weights, total // n_tasks if steps is None else steps)
        except ValueError as err:
            raise ScheduleError(f"The TaskSchedule callback's {err}") from err

    def _weights(self, env_id: str) -> np.ndarray:
        if self.literal_tasks is not None:
            weights = [np.asarray(w, dtype=np.float64) for w in self.literal_tasks]
            return np.stack([validate_task(w, len(weights[0])) for w in weights])
        family = env_task_family(env_id)
        if family is None:
            raise ValueError(f"{env_id} has no task table: give the tasks as w (one weight list per task).")
        spec = self.task_spec if self.task_spec is not None else f"1-{len(task_table(family))}"
        return tasks_from_spec(family, str(spec))[1]


def register() -> None:
    """
    Add :data:`ZOO_ALGOS` to rl_zoo3's ``ALGOS`` and their hyperparameter samplers
    (:mod:`sb3_cpesfa.zoo_samplers`; ``sac_relabel``, SB3's SAC with the φ buffer, takes rl_zoo3's
    ``sac`` sampler) to its ``HYPERPARAMS_SAMPLER`` and ``HYPERPARAMS_CONVERTER`` (idempotent), and
    register the envs.

    :raises ImportError: without rl_zoo3 (the ``zoo`` extra).
    """
    try:
        from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER
        from rl_zoo3.utils import ALGOS
    except ImportError as err:
        raise ImportError("rl-zoo3 support needs the `zoo` extra: pip install 'sb3-cpesfa[zoo]'.") from err
    from sb3_cpesfa.zoo_samplers import converters, samplers

    ALGOS.update(ZOO_ALGOS)
    HYPERPARAMS_SAMPLER.update({**samplers(), "sac_relabel": HYPERPARAMS_SAMPLER["sac"]})
    HYPERPARAMS_CONVERTER.update({**converters(), "sac_relabel": HYPERPARAMS_CONVERTER["sac"]})
    if importlib.util.find_spec("mo_gymnasium") is not None:
        import mo_gymnasium  # noqa: F401  (registers the MO-Gymnasium ids)


def _option(args: Sequence[str], *names: str) -> str | None:
    for i, arg in enumerate(args):
        for name in names:
            if arg == name and i + 1 < len(args):
                return args[i + 1]
            if arg.startswith(name + "="):
                return arg.split("=", 1)[1]
    return None


def _values(args: Sequence[str], *names: str) -> list[str]:
    """The values after an option of rl_zoo3 that takes several (they run to the next option)."""
    for i, arg in enumerate(args):
        if arg in names:
            rest = args[i + 1 :]
            end = next((j for j, value in enumerate(rest) if value.startswith("-")), len(rest))
            return list(rest[:end])
    return []


def _gym_packages(args: Sequence[str]) -> list[str]:
    """The modules after rl_zoo3's ``--gym-packages``."""
    return _values(args, "--gym-packages")


def _given(args: Sequence[str], name: str, shortest: str) -> bool:
    """Whether an option is on the command line, by its name or an abbreviation argparse takes for it
    (at least ``shortest``), alone or as ``name=value``."""
    return any(
        name.startswith(arg.split("=", 1)[0]) and arg.split("=", 1)[0].startswith(shortest) for arg in args
    )


def record_zoo_entry(algo: str, env_id: str) -> dict[str, Any]:
    """
    An rl-zoo3 hyperparameter entry for an env record that the algorithm's packaged file does not
    name: the hyperparameters ``cpesfa train`` resolves for it (the record's for the algorithm, else the
    algorithm's defaults, with its fixed values), ``policy``, and the record's whole task table as the
    :class:`TaskSchedule` of ``n_timesteps`` (its tasks x its ``steps_per_task``).

    :param algo: The algorithm's name.
    :param env_id: The env record's id.
    :return: The entry.
    :raises ConfigError: for an unknown algorithm or invalid hyperparameters.
    """
    from sb3_cpesfa.env_records import get_env_record
    from sb3_cpesfa.experiment.algos import check_record_algorithms, get_algo
    from sb3_cpesfa.experiment.config import RUN_DEFAULTS, resolve_config
    from sb3_cpesfa.experiment.folders import ZOO_SCHEDULE_CALLBACK

    spec = get_algo(algo)
    record = get_env_record(env_id)
    check_record_algorithms(record.env_id)
    config = resolve_config(spec, record.env_id).hyperparams
    n_tasks = 1 if record.tasks is None else len(record.tasks)
    entry: dict[str, Any] = {"n_timesteps": n_tasks * int(config["steps_per_task"]), "policy": spec.policy}
    if record.tasks is not None:
        entry["callback"] = ZOO_SCHEDULE_CALLBACK
    entry.update({key: value for key, value in config.items() if key not in RUN_DEFAULTS})
    return entry


def zoo_arguments(args: Sequence[str], conf_folder: Path | None = None) -> list[str]:
    """
    rl_zoo3 ``train`` arguments with the package's hyperparameter file added as ``-conf`` where rl_zoo3
    would not find one: for the package's algorithms, and for any algorithm on an env record. The
    modules of ``--gym-packages`` are imported first (they may register records). For a record that
    the file does not name, the file is copied into ``conf_folder`` with the entry of
    :func:`record_zoo_entry` added (without ``conf_folder``, the file is given as it is).

    :param args: The arguments after ``train``.
    :param conf_folder: A folder for such a copy.
    :return: The arguments for rl_zoo3.
    :raises ConfigError: if a module cannot be imported, or the entry of a record is invalid.
    """
    from sb3_cpesfa.experiment.config import default_config_dir, read_config_file
    from sb3_cpesfa.experiment.env_specs import import_env_package

    args = list(args)
    if _option(args, "-conf", "--conf-file") is not None:
        return args
    for module in _gym_packages(args):
        import_env_package(module)
    algo = _option(args, "--algo") or "ppo"
    env = _option(args, "--env") or ""
    file = default_config_dir() / f"{algo}.yml"
    if not ((algo in ZOO_ALGOS or env in ENV_RECORDS) and file.is_file()):
        return args
    data = read_config_file(file)
    if env in ENV_RECORDS and env not in data and conf_folder is not None:
        import yaml

        data[env] = record_zoo_entry(algo, env)
        file = conf_folder / file.name
        file.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return [*args, "-conf", str(file)]


def thread_arguments(script: str, args: Sequence[str]) -> list[str]:
    """
    rl_zoo3 arguments with ``--num-threads 1`` added for ``train`` and ``enjoy`` where the command line
    gives none, as ``cpesfa train`` trains: PyTorch's default of one thread per core makes the small
    networks' steps many times slower on a CPU (rl_zoo3's ``-1`` keeps that default).

    :param script: The rl_zoo3 script.
    :param args: Its arguments.
    :return: The arguments for rl_zoo3.
    """
    args = list(args)
    if script in ("train", "enjoy") and not _given(args, "--num-threads", "--num"):
        args += ["--num-threads", "1"]
    return args


def check_optimize(args: Sequence[str]) -> None:
    """
    :param args: rl_zoo3 ``train`` arguments (the package's algorithms registered).
    :raises ConfigError: for ``-optimize`` of an algorithm that has no hyperparameter sampler.
    """
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_SAMPLER
    from rl_zoo3.utils import ALGOS

    from sb3_cpesfa.experiment.errors import ConfigError

    optimize = "-optimize" in args or _given(args, "--optimize-hyperparameters", "--optimize")
    algo = _option(args, "--algo") or "ppo"
    if optimize and algo in ALGOS and algo not in HYPERPARAMS_SAMPLER:  # rl_zoo3 names an unknown one
        ours = [name for name in ZOO_ALGOS if name in HYPERPARAMS_SAMPLER]
        theirs = [name for name in HYPERPARAMS_SAMPLER if name not in ZOO_ALGOS]
        raise ConfigError(
            f"-optimize has no hyperparameter sampler for {algo}: the package's algorithms with one are "
            f"{', '.join(ours)}, rl-zoo3's {', '.join(theirs)}. Tune {algo} with runs of your own, each "
            "with the hyperparameters it tries."
        )


def check_schedule(args: Sequence[str]) -> None:
    """
    Check the :class:`TaskSchedule` of a ``train`` run before rl_zoo3 makes its run folder: its tasks
    fit the env and ``n_timesteps`` (``-n``, else the entry's) splits evenly over them. Runs whose
    hyperparameters come from elsewhere (a ``-conf`` that is not YAML, ``-params`` that set
    ``callback`` or ``n_timesteps``) are checked when training starts.

    :param args: rl_zoo3 ``train`` arguments, with ``-conf`` (:func:`zoo_arguments`).
    :raises ScheduleError: for a schedule that does not fit.
    """
    from sb3_cpesfa.experiment.config import read_config_file
    from sb3_cpesfa.experiment.errors import ConfigError
    from sb3_cpesfa.experiment.folders import zoo_schedule_kwargs

    conf, env = _option(args, "-conf", "--conf-file"), _option(args, "--env")
    params = _values(args, "-params", "--hyperparams")
    if conf is None or env is None or not conf.endswith((".yml", ".yaml")):
        return
    if any(value.startswith(("callback:", "n_timesteps:")) for value in params):
        return
    try:
        data = read_config_file(conf)
    except ConfigError:
        return  # rl_zoo3 reads it its own way, and reports what it cannot read
    entry = data.get(env, data.get("default"))
    kwargs = None if entry is None else zoo_schedule_kwargs(entry.get("callback"))
    try:
        total = int(_option(args, "-n", "--n-timesteps") or -1)
        total = total if total > 0 else int((entry or {}).get("n_timesteps") or 0)
    except (TypeError, ValueError):
        return  # rl_zoo3 reports a length that is not a number
    if kwargs is None or total <= 0:
        return
    try:
        schedule = TaskSchedule(**kwargs)
    except (TypeError, ValueError) as err:
        raise ScheduleError(f"The TaskSchedule callback of {conf} for {env} is invalid: {err}") from err
    schedule.fit_schedule(env, total)


def main(argv: Sequence[str] | None = None) -> None:
    """
    Run an rl_zoo3 script with the package's algorithms registered. ``train`` and ``enjoy`` run with one
    PyTorch thread unless ``--num-threads`` says otherwise (:func:`thread_arguments`); ``train`` checks
    ``-optimize`` (:func:`check_optimize`) and the task schedule (:func:`check_schedule`) first. What
    does not fit is one ``Error:`` line, exit status 2.

    :param argv: ``SCRIPT`` and its arguments (default: the command line).
    """
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] not in SCRIPTS:
        print(f"Usage: python -m sb3_cpesfa.zoo {{{','.join(SCRIPTS)}}} [rl_zoo3's options]", file=sys.stderr)
        sys.exit(2)
    register()
    from rl_zoo3 import cli

    from sb3_cpesfa.experiment.errors import EXIT_BAD_INPUT, ConfigError

    script, rest = args[0], thread_arguments(args[0], args[1:])
    with tempfile.TemporaryDirectory(prefix="sb3_cpesfa_zoo_") as conf_folder:
        try:
            if script == "train":
                rest = zoo_arguments(rest, Path(conf_folder))
                check_optimize(rest)
                check_schedule(rest)
                for handler in logging.getLogger("optuna").handlers:  # rl_zoo3 has imported Optuna
                    handler.addFilter(_ScheduleErrorLog())
            sys.argv = [f"sb3_cpesfa.zoo {script}", script, *rest]
            cli.main()
        except (ScheduleError, ConfigError) as err:
            print(f"Error: {err}", file=sys.stderr)
            sys.exit(EXIT_BAD_INPUT)


if __name__ == "__main__":
    # Run the imported module's main, not this __main__ copy's: the callback rl_zoo3 builds from the
    # string "sb3_cpesfa.zoo.TaskSchedule" raises sb3_cpesfa.zoo's ScheduleError, which main catches.
    from sb3_cpesfa.zoo import main as zoo_main

    zoo_main()
