"""The hyperparameters each algorithm of the package checks, declared as data, and the one check.

Every algorithm class has a table, ``hyperparameter_checks`` (name -> :class:`Check`): what kind of
value each hyperparameter is (an integer ``batch_size``: else a ``TypeError``) and the range its type
cannot state (a ``batch_size`` of at least 1, a ``gamma`` in [0, 1], an option that is ``True`` or
``False``: else a ``ValueError``). :func:`check_value_ranges` checks a model against its class's table
and its ``policy_kwargs`` against :data:`POLICY_KINDS` and :data:`POLICY_RANGES`, once, when the model
is set up and before anything is built, so that ``CPeSFASAC(..., batch_size=0)`` is a ``ValueError``
naming the value instead of a NaN loss or an error deep in NumPy or SB3 many steps later. The CLI
checks the same ranges before it builds a model (:mod:`sb3_cpesfa.experiment.values`).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Iterable, Mapping
from typing import Any, NamedTuple

import numpy as np

from sb3_cpesfa.common.signatures import constructor_parameters, unknown_keyword

_Range = tuple[Callable[[Any], bool], str]


def is_number(value: Any) -> bool:
    """Whether a value is a real number (not a boolean)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _finite_number(value: Any) -> bool:
    return is_number(value) and math.isfinite(value)


def _at_least(minimum: float) -> _Range:
    return (lambda v: not is_number(v) or v >= minimum), f">= {minimum}"


def _within(low: float, high: float) -> _Range:
    return (lambda v: not is_number(v) or low <= v <= high), f"in [{low}, {high}]"


def _positive() -> _Range:
    return (lambda v: not is_number(v) or (_finite_number(v) and v > 0)), "> 0 and finite"


def _auto_or_positive(value: Any) -> bool:
    """SAC's ``ent_coef``: a number > 0, ``"auto"`` or ``"auto_<initial value > 0>"``."""
    if isinstance(value, str):
        head, _, initial = value.partition("_")
        if value == "auto" or head != "auto":
            return value == "auto"
        try:
            return _positive()[0](float(initial))
        except ValueError:
            return False
    return _positive()[0](value)


def _auto_or_finite(value: Any) -> bool:
    """SAC's ``target_entropy``: a finite number or ``"auto"``."""
    if isinstance(value, str):
        return value == "auto"
    return not is_number(value) or _finite_number(value)


def _widths(value: Any) -> bool:
    """Every integer in a (nested) layer list or dict is at least 1."""
    if isinstance(value, Mapping):
        return all(_widths(v) for v in value.values())
    if isinstance(value, (list, tuple)):
        return all(_widths(v) for v in value)
    return not is_number(value) or value >= 1


def _steps_or_minus_one(value: Any) -> bool:
    return not is_number(value) or value >= 1 or value == -1


def _train_freq(value: Any) -> bool:
    first = value[0] if isinstance(value, (list, tuple)) and value else value
    return not is_number(first) or first >= 1


