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
from sb3_cpesfa.common.sf_losses import (
    expected_next,
    min_head,
    min_head_per_policy,
    soft_sf_target,
    soft_sf_targets,
)
from sb3_cpesfa.cpesfa_discrete.policies import DiscreteActor, DiscreteSFCritic, taken_actions_psi
from sb3_cpesfa.cpesfa_sac.compiled import CompiledUpdate, LibraryInputs, _Losses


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

    def _step(
        self,
        data: PhiReplayBufferSamples,
        noise: th.Tensor | None,
        task_bar: th.Tensor,
        metric: th.Tensor,
        bounds: th.Tensor | None,
        rates: list[th.Tensor],
        library: LibraryInputs | None,
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        """CPeSFADiscreteSAC's gradient step; returns α, the critic's, the actor's and α's losses."""
        model = self.model
        obs, actions, next_obs = data.observations, data.actions, data.next_observations
        phis, dones, discount = data.phis, data.dones, model._bootstrap_discount(data)
        actor, critic, target_critic = model.actor, model.critic, model.critic_target
        probs, log_probs = actor.action_probs(obs)
        # E_π[log π(·|s)] = minus the entropy: what SAC's temperature loss compares to the target.
        ent_coef, ent_loss = self._entropy_step((probs * log_probs).sum(dim=1, keepdim=True), rates[2])

        # Critic and its encoder: CPeSFADiscreteSAC.sf_target (and library_targets).
        rows = None if critic.encoder is None else critic.encoder.actor_rows(model._actor_layers)
        next_probs, next_log_probs = actor.action_probs(next_obs)
        chi_target = target_critic.represent([], rows=rows)
        next_psi = min_head(target_critic.all_actions(next_obs, chi_target), task_bar)
        expected_psi, expected_log_prob = expected_next(next_probs, next_log_probs, next_psi)
        target = soft_sf_target(phis, dones, discount, expected_psi, expected_log_prob, ent_coef)
        library_rows = library_targets = None
        if library is not None:
            drawn, chi_library = self._library_policies(library, next_obs)
            library_rows, library_tasks = library[2], library[3]
            next_library_psi = min_head_per_policy(
                target_critic.all_actions(next_obs, chi_library), library_tasks
            )  # (k, batch, |A|, d+1)
            expected = [
                expected_next(policy_probs, policy_log_probs, psi)
                for (policy_probs, policy_log_probs), psi in zip(drawn, next_library_psi, strict=True)
            ]
            library_targets = soft_sf_targets(
                phis,
                dones,
                discount,
                th.stack([psi for psi, _ in expected]),
                [lp for _, lp in expected],
                ent_coef,
            )
        loss, chi = self._critic_step(
            (rows, obs, actions, target, metric, library_rows, library_targets), rates[1]
        )
        # Actor with the updated ψ heads and this step's χπ as a constant.
        policy_loss = self._actor_step((obs, chi, ent_coef, task_bar), rates[0])
        return ent_coef, loss, policy_loss, ent_loss
