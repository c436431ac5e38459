"""Value-based successor-feature algorithms on SB3's DQN: the pieces SF-DQN and PeSFA share."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import GymEnv, PyTorchObs, Schedule
from stable_baselines3.dqn.policies import DQNPolicy
from torch import nn

from sb3_cpesfa.common.buffers import PhiReplayBuffer, PhiReplayBufferSamples
from sb3_cpesfa.common.discrete_queries import discrete_successor_features
from sb3_cpesfa.common.gradient_step import GradientStep, Params, Steps
from sb3_cpesfa.common.onednn import check_onednn_products
from sb3_cpesfa.common.sf_model import SFModel
from sb3_cpesfa.common.speed import fast_optimizer_kwargs, set_train_mode
from sb3_cpesfa.common.value_ranges import DQN_CHECKS, FLAG, Check

#: Paper Tables 3 and 4: the ψ network is MLP([256, 256]).
DEFAULT_PSI_ARCH: list[int] = [256, 256]


class TaskQNetwork(BasePolicy):
    """
    A successor-feature network in the place of DQN's Q-network: it gives ψ of every head and action
    (:meth:`psi_all`) and holds the task w (a buffer, saved with the weights), so that its Q-values are
    ``max_heads ψᵀw`` — generalised policy improvement (GPI; Barreto et al. 2017) over its heads, plain
    greedy Q for one head. Subclasses build the ψ heads and implement :meth:`psi_all`.

    :param observation_space: Observation space.
    :param action_space: A ``Discrete`` action space.
    :param features_extractor: Network turning observations into features.
    :param features_dim: Size of the extractor's output.
    :param phi_dim: Number d of successor features.
    :param net_arch: Hidden sizes of the ψ network.
    :param activation_fn: Activation of the hidden layers.
    :param normalize_images: Whether to divide images by 255.
    :param onednn_products: Compute the hidden-to-hidden products on the CPU with oneDNN's float32
        kernel (see :mod:`sb3_cpesfa.common.onednn`): ``None`` (the default) in the
        compiled step only, ``True`` eagerly too; it changes float rounding.
    """

    action_space: spaces.Discrete
    task: th.Tensor

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        phi_dim: int,
        net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
        onednn_products: bool | None = None,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            features_extractor=features_extractor,
            normalize_images=normalize_images,
        )
        self.onednn_products = check_onednn_products(onednn_products)
        self.features_dim = features_dim
        self.phi_dim = phi_dim
        self.net_arch = list(DEFAULT_PSI_ARCH if net_arch is None else net_arch)
        self.activation_fn = activation_fn
        self.n_actions = int(action_space.n)
        self.register_buffer("task", th.zeros(phi_dim))  # (d,)

    def set_task(self, w: np.ndarray) -> None:
        """
        :param w: The (validated) task weights, shape (phi_dim,).
        """
        self.task.copy_(th.as_tensor(w, dtype=th.float32, device=self.task.device))

    def psi_all(self, obs: PyTorchObs) -> th.Tensor:
        """
        :param obs: Observations, batch first.
        :return: ψ of every head and action, shape (batch, n_heads, n_actions, phi_dim).
        """
        raise NotImplementedError

    def forward(self, obs: PyTorchObs) -> th.Tensor:
        """
        :param obs: Observations, batch first.
        :return: GPI Q-values ``max_heads ψᵀw``, shape (batch, n_actions).
        """
        return (self.psi_all(obs) @ self.task).max(dim=1).values

    def _predict(self, observation: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        return self(observation).argmax(dim=1).reshape(-1)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            net_arch=self.net_arch,
            features_dim=self.features_dim,
            phi_dim=self.phi_dim,
            activation_fn=self.activation_fn,
            features_extractor=self.features_extractor,
            onednn_products=self.onednn_products,
        )
        return data


class SFValuePolicy(DQNPolicy):
    """
    SB3's :class:`~stable_baselines3.dqn.policies.DQNPolicy` whose Q-network (and its target) is a
    :class:`TaskQNetwork` of class :attr:`network_class`, built with :meth:`_network_kwargs`.

    :param observation_space: Observation space.
    :param action_space: A ``Discrete`` action space.
    :param lr_schedule: Learning-rate schedule.
    :param phi_dim: Number d of successor features.
    :param net_arch: Hidden sizes of the ψ network (default: paper Tables 3-4, [256, 256]).
    :param onednn_products: Compute the network's hidden-to-hidden products on the CPU with oneDNN's float32
        kernel (see :mod:`sb3_cpesfa.common.onednn`): ``None`` (the default) in the
        compiled step only, ``True`` eagerly too; it changes float rounding.
    :param kwargs: Passed to :class:`~stable_baselines3.dqn.policies.DQNPolicy`; ``optimizer_kwargs``
        gets ``fused=True`` unless it chooses an implementation (see
        :func:`~sb3_cpesfa.common.speed.fast_optimizer_kwargs`).
    """

    network_class: ClassVar[type[TaskQNetwork]]
    q_net: TaskQNetwork  # type: ignore[assignment]
    q_net_target: TaskQNetwork  # type: ignore[assignment]

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        lr_schedule: Schedule,
        phi_dim: int,
        net_arch: list[int] | None = None,
        onednn_products: bool | None = None,
        **kwargs: Any,
    ) -> None:
        self.phi_dim = phi_dim
        self.onednn_products = check_onednn_products(onednn_products)
        optimizer_class = kwargs.get("optimizer_class", th.optim.Adam)
        kwargs["optimizer_kwargs"] = fast_optimizer_kwargs(optimizer_class, kwargs.get("optimizer_kwargs"))
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=list(DEFAULT_PSI_ARCH if net_arch is None else net_arch),
            **kwargs,
        )

    def set_training_mode(self, mode: bool) -> None:
        """
        DQN's switch of the Q-network (not the target) to training or evaluation mode, through the
        exact shortcut :func:`~sb3_cpesfa.common.speed.set_train_mode`.

        :param mode: ``True`` for training mode, ``False`` for evaluation mode.
        """
        set_train_mode(self.q_net, mode)
        self.training = mode

    def _network_kwargs(self) -> dict[str, Any]:
        """Constructor arguments of the network beyond DQN's."""
        return {"phi_dim": self.phi_dim, "onednn_products": self.onednn_products}

    def make_q_net(self) -> TaskQNetwork:  # type: ignore[override]
        net_args = self._update_features_extractor(self.net_args, features_extractor=None)
        return self.network_class(**net_args, **self._network_kwargs()).to(self.device)

    def set_task(self, w: np.ndarray) -> None:
        """
        Give the task to the network and its target (for the greedy action).

        :param w: The (validated) task weights, shape (phi_dim,).
        """
        self.q_net.set_task(w)
        self.q_net_target.set_task(w)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(self._network_kwargs())
        return data


