"""Tiny successor-feature task envs for fast tests (seconds to learn)."""

from __future__ import annotations

import os
import time
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_cpesfa.envs.core import SFTaskMixin


class LineEnv(gym.Env, SFTaskMixin):
    """
    A point on a line, x in [-1, 1], moved by a continuous action (dx = 0.25 a). Two features, one per
    target at +0.8 and -0.8: ``phi_i = 1 - |x - target_i|`` after the step. 20 steps an episode.

    :param task: Initial task (default [1, 0]: go right).
    :param nan_phi_at: If set, ``info["phi"]`` is NaN at this global step (to test failure handling).
    :param short_phi_at: If set, ``info["phi"]`` has one entry too few from this global step on (an env
        that breaks the SF task contract).
    :param slow_steps: ``(first, last, seconds)``: sleep this long in each of this instance's steps
        ``first..last`` (to interrupt a run at a known moment, e.g. in its final evaluation).
    :param gate_variable: If set, the name of an environment variable holding a file path: each step
        waits while that file exists (at most :attr:`gate_timeout` seconds), so that a test can hold a
        run alive for exactly as long as it needs.
    :param reward_bonus_from: If set, the reward is ``φᵀw + 1`` from this global step on (an env whose
        reward drifts away from the SF task contract).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}
    phi_dim = 2
    targets = np.array([0.8, -0.8])
    horizon = 20
    gate_timeout = 120.0

    def __init__(
        self,
        task: object | None = None,
        nan_phi_at: int | None = None,
        short_phi_at: int | None = None,
        slow_steps: tuple[int, int, float] | None = None,
        gate_variable: str | None = None,
        reward_bonus_from: int | None = None,
    ) -> None:
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self._init_task(task, np.array([1.0, 0.0]))
        self.nan_phi_at = nan_phi_at
        self.short_phi_at = short_phi_at
        self.slow_steps = slow_steps
        self.gate = os.environ.get(gate_variable) if gate_variable is not None else None
        self.reward_bonus_from = reward_bonus_from
        self.total_steps = 0
        self._x = 0.0
        self._t = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._x = float(self.np_random.uniform(-0.2, 0.2))
        self._t = 0
        return np.array([self._x], dtype=np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self._x = float(np.clip(self._x + 0.25 * float(np.clip(action[0], -1, 1)), -1.0, 1.0))
        self._t += 1
        self.total_steps += 1
        if self.slow_steps is not None and self.slow_steps[0] <= self.total_steps <= self.slow_steps[1]:
            time.sleep(self.slow_steps[2])
        if self.gate is not None:
            deadline = time.monotonic() + self.gate_timeout
            while os.path.exists(self.gate) and time.monotonic() < deadline:
                time.sleep(0.05)
        phi = 1.0 - np.abs(self._x - self.targets)
        if self.nan_phi_at is not None and self.total_steps == self.nan_phi_at:
            phi = np.full(2, np.nan)
        obs = np.array([self._x], dtype=np.float32)
        reward = self.sf_reward(phi)
        if self.reward_bonus_from is not None and self.total_steps >= self.reward_bonus_from:
            reward += 1.0
        if self.short_phi_at is not None and self.total_steps >= self.short_phi_at:
            phi = phi[:1]
        return obs, reward, False, self._t >= self.horizon, {"phi": phi}


class EchoPhiEnv(gym.Env, SFTaskMixin):
    """
    Observations are the features of the step that led to them (``obs' == phi``), drawn at random:
    lets buffer tests check that sampled φ line up with sampled next observations.

    :param phi_dim: Number of features.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, phi_dim: int = 3) -> None:
        self.phi_dim = phi_dim
        self.observation_space = spaces.Box(-10.0, 10.0, shape=(phi_dim,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self._init_task(None, np.ones(phi_dim))

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        return self.np_random.uniform(-1, 1, self.phi_dim).astype(np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        phi = self.np_random.uniform(-1, 1, self.phi_dim).astype(np.float32)
        return phi.copy(), self.sf_reward(phi), False, False, {"phi": phi.astype(np.float64)}


class Corridor(gym.Env, SFTaskMixin):
    """Cells 0..4, start in the middle, LEFT/RIGHT (walls: stay); φ = [at the left end, at the right end].

    :param task: Initial task (default [-1, 1]: go right, avoid the left end).
    :param max_steps: Episode length.
    """

    phi_dim = 2

    def __init__(self, task: object = (-1.0, 1.0), max_steps: int = 10) -> None:
        self.observation_space = spaces.Box(0.0, 1.0, (5,), np.float32)
        self.action_space = spaces.Discrete(2)
        self.max_steps = max_steps
        self._init_task(task, np.zeros(2))

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.pos, self.t = 2, 0
        return np.eye(5, dtype=np.float32)[self.pos], {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self.pos = min(max(self.pos + (1 if int(action) == 1 else -1), 0), 4)
        self.t += 1
        phi = np.array([self.pos == 0, self.pos == 4], dtype=np.float64)
        obs = np.eye(5, dtype=np.float32)[self.pos]
        return obs, self.sf_reward(phi), False, self.t >= self.max_steps, {"phi": phi}


def random_return(env: gym.Env, episodes: int = 50) -> float:
    """Mean return of uniformly random discrete actions over ``episodes`` episodes."""
    rng, total = np.random.default_rng(0), 0.0
    n_actions = int(env.action_space.n)  # type: ignore[attr-defined]
    for _ in range(episodes):
        env.reset()
        done = False
        while not done:
            _, reward, terminated, truncated, _ = env.step(int(rng.integers(n_actions)))
            total, done = total + float(reward), terminated or truncated
    return total / episodes


def sample_obs(model: Any, n: int = 6) -> np.ndarray:
    """``n`` observations drawn (seeded) from a model's observation space, as float32."""
    model.observation_space.seed(0)
    return np.stack([model.observation_space.sample() for _ in range(n)]).astype(np.float32)
