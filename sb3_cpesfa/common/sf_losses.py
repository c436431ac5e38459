"""Successor-feature TD targets and losses shared by the algorithms (docs/algorithm.md)."""

from __future__ import annotations

from typing import Literal

import torch as th

SFLoss = Literal["vector", "scalar", "both"]
SF_LOSSES: tuple[str, ...] = ("vector", "scalar", "both")


def check_sf_loss(sf_loss: str) -> None:
    """
    :param sf_loss: The loss name to check.
    :raises ValueError: if it is not one of :data:`SF_LOSSES`.
    """
    if sf_loss not in SF_LOSSES:
        raise ValueError(f"sf_loss must be one of {', '.join(SF_LOSSES)}; got {sf_loss!r}.")


def min_head(psi: th.Tensor, weights: th.Tensor) -> th.Tensor:
    """
    Clipped double Q for successor features: for every entry, the head (dim 1) whose ``ψᵀw`` is smallest.

    :param psi: ψ of all heads, shape (batch, n_heads, ..., dim).
    :param weights: The vector ψ is dotted with (w, or w̄ = [w, 1]), shape (dim,).
    :return: The selected ψ, shape (batch, ..., dim).
    """
    head = th.argmin(psi @ weights, dim=1, keepdim=True)  # (batch, 1, ...)
    index = head.unsqueeze(-1).expand(*head.shape, psi.shape[-1])  # (batch, 1, ..., dim)
    return psi.gather(1, index).squeeze(1)


def min_head_per_policy(psi: th.Tensor, weights: th.Tensor) -> th.Tensor:
    """
    :func:`min_head` for k policies at once, each with weights of its own: for policy ``j``, the head
    (dim 2) whose ``ψᵀw_j`` is smallest.

    :param psi: ψ of all heads under each policy, shape (k, batch, n_heads, ..., dim).
    :param weights: Each policy's vector (w̄_j = [w_j, 1]), shape (k, dim).
    :return: The selected ψ, shape (k, batch, ..., dim).
    """
    shape = (len(weights),) + (1,) * (psi.dim() - 2)
    q = (psi * weights.view(*shape, -1)).sum(-1)  # (k, batch, heads, ...)
    head = q.argmin(dim=2, keepdim=True)
    return psi.gather(2, head.unsqueeze(-1).expand(*head.shape, psi.shape[-1])).squeeze(2)


def soft_sf_target(
    phis: th.Tensor,
    dones: th.Tensor,
    gamma: float | th.Tensor,
    next_psi: th.Tensor,
    next_log_prob: th.Tensor,
    ent_coef: th.Tensor,
) -> th.Tensor:
    """
    Soft TD target of ψ ∈ R^(d+1) (docs/algorithm.md):
    ``y = [φ + γ(1-done)ψ'_{1..d}, γ(1-done)(ψ'_{d+1} - α log π(a'|s'))]``, so that ``yᵀ[w, 1]`` is
    SAC's soft TD target. For discrete SAC pass the expectations over ``a' ~ π(·|s')`` of ψ' and log π.
    For n-step samples φ is the discounted n-step sum and γ each sample's ``γ^m`` (the entropy of the
    intermediate steps is left out, as in SB3's n-step SAC).

    :param phis: φ of the transitions, shape (batch, d).
    :param dones: Episode-end flags, shape (batch, 1).
    :param gamma: The discount factor, or one per sample, shape (batch, 1).
    :param next_psi: ψ' at the next states (already head-selected), shape (batch, d + 1).
    :param next_log_prob: ``log π(a'|s')``, shape (batch,) or (batch, 1).
    :param ent_coef: The entropy coefficient α.
    :return: y, shape (batch, d + 1).
    """
    discount = gamma * (1.0 - dones)  # (batch, 1)
    entropy_part = next_psi[:, -1:] - ent_coef * next_log_prob.reshape(-1, 1)
    return th.cat([phis + discount * next_psi[:, :-1], discount * entropy_part], dim=1)


def entropy_coef_loss(log_ent_coef: th.Tensor, log_prob: th.Tensor, target_entropy: float) -> th.Tensor:
    """
    SAC's loss of the log entropy coefficient, ``-mean(log α · (log π(a|s) + H̄))`` with log π a
    constant: its gradient moves α up when the policy's entropy is below the target H̄.

    :param log_ent_coef: log α, shape (1,).
    :param log_prob: log π(a|s) of the sampled states, shape (batch, 1).
    :param target_entropy: H̄.
    :return: The scalar loss.
    """
    return -(log_ent_coef * (log_prob + target_entropy).detach()).mean()


