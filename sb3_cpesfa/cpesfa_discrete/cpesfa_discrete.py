"""CPeSFA-Discrete: discrete-action SAC whose critic is ψ(s, ·, χπ)ᵀ[w, 1] (paper §5, Reacher)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.base_class import BasePolicy
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.type_aliases import GymEnv, PyTorchObs

from sb3_cpesfa.common.buffers import PhiReplayBuffer, PhiReplayBufferSamples
from sb3_cpesfa.common.compiled_program import CompiledProgram, CompileUpdateMixin
from sb3_cpesfa.common.library import ChiLibraryMixin
from sb3_cpesfa.common.sf_losses import (
    SFLoss,
    check_sf_loss,
    expected_next,
    min_head,
    soft_sf_target,
    soft_sf_targets,
)
from sb3_cpesfa.common.sf_mixins import DiscreteSFMixin, SoftSFMixin
from sb3_cpesfa.common.utils import check_flag
from sb3_cpesfa.cpesfa_discrete.compiled import CompiledDiscreteUpdate
from sb3_cpesfa.cpesfa_discrete.policies import (
    CPeSFADiscretePolicy,
    DiscreteActor,
    DiscreteSFCritic,
    taken_actions_psi,
)


class CPeSFADiscreteSAC(CompileUpdateMixin, ChiLibraryMixin, DiscreteSFMixin, SoftSFMixin, SAC):
    """
    CPeSFA on discrete-action SAC (paper §5, "CPeSFA-Discrete"; discrete SAC after Christodoulou 2019,
    "Soft Actor-Critic for Discrete Action Settings").

    The actor is categorical; the critic is the successor-feature network ψ(s, ·, χπ) ∈ R^(|A| x (d+1))
    of :class:`~sb3_cpesfa.cpesfa_discrete.policies.DiscreteSFCritic`, χπ the OPR encoding of the
    actor's linear layers, Q(s, a) = ψ(s, a, χπ)ᵀ[w, 1]. With the full distribution π(·|s) at hand,
    the expectations over actions are exact sums:

    * target: per next action the target head with the smallest Q (clipped double Q), then
      ``y = [φ + γ(1-done) Σ_a' π(a'|s') ψ'_{1..d}, γ(1-done) Σ_a' π(a'|s')(ψ'_{d+1} - α log π(a'|s'))]``;
    * actor: ``Σ_a π(a|s) (α log π(a|s) - min_heads Q(s, a))``;
    * temperature: SAC's loss with the expected log-probability, towards the target entropy
      ``target_entropy_ratio · log|A|``.

    Everything else (entropy-coefficient set-up, target updates, saving) is SB3's SAC, which this class
    subclasses; its constructor is bypassed only because it fixes the action space to ``Box``. The loss
    options, the replay buffer and the task handling are shared with
    :class:`~sb3_cpesfa.cpesfa_sac.CPeSFASAC`.

    :param policy: ``"MlpPolicy"`` or a :class:`CPeSFADiscretePolicy` subclass.
    :param env: An SF task env with a ``Discrete`` action space, or its id.
    :param task: First task weights (default: the env's current task).
    :param sf_loss: ``"vector"``, ``"scalar"`` or ``"both"``, as :class:`~sb3_cpesfa.cpesfa_sac.CPeSFASAC`.
    :param actor_chi_grad: Let the actor loss's gradient flow through χπ into the actor's parameters.
    :param target_entropy_ratio: With ``target_entropy="auto"``, the target entropy as a fraction of
        the maximum entropy log|A| (Christodoulou 2019: 0.98). Lower it where the reward comes with the
        end of an episode (Grid World's goal): a large entropy bonus for staying alive outweighs it.
    :param library_size: Most actor snapshots the policy library keeps (as :class:`CPeSFASAC`).
    :param library_snapshot_freq: Also snapshot the actor every this many env steps (0: task ends only).
    :param library_training: Also fit ψ(s, ·, χ_i) of library policies every gradient step (on by
        default, as for CPeSFA-SAC: without it GPI over the library fell below the current actor on
        Grid World; it costs about 1.45x the time per env step once the library is not empty).
    :param library_batch: Library policies fitted per gradient step.
    :param gpi_collect_steps: Collect the first this many env steps of every new task by GPI.
    :param compile_update: Run each gradient step as one ``torch.compile`` program
        (:mod:`sb3_cpesfa.cpesfa_discrete.compiled`, as CPeSFA-SAC's option): the same update up to
        float rounding; off by default. It needs Adam optimizers and no ``actor_chi_grad``.
    :param learning_rate: Learning rate of every optimizer (paper Table 2).
    :param batch_size: Minibatch size (paper Table 2).
    :param ent_coef: Entropy coefficient α, or ``"auto"`` / ``"auto_<init>"`` to learn it (as SAC).
    :param target_entropy: Target entropy of the learned α, or ``"auto"`` (see ``target_entropy_ratio``).
    :param target_update_interval: Gradient steps between two target updates (as SAC).
    :param kwargs: Passed to :class:`~stable_baselines3.common.off_policy_algorithm.OffPolicyAlgorithm`
        (``buffer_size``, ``gamma``, ``tau``, ``learning_starts``, ``train_freq``, ``policy_kwargs``, ...).
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": CPeSFADiscretePolicy}
    policy: CPeSFADiscretePolicy
    actor: DiscreteActor  # type: ignore[assignment]
    critic: DiscreteSFCritic  # type: ignore[assignment]
    critic_target: DiscreteSFCritic  # type: ignore[assignment]
    replay_buffer: PhiReplayBuffer
    action_space: spaces.Discrete
    compiled_update_class: ClassVar[type[CompiledProgram]] = CompiledDiscreteUpdate

    def __init__(
        self,
        policy: str | type[CPeSFADiscretePolicy],
        env: GymEnv | str | None,
        task: object | None = None,
        sf_loss: SFLoss = "both",
        actor_chi_grad: bool = False,
        target_entropy_ratio: float = 0.98,
        library_size: int = 16,
        library_snapshot_freq: int = 0,
        library_training: bool = True,
        library_batch: int = 1,
        gpi_collect_steps: int = 0,
        compile_update: bool = False,
        learning_rate: float = 1e-3,
        batch_size: int = 128,
        ent_coef: str | float = "auto",
        target_entropy: str | float = "auto",
        target_update_interval: int = 1,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        check_sf_loss(sf_loss)
        if not 0.0 < float(target_entropy_ratio) <= 1.0:
            raise ValueError(f"target_entropy_ratio must be in (0, 1], got {target_entropy_ratio!r}.")
        # Not SAC.__init__: it passes supported_action_spaces=(spaces.Box,) to OffPolicyAlgorithm,
        # which then refuses a Discrete action space (SB3 2.9), and it only adds the five attributes
        # set below on top of OffPolicyAlgorithm's. So the base is called directly, and SAC's
        # attributes are set here; everything after (_setup_model, train's helpers, saving) is SAC's.
        OffPolicyAlgorithm.__init__(
            self,
            policy,
            env,  # type: ignore[arg-type]
            learning_rate,
            batch_size=batch_size,
            sde_support=False,
            supported_action_spaces=(spaces.Discrete,),
            support_multi_env=True,
            **self._sb3_kwargs(kwargs),
        )
        self.target_entropy = target_entropy
        self.log_ent_coef = None
        self.ent_coef = ent_coef
        self.target_update_interval = target_update_interval
        self.ent_coef_optimizer = None
        self.sf_loss = sf_loss
        self.actor_chi_grad = check_flag("actor_chi_grad", actor_chi_grad)
        self.target_entropy_ratio = float(target_entropy_ratio)
        self._init_compile_update(compile_update)
        self._init_library(
            library_size, library_snapshot_freq, library_training, library_batch, gpi_collect_steps
        )
        self._finish_init(task, _init_setup_model)
        if _init_setup_model and self.compile_update:
            self._check_compile_update()

    def _setup_model(self) -> None:
        if self.target_entropy == "auto":
            # A fraction of the maximum entropy log|A| (SAC's "auto" is -dim(A), for Box actions).
            self.target_entropy = self.target_entropy_ratio * float(np.log(self.action_space.n))
        super()._setup_model()

    # --- training -------------------------------------------------------------------------------

    def sf_target(
        self, data: PhiReplayBufferSamples, ent_coef: th.Tensor, actor_rows: th.Tensor | None = None
    ) -> th.Tensor:
        """
        TD target of ψ with exact expectations over the next action: per next action the target head
        with the smallest ψ'ᵀw̄, then the π(·|s')-weighted sums of ψ' and log π (Christodoulou 2019),
        so that ``yᵀw̄`` is discrete SAC's soft TD target.

        :param data: A replay sample.
        :param ent_coef: The entropy coefficient α.
        :param actor_rows: The actor's encoder input (``SFCritic.actor_rows``), if already built.
        :return: y, shape (batch, feature_dim + 1).
        """
        with th.no_grad():
            next_probs, next_log_probs = self.actor.action_probs(data.next_observations)  # (batch, |A|)
            chi_target = self.critic_target.represent(self._actor_layers, rows=actor_rows)
            next_psi = self.critic_target.all_actions(data.next_observations, chi_target)
            next_psi = min_head(next_psi, self._task_bar)  # (batch, |A|, d+1)
            expected_psi, expected_log_prob = expected_next(next_probs, next_log_probs, next_psi)
            return soft_sf_target(
                data.phis, data.dones, self.gamma, expected_psi, expected_log_prob, ent_coef
            )

    def _gradient_step(
        self, data: PhiReplayBufferSamples, ent_coef_losses: list[float]
    ) -> tuple[float, float, float]:
        done = self._compiled_gradient_step(data, ent_coef_losses)
        if done is not None:
            return done
        probs, log_probs = self.actor.action_probs(data.observations)  # (batch, |A|)
        # E_π[log π(·|s)] = minus the entropy: what SAC's temperature loss compares to the target.
        expected_log_prob = (probs * log_probs).sum(dim=1, keepdim=True)  # (batch, 1)
        ent_coef = self._entropy_coef(expected_log_prob, ent_coef_losses)

        critic_loss, chi = self._critic_step(
            data, ent_coef, lambda rows: self.sf_target(data, ent_coef, rows)
        )

        # Actor with the updated ψ heads: the expectation over actions needs no gradient through Q,
        # except through χπ with actor_chi_grad.
        if self.actor_chi_grad:
            chi = self.critic.represent(self._actor_layers, detach_actor=False)
            q = self.critic.all_actions(data.observations, chi) @ self._task_bar
        else:
            with th.no_grad():
                q = self.critic.all_actions(data.observations, chi) @ self._task_bar
        min_q = q.min(dim=1).values  # (batch, |A|): clipped double Q per action
        actor_loss = (probs * (ent_coef * log_probs - min_q)).sum(dim=1).mean()
        self.actor.optimizer.zero_grad()
        actor_loss.backward()
        self.actor.optimizer.step()
        return ent_coef.item(), critic_loss.item(), actor_loss.item()

    def library_targets(
        self, data: PhiReplayBufferSamples, ent_coef: th.Tensor, index: th.Tensor
    ) -> th.Tensor:
        """
        The targets of the vector SF loss of library policies, with exact expectations over each
        policy's own next action distribution π_i(·|s') (as :meth:`sf_target`, with π_i and the head
        chosen by ψ'ᵀw̄_i).

        :param data: A replay sample.
        :param ent_coef: The entropy coefficient α.
        :param index: The library positions to fit (k of them).
        :return: Shape (k, batch, d+1).
        """
        with th.no_grad():
            next_psi = self._selected_target(
                self.critic_target.all_actions(
                    data.next_observations, self._policy_chis(self.critic_target, index)
                ),
                index,
            )  # (k, batch, |A|, d+1)
            drawn = [
                self._library_actor_call(i, "action_probs", data.next_observations) for i in index.tolist()
            ]
            expected = [
                expected_next(probs, log_probs, psi)
                for (probs, log_probs), psi in zip(drawn, next_psi, strict=True)
            ]
            expected_psi = th.stack([psi for psi, _ in expected])
            log_probs = [log_prob for _, log_prob in expected]
            return soft_sf_targets(data.phis, data.dones, self.gamma, expected_psi, log_probs, ent_coef)

    def _pairs_psi(self, data: PhiReplayBufferSamples, chi: th.Tensor | None) -> th.Tensor:
        if chi is None or chi.dim() == 1:
            return super()._pairs_psi(data, chi)
        return taken_actions_psi(self.critic.all_actions(data.observations, chi), data.actions)

    def _policies_psi(self, obs: PyTorchObs, actions: th.Tensor | None, current: bool) -> th.Tensor:
        return self.critic.all_actions(obs, self._policy_chis(self.critic, current=current))

    def _gpi_actions(self, obs: th.Tensor, w_bar: th.Tensor, deterministic: bool) -> th.Tensor:
        if deterministic:  # every action is a candidate: argmax_a max_j Q_j(s, a)
            q = self._policies_psi(obs, None, current=True) @ w_bar  # (J, n, heads, |A|)
            return q.min(dim=2).values.max(dim=0).values.argmax(dim=1)
        candidates = [
            self._library_actor_call(i, "forward", obs, deterministic=False)
            for i in range(len(self._library_records))
        ]
        candidates.append(self.actor(obs, deterministic=False))
        return self._gpi_choose(obs, th.stack(candidates), w_bar)

    # --- diagnostics ----------------------------------------------------------------------------

    def _psi_all_actions(self, obs: PyTorchObs) -> th.Tensor:
        chi = self.critic.represent(self._actor_layers)
        return self.critic.all_actions(obs, chi)  # (n, n_critics, |A|, d+1)

    def action_probabilities(self, obs: np.ndarray) -> np.ndarray:
        """
        π(·|s) of the actor.

        :param obs: Observations, shape (n, *obs_shape) (or one observation).
        :return: Probabilities, shape (n, n_actions).
        """
        obs_tensor, _ = self.policy.obs_to_tensor(obs)
        with th.no_grad():
            probs, _ = self.actor.action_probs(obs_tensor)
        return probs.cpu().numpy()
