"""The task list of a run: task ids of an env family's table (``--tasks 1-9``) or one literal ``--w``."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sb3_cpesfa.experiment.env_specs import EnvSpec
from sb3_cpesfa.experiment.errors import ConfigError
from sb3_cpesfa.tasks import format_task, task_table, tasks_from_spec, validate_task


@dataclass(frozen=True)
class TaskList:
    """
    The tasks of a run, in schedule order.

    :param ids: Task ids in the env family's table (1-based); ``None`` for a literal weight vector.
    :param weights: Task weights, shape (n_tasks, phi_dim).
    """

    ids: tuple[int | None, ...]
    weights: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)

    def label(self, position: int) -> str:
        """
        A short name of the task at a schedule position, e.g. ``"task 3"`` or ``"w"``.

        :param position: 0-based position in the schedule.
        :return: The label.
        """
        task_id = self.ids[position]
        return "w" if task_id is None else f"task {task_id}"

    def describe(self, position: int) -> str:
        """
        The label and weights, e.g. ``"task 3 w=[0, 0, 1, 0]"``.

        :param position: 0-based position in the schedule.
        :return: The description.
        """
        return f"{self.label(position)} w={format_task(self.weights[position])}"


def parse_weights(text: str | Sequence[float], phi_dim: int) -> np.ndarray:
    """
    Parse literal task weights such as ``"1,0,0,0"`` (commas and/or spaces, brackets allowed).

    :param text: The weights as text, or as numbers.
    :param phi_dim: The env's number of successor features d.
    :return: The weights, shape (phi_dim,).
    :raises ConfigError: if they are not ``phi_dim`` finite numbers.
    """
    if isinstance(text, str):
        items = [item for item in text.strip().strip("[]").replace(",", " ").split() if item]
        try:
            values: Sequence[float] = [float(item) for item in items]
        except ValueError as err:
            raise ConfigError(
                f"`w` must be {phi_dim} comma-separated numbers (e.g. {_example(phi_dim)}), got {text!r}."
            ) from err
    else:
        values = text
    try:
        return validate_task(values, phi_dim)
    except ValueError as err:
        raise ConfigError(
            f"`w` must be {phi_dim} finite numbers for this env (e.g. {_example(phi_dim)}), "
            f"got {text!r}: {err}"
        ) from err


def _example(phi_dim: int) -> str:
    return ",".join(["1"] + ["0"] * (phi_dim - 1))


def literal_tasks(w: str | Sequence[str] | Sequence[float]) -> list[str | Sequence[float]]:
    """
    The literal tasks of ``--w``: one task (a string such as ``"1,0,0,0"`` or a sequence of numbers) or
    several (a sequence of such strings, ``--w`` repeated).

    :param w: The literal task(s).
    :return: One entry per task.
    """
    if isinstance(w, str):
        return [w]
    items: list[Any] = list(w)
    if items and all(isinstance(item, str) for item in items):
        return items
    return [items]  # numbers: one task


def resolve_tasks(
    env: EnvSpec,
    phi_dim: int,
    tasks: str | Sequence[int] | None = None,
    w: str | Sequence[str] | Sequence[float] | None = None,
) -> TaskList:
    """
    The task list named by ``--tasks`` (ids of the env family's table) or ``--w`` (literal tasks, in
    order: one, or several with ``--w`` repeated); with neither, every task of the family's table in
    order (paper Algorithm 1).

    :param env: The env.
    :param phi_dim: Its number of successor features d.
    :param tasks: A task spec (``"1-9"``, ``"2,4-6"``) or a list of task ids.
    :param w: Literal task weights: ``"1,0,0,0"``, a sequence of numbers, or a sequence of such strings.
    :return: The task list.
    :raises ConfigError: for both or a bad one of ``tasks`` and ``w``, or ``tasks`` on an env without
        a task table.
    """
    if tasks is not None and w is not None:
        raise ConfigError("Give either `tasks` or `w`, not both.")
    if w is not None:
        rows = [parse_weights(task, phi_dim) for task in literal_tasks(w)]
        if not rows:
            raise ConfigError("`w` needs at least one task.")
        return TaskList((None,) * len(rows), np.stack(rows))
    if env.family is None:
        why = "so `tasks` cannot name its tasks" if tasks is not None else "so its tasks must be given"
        raise ConfigError(
            f"{env.env_id} has no task table, {why}: give one task with `w` "
            f"(e.g. `w` {','.join([f'{1 / phi_dim:g}'] * phi_dim)}), or several with `w` repeated."
        )
    if tasks is None:
        tasks = f"1-{len(task_table(env.family))}"
    spec = tasks if isinstance(tasks, str) else ",".join(str(int(task_id)) for task_id in tasks)
    try:
        ids, weights = tasks_from_spec(env.family, spec)
    except ValueError as err:
        raise ConfigError(f"Bad `tasks` for {env.env_id}: {err}") from err
    if weights.shape[1] != phi_dim:
        raise ConfigError(
            f"The {env.family!r} task table has {weights.shape[1]} weights but {env.env_id} has "
            f"{phi_dim} features."
        )
    return TaskList(tuple(ids), weights)
