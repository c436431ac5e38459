"""Task weights (paper Table 1), task-spec parsing and task validation.

A *task* of a successor-feature environment is a weight vector ``w`` with ``reward = phi @ w``.
The paper's task tables (nine tasks each) are data here; each env's record
(:class:`~sb3_cpesfa.env_records.EnvRecord`) holds its table, and :data:`TASK_TABLES` lists the tables of
the registered records, task ``k`` in row ``k - 1``.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence

import numpy as np

from sb3_cpesfa.env_records import TASK_TABLES as _TASK_TABLES
from sb3_cpesfa.env_records import TaskRows

#: Paper Table 1, the Reacher envs' tasks (four targets); row ``k - 1`` is task ``k``.
REACHER_TASKS: TaskRows = (
    (1.0, 0.0, 0.0, 0.0),
    (0.0, 1.0, 0.0, 0.0),
    (0.0, 0.0, 1.0, 0.0),
    (0.0, 0.0, 0.0, 1.0),
    (0.25, 0.25, 0.25, 0.25),
    (-0.25, 0.25, 0.25, 0.25),
    (0.25, -0.25, 0.25, 0.25),
    (0.25, 0.25, -0.25, 0.25),
    (0.25, 0.25, 0.25, -0.25),
)
#: Paper Table 1, the tasks Grid World and Point Maze share: three object types and the goal (w_4 = 10).
OBJECT_TASKS: TaskRows = (
    (1.0, 0.0, 0.0, 10.0),
    (0.0, 1.0, 0.0, 10.0),
    (1.0, 0.0, 1.0, 10.0),
    (1.0, 1.0, 1.0, 10.0),
    (-1.0, 1.0, 1.0, 10.0),
    (1.0, -1.0, 1.0, 10.0),
    (1.0, 1.0, -1.0, 10.0),
    (1.0, -1.0, -1.0, 10.0),
    (-1.0, 1.0, -1.0, 10.0),
)
#: Task family -> task table of the registered env records (a read-only view of the records; the
#: package's are ``"reacher"`` and ``"objects"``); row ``k - 1`` is task ``k``.
TASK_TABLES: Mapping[str, TaskRows] = _TASK_TABLES

_SPEC_ITEM = re.compile(r"^\s*(\d+)\s*(?:-\s*(\d+)\s*)?$")


def task_table(family: str) -> np.ndarray:
    """
    Return the task table of an environment family as an array.

    :param family: A key of :data:`TASK_TABLES` (the package's are ``"reacher"`` and ``"objects"``).
    :return: Array of shape (n_tasks, phi_dim); row ``k - 1`` holds task ``k``.
    :raises ValueError: for a family no registered env record has.
    """
    tables = dict(TASK_TABLES)
    if family not in tables:
        raise ValueError(f"Unknown task family {family!r}; valid families: {', '.join(sorted(tables))}.")
    return np.array(tables[family], dtype=np.float64)


def parse_task_spec(spec: str, n_tasks: int) -> list[int]:
    """
    Parse a task spec such as ``"1-9"``, ``"2,4-6"`` or ``"3"`` into task ids, in order.

    :param spec: Comma-separated task ids or inclusive ranges ``a-b`` with ``a <= b``.
    :param n_tasks: Number of tasks in the table; valid ids are ``1..n_tasks``.
    :return: The task ids (1-based), in the order given.
    :raises ValueError: for an empty, malformed, reversed or out-of-range spec.
    """
    valid = f"valid task ids are 1-{n_tasks}, e.g. '1-{n_tasks}', '2,4-6' or '3'"
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f"Empty task spec; {valid}.")
    ids: list[int] = []
    for item in spec.split(","):
        match = _SPEC_ITEM.match(item)
        if match is None:
            raise ValueError(f"Malformed task spec {spec!r} (item {item.strip()!r}); {valid}.")
        first = int(match.group(1))
        last = int(match.group(2)) if match.group(2) is not None else first
        if first > last:
            raise ValueError(f"Reversed range {item.strip()!r} in task spec {spec!r}; {valid}.")
        for task_id in (first, last):
            if not 1 <= task_id <= n_tasks:
                raise ValueError(f"Task {task_id} in spec {spec!r} is out of range; {valid}.")
        ids.extend(range(first, last + 1))
    return ids


def tasks_from_spec(family: str, spec: str) -> tuple[list[int], np.ndarray]:
    """
    Look up the weights of the tasks named by a spec in a family's table.

    :param family: A key of :data:`TASK_TABLES`.
    :param spec: A task spec, see :func:`parse_task_spec`.
    :return: The task ids and their weights, shape (len(ids), phi_dim), in spec order.
    """
    table = task_table(family)
    ids = parse_task_spec(spec, len(table))
    return ids, table[np.array(ids) - 1]


def validate_task(w: object, phi_dim: int) -> np.ndarray:
    """
    Check a task weight vector and return it as a float64 array.

    :param w: The candidate weights (array-like of numbers).
    :param phi_dim: The expected length d of ``w``.
    :return: A new float64 array of shape (phi_dim,).
    :raises ValueError: if ``w`` is not numeric, has the wrong shape or holds a non-finite value.
    """
    if isinstance(w, (str, bytes)):
        raise ValueError(f"Task weights must be {phi_dim} numbers (shape ({phi_dim},)), got {w!r}.")
    try:
        arr = np.array(w, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"Task weights must be {phi_dim} numbers (shape ({phi_dim},)), got {w!r}.") from err
    if arr.shape != (phi_dim,):
        raise ValueError(f"Task weights must have shape ({phi_dim},), got shape {arr.shape}.")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"Task weights must be finite, got {arr.tolist()} (expected shape ({phi_dim},)).")
    return arr


def format_task(w: Sequence[float] | np.ndarray) -> str:
    """
    Format task weights compactly, e.g. ``[1, 0, 0.25, -1]``.

    :param w: The weights.
    :return: The formatted string.
    """
    return "[" + ", ".join(f"{float(x):g}" for x in np.asarray(w).ravel()) + "]"
