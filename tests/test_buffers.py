"""PhiReplayBuffer: φ stored and aligned with each sample, rewards relabelled, several envs, save/load."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import DummyVecEnv
from toy_envs import EchoPhiEnv

from sb3_cpesfa import CPeSFASAC, PhiReplayBuffer
from sb3_cpesfa.common.buffer_files import filled_size, save_compact_buffer


def fill(buffer: PhiReplayBuffer, venv: DummyVecEnv, n_steps: int) -> None:
    obs = venv.reset()
    for _ in range(n_steps):
        actions = np.stack([venv.action_space.sample() for _ in range(venv.num_envs)])
        next_obs, rewards, dones, infos = venv.step(actions)
        buffer.add(obs, next_obs, actions, rewards, dones, infos)
        obs = next_obs


@pytest.mark.parametrize("n_envs", [1, 2, 3])
def test_phi_lines_up_with_each_sample_and_rewards_are_relabelled(n_envs: int) -> None:
    venv = DummyVecEnv([lambda: EchoPhiEnv(3) for _ in range(n_envs)])
    venv.seed(0)
    buffer = PhiReplayBuffer(300, venv.observation_space, venv.action_space, phi_dim=3, n_envs=n_envs)
    assert isinstance(buffer, ReplayBuffer)
    fill(buffer, venv, 40)
    w = np.array([0.5, -2.0, 1.0])
    buffer.set_task(w)
    np.random.seed(1)
    samples = buffer.sample(64)
    # EchoPhiEnv's next observation is exactly the step's φ (no episode ends, so no auto-reset).
    np.testing.assert_allclose(samples.phis.numpy(), samples.next_observations.numpy(), atol=1e-6)
    np.testing.assert_allclose(samples.rewards.numpy()[:, 0], samples.phis.numpy() @ w, rtol=1e-5, atol=1e-6)
    # A new task relabels the same data.
    buffer.set_task([0.0, 0.0, 1.0])
    samples = buffer.sample(64)
    np.testing.assert_allclose(samples.rewards.numpy()[:, 0], samples.phis.numpy()[:, 2], atol=1e-6)


def test_sampling_draws_the_same_random_numbers_as_sb3() -> None:
    # The φ lookup replays SB3's env-index draw; the global RNG must end where SB3 alone leaves it.
    venv = DummyVecEnv([lambda: EchoPhiEnv(2) for _ in range(2)])
    buffer = PhiReplayBuffer(100, venv.observation_space, venv.action_space, phi_dim=2, n_envs=2)
    fill(buffer, venv, 20)
    np.random.seed(5)
    ReplayBuffer.sample(buffer, 16)
    expected = np.random.random()
    np.random.seed(5)
    buffer.sample(16)
    assert np.random.random() == expected


def test_add_without_phi_is_a_clear_error() -> None:
    venv = DummyVecEnv([lambda: EchoPhiEnv(2)])
    buffer = PhiReplayBuffer(10, venv.observation_space, venv.action_space, phi_dim=2)
    obs = venv.reset()
    with pytest.raises(ValueError, match=r"info\['phi'\]"):
        buffer.add(obs, obs, np.zeros((1, 1)), np.zeros(1), np.zeros(1), [{}])
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        buffer.add(obs, obs, np.zeros((1, 1)), np.zeros(1), np.zeros(1), [{"phi": np.zeros(3)}])
    with pytest.raises(ValueError, match=r"non-finite info\['phi'\] \(env 0: \[0.0, nan\]\)"):
        buffer.add(obs, obs, np.zeros((1, 1)), np.zeros(1), np.zeros(1), [{"phi": [0.0, np.nan]}])
    assert buffer.size() == 0  # nothing of a bad step is kept


@pytest.mark.parametrize("bad", [[1.0], [1.0, np.nan], "ab"])
def test_set_task_validates(bad: object) -> None:
    venv = DummyVecEnv([lambda: EchoPhiEnv(2)])
    buffer = PhiReplayBuffer(10, venv.observation_space, venv.action_space, phi_dim=2)
    with pytest.raises(ValueError, match=r"\(2,\)"):
        buffer.set_task(bad)


def test_buffer_round_trips_with_phi(tmp_path) -> None:
    model = CPeSFASAC(
        "MlpPolicy", EchoPhiEnv(3), learning_starts=1000, policy_kwargs={"net_arch": [8]}, seed=0
    )
    model.learn(60)
    path = tmp_path / "buffer.pkl"
    model.save_replay_buffer(path)
    stored = model.replay_buffer.phis[: model.replay_buffer.pos].copy()
    assert np.abs(stored).sum() > 0

    loaded = CPeSFASAC("MlpPolicy", EchoPhiEnv(3), policy_kwargs={"net_arch": [8]}, task=[1.0, 2.0, 3.0])
    loaded.load_replay_buffer(path)
    assert isinstance(loaded.replay_buffer, PhiReplayBuffer)
    np.testing.assert_array_equal(loaded.replay_buffer.phis[: loaded.replay_buffer.pos], stored)
    # The loaded buffer is relabelled for the loading model's task.
    samples = loaded.replay_buffer.sample(32)
    np.testing.assert_allclose(
        samples.rewards.numpy()[:, 0], samples.phis.numpy() @ [1.0, 2.0, 3.0], rtol=1e-5
    )


def _arrays(buffer: ReplayBuffer) -> dict[str, np.ndarray]:
    return {k: v for k, v in vars(buffer).items() if isinstance(v, np.ndarray)}


@pytest.mark.parametrize(
    ("n_envs", "n_steps", "optimize_memory_usage"),
    [(1, 37, False), (2, 37, False), (2, 130, False), (1, 37, True)],
)
def test_compact_buffer_files_hold_the_filled_part_and_load_back_exactly(
    n_envs: int, n_steps: int, optimize_memory_usage: bool, tmp_path: Path
) -> None:
    venv = DummyVecEnv([lambda: EchoPhiEnv(3) for _ in range(n_envs)])
    venv.seed(0)
    kwargs = {
        "optimize_memory_usage": optimize_memory_usage,
        "handle_timeout_termination": not optimize_memory_usage,
    }
    buffer = PhiReplayBuffer(
        200, venv.observation_space, venv.action_space, phi_dim=3, n_envs=n_envs, **kwargs
    )
    fill(buffer, venv, n_steps)
    if not optimize_memory_usage:  # as at episode ends: next observations other than the next row's
        buffer.next_observations[[3, 10, 11]] += 1.0
        buffer.next_observations[5, 0, 0] = -0.0
    path = tmp_path / "buffer.pkl"
    with open(path, "wb") as handle:
        save_compact_buffer(buffer, handle)
    with open(tmp_path / "full.pkl", "wb") as handle:
        pickle.dump(buffer, handle, protocol=pickle.HIGHEST_PROTOCOL)
    rows = filled_size(buffer)
    assert rows == (buffer.buffer_size if buffer.full else buffer.pos + optimize_memory_usage)
    row_bytes = sum(a.nbytes for a in _arrays(buffer).values()) / buffer.buffer_size
    saved = (tmp_path / "full.pkl").stat().st_size - path.stat().st_size
    assert saved >= 0.95 * row_bytes * (buffer.buffer_size - rows) - 200  # the empty rows are not written
    model = CPeSFASAC("MlpPolicy", EchoPhiEnv(3), buffer_size=200, learning_starts=10)
    model.load_replay_buffer(path)  # SB3's loader reads it
    loaded = model.replay_buffer
    assert type(loaded) is PhiReplayBuffer and loaded.observations.dtype == np.float32
    assert (loaded.pos, loaded.full, loaded.buffer_size) == (buffer.pos, buffer.full, buffer.buffer_size)
    original, restored = _arrays(buffer), _arrays(loaded)
    assert original.keys() == restored.keys() and "phis" in restored
    for key, array in original.items():
        if key == "task":
            continue  # relabelled for the loading model's task
        assert restored[key].dtype == array.dtype and restored[key].shape == array.shape, key
        np.testing.assert_array_equal(restored[key], array, err_msg=key)


def test_a_full_buffer_is_stored_whole() -> None:
    venv = DummyVecEnv([lambda: EchoPhiEnv(3)])
    buffer = PhiReplayBuffer(50, venv.observation_space, venv.action_space, phi_dim=3)
    fill(buffer, venv, 73)
    assert buffer.full and filled_size(buffer) == 50
