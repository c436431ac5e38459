"""CPeSFA-Discrete's gradient step as one compiled program (its opt-in ``compile_update``).

The program of :mod:`sb3_cpesfa.cpesfa_sac.compiled` (the same entropy-coefficient, critic and actor
updates by ``torch.func`` and the optimizers' functional Adam, the same library inputs) with discrete
SAC's losses: exact expectations over the actions in place of the squashed Gaussian's samples, so the
program draws no random numbers of its own.
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch as th

from sb3_cpesfa.common.buffers import PhiReplayBufferSamples
from sb3_cpesfa.common.sf_losses import expected_next, min_head, min_head_per_policy
from sb3_cpesfa.cpesfa_discrete.policies import DiscreteActor, DiscreteSFCritic, taken_actions_psi
from sb3_cpesfa.cpesfa_sac.compiled import CompiledUpdate, PolicyAt, _Losses


class _DiscreteLosses(_Losses):
    """:class:`~sb3_cpesfa.cpesfa_sac.compiled._Losses` with CPeSFA-Discrete's actor and critic."""

    actor: DiscreteActor  # type: ignore[assignment]
    critic: DiscreteSFCritic

    def forward(self, which: str, *args: Any) -> Any:
        """:param which: ``"critic"``, ``"actor"`` or ``"policy"`` (π(·|s) and log π(·|s))."""
        if which == "critic":
            return self.critic_loss(*args)
        if which == "actor":
            return self.actor_loss(*args)
        return self.actor.action_probs(*args)

    def pairs_psi(self, obs: th.Tensor, actions: th.Tensor, chis: th.Tensor) -> th.Tensor:
        return taken_actions_psi(self.critic.all_actions(obs, chis), actions)

    def actor_loss(  # type: ignore[override]
        self, obs: th.Tensor, chi: th.Tensor | None, ent_coef: th.Tensor, task_bar: th.Tensor
    ) -> th.Tensor:
        """Discrete SAC's actor loss ``Σ_a π(a|s)(α log π(a|s) - min_heads Q(s, a))`` (Q as a constant)."""
        probs, log_probs = self.actor.action_probs(obs)
        min_q = (self.critic.all_actions(obs, chi) @ task_bar).min(dim=1).values  # (batch, |A|)
        return (probs * (ent_coef * log_probs - min_q)).sum(dim=1).mean()


class CompiledDiscreteUpdate(CompiledUpdate):
    """
    A CPeSFADiscreteSAC model's gradient step as one ``torch.compile`` program (``compile_update``).

    :param model: The model (a ``CPeSFADiscreteSAC``).
    """

    losses_class: ClassVar[type[_Losses]] = _DiscreteLosses

    def _policy_noise(self, rows: int) -> th.Tensor | None:
        return None  # the expectations are exact: nothing is drawn

    def _policy_step(
        self, data: PhiReplayBufferSamples, noise: th.Tensor | None, rate: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor, PolicyAt, tuple[th.Tensor, ...]]:
        """π(·|s) and log π(·|s) at the sample's observations and next observations, and α's update
        from E_π[log π(·|s)] (minus the entropy: what SAC's temperature loss compares to the target)."""
        actor = self.model.actor
        probs, log_probs = actor.action_probs(data.observations)
        ent_coef, ent_loss = self._entropy_step((probs * log_probs).sum(dim=1, keepdim=True), rate)
        return ent_coef, ent_loss, actor.action_probs(data.next_observations), (data.observations,)

    def _next_psi(
        self, next_obs: th.Tensor, next_policy: PolicyAt, chi: th.Tensor | None, task_bar: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor]:
        """The π(·|s')-weighted sums of ψ' (per next action the head with the smallest ψ'ᵀw̄) and of
        log π: ``CPeSFADiscreteSAC.sf_target``'s exact expectations."""
        next_probs, next_log_probs = next_policy
        next_psi = min_head(self.model.critic_target.all_actions(next_obs, chi), task_bar)
        return expected_next(next_probs, next_log_probs, next_psi)

    def _library_next_psi(
        self, next_obs: th.Tensor, drawn: list[Any], chi_library: th.Tensor, tasks: th.Tensor
    ) -> tuple[th.Tensor, list[th.Tensor]]:
        """The same for the fitted library policies, each under its own π_i(·|s') and task
        (``CPeSFADiscreteSAC.library_targets``)."""
        psi = min_head_per_policy(self.model.critic_target.all_actions(next_obs, chi_library), tasks)
        expected = [
            expected_next(policy_probs, policy_log_probs, policy_psi)
            for (policy_probs, policy_log_probs), policy_psi in zip(drawn, psi, strict=True)
        ]
        return th.stack([psi for psi, _ in expected]), [log_prob for _, log_prob in expected]