def is_integer(value: Any) -> bool:
    """Whether a value is an integer (Python's or NumPy's, not a boolean)."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _integer_widths(value: Any) -> bool:
    """A (nested) layer list or dict holds integers only."""
    if isinstance(value, Mapping):
        return all(_integer_widths(v) for v in value.values())
    if isinstance(value, (list, tuple)):
        return all(_integer_widths(v) for v in value)
    return is_integer(value)


_INTEGER: _Range = (is_integer, "an integer")
_NUMBER: _Range = (is_number, "a number")


class Check(NamedTuple):
    """
    What one hyperparameter must be.

    :param kind: Its kind (test, description), checked first: a value of another kind is a ``TypeError``.
    :param range: Its range (test, description), checked next: a value outside is a ``ValueError``.
    """

    kind: _Range | None = None
    range: _Range | None = None


def integer(minimum: int) -> Check:
    """An integer of at least ``minimum``."""
    return Check(_INTEGER, _at_least(minimum))


def one_of(options: Iterable[object]) -> Check:
    """One of ``options``."""
    allowed = tuple(options)
    return Check(range=((lambda v: v in allowed), "one of " + ", ".join(repr(o) for o in allowed)))


def fraction() -> Check:
    """A number in (0, 1]."""
    return Check(_NUMBER, ((lambda v: not is_number(v) or 0 < v <= 1), "in (0, 1]"))


def non_negative() -> Check:
    """A number of at least 0."""
    return Check(_NUMBER, _at_least(0))


#: An on/off option: ``True`` or ``False``, nothing else that is truthy.
FLAG = Check(range=((lambda v: isinstance(v, (bool, np.bool_))), "True or False"))

#: ``compile_update``: ``True``, ``False`` or ``"auto"``.
COMPILE_SETTING = Check(
    range=(
        (lambda v: isinstance(v, (bool, np.bool_)) or (isinstance(v, str) and v == "auto")),
        "True, False or 'auto'",
    )
)

#: SB3's off-policy algorithms' hyperparameters.
OFF_POLICY_CHECKS: dict[str, Check] = {
    "batch_size": integer(1),
    "buffer_size": integer(1),
    "learning_starts": integer(0),
    "gamma": Check(_NUMBER, _within(0, 1)),
    "tau": Check(_NUMBER, _within(0, 1)),
    # The learning rate's kind only: rl-zoo3's enjoy loads models with 0 (no training), and PyTorch's
    # optimizers refuse a negative one themselves.
    "learning_rate": Check(((lambda v: is_number(v) or callable(v)), "a number or a schedule (a callable)")),
    "gradient_steps": Check(_INTEGER, (_steps_or_minus_one, ">= 1, or -1 (as many as env steps)")),
    "train_freq": Check(range=(_train_freq, ">= 1 (or [n >= 1, 'step' | 'episode'])")),
    "target_update_interval": integer(1),
}
#: SB3's SAC's.
SAC_CHECKS: dict[str, Check] = {
    **OFF_POLICY_CHECKS,
    "ent_coef": Check(
        ((lambda v: is_number(v) or isinstance(v, str)), "a number or 'auto'"),
        (_auto_or_positive, "> 0 and finite, 'auto' or 'auto_<initial value > 0>'"),
    ),
    "target_entropy": Check(
        range=(_auto_or_finite, "a finite number or 'auto' (minus the action dimension)")
    ),
    "sde_sample_freq": Check(_INTEGER, (_steps_or_minus_one, ">= 1, or -1")),
}
#: SB3's DQN's.
DQN_CHECKS: dict[str, Check] = {
    **OFF_POLICY_CHECKS,
    "exploration_fraction": Check(_NUMBER, _within(0, 1)),
    "exploration_initial_eps": Check(_NUMBER, _within(0, 1)),
    "exploration_final_eps": Check(_NUMBER, _within(0, 1)),
    "max_grad_norm": Check(_NUMBER, _positive()),
}
#: The policy library's options (CPeSFA-SAC and the algorithms built on it).
LIBRARY_CHECKS: dict[str, Check] = {
    "library_size": integer(0),
    "library_snapshot_freq": integer(0),
    "library_training": FLAG,
    "library_batch": integer(1),
    "library_train_freq": integer(1),
    "gpi_collect_steps": integer(0),
}

#: The kinds of ``policy_kwargs`` entries; every key ending in ``arch`` holds integer layer widths.
POLICY_KINDS: dict[str, _Range] = {"n_critics": _INTEGER, "repr_dim": _INTEGER}
#: The kind of every ``policy_kwargs`` entry whose name ends in ``arch``.
ARCH_KIND: _Range = (
    (lambda v: isinstance(v, (list, tuple, Mapping)) and _integer_widths(v)),
    "a list of integer layer widths (or a dict of such lists, e.g. {'pi': [64, 64], 'qf': [256, 256]})",
)
#: Ranges of ``policy_kwargs`` entries; every key ending in ``arch`` holds layer widths >= 1.
POLICY_RANGES: dict[str, _Range] = {
    "n_critics": _at_least(1),
    "repr_dim": _at_least(0),
}
#: The range of every ``policy_kwargs`` entry whose name ends in ``arch``.
ARCH_RANGE: _Range = (_widths, "a list of layer widths >= 1")


def checks_for(algo_class: type) -> Mapping[str, Check]:
    """
    :param algo_class: An algorithm class: one of the package's, or one of SB3's (e.g. ``SAC``).
    :return: Its table: the class's ``hyperparameter_checks``, or that of the SB3 algorithm it is.
    """
    own = getattr(algo_class, "hyperparameter_checks", None)
    if own is not None:
        return own
    names = {cls.__name__ for cls in algo_class.__mro__}
    if "SAC" in names:
        return SAC_CHECKS
    return DQN_CHECKS if "DQN" in names else OFF_POLICY_CHECKS


def _all_checks() -> dict[str, Check]:
    """Every algorithm's table together (the same name means the same check in each)."""
    from sb3_cpesfa.common.sf_model import SFModel

    found: dict[str, Check] = {}
    todo = list(SFModel.__subclasses__())
    while todo:
        cls = todo.pop()
        found.update(getattr(cls, "hyperparameter_checks", {}))
        todo.extend(cls.__subclasses__())
    return found


