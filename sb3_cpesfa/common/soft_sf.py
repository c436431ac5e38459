"""Pieces of the soft successor-feature actor-critic step shared by CPeSFA-SAC and CPeSFA-Discrete.

They are called by each algorithm's step function (``cpesfa_sac.soft_sf_step``,
``cpesfa_discrete.discrete_soft_sf_step``), which reads from sampling to the actor update; the
losses and targets themselves are the pure functions of :mod:`sb3_cpesfa.common.sf_losses`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
import torch as th
from torch import nn

from sb3_cpesfa.common.gradient_step import Params, Steps
from sb3_cpesfa.common.sf_losses import entropy_coef_loss, library_td_loss, sf_td_loss

#: ψ of the sampled state-action pairs under one χ (or P of them): ``pairs_psi(critic, obs, actions, chi)``.
PairsPsi = Callable[[Any, th.Tensor, th.Tensor, th.Tensor | None], th.Tensor]


class LibraryBatch(NamedTuple):
    """
    The library policies one gradient step fits (``library_training``).

    :param params: Each policy's actor parameters, named as in :class:`SoftSFNetworks` (``actor.*``).
    :param noise: Each policy's standard normal draws of its next actions (``None``: nothing drawn).
    :param rows: Their encoder input, shape (k, n_layers, rows, width).
    :param tasks_bar: Their tasks w̄_i = [w_i, 1], shape (k, d+1).
    """

    params: list[Params]
    noise: list[th.Tensor | None]
    rows: th.Tensor
    tasks_bar: th.Tensor


class SoftSFNetworks(nn.Module):
    """
    The actor and the critic of a soft SF actor-critic as one module (the networks are shared, not
    copied), so that a step can evaluate a function of both with other tensors in place of either
    network's parameters (:meth:`~sb3_cpesfa.common.gradient_step.Steps.call`).

    :param actor: The actor.
    :param critic: The SF critic (with its policy encoder).
    """

    def __init__(self, actor: nn.Module, critic: nn.Module) -> None:
        super().__init__()
        self.actor = actor
        self.critic = critic

    def forward(self, function: Callable[..., Any], *args: Any) -> Any:
        """:return: ``function(actor, critic, *args)``."""
        return function(self.actor, self.critic, *args)


def trained_parameters(module: nn.Module, optimizer: th.optim.Optimizer) -> Params:
    """The tensors ``optimizer`` trains, by their names in ``module``."""
    names = {id(p): name for name, p in module.named_parameters()}
    return {names[id(p)]: p for group in optimizer.param_groups for p in group["params"]}


def entropy_step(steps: Steps, model: Any, log_prob: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """
    SAC's entropy coefficient for this step, optimised first when it is learned.

    :param steps: How the step minimises its losses.
    :param model: The model (its ``ent_coef_optimizer``, ``log_ent_coef``, ``target_entropy`` and
        ``ent_coef_tensor``).
    :param log_prob: log π(a|s) of the sampled states, shape (batch, 1) (discrete SAC: its expectation).
    :return: α (the one before its update) and its loss (0 when α is fixed).
    """
    optimizer, log_ent_coef = model.ent_coef_optimizer, model.log_ent_coef
    if optimizer is None or log_ent_coef is None:
        return model.ent_coef_tensor, th.zeros((), device=log_prob.device)
    ent_coef = th.exp(log_ent_coef.detach())
    target_entropy = float(model.target_entropy)

    def objective(params: Params | None) -> tuple[th.Tensor, None]:
        value = log_ent_coef if params is None else params["log_ent_coef"]
        return entropy_coef_loss(value, log_prob, target_entropy), None

    loss, _ = steps.minimize(optimizer, {"log_ent_coef": log_ent_coef}, objective)
    return ent_coef, loss


def critic_loss(
    actor: nn.Module,
    critic: Any,
    pairs_psi: PairsPsi,
    rows: th.Tensor | None,
    obs: th.Tensor,
    actions: th.Tensor,
    target: th.Tensor,
    metric: th.Tensor,
    library: LibraryBatch | None,
    library_targets: th.Tensor | None,
) -> tuple[th.Tensor, th.Tensor | tuple[th.Tensor, th.Tensor] | None]:
    """
    The SF TD loss of the sampled pairs under this step's χπ; with library policies, their vector
    loss added, the current actor and the library policies encoded and valued in one batched pass.

    :return: The loss and this step's χπ (``None`` without a policy representation); with library
        policies, χπ and the library's part of the loss, without gradient.
    """
    encoder = critic.encoder
    if library is None or library_targets is None or encoder is None:
        chi = critic.represent([], rows=rows)
        return sf_td_loss(pairs_psi(critic, obs, actions, chi), target, metric), chi
    assert rows is not None  # a critic with an encoder reads the actor's rows
    chis = encoder.encode_many(th.cat([library.rows, rows.unsqueeze(0)]))
    psi = pairs_psi(critic, obs, actions, chis)  # (k + 1, batch, n_critics, d+1), the current actor last
    library_loss = library_td_loss(psi[:-1], library_targets)
    return sf_td_loss(psi[-1], target, metric) + library_loss, (chis[-1], library_loss.detach())


def critic_step(
    steps: Steps,
    model: Any,
    pairs_psi: PairsPsi,
    rows: th.Tensor | None,
    target: th.Tensor,
    metric: th.Tensor,
    library: LibraryBatch | None,
    library_targets: th.Tensor | None,
    data: Any,
) -> tuple[th.Tensor, th.Tensor | None, th.Tensor | None]:
    """
    One update of the critic and its policy encoder on :func:`critic_loss` (the encoder learns end to
    end through the critic loss).

    :return: The loss, this step's χπ before the update, without gradient, and the library policies'
        part of the loss (``None`` when the step fits none).
    """

    def objective(params: Params | None) -> tuple[th.Tensor, Any]:
        args = (pairs_psi, rows, data.observations, data.actions, target, metric, library, library_targets)
        return steps.call(params, critic_loss, *args)

    loss, aux = steps.minimize(model.critic.optimizer, model._critic_trained, objective)
    chi, library_loss = aux if isinstance(aux, tuple) else (aux, None)
    return loss, None if chi is None else chi.detach(), library_loss


def library_outputs(
    steps: Steps, policy: Callable[..., Any], library: LibraryBatch, obs: th.Tensor
) -> list[Any]:
    """
    Each fitted library policy's ``policy(actor, critic, obs[, noise])`` (its actions and log π, or its
    action probabilities), its parameters in place of the actor's.
    """
    return [
        steps.call(params, policy, obs, *([] if noise is None else [noise]))
        for params, noise in zip(library.params, library.noise, strict=True)
    ]


class TargetClip:
    """
    What the φ part of ψ's TD targets is clipped to (``clip_psi_targets``): component i to
    ``[min(m_i, m_i / (1 - γ)), max(M_i, M_i / (1 - γ))]``, m_i and M_i the smallest and largest φ_i in
    the replay buffer, so that no value is learned beyond what a discounted sum of the φ seen reaches.
    Cached until the buffer's φ range changes.
    """

    def __init__(self) -> None:
        self._cached: tuple[Any, th.Tensor] | None = None

    def bounds(self, buffer: Any, gamma: float, device: th.device) -> th.Tensor | None:
        """
        :param buffer: The model's :class:`~sb3_cpesfa.common.buffers.PhiReplayBuffer`.
        :param gamma: The discount.
        :param device: The targets' device.
        :return: Lows and highs, shape (2, d); ``None`` before any transition.
        """
        key = (buffer, buffer.phi_range_version, gamma, device)  # the buffer held: a new one never matches
        if self._cached is None or self._cached[0] != key:
            low, high = buffer.phi_range()
            if not np.isfinite(low).all():
                return None
            scale = 1.0 / (1.0 - gamma)
            limits = np.stack([np.minimum(low, low * scale), np.maximum(high, high * scale)])
            self._cached = (key, th.as_tensor(limits, device=device, dtype=th.float32))
        return self._cached[1]
