"""The ``sac_relabel`` baseline: SB3's SAC on the φ replay buffer, rewards relabelled for the current task."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import gymnasium as gym
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import GymEnv
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from sb3_cpesfa.common.buffers import PhiReplayBuffer, n_step_buffer_set_up, phi_buffer_setup
from sb3_cpesfa.common.sf_model import SFModel
from sb3_cpesfa.common.signatures import check_keywords
from sb3_cpesfa.common.task_models import env_phi_dim
from sb3_cpesfa.common.value_ranges import SAC_CHECKS, Check, check_value_ranges


class SACRelabel(SFModel, SAC):
    """
    SB3's SAC whose replay buffer is a :class:`~sb3_cpesfa.common.buffers.PhiReplayBuffer`: it stores
    φ(s, a, s') instead of rewards and samples r = φᵀw for the model's task, so that after a task
    switch the old transitions are valued for the new task. As the package's other algorithms it has
    ``model.task`` (the env's task at first, or ``task``) and :meth:`set_task`, which switches the
    buffer and every training env together; switch tasks through it (or
    :func:`~sb3_cpesfa.common.task_models.apply_task`, or a
    :class:`~sb3_cpesfa.common.callbacks.TaskScheduleCallback`), not through the envs alone. The
    buffer's ``phi_dim`` is read from the env; with ``n_steps > 1`` the buffer is the n-step
    :class:`~sb3_cpesfa.common.buffers.NStepPhiReplayBuffer` (φ summed over SB3's n-step window).

    :param policy: The policy, as SAC's.
    :param env: An SF task env (its ``phi_dim`` sizes the buffer), its id, or ``None`` (loading).
    :param task: First task weights (default: the env's current task).
    :param replay_buffer_class: A :class:`~sb3_cpesfa.common.buffers.PhiReplayBuffer` subclass
        (default: that class).
    :param replay_buffer_kwargs: Extra buffer arguments (``phi_dim`` is filled in from the env).
    :param kwargs: Passed to :class:`stable_baselines3.SAC`.
    :raises TypeError: if ``replay_buffer_class`` is not a φ buffer.
    """

    hyperparameter_checks: ClassVar[Mapping[str, Check]] = SAC_CHECKS

    def __init__(
        self,
        policy: Any,
        env: GymEnv | str | None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        task: object | None = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        check_keywords(type(self), kwargs)
        self._initial_task = task  # before SB3's constructor, which sets the model up
        buffer_class = PhiReplayBuffer if replay_buffer_class is None else replay_buffer_class
        if not (isinstance(buffer_class, type) and issubclass(buffer_class, PhiReplayBuffer)):
            raise TypeError(
                f"SACRelabel needs a PhiReplayBuffer subclass as replay_buffer_class, got {buffer_class!r}; "
                "leave it out for the default."
            )
        buffer_kwargs = dict(replay_buffer_kwargs or {})
        if env is not None and "phi_dim" not in buffer_kwargs:
            env = gym.make(env) if isinstance(env, str) else env
            made = env
            vec = made if isinstance(made, VecEnv) else DummyVecEnv([lambda: made])
            buffer_kwargs["phi_dim"] = env_phi_dim(vec)
        if kwargs.get("policy_kwargs") is not None:  # SB3's SAC writes use_sde into the dict it gets
            kwargs["policy_kwargs"] = dict(kwargs["policy_kwargs"])
        super().__init__(
            policy,
            env,  # type: ignore[arg-type]  # None when SB3 loads a model
            replay_buffer_class=buffer_class,
            replay_buffer_kwargs=buffer_kwargs,
            _init_setup_model=_init_setup_model,
            **kwargs,
        )

    def _setup_model(self) -> None:
        if self.env is None and not hasattr(self, "observation_space"):  # built without env, not loaded
            raise ValueError("SACRelabel needs an SF task env to build its model: give one (env=...).")
        self._rename_saved_names()
        check_value_ranges(self)
        # Here, not in __init__: SB3's load calls _setup_model again on the saved n_steps and buffer.
        self.replay_buffer_class, self.replay_buffer_kwargs = phi_buffer_setup(
            self.replay_buffer_class, dict(self.replay_buffer_kwargs), self.n_steps, self.gamma
        )
        with n_step_buffer_set_up():
            SAC._setup_model(self)  # SB3's, not SFModel's: the policy is SAC's (no phi_dim)
        if not hasattr(self, "phi_dim") and "phi_dim" in self.replay_buffer_kwargs:
            self.phi_dim = int(self.replay_buffer_kwargs["phi_dim"])  # a zip saved before `task`
        self._setup_phi_dim()
        initial_task, self._initial_task = self._initial_task, None
        if initial_task is not None or getattr(self, "task", None) is not None or self.env is not None:
            self._setup_task(initial_task)  # (a zip saved before `task`, loaded without env: none yet)
        self._record_algorithm_class()
