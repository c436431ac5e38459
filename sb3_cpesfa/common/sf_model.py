"""The base of every algorithm of the package: an SB3 off-policy algorithm on successor-feature tasks."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from stable_baselines3.common.vec_env import VecEnv

from sb3_cpesfa.common.action_spaces import check_action_space
from sb3_cpesfa.common.buffers import (
    PhiReplayBuffer,
    PhiReplayBufferSamples,
    n_step_buffer_set_up,
    phi_buffer_setup,
)
from sb3_cpesfa.common.gradient_step import refusal, resolve_compile
from sb3_cpesfa.common.saved_class import check_saved_class, class_path
from sb3_cpesfa.common.signatures import check_keywords
from sb3_cpesfa.common.task_models import broadcast_task, env_phi_dim
from sb3_cpesfa.common.utils import warn_renamed
from sb3_cpesfa.common.value_ranges import Check, check_value_ranges
from sb3_cpesfa.tasks import validate_task

SelfSFModel = TypeVar("SelfSFModel", bound="SFModel")


class SFModel:
    """
    What every algorithm of the package adds to its SB3 algorithm (it comes first among the bases):

    * **tasks**: ``model.task``, ``model.phi_dim`` (d, read from the env) and :meth:`set_task`,
      which switches the model, its φ replay buffer and every training env together;
      ``model.task_start_timestep`` is the env step at which the current task began (saved);
    * **the φ replay buffer**: a :class:`~sb3_cpesfa.common.buffers.PhiReplayBuffer` (n-step with
      SB3's ``n_steps`` > 1 where the algorithm supports it), relabelled when loaded;
    * **envs**: an action space of another kind is a ``TypeError`` naming the algorithm to use, a
      ``Box`` without finite bounds and ``Dict``/``Tuple`` observations are refused, an env given by
      ``set_env`` gets the model's task, a reward-normalising ``VecNormalize`` is refused;
    * **loading**: ``load`` refuses a zip saved by another algorithm;
    * **the compiled step**: each ``learn`` decides whether the gradient steps run compiled
      (``compile_update``, :func:`~sb3_cpesfa.common.gradient_step.resolve_compile`), read by the
      step as :attr:`compiled_step`.

    An algorithm's ``__init__`` calls SB3's with ``_init_setup_model=False`` and
    ``**self._sb3_kwargs(kwargs)``, sets its own attributes, then calls :meth:`_finish_init`.
    """

    #: The action space types the algorithm acts in.
    action_space_types: ClassVar[tuple[type[spaces.Space], ...]] = (spaces.Box,)
    #: Whether the algorithm's TD targets take n-step samples (SB3's ``n_steps`` > 1).
    supports_n_steps: ClassVar[bool] = False
    #: What each hyperparameter must be (:mod:`sb3_cpesfa.common.value_ranges`), checked once at set-up.
    hyperparameter_checks: ClassVar[Mapping[str, Check]] = {}

    #: The algorithm's ``compile_update`` option (``False`` where the algorithm has none).
    compile_update: bool | str = False
    #: What ``compile_update="auto"`` chose at the last ``learn``.
    _auto_compiled: bool = False

    phi_dim: int
    task: np.ndarray
    task_start_timestep: int
    env: VecEnv | None
    replay_buffer: Any
    policy_kwargs: dict[str, Any]
    replay_buffer_kwargs: dict[str, Any]
    replay_buffer_class: Any
    gamma: float
    _initial_task: object | None

    # --- construction -------------------------------------------------------------------------------

    def _sb3_kwargs(self, kwargs: dict[str, Any]) -> dict[str, Any]:
        """
        The SB3 constructor's arguments: the caller's, with a ``PhiReplayBuffer`` unless another buffer
        class is given, and a copy of ``policy_kwargs`` (SB3's SAC writes ``use_sde`` into the dict).

        :raises TypeError: for a keyword that neither the algorithm nor SB3's takes.
        """
        check_keywords(type(self), kwargs)
        policy_kwargs = kwargs.get("policy_kwargs")
        copied = {} if policy_kwargs is None else {"policy_kwargs": dict(policy_kwargs)}
        return {"replay_buffer_class": PhiReplayBuffer, **kwargs, **copied}

    def _finish_init(self, task: object | None, init_setup_model: bool) -> None:
        """
        The end of the constructor: remember the first task and set up the model.

        :param task: First task weights (default: the env's current task).
        :param init_setup_model: Whether to build the networks now (SB3's ``_init_setup_model``).
        """
        self._initial_task = task
        if init_setup_model:
            self._setup_model()

    @classmethod
    def _wrap_env(cls, env: GymEnv, verbose: int = 0, monitor_wrapper: bool = True) -> VecEnv:
        vec_env = BaseAlgorithm._wrap_env(env, verbose, monitor_wrapper)
        if isinstance(vec_env.observation_space, (spaces.Dict, spaces.Tuple)):
            raise TypeError(
                f"{cls.__name__} takes array observations (a Box or Discrete space), but the env's is "
                f"{vec_env.observation_space}: flatten them with gymnasium.wrappers.FlattenObservation."
            )
        check_action_space(cls.__name__, vec_env.action_space, cls.action_space_types)
        return vec_env

    @property
    def feature_dim(self) -> int:
        """Deprecated name of ``phi_dim``."""
        warn_renamed("feature_dim", "phi_dim")
        return self.phi_dim

    def _rename_saved_names(self) -> None:
        """A zip saved while d was named ``feature_dim`` (the model's, its policy's and its buffer's
        argument): the names of now."""
        saved = self.__dict__.pop("feature_dim", None)
        if saved is not None and not hasattr(self, "phi_dim"):
            self.phi_dim = int(saved)
        for name in ("policy_kwargs", "replay_buffer_kwargs"):
            kwargs = getattr(self, name, None)
            if kwargs and "feature_dim" in kwargs:
                renamed = {k: v for k, v in kwargs.items() if k != "feature_dim"}
                setattr(self, name, {"phi_dim": kwargs["feature_dim"], **renamed})

    def _setup_model(self) -> None:
        self._rename_saved_names()
        check_value_ranges(self)
        self._resolve_hyperparameters()
        n_steps = getattr(self, "n_steps", 1)
        if n_steps != 1 and not self.supports_n_steps:
            raise ValueError(f"{type(self).__name__} does not support n-step returns (n_steps must be 1).")
        initial_task = getattr(self, "_initial_task", None)
        self._setup_phi_dim()
        buffer_class = self.replay_buffer_class
        if buffer_class is None or not issubclass(buffer_class, PhiReplayBuffer):
            raise ValueError(
                f"{type(self).__name__} needs a PhiReplayBuffer as replay_buffer_class, got {buffer_class}."
            )
        # Copies: SB3 keeps the caller's dicts by reference, and we must not write into them.
        self.policy_kwargs = {**self.policy_kwargs, "phi_dim": self.phi_dim}
        self.replay_buffer_class, self.replay_buffer_kwargs = phi_buffer_setup(
            buffer_class, {**self.replay_buffer_kwargs, "phi_dim": self.phi_dim}, n_steps, self.gamma
        )
        with n_step_buffer_set_up():
            super()._setup_model()  # type: ignore[misc]
        self._setup_task(initial_task)
        self._initial_task = None
        self._record_algorithm_class()
        self._check_compile_update()

    def _resolve_hyperparameters(self) -> None:
        """Hook after the hyperparameters are checked and before anything is built (e.g. to work out a
        value given as ``"auto"``); the default does nothing."""

    def _setup_phi_dim(self) -> None:
        """Work out ``phi_dim`` from the env, or keep the loaded one (checked against the env)."""
        if self.env is not None:
            dim = env_phi_dim(self.env)
            if getattr(self, "phi_dim", dim) != dim:
                raise ValueError(
                    f"The env has {dim} successor features but the model was built for {self.phi_dim}."
                )
            self.phi_dim = dim
        if not hasattr(self, "phi_dim"):
            raise ValueError("The model needs an SF task env to work out phi_dim: give one (env=...).")

    def _record_algorithm_class(self) -> None:
        """Record the class in the zip's data (``algorithm_class``), so that a reader (``load``'s check,
        ``cpesfa eval``) tells the algorithm without unpickling."""
        self.algorithm_class = class_path(type(self))

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_initial_task", "_auto_compiled"]  # type: ignore[misc]

    # --- tasks --------------------------------------------------------------------------------------

    def _setup_task(self, task: object | None) -> None:
        """
        Set the first task, after :meth:`_setup_phi_dim`.

        :param task: Task weights given by the user; ``None`` keeps a loaded task or takes the env's.
        """
        if task is None:
            task = getattr(self, "task", None)
        if task is None and self.env is not None:
            task = self.env.get_attr("task", indices=0)[0]
        if task is None:
            raise ValueError("No task given and the env has none: pass task=[...] to the model.")
        self._check_reward_normalization()
        self.set_task(task)

    def set_task(self, w: object) -> None:
        """
        Switch to task ``w``: the model's value estimates, the replay buffer's rewards and every
        training env's reward all use ``w`` from now on.

        :param w: Task weights, shape (phi_dim,), finite.
        :raises ValueError: for a wrong shape, a non-number or a non-finite value.
        """
        self.task = validate_task(w, self.phi_dim)
        broadcast_task(self.task, self.replay_buffer, self.env)
        started = getattr(self, "_started_task", None)
        if started is None or not np.array_equal(started, self.task):  # a new task, not a reload
            self.task_start_timestep = int(getattr(self, "num_timesteps", 0))
            self._started_task = self.task.copy()
        self._on_task_changed()

    def _on_task_changed(self) -> None:
        """Hook called after every :meth:`set_task` (e.g. to refresh cached tensors)."""

    def _q_weights(self, w: object | None) -> np.ndarray:
        """
        The vector that ψ is dotted with to give Q under a task.

        :param w: Task weights (default: the current task).
        :return: w, shape (phi_dim,).
        """
        return self.task if w is None else validate_task(w, self.phi_dim)

    def _bootstrap_discount(self, data: PhiReplayBufferSamples) -> th.Tensor | float:
        """The factor of a sample's bootstrapped term: ``gamma``, or each n-step sample's ``discounts``."""
        return self.gamma if data.discounts is None else data.discounts

    # --- envs, buffers and loading ----------------------------------------------------------------------

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        """
        SB3's ``set_env``, and the new env takes on the model's task (as at construction and ``load``).

        :param env: The new environment.
        :param force_reset: See SB3's ``set_env``.
        """
        super().set_env(env, force_reset)  # type: ignore[misc]
        self._check_reward_normalization()
        task = getattr(self, "task", None)
        if task is not None:
            broadcast_task(task, None, self.env)

    def _check_reward_normalization(self) -> None:
        """:raises ValueError: for a ``VecNormalize`` env that normalises rewards (they would be ignored)."""
        normalize = self.get_vec_normalize_env()  # type: ignore[attr-defined]  # SB3's
        if normalize is not None and normalize.norm_reward:
            raise ValueError(
                f"VecNormalize(norm_reward=True) cannot normalise the rewards of {type(self).__name__}: its "
                "replay buffer computes every reward from φ for the current task (and an SF critic learns "
                "from φ itself). Use VecNormalize(norm_reward=False); observations may still be normalised."
            )

    def load_replay_buffer(self, path: Any, truncate_last_traj: bool = True) -> None:
        """
        Load a replay buffer (see SB3) and relabel it for the model's current task.

        :param path: Path of the pickled buffer.
        :param truncate_last_traj: See SB3's ``OffPolicyAlgorithm.load_replay_buffer``.
        """
        super().load_replay_buffer(path, truncate_last_traj)  # type: ignore[misc]
        if not isinstance(self.replay_buffer, PhiReplayBuffer):
            raise ValueError(f"{path} holds a {type(self.replay_buffer).__name__}, not a PhiReplayBuffer.")
        self.replay_buffer.set_task(self.task)

    @classmethod
    def load(cls: type[SelfSFModel], path: Any, *args: Any, **kwargs: Any) -> SelfSFModel:
        """
        SB3's ``load`` (same arguments), after checking that ``path`` holds a model of this class.

        :param path: The saved model (a path, with or without ``.zip``, or a file object).
        :param args: SB3's ``load`` arguments (``env``, ``device``, ...).
        :param kwargs: SB3's ``load`` keyword arguments (attributes to set on the model).
        :return: The loaded model.
        :raises ValueError: if the zip was saved by another algorithm (naming it).
        """
        check_saved_class(cls, path)
        return super().load(path, *args, **kwargs)  # type: ignore[misc]

    def _check_compile_update(self) -> None:
        """:raises ValueError: for ``compile_update=True`` where the model's options rule the compiled
        step out (naming why); ``"auto"`` then runs the eager step instead."""
        reason = self._compile_refusal() if self.compile_update is True else None
        if reason is not None:
            raise ValueError(
                f"compile_update cannot be used here: {reason}. Turn it off (compile_update=False)."
            )

    def _compile_refusal(self) -> str | None:
        """Why the model's options rule the compiled step out (``None``: they do not); by default,
        optimizers other than plain Adam."""
        optimizers = [getattr(getattr(self, "policy", None), "optimizer", None)]
        optimizers += [getattr(getattr(self, name, None), "optimizer", None) for name in ("actor", "critic")]
        optimizers.append(getattr(self, "ent_coef_optimizer", None))
        return refusal(optimizers)

    def _setup_learn(self, total_timesteps: int, *args: Any, **kwargs: Any) -> tuple[int, Any]:
        total, callback = super()._setup_learn(total_timesteps, *args, **kwargs)  # type: ignore[misc]
        if self.compile_update == "auto":
            device: th.device = self.device  # type: ignore[attr-defined]
            steps = self._planned_gradient_steps(total)
            self._auto_compiled = resolve_compile("auto", device, steps, self._compile_refusal)
        return total, callback

    def _planned_gradient_steps(self, total_timesteps: int) -> int:
        """The gradient steps a ``learn`` up to ``total_timesteps`` env steps takes (as SB3 schedules
        them: ``gradient_steps`` every ``train_freq`` env steps after ``learning_starts``)."""
        steps = max(0, total_timesteps - max(self.num_timesteps, self.learning_starts))  # type: ignore[attr-defined]
        freq, per_rollout = self.train_freq, self.gradient_steps  # type: ignore[attr-defined]
        if freq.unit.value == "step" and per_rollout > 0:
            steps = steps * per_rollout // max(1, freq.frequency)
        return steps

    @property
    def compiled_step(self) -> bool:
        """Whether the gradient steps run compiled: ``compile_update`` when it is ``True`` or ``False``,
        for ``"auto"`` what the last ``learn`` chose
        (:func:`~sb3_cpesfa.common.gradient_step.resolve_compile`)."""
        return self._auto_compiled if self.compile_update == "auto" else bool(self.compile_update)

    def learn(
        self: SelfSFModel,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfSFModel:
        """
        SB3's ``learn``; the TensorBoard run is named after the class unless ``tb_log_name`` is given.

        :param total_timesteps: Env steps to train for.
        :param callback: Callback(s) called at every step.
        :param log_interval: Episodes between two logs.
        :param tb_log_name: Name of the TensorBoard run (default: the class name).
        :param reset_num_timesteps: Whether to reset the step counter.
        :param progress_bar: Show a progress bar.
        :return: The trained model.
        """
        return super().learn(  # type: ignore[misc]
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=type(self).__name__ if tb_log_name is None else tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )
