"""Env records: one :class:`EnvRecord` per successor-feature task env holds everything the package knows
of it (Gymnasium id, entry point, time limit, task table, CLI alias, run settings, upper bound,
hyperparameters), and :func:`register_env` adds it.

Every other table of envs is a read-only view of the records, computed when read: Gymnasium's
registry entry, :data:`ENV_FAMILIES` (id -> task family), :data:`TASK_TABLES` (family -> table),
:data:`ENV_ALIASES` (alias -> id), the run settings of ``cpesfa train`` and the rows of ``cpesfa list``.
The package's own envs are records too, declared in :mod:`sb3_cpesfa.envs`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, TypeVar, cast

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import registry

#: A task table: one tuple of weights per task, task ``k`` in row ``k - 1``.
TaskRows = tuple[tuple[float, ...], ...]
#: The run settings a record may give (``cpesfa train``'s ``steps_per_task``, ``eval_freq``,
#: ``eval_episodes``), with the least value of each.
RECORD_RUN_SETTINGS: Mapping[str, int] = MappingProxyType(
    {"steps_per_task": 1, "eval_freq": 0, "eval_episodes": 1}
)


class EnvRecordError(ValueError):
    """An invalid :class:`EnvRecord`, or one that :func:`register_env` cannot add."""


class EnvRecordTypeError(EnvRecordError, TypeError):
    """A field of an :class:`EnvRecord` (or the argument of :func:`register_env`) of the wrong type."""


_K = TypeVar("_K")
_V = TypeVar("_V")


def _frozen_mapping(value: Mapping[str, Any] | None, what: str) -> Mapping[str, Any]:
    if value is None:
        return MappingProxyType({})
    if not isinstance(value, Mapping) or not all(isinstance(key, str) for key in value):
        raise EnvRecordTypeError(f"{what} must be a mapping with string keys, got {value!r}.")
    return MappingProxyType(dict(value))


def _check_import_path(value: str, what: str) -> None:
    module, sep, name = value.partition(":")
    if not sep or not module or not name:
        raise EnvRecordError(f"{what} must be 'module:name' (e.g. 'mypackage.envs:MyEnv'), got {value!r}.")


def _task_rows(tasks: object, env_id: str) -> TaskRows:
    try:
        table = np.array(tasks, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise EnvRecordError(f"The task table of {env_id} must be rows of numbers, got {tasks!r}.") from err
    if table.ndim != 2 or table.shape[0] < 1 or table.shape[1] < 1:
        raise EnvRecordError(
            f"The task table of {env_id} must be a non-empty list of equally long weight lists, "
            f"got shape {table.shape}."
        )
    if not np.all(np.isfinite(table)):
        raise EnvRecordError(f"The task table of {env_id} holds a non-finite weight.")
    return tuple(tuple(float(x) for x in row) for row in table)


@dataclass(frozen=True)
class EnvRecord:
    """
    One successor-feature task env, as :func:`register_env` adds it: its Gymnasium registration and
    what ``cpesfa`` and the experiment layer read of it. The env itself must honour the SF task
    contract (:mod:`sb3_cpesfa.envs.core`).

    :param env_id: The Gymnasium id, e.g. ``"cpesfa/Reacher-v0"``.
    :param entry_point: What Gymnasium builds: ``"module:Class"`` (imported only when the env is first
        made, so a slow import stays lazy) or a callable that returns the env.
    :param max_episode_steps: The time limit Gymnasium wraps the env in (``None``: none).
    :param tasks: The task table, one weight list per task (task ``k`` is row ``k - 1``; ``--tasks 1-9``
        names them), kept as a tuple of tuples of floats; ``None`` for an env without one, whose tasks
        are given as literal weights.
    :param task_family: The name of the table (in ``cpesfa list`` and :func:`sb3_cpesfa.tasks.task_table`);
        records that share a table share its name. Default: the env id (``None`` without ``tasks``).
    :param alias: A short name for ``cpesfa train --env`` (``None``: the id only).
    :param steps_per_task: ``cpesfa train``'s env steps per task on this env (``None``: the run default).
    :param eval_freq: Its steps between evaluations (``None``: the run default).
    :param eval_episodes: Its episodes per evaluation (``None``: the run default).
    :param upper_bound: ``"module:function"`` or a callable ``f(w) -> float``: a bound on one episode's
        return under task ``w``, used to normalise scores of an env that has no ``upper_bound`` method
        of its own (``None``: none).
    :param hyperparams: Hyperparameters per algorithm name (``{"cpesfa_sac": {"gamma": 0.9}}``), in the
        format of the hyperparameter files (``zoo_configs/<algo>.yml``). They are an algorithm's
        hyperparameters on this env where its packaged file has no entry for the env; an algorithm that
        neither names trains with its defaults.
    :param kwargs: Keyword arguments Gymnasium passes to the entry point.
    :raises EnvRecordError: (a ``ValueError``) for a field of the wrong form or value.
    :raises EnvRecordTypeError: (also a ``TypeError``) for an entry point, upper bound or mapping of
        the wrong type.
    """

    env_id: str
    entry_point: str | Callable[..., gym.Env]
    max_episode_steps: int | None = None
    tasks: Sequence[Sequence[float]] | None = None
    task_family: str | None = None
    alias: str | None = None
    steps_per_task: int | None = None
    eval_freq: int | None = None
    eval_episodes: int | None = None
    upper_bound: str | Callable[[np.ndarray], float] | None = None
    hyperparams: Mapping[str, Mapping[str, Any]] = field(default_factory=dict, hash=False)
    kwargs: Mapping[str, Any] = field(default_factory=dict, hash=False)

    def __post_init__(self) -> None:
        if not isinstance(self.env_id, str) or not self.env_id.strip() or self.env_id != self.env_id.strip():
            raise EnvRecordError(f"env_id must be a Gymnasium id such as 'MyTask-v0', got {self.env_id!r}.")
        self._check_callables()
        self._check_tasks()
        self._check_settings()
        hyperparams = _frozen_mapping(self.hyperparams, f"hyperparams of {self.env_id}")
        frozen = {
            algo: _frozen_mapping(entry, f"hyperparams[{algo!r}] of {self.env_id}")
            for algo, entry in hyperparams.items()
        }
        object.__setattr__(self, "hyperparams", MappingProxyType(frozen))
        object.__setattr__(self, "kwargs", _frozen_mapping(self.kwargs, f"kwargs of {self.env_id}"))

    def _check_callables(self) -> None:
        if isinstance(self.entry_point, str):
            _check_import_path(self.entry_point, f"entry_point of {self.env_id}")
        elif not callable(self.entry_point):
            raise EnvRecordTypeError(
                f"entry_point of {self.env_id} must be 'module:Class' or a callable, "
                f"got {self.entry_point!r}."
            )
        if isinstance(self.upper_bound, str):
            _check_import_path(self.upper_bound, f"upper_bound of {self.env_id}")
        elif self.upper_bound is not None and not callable(self.upper_bound):
            raise EnvRecordTypeError(
                f"upper_bound of {self.env_id} must be 'module:function', a callable or None, "
                f"got {self.upper_bound!r}."
            )

    def _check_tasks(self) -> None:
        if self.tasks is not None:
            object.__setattr__(self, "tasks", _task_rows(self.tasks, self.env_id))
            if self.task_family is None:
                object.__setattr__(self, "task_family", self.env_id)
        elif self.task_family is not None:
            raise EnvRecordError(
                f"{self.env_id} names a task_family {self.task_family!r} but gives no tasks."
            )
        if self.task_family is not None and (not isinstance(self.task_family, str) or not self.task_family):
            raise EnvRecordError(
                f"task_family of {self.env_id} must be a non-empty name, got {self.task_family!r}."
            )

    def _check_settings(self) -> None:
        steps = self.max_episode_steps
        if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int) or steps < 1):
            raise EnvRecordError(
                f"max_episode_steps of {self.env_id} must be an integer >= 1 or None, got {steps!r}."
            )
        alias = self.alias
        if alias is not None and (
            not isinstance(alias, str) or not alias or any(c.isspace() or c in ":/" for c in alias)
        ):
            raise EnvRecordError(
                f"alias of {self.env_id} must be a short name without spaces, ':' or '/', got {alias!r}."
            )
        for key, least in RECORD_RUN_SETTINGS.items():
            value = getattr(self, key)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < least):
                raise EnvRecordError(
                    f"{key} of {self.env_id} must be an integer >= {least} or None, got {value!r}."
                )

    def run_settings(self) -> dict[str, int]:
        """
        :return: The run settings this record gives (``steps_per_task``, ``eval_freq``,
            ``eval_episodes``; those left ``None`` are left out).
        """
        return {key: getattr(self, key) for key in RECORD_RUN_SETTINGS if getattr(self, key) is not None}

    def bound_function(self) -> Callable[[np.ndarray], float] | None:
        """
        :return: The :attr:`upper_bound` function (imported now if it is given as ``"module:function"``),
            or ``None``.
        :raises EnvRecordError: if the module or the function cannot be found.
        """
        if self.upper_bound is None or callable(self.upper_bound):
            return self.upper_bound
        module, _, name = self.upper_bound.partition(":")
        try:
            function = getattr(importlib.import_module(module), name)
        except (ImportError, AttributeError) as err:
            raise EnvRecordError(
                f"upper_bound {self.upper_bound!r} of {self.env_id} cannot be loaded: {err}"
            ) from err
        if not callable(function):
            raise EnvRecordError(f"upper_bound {self.upper_bound!r} of {self.env_id} is not a function.")
        return function


_RECORDS: dict[str, EnvRecord] = {}
#: The registered records by env id (read-only; add one with :func:`register_env`).
ENV_RECORDS: Mapping[str, EnvRecord] = MappingProxyType(_RECORDS)


class _RecordView(Mapping[_K, _V]):
    """A read-only mapping computed from the records each time it is read."""

    def __init__(self, build: Callable[[], dict[_K, _V]], what: str) -> None:
        self._make = build
        self._what = what

    def __getitem__(self, key: _K) -> _V:
        return self._make()[key]

    def __iter__(self) -> Iterator[_K]:
        return iter(self._make())

    def __len__(self) -> int:
        return len(self._make())

    def __repr__(self) -> str:
        return f"<{self._what} of the env records: {self._make()!r}>"


#: Env id -> task family, for the registered records that have a task table.
ENV_FAMILIES: Mapping[str, str] = _RecordView(
    lambda: {r.env_id: r.task_family for r in _RECORDS.values() if r.task_family is not None}, "ENV_FAMILIES"
)
#: Task family -> task table (task ``k`` in row ``k - 1``), for the registered records.
TASK_TABLES: Mapping[str, TaskRows] = _RecordView(
    lambda: {r.task_family: cast(TaskRows, r.tasks) for r in _RECORDS.values() if r.task_family and r.tasks},
    "TASK_TABLES",
)
#: CLI alias -> env id, for the registered records that have an alias.
ENV_ALIASES: Mapping[str, str] = _RecordView(
    lambda: {r.alias: r.env_id for r in _RECORDS.values() if r.alias is not None}, "ENV_ALIASES"
)


def _same_registration(record: EnvRecord) -> bool:
    spec = registry[record.env_id]
    return (
        spec.entry_point == record.entry_point
        and spec.max_episode_steps == record.max_episode_steps
        and dict(spec.kwargs) == dict(record.kwargs)
    )


def _check_conflicts(record: EnvRecord) -> None:
    for other in _RECORDS.values():
        if other.env_id == record.env_id:
            raise EnvRecordError(
                f"{record.env_id} is already registered with another record ({other!r}); give the new "
                "record another id (e.g. a new version, -v1)."
            )
        if record.alias is not None and record.alias in (other.alias, other.env_id):
            raise EnvRecordError(f"The alias {record.alias!r} of {record.env_id} is taken by {other.env_id}.")
        if other.alias is not None and other.alias == record.env_id:
            raise EnvRecordError(f"The id {record.env_id} is the alias of {other.env_id}.")
        if (
            record.task_family is not None
            and record.task_family == other.task_family
            and record.tasks != other.tasks
        ):
            raise EnvRecordError(
                f"The task family {record.task_family!r} of {record.env_id} has another table in "
                f"{other.env_id}; records that share a family share its table (give another name)."
            )
    if record.env_id in registry and not _same_registration(record):
        raise EnvRecordError(
            f"{record.env_id} is already registered with Gymnasium (entry point "
            f"{registry[record.env_id].entry_point!r}); a record registers the env itself: give it an id "
            "that is not registered yet."
        )


def _register_with_gymnasium(record: EnvRecord) -> None:
    if record.env_id not in registry:
        gym.register(
            id=record.env_id,
            entry_point=record.entry_point,
            max_episode_steps=record.max_episode_steps,
            kwargs=dict(record.kwargs),
        )


def register_env(record: EnvRecord) -> EnvRecord:
    """
    Add an env: register it with Gymnasium and make it known to the package (its task table, alias,
    run settings, upper bound and hyperparameters). Registering the same record again changes nothing.

    :param record: The env's record.
    :return: The same record.
    :raises EnvRecordTypeError: (a ``TypeError``) if ``record`` is not an :class:`EnvRecord`.
    :raises EnvRecordError: if its id is registered with another record or another Gymnasium entry, its
        alias is taken, or its task family names another table.
    """
    if not isinstance(record, EnvRecord):
        raise EnvRecordTypeError(f"register_env takes an EnvRecord, got {type(record).__name__}.")
    if _RECORDS.get(record.env_id) == record:
        _register_with_gymnasium(record)
        return record
    _check_conflicts(record)
    _register_with_gymnasium(record)
    _RECORDS[record.env_id] = record
    return record


def register_recorded_envs() -> None:
    """Register every record with Gymnasium again, where Gymnasium's registry lacks it (idempotent)."""
    for record in _RECORDS.values():
        _register_with_gymnasium(record)


def find_env_record(name: str) -> EnvRecord | None:
    """
    :param name: An env id or a record's alias.
    :return: Its record, or ``None`` if no record has that id or alias.
    """
    if name in _RECORDS:
        return _RECORDS[name]
    return next((r for r in _RECORDS.values() if r.alias is not None and r.alias == name), None)


def known_env_names() -> str:
    """:return: The registered records as text, ``"alias (id)"`` or ``"id"`` each, for messages."""
    return ", ".join(r.env_id if r.alias is None else f"{r.alias} ({r.env_id})" for r in _RECORDS.values())


def get_env_record(name: str) -> EnvRecord:
    """
    :param name: An env id or a record's alias, e.g. ``"cpesfa/Reacher-v0"`` or ``"reacher"``.
    :return: Its record.
    :raises ValueError: if no record has that id or alias (naming those that exist).
    """
    record = find_env_record(name)
    if record is None:
        raise ValueError(f"No env record for {name!r}; the registered envs: {known_env_names()}.")
    return record


def env_task_family(env_id: str) -> str | None:
    """
    :param env_id: An env id.
    :return: The task family of its record, or ``None`` for an env without a record or a table.
    """
    record = _RECORDS.get(env_id)
    return None if record is None else record.task_family
