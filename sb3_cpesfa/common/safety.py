"""Stop training at the first non-finite number, naming the quantity and the step.

Two layers, both for any SB3 algorithm:

* :class:`FiniteGuard` hooks every optimizer of a model (``torch.optim.Optimizer`` step hooks): the
  gradients must be finite before a step and the trained parameters after it. A diverging learning
  rate is so stopped at the optimizer step that made it, before the next forward pass (for SAC: before
  the next sampling of the actor's Normal distribution, which would fail in torch's checks).
* :class:`FiniteCheckCallback` checks, at every env step, the rewards, each ``info["phi"]`` and the
  training losses logged (``train/*``), and installs a :class:`FiniteGuard` for the duration of
  ``learn``.

The package's SAC-family algorithms also check their losses in each gradient step
(``CPeSFASAC._train_step``), so the message names the loss rather than the
gradient it leads to.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from operator import attrgetter
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from torch.utils.hooks import RemovableHandle


class NonFiniteError(FloatingPointError):
    """A NaN or infinity appeared in training (a loss, ψ, φ, a reward, a gradient or a parameter).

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


def all_finite(tensors: Iterable[th.Tensor | None]) -> bool:
    """
    :param tensors: Tensors (``None`` entries are skipped).
    :return: Whether every element of every tensor is finite. Fast path: the sum of the tensors' sums
        is finite (a NaN or infinity makes it non-finite); only then is each tensor checked exactly
        (a sum can also overflow).
    """
    kept = [t.detach() for t in tensors if t is not None]
    if not kept or bool(th.isfinite(th.stack([t.sum() for t in kept]).sum())):
        return True
    return all(bool(th.isfinite(t).all()) for t in kept)


def model_optimizers(model: BaseAlgorithm) -> dict[str, th.optim.Optimizer]:
    """
    The optimizers of an SB3 model, by the attribute names SB3 saves them under
    (``_get_torch_save_params``, e.g. ``"actor.optimizer"``, ``"ent_coef_optimizer"``).

    :param model: The model.
    :return: Name -> optimizer.
    """
    names, _ = model._get_torch_save_params()
    found = {}
    for name in names:
        try:
            value = attrgetter(name)(model)
        except AttributeError:
            continue
        if isinstance(value, th.optim.Optimizer):
            found[name.removesuffix(".optimizer").removesuffix("_optimizer")] = value
    return found


class FiniteGuard:
    """
    Step hooks on every optimizer of a model: before a step its gradients, after it the parameters it
    trains must be finite, else :class:`NonFiniteError` (e.g. ``"gradient of actor"``, ``"actor
    parameters"``) at ``model.num_timesteps``. Use :meth:`install` and :meth:`remove`, or ``with``.

    :param model: The model.
    """

    def __init__(self, model: BaseAlgorithm) -> None:
        self.model = model
        self._handles: list[RemovableHandle] = []

    def install(self) -> FiniteGuard:
        """Hook the model's optimizers (again: replacing hooks of an earlier :meth:`install`)."""
        self.remove()
        for name, optimizer in model_optimizers(self.model).items():
            self._handles.append(optimizer.register_step_pre_hook(self._pre_hook(name)))
            self._handles.append(optimizer.register_step_post_hook(self._post_hook(name)))
        return self

    def remove(self) -> None:
        """Remove the hooks."""
        for handle in self._handles:
            handle.remove()
        self._handles = []

    @staticmethod
    def _params(optimizer: th.optim.Optimizer) -> list[th.Tensor]:
        return [p for group in optimizer.param_groups for p in group["params"]]

    def _pre_hook(self, name: str) -> Any:
        def check(optimizer: th.optim.Optimizer, args: Any, kwargs: Any) -> None:
            if not all_finite(p.grad for p in self._params(optimizer)):
                raise NonFiniteError(
                    f"gradient of {name}", self.model.num_timesteps, "before its optimizer step"
                )

        return check

    def _post_hook(self, name: str) -> Any:
        def check(optimizer: th.optim.Optimizer, args: Any, kwargs: Any) -> None:
            if not all_finite(self._params(optimizer)):
                raise NonFiniteError(
                    f"{name} parameters", self.model.num_timesteps, "after an optimizer step"
                )

        return check

    def __enter__(self) -> FiniteGuard:
        return self.install()

    def __exit__(self, *exc: object) -> None:
        self.remove()


class FiniteCheckCallback(BaseCallback):
    """
    Checks every env step that the rewards and each ``info["phi"]`` are finite, and that the training
    losses the algorithm logged (``train/*``) are finite; during ``learn`` a :class:`FiniteGuard` checks
    every optimizer step. Raises :class:`NonFiniteError` at the first NaN or infinity. Works with any
    SB3 algorithm.
    """

    def __init__(self, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.guard: FiniteGuard | None = None

    def _on_training_start(self) -> None:
        if self.guard is not None:
            self.guard.remove()
        self.guard = FiniteGuard(self.model).install()

    def _on_training_end(self) -> None:
        if self.guard is not None:
            self.guard.remove()
            self.guard = None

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
