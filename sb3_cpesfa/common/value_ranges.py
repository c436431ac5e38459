"""The ranges of hyperparameter values that a type cannot state (a ``batch_size`` of at least 1, a
``gamma`` in [0, 1], layer widths of at least 1, ...), the kinds of the numeric ones (an integer
``batch_size``), and their check in the package's algorithms: :func:`check_value_ranges` runs when a
model is set up, so that ``CPeSFASAC(..., batch_size=0)`` is a ``ValueError`` and
``CPeSFASAC(..., batch_size="32")`` a ``TypeError`` naming the value, instead of a NaN loss or an
error deep in NumPy or SB3 many steps later. The CLI checks
the same ranges (and the types) before anything is built (:mod:`sb3_cpesfa.experiment.values`).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping
from typing import Any

from sb3_cpesfa.common.signatures import constructor_parameters, unknown_keyword
from sb3_cpesfa.common.utils import check_flag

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
#: The kinds of the numeric hyperparameters (checked before their ranges): key -> (test, kind).
KINDS: dict[str, _Range] = {
    **dict.fromkeys(
        ["batch_size", "buffer_size", "learning_starts", "gradient_steps", "target_update_interval"],
        _INTEGER,
    ),
    "sde_sample_freq": _INTEGER,
    **dict.fromkeys(
        ["gamma", "tau", "exploration_fraction", "exploration_initial_eps", "exploration_final_eps"],
        _NUMBER,
    ),
    "max_grad_norm": _NUMBER,
    "target_entropy_ratio": _NUMBER,
    "learning_rate": ((lambda v: is_number(v) or callable(v)), "a number or a schedule (a callable)"),
    "ent_coef": ((lambda v: is_number(v) or isinstance(v, str)), "a number or 'auto'"),
}
#: The kinds of ``policy_kwargs`` entries; every key ending in ``arch`` holds integer layer widths.
POLICY_KINDS: dict[str, _Range] = {"n_critics": _INTEGER, "repr_dim": _INTEGER}
#: The kind of every ``policy_kwargs`` entry whose name ends in ``arch``.
ARCH_KIND: _Range = (
    (lambda v: isinstance(v, (list, tuple, Mapping)) and _integer_widths(v)),
    "a list of integer layer widths (or a dict of such lists, e.g. {'pi': [64, 64], 'qf': [256, 256]})",
)

#: The package's on/off options (``True`` or ``False``, nothing else that is truthy).
FLAGS: tuple[str, ...] = (
    "actor_chi_grad",
    "clip_psi_targets",
    "compile_update",
    "library_training",
    "exploration_restart",
)

#: Ranges of algorithm hyperparameters: key -> (test, what the value must be).
RANGES: dict[str, _Range] = {
    "batch_size": _at_least(1),
    "buffer_size": _at_least(1),
    "learning_starts": _at_least(0),
    "gamma": _within(0, 1),
    "tau": _within(0, 1),
    "learning_rate": _positive(),
    "gradient_steps": (_steps_or_minus_one, ">= 1, or -1 (as many as env steps)"),
    "target_update_interval": _at_least(1),
    "train_freq": (_train_freq, ">= 1 (or [n >= 1, 'step' | 'episode'])"),
    "ent_coef": (_auto_or_positive, "> 0 and finite, 'auto' or 'auto_<initial value > 0>'"),
    "target_entropy": (_auto_or_finite, "a finite number or 'auto' (minus the action dimension)"),
    "exploration_fraction": _within(0, 1),
    "exploration_initial_eps": _within(0, 1),
    "exploration_final_eps": _within(0, 1),
    "max_grad_norm": _positive(),
    "target_entropy_ratio": ((lambda v: not is_number(v) or 0 < v <= 1), "in (0, 1]"),
    "sde_sample_freq": (_steps_or_minus_one, ">= 1, or -1"),
}
#: Ranges of ``policy_kwargs`` entries; every key ending in ``arch`` holds layer widths >= 1.
POLICY_RANGES: dict[str, _Range] = {
    "n_critics": _at_least(1),
    "repr_dim": _at_least(0),
}
#: The range of every ``policy_kwargs`` entry whose name ends in ``arch``.
ARCH_RANGE: _Range = (_widths, "a list of layer widths >= 1")


def _violation(
    key: str, value: Any, algorithm: Mapping[str, _Range], policy: Mapping[str, _Range], arch: _Range
) -> str | None:
    """The description of the test in ``algorithm``/``policy``/``arch`` (by ``key``) that fails, if any."""
    name = key.removeprefix("policy_kwargs.")
    if name != key:
        test = arch if name.endswith("arch") else policy.get(name)
    else:
        test = algorithm.get(key)
    return None if test is None or test[0](value) else test[1]


def kind_violation(key: str, value: Any) -> str | None:
    """
    :param key: A hyperparameter name; ``policy_kwargs.<name>`` for a policy's.
    :param value: Its value.
    :return: What kind of value it must be (e.g. ``"an integer"``) when it is of another kind, else
        ``None`` (also for keys whose kind is not checked here).
    """
    return _violation(key, value, KINDS, POLICY_KINDS, ARCH_KIND)


def range_violation(key: str, value: Any) -> str | None:
    """
    :param key: A hyperparameter name; ``policy_kwargs.<name>`` for a policy's.
    :param value: Its value.
    :return: What it must be (e.g. ``">= 1"``) when the value is out of its range, else ``None``.
    """
    return _violation(key, value, RANGES, POLICY_RANGES, ARCH_RANGE)


def check_value_ranges(model: Any) -> None:
    """
    Check the hyperparameters a model holds (those of :data:`KINDS` and :data:`RANGES` it has, and its
    ``policy_kwargs``): first their kind, then their range (not the learning rate's); the package's
    algorithms call it first thing in ``_setup_model``.

    :param model: An SB3 algorithm, its attributes set.
    :raises TypeError: naming the first value of the wrong kind (``batch_size="32"``) and its kind, or a
        ``policy_kwargs`` key the policy does not take (with the closest one it does).
    :raises ValueError: for an option of :data:`FLAGS` that is not ``True`` or ``False``, and naming the
        first value out of range and what it must be.
    """
    for flag in FLAGS:
        if hasattr(model, flag):  # again here: SB3's load sets attributes without the constructor
            check_flag(flag, getattr(model, flag))
    values = {key: getattr(model, key) for key in {**KINDS, **RANGES} if hasattr(model, key)}
    policy_kwargs = getattr(model, "policy_kwargs", None) or {}
    _check_policy_keys(model, policy_kwargs)
    values.update({f"policy_kwargs.{k}": v for k, v in policy_kwargs.items()})
    for key, value in values.items():
        kind = kind_violation(key, value)
        if kind is not None:
            raise TypeError(f"{type(model).__name__}: {key} must be {kind}, got {value!r}.")
    for key, value in values.items():
        # Not the learning rate's range: rl-zoo3's enjoy loads models with 0 (no training), and
        # PyTorch's optimizers refuse a negative one themselves.
        must = None if key == "learning_rate" else range_violation(key, value)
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
