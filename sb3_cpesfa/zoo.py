"""rl-baselines3-zoo with the package's algorithms (as sbx does it): ``python -m sb3_cpesfa.zoo SCRIPT ...``.

``SCRIPT`` is one of rl_zoo3's ``train``, ``enjoy``, ``plot_train``, ``plot_from_file``, ``all_plots``, with
rl_zoo3's own options. Before running it, this module adds the package's algorithms to rl_zoo3's
``ALGOS`` (:data:`ZOO_ALGOS`), registers the package's envs (and MO-Gymnasium's, if installed), and for
``train`` of one of them (or on an env with an env record) without ``-conf`` gives rl_zoo3 the package's
hyperparameter file ``zoo_configs/<algo>.yml``; for an env record that the file does not name (an env
of ``--gym-packages`` added with :func:`~sb3_cpesfa.env_records.register_env`), a copy of the file with
an entry for it, as ``cpesfa train`` would resolve it. Those files name :class:`TaskSchedule` as their
``callback``, so an rl_zoo3 run trains the env's task table in sequence, ``n_timesteps / n_tasks`` steps
per task, and rl_zoo3's ``EvalCallback`` follows the task. Needs the ``zoo`` extra (rl_zoo3).

Example::

    python -m sb3_cpesfa.zoo train --algo cpesfa_sac --env cpesfa/Reacher-v0 --eval-freq 1000
    python -m sb3_cpesfa.zoo enjoy --algo cpesfa_sac --env cpesfa/Reacher-v0 -f logs --no-render
"""

from __future__ import annotations

import importlib.util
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


class ScheduleError(ValueError):
    """A :class:`TaskSchedule` that does not fit its run: :func:`main` prints it as one ``Error:`` line."""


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
        try:
            self._set_schedule(self._weights(env_id), 1)
        except ValueError as err:
            raise ScheduleError(f"The TaskSchedule callback's tasks do not fit {env_id}: {err}") from err
        total = self.model._total_timesteps - self.model.num_timesteps
        steps = self.requested_steps_per_task
        if steps is None:
            if total % self.n_tasks:
                below, above = (
                    total // self.n_tasks * self.n_tasks,
                    (total // self.n_tasks + 1) * self.n_tasks,
                )
                raise ScheduleError(
                    f"n_timesteps {total} is not a multiple of the {self.n_tasks} tasks of the schedule: "
                    f"give -n {above}{f' or {below}' if below else ''}, or the callback's steps_per_task."
                )
            steps = total // self.n_tasks
        self._set_schedule(self.tasks, steps)
        super()._init_callback()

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
    Add :data:`ZOO_ALGOS` to rl_zoo3's ``ALGOS`` (idempotent) and register the envs.

    :raises ImportError: without rl_zoo3 (the ``zoo`` extra).
    """
    try:
        from rl_zoo3.utils import ALGOS
    except ImportError as err:
        raise ImportError("rl-zoo3 support needs the `zoo` extra: pip install 'sb3-cpesfa[zoo]'.") from err
    ALGOS.update(ZOO_ALGOS)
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


def _gym_packages(args: Sequence[str]) -> list[str]:
    """The modules after rl_zoo3's ``--gym-packages`` (its values run to the next option)."""
    for i, arg in enumerate(args):
        if arg == "--gym-packages":
            rest = args[i + 1 :]
            end = next((j for j, value in enumerate(rest) if value.startswith("-")), len(rest))
            return list(rest[:end])
    return []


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


def main(argv: Sequence[str] | None = None) -> None:
    """
    Run an rl_zoo3 script with the package's algorithms registered.

    :param argv: ``SCRIPT`` and its arguments (default: the command line).
    """
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] not in SCRIPTS:
        print(f"Usage: python -m sb3_cpesfa.zoo {{{','.join(SCRIPTS)}}} [rl_zoo3's options]", file=sys.stderr)
        sys.exit(2)
    register()
    from rl_zoo3 import cli

    from sb3_cpesfa.experiment.errors import EXIT_BAD_INPUT, ConfigError

    script, rest = args[0], args[1:]
    with tempfile.TemporaryDirectory(prefix="sb3_cpesfa_zoo_") as conf_folder:
        try:
            if script == "train":
                rest = zoo_arguments(rest, Path(conf_folder))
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
