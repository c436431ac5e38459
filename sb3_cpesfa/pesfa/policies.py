"""Policies of PeSFA: ψ(s, ·, χπ) with a surface policy representation χπ of state-action pairs."""

from __future__ import annotations

from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn
from torch.nn import functional as F

from sb3_cpesfa.common.onednn import mlp
from sb3_cpesfa.common.value_based import SFValuePolicy, TaskQNetwork

#: Paper Table 3: SPR encoder MLP([64, 64]) and decoder MLP([128, 128]).
DEFAULT_SPR_ENCODER_ARCH: list[int] = [64, 64]
DEFAULT_SPR_DECODER_ARCH: list[int] = [128, 128]


class PeSFANetwork(TaskQNetwork):
    """
    Policy-extended successor features with a surface policy representation (PeSFA, Li et al. 2022;
    SPR after Tang et al. 2022, "What About Inputting Policy in Value Function"):

    * ψ network: an MLP over ``[features(s), χπ]`` giving ψ(s, a, χπ) ∈ R^d for every action a;
    * SPR encoder: each state-action pair ``[features(s), one_hot(π(s))]`` of the represented policy
      through an MLP to ``repr_dim`` values, mean-pooled over the pairs into χπ;
    * SPR decoder: an MLP over ``[features(s), χπ]`` giving the logits of the represented policy's
      action at s (the auxiliary "policy recovery" task that makes χπ describe the policy).

    The representation of the policy that acts is kept in the buffer ``chi`` (saved with the weights),
    so Q-values ψ(s, a, χ)ᵀw and the greedy action need no state-action pairs.

    :param observation_space: Observation space.
    :param action_space: A ``Discrete`` action space.
    :param features_extractor: Network turning observations into features.
    :param features_dim: Size of the extractor's output.
    :param phi_dim: Number d of successor features.
    :param repr_dim: Size of χπ (paper Table 3: Grid World 32, Reacher 32, Point Maze 24).
    :param net_arch: Hidden sizes of the ψ network.
    :param encoder_arch: Hidden sizes of the SPR encoder.
    :param decoder_arch: Hidden sizes of the SPR decoder.
    :param activation_fn: Activation of the hidden layers.
    :param normalize_images: Whether to divide images by 255.
    :param onednn_products: Hidden-to-hidden products through oneDNN (see :class:`TaskQNetwork`).
    """

    chi: th.Tensor

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        phi_dim: int,
        repr_dim: int = 32,
        net_arch: list[int] | None = None,
        encoder_arch: list[int] | None = None,
        decoder_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
        onednn_products: bool | None = None,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            features_extractor,
            features_dim,
            phi_dim,
            net_arch,
            activation_fn,
            normalize_images,
            onednn_products=onednn_products,
        )
        if not isinstance(repr_dim, int) or repr_dim < 1:
            raise ValueError(f"repr_dim must be a positive int, got {repr_dim!r}.")
        self.repr_dim = repr_dim
        self.encoder_arch = list(DEFAULT_SPR_ENCODER_ARCH if encoder_arch is None else encoder_arch)
        self.decoder_arch = list(DEFAULT_SPR_DECODER_ARCH if decoder_arch is None else decoder_arch)
        n, d, act = self.n_actions, phi_dim, activation_fn
        self.psi_net = nn.Sequential(*create_mlp(features_dim + repr_dim, n * d, self.net_arch, act))
        self.encoder = nn.Sequential(*create_mlp(features_dim + n, repr_dim, self.encoder_arch, act))
        self.decoder = nn.Sequential(*create_mlp(features_dim + repr_dim, n, self.decoder_arch, act))
        self.register_buffer("chi", th.zeros(repr_dim))  # (repr_dim,): the acting policy's χπ

    def _with_chi(self, obs: PyTorchObs, chi: th.Tensor) -> th.Tensor:
        features = self.extract_features(obs, self.features_extractor)
        return th.cat([features, chi.expand(features.shape[0], -1)], dim=1)  # (batch, features + repr)

    def psi(self, obs: PyTorchObs, chi: th.Tensor | None = None) -> th.Tensor:
        """
        :param obs: Observations, batch first.
        :param chi: χπ of the policy to evaluate (default: the acting policy's, ``self.chi``).
        :return: ψ of every action, shape (batch, n_actions, phi_dim).
        """
        x = self._with_chi(obs, self.chi if chi is None else chi)
        return mlp(self.psi_net, x, self.onednn_products).unflatten(-1, (self.n_actions, self.phi_dim))

    def psi_all(self, obs: PyTorchObs) -> th.Tensor:
        return self.psi(obs).unsqueeze(1)  # (batch, 1, |A|, d): one head

    def represent(self, obs: PyTorchObs, actions: th.Tensor) -> th.Tensor:
        """
        SPR: χπ of the policy that takes ``actions`` at ``obs``.

        :param obs: Observations of the pairs, batch first.
        :param actions: The policy's action indices at them, shape (batch,).
        :return: χπ, shape (repr_dim,).
        """
        features = self.extract_features(obs, self.features_extractor)
        pairs = th.cat([features, F.one_hot(actions.long(), self.n_actions).float()], dim=1)
        return self.encoder(pairs).mean(dim=0)

    def decode(self, obs: PyTorchObs, chi: th.Tensor) -> th.Tensor:
        """
        :param obs: Observations, batch first.
        :param chi: χπ.
        :return: Logits of the represented policy's action, shape (batch, n_actions).
        """
        return mlp(self.decoder, self._with_chi(obs, chi), self.onednn_products)

    def set_chi(self, chi: th.Tensor) -> None:
        """
        :param chi: The acting policy's new χπ, shape (repr_dim,).
        """
        self.chi.copy_(chi.detach())

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(repr_dim=self.repr_dim, encoder_arch=self.encoder_arch, decoder_arch=self.decoder_arch)
        return data


