"""Check hyperparameter values before anything is built or written.

Two checks, for every key of every algorithm: the value's type against the constructor's annotation
(the algorithm's, through the SB3 base classes its ``**kwargs`` reach; ``policy_kwargs`` against the
policy's), and the ranges an annotation cannot state, from the algorithm's own table
(``hyperparameter_checks``, :mod:`sb3_cpesfa.common.value_ranges`: a ``batch_size`` of at least 1, a
``gamma`` in [0, 1], layer widths of at least 1, ...). Values that pass
both and still make SB3 or PyTorch refuse are caught where the model is built.
"""

from __future__ import annotations

import types
import typing
from collections.abc import Callable, Mapping
from functools import cache
from typing import Any

import numpy as np
import stable_baselines3.common.vec_env as sb3_vec_env

from sb3_cpesfa.common.signatures import constructor_parameters
from sb3_cpesfa.common.value_ranges import Check, checks_for, is_number, range_violation
from sb3_cpesfa.experiment.errors import ConfigError


@cache
def _resolved_hints(klass: type) -> dict[str, Any]:
    init = vars(klass)["__init__"]
    try:
        return typing.get_type_hints(init)
    except NameError:  # an annotation naming a type imported for type checking only
        try:
            return typing.get_type_hints(init, localns=dict(vars(sb3_vec_env)))
        except NameError:
            return {}


@cache
def constructor_annotations(cls: type) -> dict[str, Any]:
    """
    :param cls: A class.
    :return: The annotation of each constructor parameter, from the first class of the MRO that
        declares it, following ``**kwargs`` through the base classes (unresolvable ones left out).
    """
    found: dict[str, Any] = {}
    for name, klass in constructor_parameters(cls).items():
        hints = _resolved_hints(klass)
        if name in hints:
            found[name] = hints[name]
    return found


def matches(value: Any, annotation: Any) -> bool:
    """
    Whether a config value fits a type annotation (YAML values: numbers, strings, booleans, null,
    lists and mappings; classes where the runner put them, e.g. a named activation).

    :param value: The value.
    :param annotation: The annotation (``Any``, classes, unions, ``Literal``, ``list``, ``tuple``,
        ``dict``, ``type[...]``; other forms are accepted as they are).
    :return: Whether it fits.
    """
    if annotation is Any or isinstance(annotation, (typing.TypeVar, typing.ForwardRef, str)):
        return True
    if annotation is None or annotation is type(None):
        return value is None
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Union or origin is types.UnionType:
        return any(matches(value, arg) for arg in args)
    if origin is typing.Literal:
        return value in args
    if origin in (list, typing.List):  # noqa: UP006
        return isinstance(value, list) and (not args or all(matches(v, args[0]) for v in value))
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            return False
        if not args or (len(args) == 2 and args[1] is Ellipsis):
            return not args or all(matches(v, args[0]) for v in value)
        return len(value) == len(args) and all(matches(v, a) for v, a in zip(value, args, strict=True))
    if origin in (dict, Mapping):
        return isinstance(value, Mapping) and (
            len(args) != 2 or all(matches(k, args[0]) and matches(v, args[1]) for k, v in value.items())
        )
    if origin is type:
        return isinstance(value, type) and (
            not args or not isinstance(args[0], type) or issubclass(value, args[0])
        )
    if origin is not None:  # Callable and other generics: no YAML value is one
        return callable(value) if origin is Callable or str(origin).endswith("Callable") else True
    if annotation is float:
        return is_number(value)
    if annotation is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if isinstance(annotation, type):
        return isinstance(value, annotation)
    return True


def describe(annotation: Any) -> str:
    """
    :param annotation: A type annotation.
    :return: It in words, e.g. ``"an integer or null"``.
    """
    if annotation is None or annotation is type(None):
        return "null"
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Union or origin is types.UnionType:
        parts = [describe(a) for a in args]
        return " or ".join(dict.fromkeys(p for p in parts if p))
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in args)
    if origin in (list, tuple):
        plural = {int: "integers", float: "numbers", str: "strings", bool: "booleans"}
        return f"a list of {plural[args[0]]}" if args and args[0] in plural else "a list"
    if origin in (dict, Mapping):
        return "a mapping"
    if origin is type:
        return "a class"
    if origin is not None:
        return ""  # a callable or schedule: not something a config can give
    names = {int: "an integer", float: "a number", bool: "true or false", str: "a string"}
    if annotation in names:
        return names[annotation]
    return getattr(annotation, "__name__", str(annotation))


def _check(key: str, value: Any, annotation: Any | None, checks: Mapping[str, Check]) -> None:
    if annotation is not None and not matches(value, annotation):
        raise ConfigError(
            f"Bad value for hyperparameter {key}: expected {describe(annotation)}, got {value!r}."
        )
    must = range_violation(key, value, checks)
    if must is not None:
        raise ConfigError(f"Bad value for hyperparameter {key}: it must be {must}, got {value!r}.")


def check_values(algo_class: type, policy_class: type, kwargs: Mapping[str, Any]) -> None:
    """
    Check the constructor kwargs of an algorithm (and their ``policy_kwargs``) by type and range.

    :param algo_class: The algorithm class.
    :param policy_class: Its policy class.
    :param kwargs: The kwargs (as the runner passes them: classes for named activations, tuples for
        ``train_freq``).
    :raises ConfigError: naming the first bad value and what it must be.
    """
    hints = constructor_annotations(algo_class)
    checks = checks_for(algo_class)
    for key, value in kwargs.items():
        if key == "policy":
            continue
        _check(key, value, hints.get(key), checks)
    policy_kwargs = kwargs.get("policy_kwargs")
    if isinstance(policy_kwargs, Mapping):
        policy_hints = constructor_annotations(policy_class)
        for key, value in policy_kwargs.items():
            _check(f"policy_kwargs.{key}", value, policy_hints.get(key), checks)


def check_seed(seed: object) -> int:
    """
    :param seed: A seed given by the user.
    :return: It as an ``int``.
    :raises ConfigError: unless it is an integer >= 0 (what Gymnasium and NumPy seed with).
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"The seed must be an integer >= 0, got {seed!r}.")
    return int(seed)