class SFValueAlgorithm(SFModel, DQN):
    """
    SB3's :class:`~stable_baselines3.DQN` (ε-greedy exploration, target network, replay) for a
    successor-feature network: the :class:`~sb3_cpesfa.common.buffers.PhiReplayBuffer` gives φ, the
    task reaches the network, and :meth:`train` minimises :meth:`_loss` by :func:`value_step`.

    :param policy: The policy class or alias.
    :param env: An SF task env with a ``Discrete`` action space, or its id.
    :param task: First task weights (default: the env's current task).
    :param exploration_restart: ε restarts at every task switch: it follows DQN's linear schedule
        (``exploration_initial_eps`` to ``exploration_final_eps`` over ``exploration_fraction`` of
        ``learn``'s steps) counted from the task's first step (``task_start_timestep``), so every task
        of a sequence explores as the first one did. The default, as the paper's protocol learns each
        task of the sequence anew (its SF baseline, Barreto et al.'s SFQL, explores ε-greedily in
        every task). ``False``: SB3's DQN, one decay over the whole ``learn`` call, so that after the
        first switches ε stays at its final value.
    :param learning_rate: Learning rate.
    :param batch_size: Minibatch size.
    :param kwargs: Passed to :class:`stable_baselines3.DQN`.
    """

    policy: SFValuePolicy
    q_net: TaskQNetwork  # type: ignore[assignment]
    q_net_target: TaskQNetwork  # type: ignore[assignment]
    replay_buffer: PhiReplayBuffer
    action_space: spaces.Discrete
    action_space_types: ClassVar[tuple[type[spaces.Space], ...]] = (spaces.Discrete,)
    hyperparameter_checks: ClassVar[Mapping[str, Check]] = {**DQN_CHECKS, "exploration_restart": FLAG}
    #: Values of :meth:`_loss` that :meth:`train` also logs under a key of the SF namespace (``sf/``),
    #: by their ``train/`` name.
    sf_log_keys: ClassVar[Mapping[str, str]] = {}

    def __init__(
        self,
        policy: str | type[SFValuePolicy],
        env: GymEnv | str | None,
        task: object | None = None,
        exploration_restart: bool = True,
        learning_rate: float = 1e-3,
        batch_size: int = 128,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        self.exploration_restart = exploration_restart
        super().__init__(
            policy,
            env,  # type: ignore[arg-type]
            learning_rate=learning_rate,
            batch_size=batch_size,
            _init_setup_model=False,
            **self._sb3_kwargs(kwargs),
        )
        self._finish_init(task, _init_setup_model)

    def _on_task_changed(self) -> None:
        self.policy.set_task(self.task)

    def _on_step(self) -> None:
        super()._on_step()  # DQN's target update and its ε, from the progress of the whole learn()
        if self.exploration_restart:
            elapsed = self.num_timesteps - self.task_start_timestep
            self.exploration_rate = self.exploration_schedule(max(0.0, 1.0 - elapsed / self._total_timesteps))
            self.logger.record("rollout/exploration_rate", self.exploration_rate)

    def _psi_all_actions(self, obs: PyTorchObs) -> th.Tensor:
        return self.q_net.psi_all(obs)  # (n, n_heads, |A|, d)

    def successor_features(self, obs: np.ndarray, actions: np.ndarray | None = None) -> np.ndarray:
        """
        ψ of the model at the given states, for all actions or the given ones.

        :param obs: Observations, shape ``(n, *obs_shape)`` (or one observation).
        :param actions: Action indices, shape (n,) (or ``None`` for all actions).
        :return: ψ, shape (n, n_heads, n_actions, d), or (n, n_heads, d) at ``actions``.
        """
        return discrete_successor_features(self, self._psi_all_actions, obs, actions)

    def q_values(
        self, obs: np.ndarray, actions: np.ndarray | None = None, w: object | None = None
    ) -> np.ndarray:
        """
        Q-values ψᵀw of every head.

        :param obs: Observations, shape ``(n, *obs_shape)``.
        :param actions: Action indices, shape (n,), or ``None`` for all actions.
        :param w: Task weights (default: the current task).
        :return: Q, shape (n, n_heads, n_actions), or (n, n_heads) at ``actions``.
        """
        return self.successor_features(obs, actions) @ self._q_weights(w)

    def _create_aliases(self) -> None:
        super()._create_aliases()
        self._losses = LossModule(self.q_net, self._loss)
        name = f"{type(self).__name__}'s gradient step"
        self._step = GradientStep(
            value_step, self._losses, [self.policy.optimizer], self.compiled_step, name, self._describe_key
        )
        self._trained_of: dict[int, Params] = {}

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_losses", "_step", "_trained_of"]

    def _loss(self, data: PhiReplayBufferSamples) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        """
        The training loss of one minibatch.

        :param data: A replay sample.
        :return: The loss and the values to log (``train/<key>``), as tensors.
        """
        raise NotImplementedError

    def _describe_key(self, key: object) -> str:
        """What the program of a key computes (for the log line of its compilation)."""
        return f"({key})"

    def _trained(self) -> tuple[int, Params]:
        """
        The tensors a step trains now (by name in the loss module) and the step's program key; by
        default all of the Q-network's.
        """
        trained = self._trained_of.get(0)
        if trained is None:
            trained = self._trained_of[0] = dict(self._losses.named_parameters())
        return 0, trained

    def _train_step(self, data: PhiReplayBufferSamples) -> dict[str, float]:
        """
        One gradient step on a replay sample (:func:`value_step`, eager or compiled).

        :return: The values to log (``train/<key>``).
        """
        key, trained = self._trained()
        self._step.compiled = self.compiled_step
        values = self._step(key, self, data, trained, trained=trained.values())
        return {name: float(value) for name, value in values.items()}

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        logs: dict[str, list[float]] = {}
        for _ in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            assert isinstance(data, PhiReplayBufferSamples)
            for name, value in self._train_step(data).items():
                logs.setdefault(name, []).append(value)
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        for name, values_of_name in logs.items():
            mean = np.mean(values_of_name)
            self.logger.record(f"train/{name}", mean)
            if name in self.sf_log_keys:
                self.logger.record(self.sf_log_keys[name], mean)


class LossModule(nn.Module):
    """
    A value-based model's loss as a module over its Q-network (shared, not copied), so that a
    compiled step can put the tensors being differentiated in place of the network's parameters.

    :param q_net: The Q-network.
    :param loss: The model's ``_loss`` (it reads the same ``q_net``).
    """

    def __init__(self, q_net: nn.Module, loss: Any) -> None:
        super().__init__()
        self.q_net = q_net
        self._loss = loss

    def forward(self, data: PhiReplayBufferSamples) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        """:return: The model's loss on ``data`` and its values to log."""
        return self._loss(data)


def value_step(
    steps: Steps, model: SFValueAlgorithm, data: PhiReplayBufferSamples, trained: Params
) -> dict[str, th.Tensor]:
    """
    One gradient step of a value-based SF model, eager or compiled: its loss, the gradient clipped to
    ``max_grad_norm`` (as SB3's DQN), an Adam step of the tensors it trains.

    :return: The values to log.
    """
    _, values = steps.minimize(
        model.policy.optimizer, trained, lambda params: steps.call(params, data), model.max_grad_norm
    )
    return values
