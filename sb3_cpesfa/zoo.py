"""rl-baselines3-zoo with the package's algorithms (as sbx does it): ``python -m sb3_cpesfa.zoo SCRIPT ...``.

``SCRIPT`` is one of rl_zoo3's ``train``, ``enjoy``, ``plot_train``, ``plot_from_file``, ``all_plots``, with
rl_zoo3's own options. Before running it, this module adds the package's algorithms to rl_zoo3's
``ALGOS`` (:data:`ZOO_ALGOS`), registers the package's envs (and MO-Gymnasium's, if installed), and for
``train`` of one of them (or on one of the package's envs) without ``-conf`` gives rl_zoo3 the package's
hyperparameter file ``zoo_configs/<algo>.yml``. Those files name :class:`TaskSchedule` as their
``callback``, so an rl_zoo3 run trains the env's task table in sequence, ``n_timesteps / n_tasks`` steps
per task, and rl_zoo3's ``EvalCallback`` follows the task. Needs the ``zoo`` extra (rl_zoo3).

Example::

    python -m sb3_cpesfa.zoo train --algo cpesfa_sac --env cpesfa/Reacher-v0 --eval-freq 1000
    python -m sb3_cpesfa.zoo enjoy --algo cpesfa_sac --env cpesfa/Reacher-v0 -f logs --no-render
"""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Sequence

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_cpesfa.common.callbacks import TaskScheduleCallback
from sb3_cpesfa.cpesfa_discrete import CPeSFADiscreteSAC
from sb3_cpesfa.cpesfa_sac import CPeSFASAC
from sb3_cpesfa.envs import ENV_FAMILIES
from sb3_cpesfa.pesfa import PeSFA
from sb3_cpesfa.sac_relabel import SACRelabel
from sb3_cpesfa.sfdqn import SFDQN
from sb3_cpesfa.sfgpi_sac import SFGPISAC
from sb3_cpesfa.tasks import task_table, tasks_from_spec, validate_task

#: The entries this module adds to rl_zoo3's ``ALGOS``. ``sf_sac`` is CPeSFA-SAC whose hyperparameter
#: file sets ``policy_kwargs.repr_dim: 0``; ``sac`` is rl_zoo3's own (with the package's ``sac.yml`` on
#: the package's envs); ``sac_relabel`` is :class:`~sb3_cpesfa.sac_relabel.SACRelabel`.
ZOO_ALGOS: dict[str, type[BaseAlgorithm]] = {
    "sac_relabel": SACRelabel,
    "cpesfa_sac": CPeSFASAC,
    "sf_sac": CPeSFASAC,
    "sf_sac_gpi": SFGPISAC,
    "cpesfa_discrete": CPeSFADiscreteSAC,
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
        family = ENV_FAMILIES.get(env_id)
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


def zoo_arguments(args: Sequence[str]) -> list[str]:
    """
    rl_zoo3 ``train`` arguments with the package's hyperparameter file added as ``-conf`` where rl_zoo3
    would not find one: for the package's algorithms, and for any algorithm on the package's envs.

    :param args: The arguments after ``train``.
    :return: The arguments for rl_zoo3.
    """
    from sb3_cpesfa.experiment.config import default_config_dir

    args = list(args)
    if _option(args, "-conf", "--conf-file") is not None:
        return args
    algo = _option(args, "--algo") or "ppo"
    env = _option(args, "--env") or ""
    file = default_config_dir() / f"{algo}.yml"
    if (algo in ZOO_ALGOS or env in ENV_FAMILIES) and file.is_file():
        args += ["-conf", str(file)]
    return args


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

    script, rest = args[0], args[1:]
    if script == "train":
        rest = zoo_arguments(rest)
    sys.argv = [f"sb3_cpesfa.zoo {script}", script, *rest]
    try:
        cli.main()
    except ScheduleError as err:
        print(f"Error: {err}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    # Run the imported module's main, not this __main__ copy's: the callback rl_zoo3 builds from the
    # string "sb3_cpesfa.zoo.TaskSchedule" raises sb3_cpesfa.zoo's ScheduleError, which main catches.
    from sb3_cpesfa.zoo import main as zoo_main

    zoo_main()
