"""The keyword arguments a class's constructor takes, through the base classes its ``**kwargs`` reach."""

from __future__ import annotations

import difflib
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


def check_keywords(cls: type, kwargs: dict[str, object]) -> None:
    """
    Refuse keyword arguments that no constructor of ``cls``'s MRO takes, naming ``cls`` (Python would
    name the SB3 base class that finally refuses them) and the closest keyword it does take.

    :param cls: The class being built.
    :param kwargs: The keyword arguments its constructor passes on.
    :raises TypeError: for the first unknown keyword.
    """
    if takes_any_keyword(cls):
        return
    known = constructor_parameters(cls)
    for key in kwargs:
        if key not in known:
            close = difflib.get_close_matches(key, [k for k in known if not k.startswith("_")], n=1)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            raise TypeError(f"{cls.__name__} got an unexpected keyword argument {key!r}.{hint}")
