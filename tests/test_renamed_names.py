"""Names the package renamed keep working, with a ``DeprecationWarning``: the SF dimension (``phi_dim``,
formerly ``feature_dim``) of envs, models and buffers."""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from toy_envs import EchoPhiEnv

from sb3_cpesfa import CPeSFASAC, PhiReplayBuffer
from sb3_cpesfa.envs.core import SFTaskMixin

TINY = {"net_arch": {"pi": [8], "qf": [8]}, "repr_dim": 3, "encoder_arch": [4]}


class OldNamedEnv(gym.Env):
    """An SF task env written to the former contract: its dimension is ``feature_dim``."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self) -> None:
        self.feature_dim = 2
        self.task = np.array([1.0, 0.0])
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def set_task(self, w: object) -> None:
        self.task = np.asarray(w, dtype=np.float64)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        return np.zeros(2, dtype=np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        phi = np.array([float(action[0]), 0.5])
        return phi.astype(np.float32), float(phi @ self.task), False, False, {"phi": phi}


class OldNamedMixinEnv(EchoPhiEnv):
    """A subclass of the package's task mixin that sets the former name."""

    def __init__(self) -> None:
        self.feature_dim = 3  # the setter gives phi_dim
        self.observation_space = spaces.Box(-10.0, 10.0, shape=(3,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self._init_task(None, np.ones(3))


def test_an_env_that_names_d_feature_dim_trains_with_a_warning() -> None:
    with pytest.warns(DeprecationWarning, match="`feature_dim` is deprecated: it is now `phi_dim`"):
        model = CPeSFASAC("MlpPolicy", OldNamedEnv(), policy_kwargs=TINY, learning_starts=8, batch_size=4)
    assert model.phi_dim == 2
    model.learn(16)


def test_the_task_mixin_takes_and_gives_the_former_name() -> None:
    with pytest.warns(DeprecationWarning):
        env = OldNamedMixinEnv()
    assert env.phi_dim == 3
    with pytest.warns(DeprecationWarning):
        assert env.feature_dim == 3
    assert isinstance(env, SFTaskMixin)


def test_a_model_and_a_buffer_answer_to_the_former_name() -> None:
    model = CPeSFASAC("MlpPolicy", EchoPhiEnv(), policy_kwargs=TINY)
    with pytest.warns(DeprecationWarning):
        assert model.feature_dim == model.phi_dim == 3
    box = spaces.Box(-1.0, 1.0, shape=(1,))
    with pytest.warns(DeprecationWarning):
        buffer = PhiReplayBuffer(10, box, box, feature_dim=3)
    assert buffer.phi_dim == 3


def test_a_buffer_pickled_under_the_former_name_loads() -> None:
    box = spaces.Box(-1.0, 1.0, shape=(1,))
    state = PhiReplayBuffer(10, box, box, phi_dim=3).__dict__.copy()
    state["feature_dim"] = state.pop("phi_dim")
    loaded = PhiReplayBuffer.__new__(PhiReplayBuffer)
    loaded.__setstate__(state)
    assert loaded.phi_dim == 3 and "feature_dim" not in vars(loaded)
