"""Which environments the experiment layer can run: the env records (by id or CLI alias), other SF task
envs and MO-Gymnasium envs."""

from __future__ import annotations

import difflib
import importlib
import importlib.util
import os
import shlex
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import registry

from sb3_cpesfa.common.utils import read_phi_dim
from sb3_cpesfa.env_records import (
    ENV_ALIASES,
    ENV_RECORDS,
    RECORD_RUN_SETTINGS,
    EnvRecordError,
    find_env_record,
    known_env_names,
)
from sb3_cpesfa.envs import make_mo_env
from sb3_cpesfa.experiment.config import RUN_DEFAULTS
from sb3_cpesfa.experiment.errors import ConfigError

if TYPE_CHECKING:  # (folders imports this module)
    from sb3_cpesfa.experiment.folders import RunArgs


def env_name(env_id: str) -> str:
    """
    The env id as a file name, as rl-zoo3 writes it (``"/"`` becomes ``"-"``).

    :param env_id: A Gymnasium id, e.g. ``"cpesfa/Reacher-v0"``.
    :return: E.g. ``"cpesfa-Reacher-v0"``.
    """
    return env_id.replace("/", "-")


@dataclass(frozen=True)
class EnvSpec:
    """
    An environment the experiment layer can build.

    :param env_id: The Gymnasium id.
    :param family: The task family of its task table (:data:`sb3_cpesfa.tasks.TASK_TABLES`, from its
        record), or
        ``None`` for an env without one (only literal task weights make sense there).
    :param multi_objective: Build it with :func:`~sb3_cpesfa.envs.make_mo_env` (an MO-Gymnasium env
        whose vector reward becomes φ).
    """

    env_id: str
    family: str | None = None
    multi_objective: bool = False

    @property
    def name(self) -> str:
        """The id as used in file names (:func:`env_name`)."""
        return env_name(self.env_id)

    def make(self, render_mode: str | None = None) -> gym.Env:
        """
        Build one instance.

        :param render_mode: Gymnasium render mode (``None``: no rendering).
        :return: An SF task env.
        :raises ConfigError: if the env needs a package that is not installed (Gymnasium's
            ``DependencyNotInstalled``, e.g. Box2D for a lunar lander, or the ``mo`` extra).
        """
        kwargs: dict[str, Any] = {} if render_mode is None else {"render_mode": render_mode}
        try:
            if self.multi_objective:
                return make_mo_env(self.env_id, **kwargs)
            return gym.make(self.env_id, **kwargs)
        except (gym.error.DependencyNotInstalled, ImportError) as err:
            raise ConfigError(f"{self.env_id} cannot be built here: {err}") from err


def phi_dim(env: gym.Env) -> int:
    """
    The number d of successor features of an SF task env (through any wrappers).

    :param env: The env.
    :return: ``phi_dim``.
    :raises ConfigError: for an env without ``phi_dim`` (e.g. an env record whose env does not
        honour the SF task contract).
    """
    try:
        return int(read_phi_dim(env.get_wrapper_attr))
    except AttributeError as err:
        name = env.spec.id if env.spec is not None else type(env.unwrapped).__name__
        raise ConfigError(
            f"{name!r} is not a successor-feature task env: it has no `phi_dim` (an SF task env has "
            "`phi_dim` and `set_task` and returns info['phi'], e.g. with sb3_cpesfa.envs.SFTaskMixin)."
        ) from err


def set_env_task(env: gym.Env, w: np.ndarray) -> None:
    """
    Set the task of an SF task env (through any wrappers).

    :param env: The env.
    :param w: The task weights.
    """
    env.get_wrapper_attr("set_task")(w)


def upper_bound(env: gym.Env, w: np.ndarray) -> float | None:
    """
    The env's bound on an episode's return under task ``w``: its ``upper_bound(w)`` (of the SF
    contract), else the ``upper_bound`` function of its env record.

    :param env: The env.
    :param w: The task weights.
    :return: The bound, or ``None`` if neither gives one.
    :raises ConfigError: if the record's function cannot be loaded.
    """
    try:
        bound = env.get_wrapper_attr("upper_bound")
    except AttributeError:
        record = None if env.spec is None else find_env_record(env.spec.id)
        try:
            bound = None if record is None else record.bound_function()
        except ValueError as err:
            raise ConfigError(str(err)) from err
        if bound is None:
            return None
    return float(bound(w))


