"""Policies of SF-DQN: one successor-feature network ``ψ_i(s) ∈ R^(|A| x d)`` per task, acting by GPI."""

from __future__ import annotations

import copy
from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from sb3_cpesfa.common.onednn import mlp
from sb3_cpesfa.common.value_based import SFValuePolicy, TaskQNetwork


class GPISFNetwork(TaskQNetwork):
    """
    The successor features of several policies (Barreto et al. 2017, "Successor Features for Transfer
    in Reinforcement Learning"): head i, an MLP over the state's features, gives ``ψ_i(s, ·) ∈ R^(|A| x d)``
    of the policy learnt for the i-th task. Q-values are GPI's ``max_i ψ_i(s, a)ᵀw`` (see
    :class:`~sb3_cpesfa.common.value_based.TaskQNetwork`). The features extractor is shared by the heads.

    :param observation_space: Observation space.
    :param action_space: A ``Discrete`` action space.
    :param features_extractor: Network turning observations into features.
    :param features_dim: Size of the extractor's output.
    :param phi_dim: Number d of successor features.
    :param n_heads: Number of ψ heads to build.
    :param net_arch: Hidden sizes of each head.
    :param activation_fn: Activation of the hidden layers.
    :param normalize_images: Whether to divide images by 255.
    :param onednn_products: Hidden-to-hidden products through oneDNN (see :class:`TaskQNetwork`).
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        phi_dim: int,
        n_heads: int = 1,
        net_arch: list[int] | None = None,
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
        if not isinstance(n_heads, int) or n_heads < 1:
            raise ValueError(f"n_heads must be a positive int, got {n_heads!r}.")
        out_dim = self.n_actions * phi_dim
        self.heads = nn.ModuleList(
            nn.Sequential(*create_mlp(features_dim, out_dim, self.net_arch, activation_fn))
            for _ in range(n_heads)
        )

    @property
    def n_heads(self) -> int:
        """Number of ψ heads."""
        return len(self.heads)

    def add_head(self, source: int) -> nn.Module:
        """
        Append a copy of head ``source``.

        :param source: Index of the head to copy.
        :return: The new head.
        """
        head = copy.deepcopy(self.heads[source])
        self.heads.append(head)
        return head

    def psi_head(self, obs: PyTorchObs, index: int) -> th.Tensor:
        """
        :param obs: Observations, batch first.
        :param index: The head.
        :return: ψ_index of every action, shape (batch, n_actions, phi_dim).
        """
        features = self.extract_features(obs, self.features_extractor)
        return mlp(self.heads[index], features, self.onednn_products).unflatten(
            -1, (self.n_actions, self.phi_dim)
        )

    def psi_all(self, obs: PyTorchObs) -> th.Tensor:
        features = self.extract_features(obs, self.features_extractor)
        psi = th.stack(
            [mlp(head, features, self.onednn_products) for head in self.heads], dim=1
        )  # (batch, n_heads, |A| * d)
        return psi.unflatten(-1, (self.n_actions, self.phi_dim))

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(n_heads=self.n_heads)
        return data


class SFDQNPolicy(SFValuePolicy):
    """
    SF-DQN policy: a :class:`GPISFNetwork` and its target, acting greedily by GPI for the current task.
    The optimizer has one parameter group per head, so heads can be added (:meth:`add_head`) and a
    saved optimizer state fits the rebuilt policy.

    :param observation_space: Observation space.
    :param action_space: A ``Discrete`` action space.
    :param lr_schedule: Learning-rate schedule.
    :param phi_dim: Number d of successor features.
    :param n_heads: Number of ψ heads (set by :class:`~sb3_cpesfa.sfdqn.SFDQN`: one per task seen).
    :param net_arch: Hidden sizes of each head (default: paper Table 4, [256, 256]).
    :param kwargs: Passed to :class:`~stable_baselines3.dqn.policies.DQNPolicy`.
    """

    network_class = GPISFNetwork
    q_net: GPISFNetwork
    q_net_target: GPISFNetwork

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        lr_schedule: Schedule,
        phi_dim: int,
        n_heads: int = 1,
        net_arch: list[int] | None = None,
        **kwargs: Any,
    ) -> None:
        self.n_heads = n_heads
        super().__init__(observation_space, action_space, lr_schedule, phi_dim, net_arch, **kwargs)

    def _network_kwargs(self) -> dict[str, Any]:
        return {**super()._network_kwargs(), "n_heads": self.n_heads}

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)
        # One parameter group per head (the shared features extractor goes with the first).
        shared = list(self.q_net.features_extractor.parameters())
        groups = [{"params": shared + list(self.q_net.heads[0].parameters())}]
        groups += [{"params": list(head.parameters())} for head in self.q_net.heads[1:]]
        self.optimizer = self.optimizer_class(groups, lr=lr_schedule(1), **self.optimizer_kwargs)  # type: ignore[call-arg]

    def add_head(self, source: int) -> int:
        """
        Append a ψ head copied from head ``source`` to the network and to its target, and give it to
        the optimizer.

        :param source: Index of the head to copy.
        :return: Index of the new head.
        """
        head = self.q_net.add_head(source)
        self.q_net_target.heads.append(copy.deepcopy(head))
        self.optimizer.add_param_group({"params": list(head.parameters())})
        self.n_heads = self.q_net.n_heads
        return self.n_heads - 1


MlpPolicy = SFDQNPolicy

__all__ = ["GPISFNetwork", "MlpPolicy", "SFDQNPolicy"]
