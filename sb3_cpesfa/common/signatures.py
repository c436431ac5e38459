"""The keyword arguments a class's constructor takes, through the base classes its ``**kwargs`` reach."""

from __future__ import annotations

import inspect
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