def normalised_score(mean_return: float, bound: float | None) -> float | None:
    """
    ``mean_return / bound``, or ``None`` where the bound is missing or not positive.

    :param mean_return: A mean episode return.
    :param bound: The env's upper bound for the same task.
    :return: The normalised score.
    """
    if bound is None or bound <= 0:
        return None
    return mean_return / bound


def describe_space(space: gym.Space) -> str:
    """
    A short text of a space, e.g. ``"Box(2,)"`` or ``"Discrete(9)"``.

    :param space: The space.
    :return: The text.
    """
    if isinstance(space, gym.spaces.Box):
        return f"Box{space.shape}"
    if isinstance(space, gym.spaces.Discrete):
        return f"Discrete({space.n})"
    return str(space)


def _is_sf_env(env: gym.Env) -> bool:
    try:
        read_phi_dim(env.get_wrapper_attr)
        env.get_wrapper_attr("set_task")
    except AttributeError:
        return False
    return True


def _mo_gymnasium_installed() -> bool:
    if importlib.util.find_spec("mo_gymnasium") is None:
        return False
    import mo_gymnasium  # noqa: F401  (registers its envs with Gymnasium)

    return True


class UnknownEnvError(ConfigError):
    """An env name that is no record's alias or id and no registered Gymnasium id."""


def close_env_names(name: str, n: int = 3) -> list[str]:
    """
    The known env names closest to a misspelt one, one name per env: an alias and the id it stands for
    (or an id that is both a record's and Gymnasium's) are one env, named by its closest name.

    :param name: The name the user gave.
    :param n: At most this many names.
    :return: The names, closest first.
    """
    env_of = {known: known for known in [*registry, *ENV_RECORDS]} | dict(ENV_ALIASES)
    close = difflib.get_close_matches(name, list(env_of), n=len(env_of), cutoff=0.6)
    by_env = {env_of[match]: match for match in reversed(close)}  # each env: its closest name
    return sorted(by_env.values(), key=close.index)[:n]


def _unknown_env(name: str) -> UnknownEnvError:
    close = close_env_names(name)
    hint = f" Did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
    return UnknownEnvError(
        f"Unknown environment {name!r}.{hint} Known: {known_env_names()}, or any registered Gymnasium "
        "id of an SF task env, or an MO-Gymnasium id such as 'mo-reacher-v5' (see `cpesfa list`)."
    )


def module_folder(module: str) -> Path | None:
    """
    :param module: An imported module's name, e.g. ``"myenvs"`` or ``"mypackage.envs"``.
    :return: The folder on the import path that holds its top-level module or package (the folder to
        run from, or to put on ``PYTHONPATH``, for the module to be found), or ``None`` for a module
        not imported or without a file.
    """
    top = sys.modules.get(module.partition(".")[0])
    file = getattr(top, "__file__", None)
    if not isinstance(file, str):
        return None
    path = Path(os.path.abspath(file))
    return path.parent.parent if path.stem == "__init__" else path.parent


def _not_found_hint(module: str, imported_from: str | os.PathLike[str] | None) -> str:
    """What to do when ``module`` is not on the import path."""
    top = module.partition(".")[0]
    if imported_from is None:
        return (
            f" Run cpesfa from the folder that holds {top}.py (or the package {top}/), or add that folder "
            "to PYTHONPATH."
        )
    return (
        f" The run imported it from {imported_from}: run cpesfa from that folder, or add it to PYTHONPATH "
        f"(PYTHONPATH={shlex.quote(os.fspath(imported_from))} cpesfa ...)."
    )


