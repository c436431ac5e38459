"""CPeSFA-SAC: SAC whose critic is ψ(s, a, χπ)ᵀw (paper §4.2-4.4, Algorithm 1)."""

from __future__ import annotations

from typing import Any, ClassVar, Literal, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.base_class import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback

from sb3_cpesfa.common.buffers import PhiReplayBuffer, PhiReplayBufferSamples
from sb3_cpesfa.common.encoders import linear_layers
from sb3_cpesfa.common.task_models import SFTaskModelMixin
from sb3_cpesfa.common.utils import polyak_update
from sb3_cpesfa.cpesfa_sac.policies import CPeSFAPolicy, SFCritic
from sb3_cpesfa.tasks import validate_task

SelfCPeSFASAC = TypeVar("SelfCPeSFASAC", bound="CPeSFASAC")
SFLoss = Literal["vector", "scalar", "both"]
SF_LOSSES: tuple[str, ...] = ("vector", "scalar", "both")


class CPeSFASAC(SFTaskModelMixin, SAC):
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
        ``"scalar"``: the paper's eq. 10, (ψᵀw̄ - yᵀw̄)²; ``"both"``: their sum.
    :param actor_chi_grad: Let the actor loss's gradient flow through χπ into the actor's parameters
        (off by default: the actor sees its own representation as a constant).
    :param learning_rate: Learning rate of every optimizer (paper Table 2).
    :param batch_size: Minibatch size (paper Table 2).
    :param kwargs: Passed to :class:`stable_baselines3.SAC`.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": CPeSFAPolicy}
    policy: CPeSFAPolicy
    critic: SFCritic  # type: ignore[assignment]
    critic_target: SFCritic  # type: ignore[assignment]
    replay_buffer: PhiReplayBuffer

    def __init__(
        self,
        policy: str | type[CPeSFAPolicy],
        env: GymEnv | str | None,
        task: object | None = None,
        sf_loss: SFLoss = "vector",
        actor_chi_grad: bool = False,
        learning_rate: float = 1e-3,
        batch_size: int = 128,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        if sf_loss not in SF_LOSSES:
            raise ValueError(f"sf_loss must be one of {', '.join(SF_LOSSES)}; got {sf_loss!r}.")
        if kwargs.get("n_steps", 1) != 1:
            raise ValueError("CPeSFASAC does not support n-step returns (n_steps must be 1).")
        kwargs.setdefault("replay_buffer_class", PhiReplayBuffer)
        super().__init__(
            policy,
            env,  # type: ignore[arg-type]
            learning_rate=learning_rate,
            batch_size=batch_size,
            _init_setup_model=False,
            **kwargs,
        )
        self.sf_loss = sf_loss
        self.actor_chi_grad = actor_chi_grad
        self._initial_task = task
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        initial_task = getattr(self, "_initial_task", None)
        self._setup_feature_dim()
        buffer_class = self.replay_buffer_class
        if buffer_class is None or not issubclass(buffer_class, PhiReplayBuffer):
            raise ValueError(
                f"{type(self).__name__} needs a PhiReplayBuffer as replay_buffer_class, got {buffer_class}."
            )
        self.policy_kwargs["feature_dim"] = self.feature_dim
        self.replay_buffer_kwargs["feature_dim"] = self.feature_dim
        super()._setup_model()
        self._setup_task(initial_task)
        self._initial_task = None

    def _create_aliases(self) -> None:
        super()._create_aliases()
        # The layers χπ encodes, looked up once: the encoder reads their current parameters each call.
        self._actor_layers = linear_layers(self.actor)
        self._critic_params = list(self.critic.parameters())
        self._critic_target_params = list(self.critic_target.parameters())

    def _on_task_changed(self) -> None:
        # w̄ = [w, 1]: the last ψ component is the discounted entropy bonus.
        self._task_bar = th.as_tensor(np.append(self.task, 1.0), dtype=th.float32, device=self.device)

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "_task_bar",
            "_initial_task",
            "_actor_layers",
            "_critic_params",
            "_critic_target_params",
        ]

    def load_replay_buffer(self, path: Any, truncate_last_traj: bool = True) -> None:
        """
        Load a replay buffer (see SB3) and relabel it for the model's current task.

        :param path: Path of the pickled buffer.
        :param truncate_last_traj: See SB3's ``OffPolicyAlgorithm.load_replay_buffer``.
        """
        super().load_replay_buffer(path, truncate_last_traj)
        if not isinstance(self.replay_buffer, PhiReplayBuffer):
            raise ValueError(f"{path} holds a {type(self.replay_buffer).__name__}, not a PhiReplayBuffer.")
        self.replay_buffer.set_task(self.task)

    # --- training -------------------------------------------------------------------------------

    def _entropy_coef(self, log_prob: th.Tensor, ent_coef_losses: list[float]) -> th.Tensor:
        """SAC's entropy coefficient for this gradient step, optimised first when it is learned."""
        if self.ent_coef_optimizer is None or self.log_ent_coef is None:
            return self.ent_coef_tensor
        ent_coef = th.exp(self.log_ent_coef.detach())
        assert isinstance(self.target_entropy, float)
        ent_coef_loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach()).mean()
        ent_coef_losses.append(ent_coef_loss.item())
        self.ent_coef_optimizer.zero_grad()
        ent_coef_loss.backward()
        self.ent_coef_optimizer.step()
        return ent_coef

    def sf_target(self, data: PhiReplayBufferSamples, ent_coef: th.Tensor) -> th.Tensor:
        """
        TD target of ψ (DESIGN §4): ``a' ~ π(s')``, per sample the target head with the smallest
        ψ'ᵀw̄ (clipped double Q), ``y = [φ + γ(1-done)ψ'_{1..d}, γ(1-done)(ψ'_{d+1} - α log π(a'|s'))]``,
        so that ``yᵀw̄`` is SAC's soft TD target.

        :param data: A replay sample.
        :param ent_coef: The entropy coefficient α.
        :return: y, shape (batch, feature_dim + 1).
        """
        with th.no_grad():
            next_actions, next_log_prob = self.actor.action_log_prob(data.next_observations)
            chi_target = self.critic_target.represent(self._actor_layers)
            next_psi = self.critic_target(
                data.next_observations, next_actions, chi_target
            )  # (batch, n_critics, d+1)
            head = th.argmin(next_psi @ self._task_bar, dim=1)  # (batch,)
            next_psi = next_psi[th.arange(next_psi.shape[0], device=next_psi.device), head]  # (batch, d+1)
            discount = self.gamma * (1.0 - data.dones)  # (batch, 1)
            entropy_part = next_psi[:, -1:] - ent_coef * next_log_prob.reshape(-1, 1)
            return th.cat([data.phis + discount * next_psi[:, :-1], discount * entropy_part], dim=1)

    def sf_critic_loss(self, psi: th.Tensor, target: th.Tensor) -> th.Tensor:
        """
        The critic loss selected by ``sf_loss``, summed over heads (as SAC's critic loss).

        :param psi: ψ of the sampled pairs, shape (batch, n_critics, d+1).
        :param target: y, shape (batch, d+1).
        :return: The scalar loss.
        """
        loss = th.zeros((), device=psi.device)
        if self.sf_loss in ("vector", "both"):
            # Mean over the batch, summed over heads and components: one TD problem per component.
            loss = loss + 0.5 * (psi - target.unsqueeze(1)).pow(2).mean(dim=0).sum()
        if self.sf_loss in ("scalar", "both"):
            q, y = (
                psi @ self._task_bar,
                (target @ self._task_bar).unsqueeze(1),
            )  # (batch, n_critics), (batch, 1)
            loss = loss + 0.5 * (q - y).pow(2).mean(dim=0).sum()
        return loss

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)

        ent_coef_losses: list[float] = []
        ent_coefs: list[float] = []
        actor_losses: list[float] = []
        critic_losses: list[float] = []
        for gradient_step in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            assert isinstance(data, PhiReplayBufferSamples)
            if self.use_sde:
                self.actor.reset_noise()
            actions_pi, log_prob = self.actor.action_log_prob(data.observations)
            log_prob = log_prob.reshape(-1, 1)
            ent_coef = self._entropy_coef(log_prob, ent_coef_losses)
            ent_coefs.append(ent_coef.item())

            # Critic and policy encoder (eq. 10): the encoder learns end to end through the critic loss.
            target = self.sf_target(data, ent_coef)
            chi = self.critic.represent(self._actor_layers)
            psi = self.critic(data.observations, data.actions, chi)
            critic_loss = self.sf_critic_loss(psi, target)
            critic_losses.append(critic_loss.item())
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()

            # Actor (eq. 8) with the updated ψ heads. χπ is this step's representation as a constant
            # (computed before the encoder's step), or, with actor_chi_grad, recomputed so that the
            # actor's gradient also flows through its own representation.
            if self.actor_chi_grad:
                chi = self.critic.represent(self._actor_layers, detach_actor=False)
            elif chi is not None:
                chi = chi.detach()
            q_pi = self.critic(data.observations, actions_pi, chi) @ self._task_bar  # (batch, n_critics)
            min_q_pi, _ = th.min(q_pi, dim=1, keepdim=True)
            actor_loss = (ent_coef * log_prob - min_q_pi).mean()
            actor_losses.append(actor_loss.item())
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()

            if gradient_step % self.target_update_interval == 0:
                # The target critic holds the target encoder, so this is also θp⁻ ← τθp + (1-τ)θp⁻.
                polyak_update(self._critic_params, self._critic_target_params, self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)

        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/ent_coef", np.mean(ent_coefs))
        self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))
        if ent_coef_losses:
            self.logger.record("train/ent_coef_loss", np.mean(ent_coef_losses))

    def learn(
        self: SelfCPeSFASAC,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "CPeSFASAC",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfCPeSFASAC:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    # --- diagnostics ----------------------------------------------------------------------------

    def successor_features(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """
        ψ of the current policy at state-action pairs.

        :param obs: Observations, shape (n, *obs_shape) (or one observation).
        :param actions: Actions in the env's units, shape (n, action_dim) (or one action).
        :return: ψ, shape (n, n_critics, feature_dim + 1); the last component is the entropy part.
        """
        obs_tensor, _ = self.policy.obs_to_tensor(obs)
        assert isinstance(self.action_space, spaces.Box)
        action_dim = int(np.prod(self.action_space.shape))
        acts = np.asarray(actions, dtype=np.float32)
        n_obs = len(obs_tensor)
        if acts.size != n_obs * action_dim:
            raise ValueError(
                f"Got {acts.size} action values for {n_obs} observations; expected shape (n, {action_dim})."
            )
        scaled = self.policy.scale_action(acts.reshape(-1, action_dim))
        with th.no_grad():
            chi = self.critic.represent(self._actor_layers)
            psi = self.critic(obs_tensor, th.as_tensor(scaled, device=self.device), chi)
        return psi.cpu().numpy()

    def q_values(self, obs: np.ndarray, actions: np.ndarray, w: object | None = None) -> np.ndarray:
        """
        Soft Q-values ψᵀ[w, 1] of every critic head.

        :param obs: Observations, shape (n, *obs_shape).
        :param actions: Actions in the env's units, shape (n, action_dim).
        :param w: Task weights (default: the current task).
        :return: Q, shape (n, n_critics).
        """
        weights = self.task if w is None else validate_task(w, self.feature_dim)
        return self.successor_features(obs, actions) @ np.append(weights, 1.0)