def soft_sf_targets(
    phis: th.Tensor,
    dones: th.Tensor,
    gamma: float | th.Tensor,
    next_psi: th.Tensor,
    next_log_probs: list[th.Tensor],
    ent_coef: th.Tensor,
) -> th.Tensor:
    """
    :func:`soft_sf_target` of k policies on the same transitions, each with its own next actions.

    :param phis: φ, shape (batch, d).
    :param dones: Shape (batch, 1).
    :param gamma: The discount (or per-sample discounts, shape (batch, 1)).
    :param next_psi: Each policy's selected target ψ', shape (k, batch, d+1).
    :param next_log_probs: Each policy's ``log π_j(a'_j|s')``, k tensors of shape (batch,).
    :param ent_coef: The entropy coefficient α.
    :return: y of each policy, shape (k, batch, d+1).
    """
    return th.stack(
        [
            soft_sf_target(phis, dones, gamma, psi, log_prob, ent_coef)
            for psi, log_prob in zip(next_psi, next_log_probs, strict=True)
        ]
    )


def expected_next(probs: th.Tensor, log_probs: th.Tensor, psi: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """
    Discrete SAC's exact expectations over the next action ``a' ~ π(·|s')``, for :func:`soft_sf_target`.

    :param probs: ``π(·|s')``, shape (batch, n_actions).
    :param log_probs: ``log π(·|s')``, shape (batch, n_actions).
    :param psi: ψ' of every next action (already head-selected), shape (batch, n_actions, d+1).
    :return: ``Σ_a' π(a'|s') ψ'(a')``, shape (batch, d+1), and ``Σ_a' π(a'|s') log π(a'|s')``, shape (batch,).
    """
    return (probs.unsqueeze(-1) * psi).sum(dim=1), (probs * log_probs).sum(dim=1)


def clip_phi_part(target: th.Tensor, bounds: th.Tensor | None) -> th.Tensor:
    """
    A TD target of ψ with its φ part clipped to ``bounds`` and its entropy part (the last component)
    as it is.

    :param target: y, shape (..., d + 1).
    :param bounds: Lows and highs of the φ part, shape (2, d), or ``None`` (no clip).
    :return: The clipped y.
    """
    if bounds is None:
        return target
    return th.cat([th.clamp(target[..., :-1], bounds[0], bounds[1]), target[..., -1:]], dim=-1)


def sf_loss_metric(sf_loss: SFLoss, weights: th.Tensor) -> th.Tensor:
    """
    The matrix M of the TD loss selected by ``sf_loss``, which is ``0.5 eᵀ M e`` of the TD error
    e = ψ - y: ``"vector"``: M = I (one TD problem per component, valid for every w); ``"scalar"``:
    M = w wᵀ, i.e. (ψᵀw - yᵀw)², the paper's eq. 10; ``"both"``: their sum, I + w wᵀ.

    :param sf_loss: The loss name.
    :param weights: The vector ψ is dotted with for the scalar loss (w, or w̄ = [w, 1]), shape (dim,).
    :return: M, shape (dim, dim).
    :raises ValueError: for an unknown ``sf_loss``.
    """
    check_sf_loss(sf_loss)
    with th.no_grad():
        identity = th.eye(len(weights), dtype=weights.dtype, device=weights.device)
        outer = th.outer(weights, weights)
        return {"vector": identity, "scalar": outer, "both": identity + outer}[sf_loss]


def sf_td_loss(psi: th.Tensor, target: th.Tensor, metric: th.Tensor | None = None) -> th.Tensor:
    """
    The successor-feature TD loss ``0.5 eᵀ M e`` of the error e = ψ - y, averaged over the batch and
    summed over heads (as SAC's critic loss). One quadratic form serves every loss of
    :func:`sf_loss_metric`, in a handful of tensor operations (it runs every gradient step).

    :param psi: ψ of the sampled pairs, shape (batch, n_heads, dim).
    :param target: y, shape (batch, dim).
    :param metric: M from :func:`sf_loss_metric`, shape (dim, dim) (default: the identity, i.e. the
        ``"vector"`` loss, without building it).
    :return: The scalar loss.
    """
    error = psi - target.unsqueeze(1)  # (batch, n_heads, dim)
    weighted = error if metric is None else error @ metric
    return (weighted * error).sum() * (0.5 / len(error))


def library_td_loss(psi: th.Tensor, targets: th.Tensor) -> th.Tensor:
    """
    The vector SF TD loss of k policies, averaged over them: the mean over ``j`` of
    ``sf_td_loss(psi[j], targets[j])`` (up to float rounding), in one pass over all of them.

    :param psi: ψ of the sampled pairs under each policy, shape (k, batch, n_heads, dim).
    :param targets: Each policy's y, shape (k, batch, dim).
    :return: The scalar loss.
    """
    return sf_td_loss(psi.flatten(0, 1), targets.flatten(0, 1))
