"""Policies of CPeSFA-Discrete: a categorical actor and an SF critic ψ(s, χπ) for all actions."""

from __future__ import annotations

from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import CategoricalDistribution
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from stable_baselines3.common.type_aliases import PyTorchObs
from torch import nn
from torch.nn import functional as F

from sb3_cpesfa.cpesfa_sac.policies import CPeSFAPolicy, SFCritic

#: Arguments SB3's SAC policy gives its (Gaussian) actor that a categorical actor has no use for.
_GAUSSIAN_ACTOR_KWARGS = ("use_sde", "log_std_init", "use_expln", "clip_mean")


class DiscreteActor(BasePolicy):
    """
    Categorical actor of discrete SAC (Christodoulou 2019): an MLP over the state's features giving the
    logits of ``π(·|s)``. Its linear layers (hidden layers, then the logits head) are what OPR encodes.

    :param observation_space: Observation space.
    :param action_space: A ``Discrete`` action space.
    :param net_arch: Hidden layer sizes.
    :param features_extractor: Network turning observations into features.
    :param features_dim: Size of the extractor's output.
    :param activation_fn: Activation of the hidden layers.
    :param normalize_images: Whether to divide images by 255.
    """

    action_space: spaces.Discrete

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        net_arch: list[int],
        features_extractor: nn.Module,
        features_dim: int,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            features_extractor=features_extractor,
            normalize_images=normalize_images,
        )
        self.net_arch = net_arch
        self.features_dim = features_dim
        self.activation_fn = activation_fn
        self.latent_pi = nn.Sequential(*create_mlp(features_dim, -1, net_arch, activation_fn))
        self.action_dist = CategoricalDistribution(int(action_space.n))
        self.logits = self.action_dist.proba_distribution_net(net_arch[-1] if net_arch else features_dim)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            net_arch=self.net_arch,
            features_dim=self.features_dim,
            activation_fn=self.activation_fn,
            features_extractor=self.features_extractor,
        )
        return data

    def action_logits(self, obs: PyTorchObs) -> th.Tensor:
        """
        :param obs: Observations, batch first.
        :return: The logits of ``π(·|s)``, shape (batch, n_actions).
        """
        return self.logits(self.latent_pi(self.extract_features(obs, self.features_extractor)))

    def action_probs(self, obs: PyTorchObs) -> tuple[th.Tensor, th.Tensor]:
        """
        :param obs: Observations, batch first.
        :return: ``π(·|s)`` and ``log π(·|s)``, both shape (batch, n_actions).
        """
        log_probs = F.log_softmax(self.action_logits(obs), dim=1)
        return log_probs.exp(), log_probs

    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        """
        :param obs: Observations, batch first.
        :param deterministic: Take the most likely action instead of sampling.
        :return: Action indices, shape (batch,).
        """
        return self.action_dist.actions_from_params(self.action_logits(obs), deterministic=deterministic)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self(observation, deterministic)


class DiscreteSFCritic(SFCritic):
    """
    :class:`~sb3_cpesfa.cpesfa_sac.policies.SFCritic` for discrete actions (paper §5, CPeSFA-Discrete):
    each head maps ``[features(s), χπ]`` to ψ(s, a, χπ) ∈ R^(d+1) for every action a at once, an
    ``n_actions x (d + 1)`` output; the last component is again the discounted entropy bonus, so
    Q(s, a) = ψ(s, a, χπ)ᵀ[w, 1]. Arguments as :class:`~sb3_cpesfa.cpesfa_sac.policies.SFCritic`.
    """

    action_space: spaces.Discrete

    def _head_sizes(self, features_dim: int, chi_dim: int) -> tuple[int, int]:
        return features_dim + chi_dim, int(self.action_space.n) * (self.phi_dim + 1)

    def all_actions(self, obs: PyTorchObs, chi: th.Tensor | None) -> th.Tensor:
        """
        Successor features of every action under the policy represented by ``chi``.

        :param obs: Observations, batch first.
        :param chi: χπ from :meth:`represent` (``None`` without a policy representation).
        :return: ψ, shape (batch, n_critics, n_actions, phi_dim + 1).
        """
        return self._heads(obs, None, chi).unflatten(-1, (-1, self.phi_dim + 1))  # (-1: n_actions)

    def forward(self, obs: PyTorchObs, actions: th.Tensor, chi: th.Tensor | None) -> th.Tensor:
        """
        Successor features of state-action pairs.

        :param obs: Observations, batch first.
        :param actions: Action indices, shape (batch, 1) or (batch,).
        :param chi: χπ from :meth:`represent`.
        :return: ψ, shape (batch, n_critics, phi_dim + 1).
        """
        psi = self.all_actions(obs, chi)  # (batch, n_critics, n_actions, d+1)
        index = actions.long().reshape(-1, 1, 1, 1).expand(-1, psi.shape[1], 1, psi.shape[3])
        return psi.gather(2, index).squeeze(2)


class CPeSFADiscretePolicy(CPeSFAPolicy):
    """
    CPeSFA-Discrete policy: a :class:`DiscreteActor` and a :class:`DiscreteSFCritic` whose OPR encoder
    reads that actor's linear layers (the hidden layers and the logits head). Arguments, defaults
    (paper Table 2) and saving as :class:`~sb3_cpesfa.cpesfa_sac.policies.CPeSFAPolicy`; the Gaussian
    actor's options (``use_sde``, ``log_std_init``, ...) are accepted and ignored.
    """

    actor: DiscreteActor  # type: ignore[assignment]
    critic: DiscreteSFCritic
    critic_target: DiscreteSFCritic
    critic_class = DiscreteSFCritic

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> DiscreteActor:  # type: ignore[override]
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        for key in _GAUSSIAN_ACTOR_KWARGS:
            actor_kwargs.pop(key, None)
        return DiscreteActor(**actor_kwargs).to(self.device)


MlpPolicy = CPeSFADiscretePolicy

__all__ = ["CPeSFADiscretePolicy", "DiscreteActor", "DiscreteSFCritic", "MlpPolicy"]


def taken_actions_psi(psi_all: th.Tensor, actions: th.Tensor) -> th.Tensor:
    """
    ψ of the taken actions from ψ of every action, under P policies at once.

    :param psi_all: Shape (P, batch, n_critics, n_actions, d+1) (:meth:`DiscreteSFCritic.all_actions`
        with P policies' χ).
    :param actions: The taken action indices, shape (batch, 1) or (batch,).
    :return: Shape (P, batch, n_critics, d+1).
    """
    index = actions.long().reshape(1, -1, 1, 1, 1)
    expanded = index.expand(len(psi_all), -1, psi_all.shape[2], 1, psi_all.shape[4])
    return psi_all.gather(3, expanded).squeeze(3)
