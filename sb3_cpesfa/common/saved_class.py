"""Which algorithm a saved model belongs to, checked before ``load`` unpickles it.

SB3's ``load`` builds the class it is called on from whatever zip it is given: ``CPeSFASAC.load`` of a
``CPeSFADiscreteSAC`` zip returns a CPeSFASAC in a discrete action space, and other pairs fail later
with an error about an attribute or an argument. The package's algorithms record their class in the
zip's ``data`` (``algorithm_class``); :func:`check_saved_class` compares it (for zips without it, the
policy class's module) with the class whose ``load`` was called.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from pathlib import Path
from typing import Any


def _zip_data(path: str | os.PathLike[str] | io.BufferedIOBase) -> dict[str, Any] | None:
    """The ``data`` JSON of a saved model, ``None`` where it cannot be read (then SB3 says why)."""
    if isinstance(path, (str, os.PathLike)):
        file = Path(path)
        if not file.is_file() and file.suffix != ".zip":
            file = file.with_name(file.name + ".zip")  # as SB3's load: the suffix may be left out
        source: Any = file
    elif path.seekable():
        source = path
    else:
        return None
    start = None if isinstance(source, Path) else source.tell()
    try:
        with zipfile.ZipFile(source) as archive:
            data = json.loads(archive.read("data"))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None
    finally:
        if start is not None:
            source.seek(start)
    return data if isinstance(data, dict) else None


def class_path(cls: type) -> str:
    """
    :param cls: A class.
    :return: ``module.Name``, as the package's algorithms record themselves in a zip
        (``algorithm_class``).
    """
    return f"{cls.__module__}.{cls.__name__}"


def check_saved_class(cls: type, path: str | os.PathLike[str] | io.BufferedIOBase) -> None:
    """
    Refuse to load a zip saved by another algorithm than ``cls``.

    :param cls: The class whose ``load`` was called.
    :param path: What ``load`` was given.
    :raises ValueError: naming the zip's algorithm and the class to load it with.
    """
    data = _zip_data(path)
    if data is None:
        return
    where = path if isinstance(path, (str, os.PathLike)) else "The file"
    saved = data.get("algorithm_class")
    if isinstance(saved, str):
        if saved != class_path(cls):
            name = saved.rpartition(".")[2]
            raise ValueError(
                f"{where} holds a {name} model ({saved}), not a {cls.__name__} one: load it with {name}.load."
            )
        return
    policy = data.get("policy_class")
    module = policy.get("__module__") if isinstance(policy, dict) else None
    aliases: dict[str, type] = getattr(cls, "policy_aliases", {})
    modules = {policy_class.__module__ for policy_class in aliases.values()}
    if isinstance(module, str) and modules and module not in modules:
        raise ValueError(
            f"{where} holds a model whose policy comes from {module}, not one saved by {cls.__name__} "
            f"(its policies are in {', '.join(sorted(modules))}): load it with the algorithm that saved it."
        )
