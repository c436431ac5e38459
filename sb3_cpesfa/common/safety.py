"""Stop training at the first non-finite number, naming the quantity and the step."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback


class NonFiniteError(FloatingPointError):
    """A NaN or infinity appeared in training (a loss, ψ, φ or a reward).

    :param quantity: What was not finite (e.g. ``"phi"``, ``"train/critic_loss"``).
    :param step: The env step (``num_timesteps``) at which it was seen.
    :param detail: More context (values, env index).
    """

    def __init__(self, quantity: str, step: int, detail: str = "") -> None:
        self.quantity = quantity
        self.step = step
        message = f"Non-finite {quantity} at step {step}"
        super().__init__(f"{message}: {detail}" if detail else message)


def check_finite(value: float, quantity: str, step: int) -> None:
    """
    Raise :class:`NonFiniteError` unless ``value`` is finite.

    :param value: A scalar, e.g. a loss already taken with ``.item()``.
    :param quantity: Its name for the message.
    :param step: The current env step.
    """
    if not math.isfinite(value):
        raise NonFiniteError(quantity, step, f"value {value}")


class FiniteCheckCallback(BaseCallback):
    """
    Checks every env step that the rewards and each ``info["phi"]`` are finite, and that the training
    losses the algorithm logged (``train/*``) are finite; raises :class:`NonFiniteError` otherwise.
    Works with any SB3 algorithm (the package's algorithms also check their losses inside ``train``).
    """

    def _on_step(self) -> bool:
        step = self.num_timesteps
        rewards = np.asarray(self.locals.get("rewards", []), dtype=np.float64)
        if not np.all(np.isfinite(rewards)):
            raise NonFiniteError("reward", step, f"rewards {rewards.tolist()}")
        infos: list[dict[str, Any]] = self.locals.get("infos", [])
        for env_index, info in enumerate(infos):
            phi = info.get("phi")
            if phi is not None and not np.all(np.isfinite(phi)):
                detail = f"env {env_index} reported phi = {np.asarray(phi).tolist()}"
                raise NonFiniteError("phi", step, detail)
        for key, value in self.logger.name_to_value.items():
            if key.startswith("train/") and isinstance(value, float) and not math.isfinite(value):
                raise NonFiniteError(key, step, f"value {value}")
        return True