def import_env_package(
    module: str, for_env: str | None = None, imported_from: str | os.PathLike[str] | None = None
) -> None:
    """
    Import a module that registers envs (with :func:`~sb3_cpesfa.env_records.register_env` or
    Gymnasium's ``register``), as rl-zoo3's ``--gym-packages`` does. A module not found on the import
    path is looked for in the current folder too (as ``python`` itself does for a script's folder).

    :param module: The module's name, e.g. ``"myenvs"``.
    :param for_env: What named the module, for messages (e.g. ``"the env 'myenvs:MyTask-v0'"``).
    :param imported_from: The folder a run imported the module from (:func:`module_folder`), which the
        message names when the module is not found.
    :raises ConfigError: if the module cannot be imported (one that is not found: with where to run
        from), or an env record it registers is invalid.
    """
    where = "" if for_env is None else f" for {for_env}"
    try:
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as err:
            if err.name != module.split(".")[0] or os.getcwd() in sys.path:
                raise
            sys.path.append(os.getcwd())
            importlib.import_module(module)
    except ModuleNotFoundError as err:
        missing = err.name == module or module.startswith(f"{err.name}.")  # not one of its dependencies
        hint = _not_found_hint(module, imported_from) if missing else ""
        raise ConfigError(f"Cannot import {module!r}{where}: {err}.{hint}") from err
    except ImportError as err:
        raise ConfigError(f"Cannot import {module!r}{where}: {err}") from err
    except EnvRecordError as err:  # an invalid EnvRecord, or register_env refusing it
        raise ConfigError(f"Importing {module!r}{where} failed: {err}") from err


def import_env_module(name: str) -> str:
    """
    Gymnasium's ``module:EnvId``: import ``module`` (which registers the id, see
    :func:`import_env_package`) and return ``EnvId``; a name without ``:`` is returned as it is, so
    that ``--env myenvs:MyTask-v0`` works beside ``myenvs.py``. ``EnvId`` may be a record's alias.

    :param name: An env name as the user gave it.
    :return: The env id.
    :raises ConfigError: if the module cannot be imported.
    """
    if ":" not in name:
        return name
    module, env_id = name.split(":", 1)
    import_env_package(module, f"the env {name!r}")
    return env_id


def _entry_point_text(env_id: str) -> str | None:
    """The Gymnasium entry point of a registered id as ``module:name`` (``None`` for an unregistered id)."""
    entry_point = registry[env_id].entry_point if env_id in registry else None
    if entry_point is None or isinstance(entry_point, str):
        return entry_point
    return f"{entry_point.__module__}:{getattr(entry_point, '__qualname__', repr(entry_point))}"


def env_source(env_id: str, env_arg: str) -> dict[str, str | None]:
    """
    Where the code of a run's env lies, as ``args.yml`` records it for the messages of a later command
    that cannot find it: ``env_entry_point``, the env's Gymnasium entry point, and ``env_module_folder``,
    the folder that holds the module that ``env_arg``'s ``module:`` names (the module that registered
    the env), else that of the entry point's module (:func:`module_folder`).

    :param env_id: The env id.
    :param env_arg: The env as the user gave it (e.g. ``"myenvs:MyTask-v0"``).
    :return: The two entries (``None`` where unknown).
    """
    entry_point = _entry_point_text(env_id)
    if ":" in env_arg:
        module: str | None = env_arg.split(":", 1)[0]
    else:
        module = None if entry_point is None else entry_point.partition(":")[0]
    folder = None if module is None else module_folder(module)
    return {"env_entry_point": entry_point, "env_module_folder": None if folder is None else str(folder)}


def resolve_env(name: str) -> EnvSpec:
    """
    Find the environment a CLI name means: an env record's alias (``reacher``, ``point-maze``, ...) or
    id (``cpesfa/Reacher-v0``), an MO-Gymnasium id (``mo-reacher-v5``, with the ``mo`` extra), or any
    registered Gymnasium id of an env that honours the SF task contract.

    :param name: The name given by the user.
    :return: The env spec.
    :raises ConfigError: for an unknown env, or one that is not an SF task env.
    """
    record = find_env_record(name)
    if record is not None:
        return EnvSpec(record.env_id, record.task_family)
    env_id = name
    if env_id not in registry and name.startswith("mo-") and not _mo_gymnasium_installed():
        raise ConfigError(f"{name!r} looks like an MO-Gymnasium id: install the `mo` extra (mo-gymnasium).")
    if env_id not in registry:
        _mo_gymnasium_installed()  # MO-Gymnasium registers its ids on import
    if env_id not in registry:
        raise _unknown_env(name)
    entry_point = registry[env_id].entry_point
    if isinstance(entry_point, str) and entry_point.startswith("mo_gymnasium"):
        return EnvSpec(env_id, None, multi_objective=True)
    spec = EnvSpec(env_id)
    try:
        env = spec.make()
    except Exception as err:  # a third-party env may fail in any way (missing extra, ...)
        raise ConfigError(f"Could not create {env_id!r}: {err}") from err
    try:
        if not _is_sf_env(env):
            raise ConfigError(
                f"{env_id!r} is not a successor-feature task env (it has no `phi_dim` and `set_task`); "
                "wrap a multi-objective env with sb3_cpesfa.envs.MOTaskWrapper, or see `cpesfa list`."
            )
    finally:
        env.close()
    return spec


