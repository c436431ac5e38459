"""What a saved SB3 model is, read from its zip's ``data`` JSON without unpickling anything.

The package's algorithms record their class in the zip (``algorithm_class``, set by
:class:`~sb3_cpesfa.common.sf_model.SFModel`): that name tells the algorithm. A zip without it
(SB3's own algorithms, and the package's zips saved before it was recorded) is told by its policy
class: its module, recorded as JSON, and its name, guessed from the text of its methods that SB3 stores
beside the cloudpickle (the fallback: :func:`sniff_class_name`).
"""

from __future__ import annotations

import json
import os
import re
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sb3_cpesfa.experiment.errors import ConfigError

_METHOD = re.compile(r"<function (\w+)\.\w+ at ")


@dataclass(frozen=True)
class SavedModel:
    """
    The facts of a saved model that tell the algorithms apart.

    :param path: The zip file.
    :param policy_module: Module of the policy class (e.g. ``"stable_baselines3.sac.policies"``).
    :param policy_name: Name of the policy class, guessed for a zip without ``algorithm_class`` where
        its text shows it, else ``None``.
    :param policy_kwargs: The policy kwargs stored as JSON (values that are not JSON become text).
    :param replay_buffer_module: Module of the replay buffer class, ``None`` if none is stored.
    :param gamma: The discount factor, ``None`` if not stored.
    :param algorithm_class: ``module.Name`` of the algorithm class, as the package's algorithms
        record it (``None`` for SB3's own algorithms and for zips saved before it was recorded).
    """

    path: Path
    policy_module: str
    policy_name: str | None
    policy_kwargs: dict[str, Any] = field(default_factory=dict)
    replay_buffer_module: str | None = None
    gamma: float | None = None
    algorithm_class: str | None = None


def _class_module(entry: object) -> str | None:
    """The module of a class that SB3 stored as cloudpickle plus its ``__dict__`` as text."""
    module = entry.get("__module__") if isinstance(entry, dict) else None
    return module if isinstance(module, str) else None


def sniff_class_name(entry: object) -> str | None:
    """
    The name of a class that SB3 stored as cloudpickle plus its ``__dict__`` as text, guessed from the
    text of its methods (``<function Name.method at 0x...>``): for zips that do not record their
    algorithm.

    :param entry: The class's entry in the zip's data.
    :return: The name, ``None`` if no method shows it.
    """
    if not isinstance(entry, dict):
        return None
    for value in entry.values():
        match = _METHOD.match(value) if isinstance(value, str) else None
        if match:
            return match.group(1)
    return None


#: What a zip whose content is damaged raises while it is read: zipfile's errors (a bad CRC, a bad
#: header) and zlib's (a compressed entry that does not decompress).
ZIP_DAMAGE = (zipfile.BadZipFile, zlib.error, EOFError)


def damage_of(err: BaseException) -> BaseException | None:
    """
    :param err: An error of reading or loading a model zip.
    :return: The zip damage (:data:`ZIP_DAMAGE`) that it is or that caused it (SB3's ``load`` turns a
        ``BadZipFile`` into ``ValueError("Error: the file ... wasn't a zip-file")``), else ``None``.
    """
    seen: BaseException | None = err
    visited: set[int] = set()
    while seen is not None and id(seen) not in visited:
        if isinstance(seen, ZIP_DAMAGE):
            return seen
        visited.add(id(seen))
        seen = seen.__cause__ or seen.__context__
    return None


def damaged_model(path: Path, damage: BaseException) -> ConfigError:
    """
    :param path: A model zip.
    :param damage: What reading it raised (:func:`damage_of`).
    :return: The error that says it is damaged and what to do.
    """
    if isinstance(damage, zlib.error):
        what = "its compressed data does not decompress"
    elif isinstance(damage, EOFError):
        what = "it ends too early"
    else:
        what = str(damage).removeprefix("Error: ") or type(damage).__name__
    return ConfigError(
        f"{path} is damaged ({what}): it is not a model that can be loaded. Use an undamaged copy of it, "
        "or another model of its run (task_<k>_<EnvName>.zip, rl_model_<N>_steps.zip)."
    )


def read_saved_model(path: str | os.PathLike[str]) -> SavedModel:
    """
    Read what kind of model a zip holds.

    :param path: A zip written by an SB3 model's ``save``.
    :return: The facts of the model.
    :raises ConfigError: for a missing file, a non-zip, or a zip that is not an SB3 model.
    """
    file = Path(path)
    if not file.is_file():
        raise ConfigError(f"Model file not found: {file}")
    try:
        archive = zipfile.ZipFile(file)
    except zipfile.BadZipFile as err:
        raise ConfigError(f"{file} is not a zip file (is it a model saved by SB3?).") from err
    try:
        with archive:
            raw = archive.read("data")
    except KeyError as err:
        raise ConfigError(f"{file} is a zip but not an SB3 model (it has no 'data' entry).") from err
    except ZIP_DAMAGE as err:
        raise damaged_model(file, err) from err
    try:
        data = json.loads(raw)
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ConfigError(f"{file} is corrupt: its 'data' entry is not JSON ({err}).") from err
    if not isinstance(data, dict):
        raise ConfigError(f"{file} is corrupt: its 'data' entry is not a mapping.")
    policy_module = _class_module(data.get("policy_class"))
    if policy_module is None:
        raise ConfigError(f"{file} is not an SB3 model: it records no policy class.")
    algorithm_class = data.get("algorithm_class")
    if not isinstance(algorithm_class, str):
        algorithm_class = None
    policy_kwargs = data.get("policy_kwargs")
    gamma = data.get("gamma")
    return SavedModel(
        path=file,
        policy_module=policy_module,
        policy_name=sniff_class_name(data.get("policy_class")) if algorithm_class is None else None,
        policy_kwargs=policy_kwargs if isinstance(policy_kwargs, dict) else {},
        replay_buffer_module=_class_module(data.get("replay_buffer_class")),
        gamma=float(gamma) if isinstance(gamma, (int, float)) else None,
        algorithm_class=algorithm_class,
    )
