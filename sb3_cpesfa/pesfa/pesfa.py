"""PeSFA: value-based policy-extended SFs with a surface policy representation (Li et al. 2022)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import torch as th
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv
from torch.nn import functional as F

from sb3_cpesfa.common.buffers import PhiReplayBufferSamples
from sb3_cpesfa.common.sf_losses import sf_td_loss
from sb3_cpesfa.common.value_based import SFValueAlgorithm
from sb3_cpesfa.common.value_ranges import Check, integer, non_negative
from sb3_cpesfa.pesfa.policies import PeSFANetwork, PeSFAPolicy


class PeSFA(SFValueAlgorithm):
    """
    Policy-extended Successor Feature Approximator, value-based (Li et al. 2022, "Efficient
    Reinforcement Learning via Policy-extended Successor Feature Approximator"; paper §3.3 and the
    "PeSFA" baseline, Table 3), with the surface policy representation (SPR) of Tang et al. 2022.

    ψ(s, a, χπ) ∈ R^d is learnt for the current greedy policy π(s) = argmax_a ψ(s, a, χπ)ᵀw, which acts
    ε-greedily (SB3's DQN exploration). Each gradient step:

    1. draws ``2 * repr_batch_size`` states from the replay buffer and labels them with the greedy
       actions of the acting policy (ψ with its stored χ);
    2. encodes the first half of these state-action pairs into χπ (SPR encoder, mean-pooled; the target
       network's polyak-averaged encoder gives the target χπ⁻);
    3. minimises the per-component TD loss ``ψ(s, a, χπ) ≈ φ + γ(1 - done) ψ⁻(s', a', χπ⁻)`` with
       a' = argmax ψ⁻(s', ·, χπ⁻)ᵀw, plus ``aux_coef`` times the SPR auxiliary loss: the cross-entropy
       of the decoder's prediction, from (s, χπ), of the greedy action at the held-out second half of
       the states (policy recovery). Both losses train the encoder;
    4. stores χπ as the acting policy's representation (so acting and saving need no pairs).

    :param policy: ``"MlpPolicy"`` or a :class:`PeSFAPolicy` subclass.
    :param env: An SF task env with a ``Discrete`` action space, or its id.
    :param task: First task weights (default: the env's current task).
    :param repr_batch_size: State-action pairs encoded into χπ, and held-out states decoded, per step.
    :param aux_coef: Weight of the SPR auxiliary loss.
    :param learning_rate: Learning rate (paper Table 3).
    :param batch_size: Minibatch size (paper Table 3).
    :param kwargs: Passed to :class:`~sb3_cpesfa.common.value_based.SFValueAlgorithm`
        (``exploration_restart``: ε restarts at every task switch, the default) and
        :class:`stable_baselines3.DQN` (``gamma``, ``exploration_*``,
        ``target_update_interval``, ``policy_kwargs`` with ``repr_dim``, ``net_arch``, ...).
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": PeSFAPolicy}
    #: The loss by part: ψ's TD loss and the policy representation's auxiliary (SPR) loss.
    sf_log_keys: ClassVar[Mapping[str, str]] = {
        "sf_loss": "sf/psi_loss_task",
        "aux_loss": "sf/representation_loss",
    }
    policy: PeSFAPolicy
    hyperparameter_checks: ClassVar[Mapping[str, Check]] = {
        **SFValueAlgorithm.hyperparameter_checks,
        "repr_batch_size": integer(1),
        "aux_coef": non_negative(),
    }
    q_net: PeSFANetwork
    q_net_target: PeSFANetwork

    def __init__(
        self,
        policy: str | type[PeSFAPolicy],
        env: GymEnv | str | None,
        task: object | None = None,
        repr_batch_size: int = 64,
        aux_coef: float = 1.0,
        learning_rate: float = 1e-3,
        batch_size: int = 128,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        super().__init__(
            policy,
            env,
            task=task,
            learning_rate=learning_rate,
            batch_size=batch_size,
            _init_setup_model=False,
            **kwargs,
        )
        self.repr_batch_size = repr_batch_size
        self.aux_coef = aux_coef
        if _init_setup_model:
            self._setup_model()

    def _loss(self, data: PhiReplayBufferSamples) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        w, k = self.q_net.task, self.repr_batch_size
        states = self.replay_buffer.sample(2 * k, env=self._vec_normalize_env).observations
        with th.no_grad():
            greedy = (self.q_net.psi(states) @ w).argmax(dim=1)  # (2k,): the acting policy's actions
        chi = self.q_net.represent(states[:k], greedy[:k])  # (repr_dim,)
        rows = th.arange(len(data.phis), device=self.device)
        with th.no_grad():
            chi_target = self.q_net_target.represent(states[:k], greedy[:k])
            next_psi = self.q_net_target.psi(data.next_observations, chi_target)  # (batch, |A|, d)
            next_psi = next_psi[rows, (next_psi @ w).argmax(dim=1)]  # (batch, d)
            target = data.phis + self.gamma * (1.0 - data.dones) * next_psi
        psi = self.q_net.psi(data.observations, chi)[rows, data.actions.long().reshape(-1)]  # (batch, d)
        sf_loss = sf_td_loss(psi.unsqueeze(1), target)  # the vector loss
        aux_loss = F.cross_entropy(self.q_net.decode(states[k:], chi), greedy[k:])
        self.q_net.set_chi(chi)
        loss = sf_loss + self.aux_coef * aux_loss
        return loss, {"loss": loss.detach(), "sf_loss": sf_loss.detach(), "aux_loss": aux_loss.detach()}