def import_run_env_module(args: RunArgs) -> None:
    """
    Import the module that a run's ``env_arg`` names (Gymnasium's ``module:EnvId``), if it names one.

    :param args: The run's ``args.yml``.
    :raises ConfigError: if it cannot be imported; one not found: naming the folder the run imported
        it from, and how to make it found.
    """
    if args.env_arg is not None and ":" in args.env_arg:
        module = args.env_arg.split(":", 1)[0]
        import_env_package(module, f"the env {args.env_arg!r} of {args.path}", args.env_module_folder)


def resolve_run_env(args: RunArgs) -> EnvSpec:
    """
    The env a run trained on, from its ``args.yml``: the module that ``env_arg`` names
    (Gymnasium's ``module:EnvId``) is imported first, and a module or an env that cannot be found is
    an error that says where the run found it.

    :param args: The run's ``args.yml``.
    :return: The env spec.
    :raises ConfigError: if the module cannot be imported (naming the folder the run imported it from),
        the env is not registered here (naming its entry point, and how to give the module that
        registers it), or it is not an SF task env.
    """
    import_run_env_module(args)
    try:
        return resolve_env(args.env_id)
    except UnknownEnvError as err:
        code = ""
        if args.env_entry_point is not None:
            where = "" if args.env_module_folder is None else f", in {args.env_module_folder}"
            code = f" (its code: {args.env_entry_point}{where})"
        raise ConfigError(
            f"{args.path} records the env {args.env_id!r}, which is not registered here{code}: the module "
            f"that registers it was not imported. Give `env` as 'MODULE:{args.env_id}', MODULE the module "
            "that registers it, from the folder that holds it (or with that folder on PYTHONPATH)."
        ) from err


@dataclass(frozen=True)
class EnvSummary:
    """
    One row of ``cpesfa list``.

    :param env_id: The Gymnasium id.
    :param alias: Its CLI alias (``None`` if it has none).
    :param action_space: The action space, as text.
    :param phi_dim: The number d of successor features.
    :param family: Its task family.
    :param run_settings: The run settings a run on it takes when it gives none (``steps_per_task``,
        ``eval_freq``, ``eval_episodes``: its record's, else the run defaults).
    """

    env_id: str
    alias: str | None
    action_space: str
    phi_dim: int
    family: str | None
    run_settings: Mapping[str, int] = field(default_factory=dict)


def list_envs() -> list[EnvSummary]:
    """
    Describe the env records: the package's envs and those registered with
    :func:`~sb3_cpesfa.env_records.register_env` (each is built once to read its spaces).

    :return: One summary per env record.
    :raises ConfigError: if an env cannot be built here.
    """
    rows = []
    for record in list(ENV_RECORDS.values()):
        env = EnvSpec(record.env_id, record.task_family).make()
        try:
            space = describe_space(env.action_space)
            settings = {key: record.run_settings().get(key, RUN_DEFAULTS[key]) for key in RECORD_RUN_SETTINGS}
            rows.append(
                EnvSummary(record.env_id, record.alias, space, phi_dim(env), record.task_family, settings)
            )
        finally:
            env.close()
    return rows


def mo_gymnasium_available() -> bool:
    """Whether MO-Gymnasium (the ``mo`` extra) is installed, so ``mo-*`` ids can be used."""
    return importlib.util.find_spec("mo_gymnasium") is not None


def same_space(model_space: gym.Space, env_space: gym.Space) -> bool:
    """
    Whether a model trained on ``model_space`` acts in ``env_space``: equal spaces, or Box spaces of the
    same shape and bounds that differ only in dtype (the package's envs moved from float64 to float32
    observations; SB3 converts observations to float32 tensors either way).

    :param model_space: The space the model was trained on.
    :param env_space: The env's space.
    """
    if model_space == env_space:
        return True
    if isinstance(model_space, gym.spaces.Box) and isinstance(env_space, gym.spaces.Box):
        return (
            model_space.shape == env_space.shape
            and np.array_equal(model_space.low.astype(np.float32), env_space.low.astype(np.float32))
            and np.array_equal(model_space.high.astype(np.float32), env_space.high.astype(np.float32))
        )
    return False
