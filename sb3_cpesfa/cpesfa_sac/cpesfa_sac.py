"""CPeSFA-SAC: SAC whose critic is ψ(s, a, χπ)ᵀw (paper §4.2-4.4, Algorithm 1)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.base_class import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, PyTorchObs

from sb3_cpesfa.common.buffers import PhiReplayBuffer, PhiReplayBufferSamples
from sb3_cpesfa.common.compiled_program import CompiledProgram, CompileUpdateMixin
from sb3_cpesfa.common.library import ChiLibraryMixin
from sb3_cpesfa.common.sf_losses import (
    SF_LOSSES,
    SFLoss,
    check_sf_loss,
    min_head,
    soft_sf_target,
    soft_sf_targets,
)
from sb3_cpesfa.common.sf_mixins import SoftSFMixin
from sb3_cpesfa.common.utils import check_flag, frozen
from sb3_cpesfa.cpesfa_sac.compiled import CompiledUpdate
from sb3_cpesfa.cpesfa_sac.policies import CPeSFAPolicy, SFCritic

__all__ = ["SF_LOSSES", "CPeSFASAC", "SFLoss"]


class CPeSFASAC(CompileUpdateMixin, ChiLibraryMixin, SoftSFMixin, SAC):
    """
    Continuous Policy-extended Successor Feature Approximator on SAC (Li et al., paper §4.4).

    The critic is a successor-feature network ψ(s, a, χπ) ∈ R^(d+1), where χπ is an OPR encoding of
    the actor's own parameters; the soft Q-value of task w is ψᵀ[w, 1]. The actor is SB3's SAC actor.
    The replay buffer stores φ, so after :meth:`set_task` every stored transition serves the new task.

    Everything else is SB3's SAC: its arguments (``buffer_size``, ``gamma``, ``tau``, ``ent_coef``,
    ``train_freq``, ...) pass through ``kwargs``. Defaults that differ from SAC's follow the paper's
    Table 2 (learning rate, minibatch size, network sizes).

    :param policy: ``"MlpPolicy"`` or a :class:`CPeSFAPolicy` subclass.
    :param env: An SF task env (``feature_dim``, ``task``, ``set_task``, ``info["phi"]``) or its id.
    :param task: First task weights (default: the env's current task).
    :param sf_loss: ``"vector"``: per-component TD loss on ψ (valid for every w, what transfer needs);
        ``"scalar"``: the paper's eq. 10, (ψᵀw̄ - yᵀw̄)²; ``"both"``: their sum, the default — it
        transferred best in ``benchmarks/transfer.py`` (docs/benchmarks.md).
    :param actor_chi_grad: Let the actor loss's gradient flow through χπ into the actor's parameters
        (off by default: the actor sees its own representation as a constant).
    :param clip_psi_targets: Clip the φ part of every TD target of ψ (the current actor's and the
        library's) to what a discounted sum of the φ seen so far can reach, so that no value is learned
        beyond what any return reaches (docs/algorithm.md). On by default: in 30000-step Reacher runs
        (5 seeds each) no evaluation after 4000 steps fell below 0.85 of the bound in 9 of 10 runs of
        cpesfa_sac and sf_sac with it, against 5 of 10 without (docs/benchmarks.md).
    :param library_size: Most actor snapshots the policy library keeps (0: none); see
        :class:`~sb3_cpesfa.common.library.PolicyLibraryMixin` for snapshots, eviction and GPI.
    :param library_snapshot_freq: Also snapshot the actor every this many env steps (0: only at the
        end of each task of a :class:`~sb3_cpesfa.common.callbacks.TaskScheduleCallback` schedule).
    :param library_training: Every gradient step also fits ψ(s, a, χ_i) of library policies, with
        targets from their own next actions (keeps ψ right for past policies' χ). On by default: on
        Reacher tasks 1-9 it cut ψ's error for past policies from 5.1 to 0.33 and raised GPI's
        final mean score from 0.79 to 0.87 (docs/results/library.md).
    :param library_batch: Library policies fitted per gradient step with ``library_training``.
    :param gpi_collect_steps: Collect the first this many env steps of every new task by GPI over the
        library and the current actor (0: always the current actor; on Reacher 1000 lowered the
        actor's jumpstart, docs/results/library.md).
    :param compile_update: Run each gradient step as one ``torch.compile`` program
        (:mod:`sb3_cpesfa.cpesfa_sac.compiled`): the same update up to float rounding, faster on the CPU
        (docs/benchmarks.md); the first step compiles it (tens of seconds), and the first step that
        fits library policies (``library_training`` with a library) compiles their program (each
        logged at ``INFO``, logger ``sb3_cpesfa.common.compiled_program``). Off by default: it changes
        float rounding, and it needs Adam optimizers, no gSDE and no ``actor_chi_grad``. With
        ``policy_kwargs=dict(onednn_products=True)`` the program computes the heads' wide products
        with oneDNN too (the fastest combination on an AMD EPYC, docs/benchmarks.md).
    :param learning_rate: Learning rate of every optimizer (paper Table 2).
    :param batch_size: Minibatch size (paper Table 2).
    :param kwargs: Passed to :class:`stable_baselines3.SAC`; its ``n_steps`` > 1 gives n-step TD
        targets of ψ (an :class:`~sb3_cpesfa.common.buffers.NStepPhiReplayBuffer`, for the library's
        targets too).
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": CPeSFAPolicy}
    supports_n_steps: ClassVar[bool] = True
    compiled_update_class: ClassVar[type[CompiledProgram]] = CompiledUpdate
    policy: CPeSFAPolicy
    critic: SFCritic  # type: ignore[assignment]
    critic_target: SFCritic  # type: ignore[assignment]
    replay_buffer: PhiReplayBuffer

    def __init__(
        self,
        policy: str | type[CPeSFAPolicy],
        env: GymEnv | str | None,
        task: object | None = None,
        sf_loss: SFLoss = "both",
        actor_chi_grad: bool = False,
        clip_psi_targets: bool = True,
        library_size: int = 16,
        library_snapshot_freq: int = 0,
        library_training: bool = True,
        library_batch: int = 1,
        gpi_collect_steps: int = 0,
        compile_update: bool = False,
        learning_rate: float = 1e-3,
        batch_size: int = 128,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        check_sf_loss(sf_loss)
        super().__init__(
            policy,
            env,  # type: ignore[arg-type]
            learning_rate=learning_rate,
            batch_size=batch_size,
            _init_setup_model=False,
            **self._sb3_kwargs(kwargs),
        )
        self.sf_loss = sf_loss
        self.actor_chi_grad = check_flag("actor_chi_grad", actor_chi_grad)
        self.clip_psi_targets = check_flag("clip_psi_targets", clip_psi_targets)
        self._init_compile_update(compile_update)
        self._init_library(
            library_size, library_snapshot_freq, library_training, library_batch, gpi_collect_steps
        )
        self._finish_init(task, _init_setup_model)
        if _init_setup_model and self.compile_update:
            self._check_compile_update()

    # --- training -------------------------------------------------------------------------------

    def sf_target(
        self,
        data: PhiReplayBufferSamples,
        ent_coef: th.Tensor,
        actor_rows: th.Tensor | None = None,
        next_pi: tuple[th.Tensor, th.Tensor] | None = None,
    ) -> th.Tensor:
        """
        TD target of ψ (docs/algorithm.md): ``a' ~ π(s')``, per sample the target head with the smallest
        ψ'ᵀw̄ (clipped double Q), ``y = [φ + γ(1-done)ψ'_{1..d}, γ(1-done)(ψ'_{d+1} - α log π(a'|s'))]``,
        so that ``yᵀw̄`` is SAC's soft TD target.

        :param data: A replay sample.
        :param ent_coef: The entropy coefficient α.
        :param actor_rows: The actor's encoder input (:meth:`SFCritic.actor_rows`), if already built.
        :param next_pi: ``(a', log π(a'|s'))`` for the sample's next observations, if already drawn
            (default: drawn here).
        :return: y, shape (batch, feature_dim + 1).
        """
        with th.no_grad():
            if next_pi is None:
                next_pi = self.actor.action_log_prob(data.next_observations)
            next_actions, next_log_prob = next_pi
            chi_target = self.critic_target.represent(self._actor_layers, rows=actor_rows)
            next_psi = self.critic_target(
                data.next_observations, next_actions, chi_target
            )  # (batch, n_critics, d+1)
            next_psi = min_head(next_psi, self._task_bar)  # (batch, d+1)
            discount = self._bootstrap_discount(data)
            target = soft_sf_target(data.phis, data.dones, discount, next_psi, next_log_prob, ent_coef)
            return self._clip_psi_target(target)

    def _policy_samples(
        self, data: PhiReplayBufferSamples
    ) -> tuple[th.Tensor, th.Tensor, tuple[th.Tensor, th.Tensor]]:
        """
        ``a ~ π(s)`` with ``log π(a|s)`` for the actor and entropy losses, and ``a' ~ π(s')`` for the
        TD target, drawn in one pass of the actor on ``[s, s']``: the same draws as SAC's two calls, in
        its order, at the cost of one.

        :param data: A replay sample.
        :return: a, log π(a|s) of shape (batch, 1), and ``(a', log π(a'|s'))`` without gradient.
        """
        batch = len(data.observations)
        actions, log_prob = self.actor.action_log_prob(th.cat([data.observations, data.next_observations]))
        next_pi = actions[batch:].detach(), log_prob[batch:].detach()
        return actions[:batch], log_prob[:batch].reshape(-1, 1), next_pi

    def _gradient_step(
        self, data: PhiReplayBufferSamples, ent_coef_losses: list[float]
    ) -> tuple[float, float, float]:
        done = self._compiled_gradient_step(data, ent_coef_losses)
        if done is not None:
            return done
        if self.use_sde:
            self.actor.reset_noise()
        actions_pi, log_prob, next_pi = self._policy_samples(data)
        ent_coef = self._entropy_coef(log_prob, ent_coef_losses)

        critic_loss, chi = self._critic_step(
            data, ent_coef, lambda rows: self.sf_target(data, ent_coef, rows, next_pi)
        )

        # Actor (eq. 8) with the updated ψ heads. χπ is this step's representation as a constant
        # (computed before the encoder's step), or, with actor_chi_grad, recomputed so that the
        # actor's gradient also flows through its own representation.
        if self.actor_chi_grad:
            chi = self.critic.represent(self._actor_layers, detach_actor=False)
        elif chi is not None:
            chi = chi.detach()
        with frozen(self._critic_trained_params):  # the actor's gradient only, none for the critic
            q_pi = self.critic(data.observations, actions_pi, chi) @ self._task_bar  # (batch, n_critics)
        min_q_pi, _ = th.min(q_pi, dim=1, keepdim=True)
        actor_loss = (ent_coef * log_prob - min_q_pi).mean()
        self.actor.optimizer.zero_grad()
        actor_loss.backward()
        self.actor.optimizer.step()
        return ent_coef.item(), critic_loss.item(), actor_loss.item()

    def library_targets(
        self, data: PhiReplayBufferSamples, ent_coef: th.Tensor, index: th.Tensor
    ) -> th.Tensor:
        """
        The targets of the vector SF loss of library policies:
        ``y_i = [φ + γ(1-done)ψ'_{1..d}, γ(1-done)(ψ'_{d+1} - α log π_i(a'_i|s'))]`` with
        ``a'_i ~ π_i(s')`` (policy i's own next action) and the target head chosen by ψ'ᵀw̄_i.

        :param data: A replay sample.
        :param ent_coef: The entropy coefficient α.
        :param index: The library positions to fit (k of them).
        :return: Shape (k, batch, d+1).
        """
        with th.no_grad():
            drawn = [
                self._library_actor_call(i, "action_log_prob", data.next_observations) for i in index.tolist()
            ]
            next_actions = th.stack([actions for actions, _ in drawn])  # (k, batch, action_dim)
            chi_target = self._policy_chis(self.critic_target, index)
            next_psi = self._selected_target(
                self.critic_target(data.next_observations, next_actions, chi_target), index
            )  # (k, batch, d+1)
            discount = self._bootstrap_discount(data)
            log_probs = [log_prob for _, log_prob in drawn]
            targets = soft_sf_targets(data.phis, data.dones, discount, next_psi, log_probs, ent_coef)
            return self._clip_psi_target(targets)

    def _policies_psi(self, obs: PyTorchObs, actions: th.Tensor | None, current: bool) -> th.Tensor:
        return self.critic(obs, actions, self._policy_chis(self.critic, current=current))

    def _gpi_actions(self, obs: th.Tensor, w_bar: th.Tensor, deterministic: bool) -> th.Tensor:
        candidates = [
            self._library_actor_call(i, "forward", obs, deterministic=deterministic)
            for i in range(len(self._library_records))
        ]
        candidates.append(self.actor(obs, deterministic=deterministic))
        return self._gpi_choose(obs, th.stack(candidates), w_bar)

    # --- diagnostics ----------------------------------------------------------------------------

    def successor_features(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """
        ψ of the current policy at state-action pairs.

        :param obs: Observations, shape (n, *obs_shape) (or one observation).
        :param actions: Actions in the env's units, shape (n, action_dim) (or one action).
        :return: ψ, shape (n, n_critics, feature_dim + 1); the last component is the entropy part.
        """
        obs_tensor, _ = self.policy.obs_to_tensor(obs)
        scaled = self._prepare_actions(actions, len(obs_tensor))
        with th.no_grad():
            chi = self.critic.represent(self._actor_layers)
            psi = self.critic(obs_tensor, scaled, chi)
        return psi.cpu().numpy()

    def q_values(self, obs: np.ndarray, actions: np.ndarray, w: object | None = None) -> np.ndarray:
        """
        Soft Q-values ψᵀ[w, 1] of every critic head.

        :param obs: Observations, shape (n, *obs_shape).
        :param actions: Actions in the env's units, shape (n, action_dim).
        :param w: Task weights (default: the current task).
        :return: Q, shape (n, n_critics).
        """
        return self.successor_features(obs, actions) @ self._q_weights(w)
