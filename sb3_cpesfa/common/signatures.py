"""The keyword arguments a class's constructor takes, through the base classes its ``**kwargs`` reach."""

from __future__ import annotations

import difflib
import inspect
from collections.abc import Iterable
from functools import cache


@cache
def constructor_parameters(cls: type) -> dict[str, type]:
    """
    :param cls: A class.
    :return: Each named parameter of its constructor (``self`` left out) and the first class of the MRO
        that declares it, following ``**kwargs`` through the base classes until a constructor without
        them.
    """
    found: dict[str, type] = {}
    for klass in cls.__mro__:
        if "__init__" not in vars(klass) or klass is object:
            continue
        params = list(inspect.signature(vars(klass)["__init__"]).parameters.values())[1:]
        for param in params:
            if param.kind not in (param.VAR_POSITIONAL, param.VAR_KEYWORD):
                found.setdefault(param.name, klass)
        if not any(p.kind is p.VAR_KEYWORD for p in params):
            break
    return found


def takes_any_keyword(cls: type) -> bool:
    """
    :param cls: A class.
    :return: Whether every constructor of its MRO passes ``**kwargs`` on (so no keyword is unknown).
    """
    inits = [vars(k)["__init__"] for k in cls.__mro__ if "__init__" in vars(k) and k is not object]
    return all(
        any(p.kind is p.VAR_KEYWORD for p in inspect.signature(init).parameters.values()) for init in inits
    )


def unknown_keyword(cls: type, keys: Iterable[str], offered: Iterable[str] = ()) -> tuple[str, str] | None:
    """
    The first of ``keys`` that no constructor of ``cls``'s MRO takes, with a hint at the closest one
    it does take.

    :param cls: The class.
    :param keys: Keyword names to be passed to its constructor.
    :param offered: Keywords it takes that the hint never names (e.g. those its caller passes itself).
    :return: ``(key, hint)`` (the hint ``""`` or `` Did you mean 'x'?``), or ``None`` when it takes
        them all.
    """
    if takes_any_keyword(cls):
        return None
    known = constructor_parameters(cls)
    names = [k for k in known if not k.startswith("_") and k not in set(offered)]
    for key in keys:
        if key not in known:
            close = difflib.get_close_matches(str(key), names, n=1)
            return key, f" Did you mean {close[0]!r}?" if close else ""
    return None


def check_keywords(cls: type, kwargs: dict[str, object]) -> None:
    """
    Refuse keyword arguments that no constructor of ``cls``'s MRO takes, naming ``cls`` (Python would
    name the SB3 base class that finally refuses them) and the closest keyword it does take.

    :param cls: The class being built.
    :param kwargs: The keyword arguments its constructor passes on.
    :raises TypeError: for the first unknown keyword.
    """
    unknown = unknown_keyword(cls, kwargs)
    if unknown is not None:
        raise TypeError(f"{cls.__name__} got an unexpected keyword argument {unknown[0]!r}.{unknown[1]}")