class PeSFAPolicy(SFValuePolicy):
    """
    PeSFA policy: a :class:`PeSFANetwork` and its target (which holds the polyak-averaged SPR encoder).

    :param observation_space: Observation space.
    :param action_space: A ``Discrete`` action space.
    :param lr_schedule: Learning-rate schedule.
    :param phi_dim: Number d of successor features.
    :param repr_dim: Size of χπ (paper Table 3: Grid World 32, Reacher 32, Point Maze 24).
    :param net_arch: Hidden sizes of the ψ network (default: paper Table 3, [256, 256]).
    :param encoder_arch: Hidden sizes of the SPR encoder (default: paper Table 3, [64, 64]).
    :param decoder_arch: Hidden sizes of the SPR decoder (default: paper Table 3, [128, 128]).
    :param kwargs: Passed to :class:`~stable_baselines3.dqn.policies.DQNPolicy`.
    """

    network_class = PeSFANetwork
    q_net: PeSFANetwork
    q_net_target: PeSFANetwork

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        lr_schedule: Schedule,
        phi_dim: int,
        repr_dim: int = 32,
        net_arch: list[int] | None = None,
        encoder_arch: list[int] | None = None,
        decoder_arch: list[int] | None = None,
        **kwargs: Any,
    ) -> None:
        self.repr_dim = repr_dim
        self.encoder_arch = list(DEFAULT_SPR_ENCODER_ARCH if encoder_arch is None else encoder_arch)
        self.decoder_arch = list(DEFAULT_SPR_DECODER_ARCH if decoder_arch is None else decoder_arch)
        super().__init__(observation_space, action_space, lr_schedule, phi_dim, net_arch, **kwargs)

    def _network_kwargs(self) -> dict[str, Any]:
        return {
            **super()._network_kwargs(),
            "repr_dim": self.repr_dim,
            "encoder_arch": self.encoder_arch,
            "decoder_arch": self.decoder_arch,
        }


MlpPolicy = PeSFAPolicy

__all__ = ["MlpPolicy", "PeSFANetwork", "PeSFAPolicy"]
