"""Policies of CPeSFA-SAC: SB3's SAC actor and a successor-feature critic ψ(s, a, χπ)."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BaseModel
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.sac.policies import Actor, SACPolicy
from torch import nn
from torch.nn import functional as F

from sb3_cpesfa.common.encoders import OPREncoder, linear_layers
from sb3_cpesfa.common.onednn import check_onednn_products, mlp
from sb3_cpesfa.common.speed import fast_optimizer_kwargs, set_train_mode, squashed_gaussian_action

#: Paper Table 2: actor MLP([64, 64]), CPeSFA network MLP([256, 256]).
DEFAULT_NET_ARCH: dict[str, list[int]] = {"pi": [64, 64], "qf": [256, 256]}
#: Paper Table 2: OPR encoder MLP([32, 32]).
DEFAULT_ENCODER_ARCH: list[int] = [32, 32]


class SFCritic(BaseModel):
    """
    Successor-feature critic (paper §4.2, eq. 7): ``n_critics`` heads, each an MLP over
    ``[features(s), a, χπ]`` giving ψ ∈ R^(d+1). The last component carries the discounted entropy
    bonus, so with w̄ = [w, 1] the soft Q-value is ``ψᵀw̄``. The policy encoder that computes χπ from
    the actor's parameters is part of the critic: it is trained by the critic loss and its polyak
    average lives in the target critic (paper eq. 9).

    :param observation_space: Observation space.
    :param action_space: Action space.
    :param net_arch: Hidden sizes of each ψ head.
    :param features_extractor: Network turning observations into features.
    :param features_dim: Size of the extractor's output.
    :param phi_dim: Number d of successor features (the task dimension).
    :param encoder: The policy encoder, or ``None`` for no policy representation (SF-SAC).
    :param activation_fn: Activation of the heads.
    :param normalize_images: Whether to divide images by 255.
    :param n_critics: Number of ψ heads (clipped double Q).
    :param share_features_extractor: Whether the extractor is shared with the actor.
    :param onednn_products: Compute the heads' hidden-to-hidden products on the CPU with oneDNN's
        float32 kernel (see :mod:`sb3_cpesfa.common.onednn`): ``None`` (the default) in the
        compiled step only, ``True`` eagerly too; it changes float rounding.
    """

    features_extractor: BaseFeaturesExtractor

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        net_arch: list[int],
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        phi_dim: int,
        encoder: OPREncoder | None,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
        n_critics: int = 2,
        share_features_extractor: bool = True,
        onednn_products: bool | None = None,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            features_extractor=features_extractor,
            normalize_images=normalize_images,
        )
        self.onednn_products = check_onednn_products(onednn_products)
        self.phi_dim = phi_dim
        self.encoder = encoder
        self.n_critics = n_critics
        self.share_features_extractor = share_features_extractor
        chi_dim = 0 if encoder is None else encoder.repr_dim
        in_dim, out_dim = self._head_sizes(features_dim, chi_dim)
        # Each head's first layer is split in two, W[x, χ] + b = W_x x + (W_χ χ + b): χ is the same for
        # every sample of a batch, so its part is one matrix-vector product per head that joins the
        # bias, instead of χ being repeated over the batch. Initialised as one nn.Linear(in_dim, ·).
        self.psi_networks = nn.ModuleList(
            nn.Sequential(*create_mlp(in_dim - chi_dim, out_dim, net_arch, activation_fn))
            for _ in range(n_critics)
        )
        width = net_arch[0] if net_arch else out_dim
        self.chi_layers = nn.ModuleList(
            nn.Linear(chi_dim, width, bias=False) for _ in range(n_critics if chi_dim else 0)
        )
        bound = 1.0 / math.sqrt(in_dim)  # nn.Linear's initialisation, with the whole fan-in
        with th.no_grad():
            for param in self._first_layer_parameters():
                param.uniform_(-bound, bound)

    def _first_layer_parameters(self) -> list[nn.Parameter]:
        """The parameters of every head's first layer, χ's part included."""
        firsts = [next(iter(psi.children())) for psi in self.psi_networks]
        return [p for layer in [*firsts, *self.chi_layers] for p in layer.parameters()]

    def _head_sizes(self, features_dim: int, chi_dim: int) -> tuple[int, int]:
        """Input and output sizes of each ψ head: ``[features(s), a, χ] -> d + 1``."""
        return features_dim + get_action_dim(self.action_space) + chi_dim, self.phi_dim + 1

    def represent(
        self, actor_layers: list[nn.Linear], detach_actor: bool = True, rows: th.Tensor | None = None
    ) -> th.Tensor | None:
        """
        χπ of an actor through this critic's encoder.

        :param actor_layers: The actor's linear layers (:func:`~sb3_cpesfa.common.encoders.linear_layers`).
        :param detach_actor: Stop gradients into the actor's parameters.
        :param rows: The actor's rows from :meth:`actor_rows`, when already built (the critic and its
            target encode the same actor in a gradient step); they are used as given.
        :return: χπ, shape (repr_dim,), or ``None`` without a policy representation.
        """
        if self.encoder is None:
            return None
        if rows is not None:
            return self.encoder.encode(rows)
        return self.encoder(actor_layers, detach=detach_actor)

    def actor_rows(self, actor_layers: list[nn.Linear]) -> th.Tensor | None:
        """
        The encoder's input for an actor, without gradient into it (see :meth:`OPREncoder.actor_rows`),
        or ``None`` without a policy representation.

        :param actor_layers: The actor's linear layers.
        """
        if self.encoder is None:
            return None
        with th.no_grad():  # built as a constant: no autograd graph to record
            return self.encoder.actor_rows(actor_layers)

    def _heads(self, obs: PyTorchObs, actions: th.Tensor | None, chi: th.Tensor | None) -> th.Tensor:
        """
        Every ψ head on ``[features(s), a, χ]`` (the parts that are given).

        :return: The heads' outputs, shape (batch, n_critics, out_dim) (see :meth:`_head_sizes`).
        """
        # Learn the features extractor through the critic loss only, as SB3's ContinuousCritic.
        with th.set_grad_enabled(not self.share_features_extractor):
            features = self.extract_features(obs, self.features_extractor)
        if actions is not None and actions.dim() == 3:  # one action batch per policy: (P, batch, ·)
            features = features.expand(len(actions), *features.shape)
        x = features if actions is None else th.cat([features, actions], dim=-1)
        outputs = []
        for k, psi in enumerate(self.psi_networks):
            first, *rest = psi.children()
            assert isinstance(first, nn.Linear)  # create_mlp starts every head with one
            if chi is None:
                h = first(x)
            else:
                chi_layer = self.chi_layers[k]
                assert isinstance(chi_layer, nn.Linear)
                if chi.dim() == 1:
                    bias = th.addmv(first.bias, chi_layer.weight, chi)  # W_χ χ + b
                    h = F.linear(x, first.weight, bias)
                else:  # several policies: (P, width) biases over the shared or per-policy batch
                    bias = th.addmm(first.bias, chi, chi_layer.weight.t())
                    h = F.linear(x, first.weight)
                    h = (h if h.dim() == 3 else h.unsqueeze(0)) + bias.unsqueeze(1)
            outputs.append(mlp(rest, h, self.onednn_products))
        return th.stack(outputs, dim=-2)

    def forward(self, obs: PyTorchObs, actions: th.Tensor, chi: th.Tensor | None) -> th.Tensor:
        """
        Successor features of state-action pairs under the policy represented by ``chi``.

        :param obs: Observations, batch first.
        :param actions: Actions scaled to [-1, 1], shape (batch, action_dim).
        :param chi: χπ from :meth:`represent` (``None`` without a policy representation), or the χ of
            P policies, shape (P, repr_dim), to evaluate all of them at once.
        :return: ψ, shape (batch, n_critics, phi_dim + 1); with P policies (P, batch, n_critics,
            phi_dim + 1). ``actions`` may then also be one batch per policy, shape (P, batch, action_dim).
        """
        return self._heads(obs, actions, chi)


class CPeSFAPolicy(SACPolicy):
    """
    CPeSFA-SAC policy (paper Figure 1): SB3's SAC :class:`~stable_baselines3.sac.policies.Actor`,
    unchanged, and an :class:`SFCritic` whose OPR encoder reads that actor's parameters.

    :param observation_space: Observation space.
    :param action_space: Action space.
    :param lr_schedule: Learning-rate schedule.
    :param phi_dim: Number d of successor features.
    :param net_arch: Actor and critic sizes, ``dict(pi=[...], qf=[...])`` or one list for both
        (default: paper Table 2).
    :param repr_dim: Size of χπ (paper Table 2: Reacher 16, Point Maze 32, Grid World 48);
        0 removes the policy representation (the ``sf_sac`` ablation).
    :param encoder_arch: Hidden sizes of each actor layer's OPR encoder (default: paper Table 2).
    :param onednn_products: Compute the critic's hidden-to-hidden products on the CPU with oneDNN's
        float32 kernel: faster where PyTorch's default CPU GEMM is slow for these sizes, the same
        arithmetic in another summation order (``None``, the default: in the compiled step only; see
        :mod:`sb3_cpesfa.common.onednn`).
    :param kwargs: Passed to :class:`~stable_baselines3.sac.policies.SACPolicy` (``n_critics``,
        ``activation_fn``, ``share_features_extractor``, ...). ``optimizer_kwargs`` gets
        ``fused=True`` unless it chooses an implementation (see
        :func:`~sb3_cpesfa.common.speed.fast_optimizer_kwargs`).
    """

    critic: SFCritic  # type: ignore[assignment]
    critic_target: SFCritic  # type: ignore[assignment]
    #: The critic built by :meth:`make_critic`.
    critic_class: ClassVar[type[SFCritic]] = SFCritic

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        phi_dim: int,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        repr_dim: int = 16,
        encoder_arch: list[int] | None = None,
        onednn_products: bool | None = None,
        **kwargs: Any,
    ) -> None:
        self.onednn_products = check_onednn_products(onednn_products)
        if not isinstance(repr_dim, int) or repr_dim < 0:
            raise ValueError(f"repr_dim must be an int >= 0 (0: no policy representation), got {repr_dim!r}.")
        self.phi_dim = phi_dim
        self.repr_dim = repr_dim
        self.encoder_arch = list(DEFAULT_ENCODER_ARCH if encoder_arch is None else encoder_arch)
        optimizer_class = kwargs.get("optimizer_class", th.optim.Adam)
        kwargs["optimizer_kwargs"] = fast_optimizer_kwargs(optimizer_class, kwargs.get("optimizer_kwargs"))
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=DEFAULT_NET_ARCH if net_arch is None else net_arch,
            **kwargs,
        )

    def set_training_mode(self, mode: bool) -> None:
        """
        SAC's switch of the actor and the critic (not the target) to training or evaluation mode,
        through the exact shortcut :func:`~sb3_cpesfa.common.speed.set_train_mode`.

        :param mode: ``True`` for training mode, ``False`` for evaluation mode.
        """
        set_train_mode(self.actor, mode)
        set_train_mode(self.critic, mode)
        self.training = mode

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        """The actor's action, as SB3's SAC policy computes it
        (:func:`~sb3_cpesfa.common.speed.squashed_gaussian_action`: the same actions, faster)."""
        actions = squashed_gaussian_action(self.actor, observation, deterministic)  # type: ignore[arg-type]
        return super()._predict(observation, deterministic) if actions is None else actions

    def make_encoder(self) -> OPREncoder | None:
        """The OPR encoder for this policy's actor, or ``None`` when ``repr_dim == 0``."""
        if self.repr_dim == 0:
            return None
        shapes = [(layer.out_features, layer.in_features) for layer in linear_layers(self.actor)]
        return OPREncoder(shapes, self.repr_dim, self.encoder_arch, self.activation_fn)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> SFCritic:  # type: ignore[override]
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        critic = self.critic_class(
            **critic_kwargs,
            phi_dim=self.phi_dim,
            encoder=self.make_encoder(),
            onednn_products=self.onednn_products,
        )
        return critic.to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            phi_dim=self.phi_dim,
            repr_dim=self.repr_dim,
            encoder_arch=self.encoder_arch,
            onednn_products=self.onednn_products,
            share_features_extractor=self.share_features_extractor,
        )
        return data


MlpPolicy = CPeSFAPolicy

__all__ = ["Actor", "CPeSFAPolicy", "MlpPolicy", "SFCritic"]
