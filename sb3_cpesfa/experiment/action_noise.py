"""rl-zoo3's ``noise_type``/``noise_std`` config keys, as SB3 action noise for ``cpesfa train``.

A config (or ``-params``) may set ``noise_type: ornstein-uhlenbeck`` (or ``normal``) and ``noise_std``, as
rl-baselines3-zoo's hyperparameter files do; the runner turns them into SB3's
:class:`~stable_baselines3.common.noise.OrnsteinUhlenbeckActionNoise` (or
:class:`~stable_baselines3.common.noise.NormalActionNoise`) with mean 0 and that standard deviation on
every action dimension, passed to the algorithm as ``action_noise``. SB3's off-policy algorithms add it to
every action they collect with (SAC's sampled action included) and reset it at each episode's end;
evaluation acts without it. The config keeps the two YAML keys, so a run's ``config.yml`` records them
and a resumed run builds the same noise. rl_zoo3 (``python -m sb3_cpesfa.zoo train``) reads the same keys
itself.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.noise import ActionNoise, NormalActionNoise, OrnsteinUhlenbeckActionNoise

from sb3_cpesfa.experiment.errors import ConfigError

#: The config keys (rl-zoo3's names).
NOISE_KEYS: frozenset[str] = frozenset({"noise_type", "noise_std"})
#: ``noise_type`` values and the SB3 class each builds (rl-zoo3's names).
NOISE_TYPES: dict[str, type[NormalActionNoise | OrnsteinUhlenbeckActionNoise]] = {
    "normal": NormalActionNoise,
    "ornstein-uhlenbeck": OrnsteinUhlenbeckActionNoise,
}


def check_noise_keys(hyperparams: Mapping[str, Any], where: str) -> None:
    """
    Check ``noise_type`` and ``noise_std`` of a (merged) config: both or neither, a known type and a
    positive finite standard deviation.

    :param hyperparams: YAML-level hyperparameters.
    :param where: Where they come from, for messages.
    :raises ConfigError: for a bad value or one key without the other.
    """
    noise_type, noise_std = hyperparams.get("noise_type"), hyperparams.get("noise_std")
    if noise_type is None and noise_std is None:
        return
    if noise_type is None or noise_std is None:
        given, missing = ("noise_type", "noise_std") if noise_std is None else ("noise_std", "noise_type")
        raise ConfigError(
            f"{given} in {where} needs {missing} too (e.g. noise_type:ornstein-uhlenbeck noise_std:0.5)."
        )
    if not isinstance(noise_type, str) or noise_type.strip() not in NOISE_TYPES:
        raise ConfigError(
            f"noise_type in {where} must be one of {', '.join(NOISE_TYPES)}; got {noise_type!r}."
        )
    number = not isinstance(noise_std, bool) and isinstance(noise_std, int | float)
    if not number or not math.isfinite(noise_std) or noise_std <= 0:
        raise ConfigError(f"noise_std in {where} must be a positive number, got {noise_std!r}.")


def build_action_noise(noise_type: str, noise_std: float, action_space: spaces.Space) -> ActionNoise:
    """
    The SB3 action noise that ``noise_type``/``noise_std`` name, for an env's action space.

    :param noise_type: One of :data:`NOISE_TYPES`.
    :param noise_std: Its standard deviation (``sigma``) on every action dimension.
    :param action_space: The env's action space (a ``Box``).
    :return: The noise, mean 0.
    :raises ConfigError: if the action space is not a ``Box``.
    """
    if not isinstance(action_space, spaces.Box):
        raise ConfigError(
            f"noise_type/noise_std add noise to continuous actions; this env's actions are {action_space}. "
            "Remove them from the config."
        )
    cls = NOISE_TYPES[noise_type.strip()]
    return cls(mean=np.zeros(action_space.shape), sigma=np.full(action_space.shape, float(noise_std)))