def _violation(key: str, value: Any, checks: Mapping[str, Check], part: str) -> str | None:
    """The description of the ``part`` ("kind" or "range") test of ``key`` that fails, if any."""
    name = key.removeprefix("policy_kwargs.")
    test: _Range | None
    if name != key:
        if part == "kind":
            test = ARCH_KIND if name.endswith("arch") else POLICY_KINDS.get(name)
        else:
            test = ARCH_RANGE if name.endswith("arch") else POLICY_RANGES.get(name)
    else:
        check = checks.get(key)
        test = None if check is None else getattr(check, part)
    return None if test is None or test[0](value) else test[1]


def kind_violation(key: str, value: Any, checks: Mapping[str, Check] | None = None) -> str | None:
    """
    :param key: A hyperparameter name; ``policy_kwargs.<name>`` for a policy's.
    :param value: Its value.
    :param checks: An algorithm's table (default: every algorithm's).
    :return: What kind of value it must be (e.g. ``"an integer"``) when it is of another kind, else
        ``None`` (also for keys whose kind is not checked).
    """
    return _violation(key, value, _all_checks() if checks is None else checks, "kind")


def range_violation(key: str, value: Any, checks: Mapping[str, Check] | None = None) -> str | None:
    """
    :param key: A hyperparameter name; ``policy_kwargs.<name>`` for a policy's.
    :param value: Its value.
    :param checks: An algorithm's table (default: every algorithm's).
    :return: What it must be (e.g. ``">= 1"``) when the value is out of its range, else ``None``.
    """
    return _violation(key, value, _all_checks() if checks is None else checks, "range")


def check_value_ranges(model: Any) -> None:
    """
    Check the hyperparameters a model holds against its class's ``hyperparameter_checks`` and its
    ``policy_kwargs``: first every kind, then every range. The package's algorithms call it first
    thing in ``_setup_model`` (so also for a model that SB3's ``load`` builds from a zip).

    :param model: An algorithm of the package, its attributes set.
    :raises TypeError: naming the first value of the wrong kind (``batch_size="32"``) and its kind, or a
        ``policy_kwargs`` key the policy does not take (with the closest one it does).
    :raises ValueError: naming the first value out of range and what it must be.
    """
    checks: Mapping[str, Check] = getattr(type(model), "hyperparameter_checks", {})
    values = {key: getattr(model, key) for key in checks if hasattr(model, key)}
    policy_kwargs = getattr(model, "policy_kwargs", None) or {}
    _check_policy_keys(model, policy_kwargs)
    values.update({f"policy_kwargs.{k}": v for k, v in policy_kwargs.items()})
    for key, value in values.items():
        kind = kind_violation(key, value, checks)
        if kind is not None:
            raise TypeError(f"{type(model).__name__}: {key} must be {kind}, got {value!r}.")
    for key, value in values.items():
        must = range_violation(key, value, checks)
        if must is not None:
            raise ValueError(f"{type(model).__name__}: {key} must be {must}, got {value!r}.")


#: Policy arguments that the algorithm itself gives (left out of the keys a message offers).
_GIVEN_BY_THE_ALGORITHM = frozenset({"observation_space", "action_space", "lr_schedule", "phi_dim"})


def _check_policy_keys(model: Any, policy_kwargs: Mapping[str, Any]) -> None:
    """:raises TypeError: for a ``policy_kwargs`` key that the model's policy class does not take."""
    policy_class = getattr(model, "policy_class", None)
    if not isinstance(policy_class, type):
        return
    unknown = unknown_keyword(policy_class, policy_kwargs, offered=_GIVEN_BY_THE_ALGORITHM)
    if unknown is not None:
        ours = sorted(constructor_parameters(policy_class).keys() - _GIVEN_BY_THE_ALGORITHM)
        raise TypeError(
            f"{type(model).__name__}: policy_kwargs has {unknown[0]!r}, which {policy_class.__name__} does "
            f"not take.{unknown[1]} It takes: {', '.join(ours)}."
        )
