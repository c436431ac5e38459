"""n-step successor-feature targets: NStepPhiReplayBuffer against SB3's NStepReplayBuffer, and the models."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer
from toy_envs import EchoPhiEnv, LineEnv

from sb3_cpesfa import CPeSFADiscreteSAC, CPeSFASAC, NStepPhiReplayBuffer, PhiReplayBuffer
from sb3_cpesfa.common.buffer_files import save_compact_buffer
from sb3_cpesfa.common.buffers import phi_buffer_setup
from sb3_cpesfa.common.sf_losses import soft_sf_target
from sb3_cpesfa.sac_relabel import SACRelabel

OBS = spaces.Box(-10.0, 10.0, (3,))
ACT = spaces.Box(-1.0, 1.0, (1,))
GAMMA = 0.9
W = np.array([0.5, -2.0, 1.0])


def _filled(n_envs: int, n_steps: int) -> tuple[NStepPhiReplayBuffer, NStepReplayBuffer]:
    """The same random transitions (episode ends and time-limit truncations included) in both buffers,
    SB3's with the reward phi @ W."""
    ours = NStepPhiReplayBuffer(50, OBS, ACT, phi_dim=3, n_envs=n_envs, n_steps=n_steps, gamma=GAMMA)
    ours.set_task(W)
    sb3 = NStepReplayBuffer(50, OBS, ACT, n_envs=n_envs, n_steps=n_steps, gamma=GAMMA)
    rng = np.random.default_rng(0)
    for _ in range(40):
        obs, next_obs = rng.normal(size=(2, n_envs, 3)).astype(np.float32)
        action = rng.uniform(-1, 1, (n_envs, 1)).astype(np.float32)
        phi = rng.normal(size=(n_envs, 3)).astype(np.float32)
        done = rng.random(n_envs) < 0.15
        infos = [
            {"phi": phi[i], "TimeLimit.truncated": bool(done[i] and rng.random() < 0.5)}
            for i in range(n_envs)
        ]
        ours.add(obs, next_obs, action, phi @ W, done, infos)
        sb3.add(obs, next_obs, action, (phi @ W).astype(np.float32), done, infos)
    return ours, sb3


@pytest.mark.parametrize(("n_envs", "n_steps"), [(1, 3), (2, 5), (1, 1)])
def test_n_step_phi_sums_match_sb3s_n_step_rewards(n_envs: int, n_steps: int) -> None:
    ours, sb3 = _filled(n_envs, n_steps)
    np.random.seed(3)
    mine = ours.sample(64)
    np.random.seed(3)
    theirs = sb3.sample(64)
    for name in ("observations", "actions", "next_observations", "dones", "discounts"):
        np.testing.assert_array_equal(
            getattr(mine, name).numpy(), getattr(theirs, name).numpy(), err_msg=name
        )
    np.testing.assert_allclose(mine.rewards.numpy(), theirs.rewards.numpy(), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(mine.rewards.numpy()[:, 0], mine.phis.numpy() @ W, rtol=1e-5, atol=1e-5)
    if n_steps > 1:  # some sums ran the full n steps, some ended early
        lengths = np.rint(np.log(mine.discounts.numpy()) / np.log(GAMMA))
        assert lengths.max() == n_steps and lengths.min() < n_steps


def test_n_step_phi_of_a_known_sequence() -> None:
    buffer = NStepPhiReplayBuffer(10, OBS, ACT, phi_dim=1, n_steps=3, gamma=0.5)
    for t, done in enumerate([False, False, False, True, False]):
        buffer.add(np.zeros(3), np.zeros(3), np.zeros(1), np.zeros(1), np.array([done]), [{"phi": [t + 1.0]}])
    sample = buffer._get_samples(np.array([0, 2, 3]))
    # t=0: 1 + 0.5*2 + 0.25*3; t=2: 3 + 0.5*4 (the episode ends at t=3); t=3: 4
    np.testing.assert_allclose(sample.phis.numpy()[:, 0], [2.75, 5.0, 4.0])
    np.testing.assert_allclose(sample.discounts.numpy()[:, 0], [0.125, 0.25, 0.5])


def test_bad_n_step_buffers() -> None:
    with pytest.raises(ValueError, match="gamma in \\(0, 1\\)"):
        NStepPhiReplayBuffer(10, OBS, ACT, phi_dim=1, n_steps=3, gamma=1.0)
    with pytest.raises(ValueError, match="n_steps must be a positive int"):
        NStepPhiReplayBuffer(10, OBS, ACT, phi_dim=1, n_steps=0, gamma=0.9)

    class OneStep(PhiReplayBuffer):
        pass

    with pytest.raises(ValueError, match="OneStep is a one-step buffer"):
        phi_buffer_setup(OneStep, {}, 3, 0.9)
    assert phi_buffer_setup(PhiReplayBuffer, {"a": 1}, 1, 0.9) == (PhiReplayBuffer, {"a": 1})


def test_cpesfa_sac_trains_on_n_step_targets() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # SB3's "n_steps is ignored" warning would be wrong here
        model = CPeSFASAC(
            "MlpPolicy", LineEnv(), n_steps=4, gamma=0.9, learning_starts=20, seed=0,
            policy_kwargs={"net_arch": [16], "repr_dim": 4, "encoder_arch": [8]}, library_size=2,
        )  # fmt: skip
    buffer = model.replay_buffer
    assert isinstance(buffer, NStepPhiReplayBuffer) and buffer.n_steps == 4 and buffer.gamma == 0.9
    model.learn(60)
    data = buffer.sample(16)
    assert data.discounts is not None and not th.allclose(data.discounts, th.full_like(data.discounts, 0.9))
    assert model._bootstrap_discount(data) is data.discounts
    next_psi = th.randn(16, 3)
    log_prob = th.randn(16)
    per_sample = soft_sf_target(data.phis, data.dones, data.discounts, next_psi, log_prob, th.tensor(0.1))
    first = soft_sf_target(
        data.phis[:1], data.dones[:1], float(data.discounts[0]), next_psi[:1], log_prob[:1], th.tensor(0.1)
    )
    th.testing.assert_close(per_sample[:1], first)
    assert CPeSFASAC("MlpPolicy", LineEnv()).replay_buffer_class is PhiReplayBuffer  # one-step by default


def test_sac_relabel_and_discrete_with_n_steps() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        relabel = SACRelabel("MlpPolicy", LineEnv(), n_steps=3, gamma=0.8, policy_kwargs={"net_arch": [8]})
    assert isinstance(relabel, SAC) and isinstance(relabel.replay_buffer, NStepPhiReplayBuffer)
    assert relabel.replay_buffer.gamma == 0.8
    with pytest.raises(TypeError, match="PhiReplayBuffer subclass"):
        SACRelabel("MlpPolicy", LineEnv(), replay_buffer_class=ReplayBuffer)
    with pytest.raises(ValueError, match="does not support n-step returns"):
        CPeSFADiscreteSAC("MlpPolicy", "cpesfa/ReacherDiscrete-v0", n_steps=3)


def test_n_step_buffer_files_load_back_as_n_step_buffers(tmp_path: Path) -> None:
    ours, _ = _filled(2, 4)
    path = tmp_path / "buffer.pkl"
    with open(path, "wb") as handle:
        save_compact_buffer(ours, handle)
    model = CPeSFASAC("MlpPolicy", EchoPhiEnv(3), n_steps=4, gamma=GAMMA, buffer_size=50)
    model.load_replay_buffer(path)
    loaded = model.replay_buffer
    assert type(loaded) is NStepPhiReplayBuffer and (loaded.n_steps, loaded.gamma) == (4, GAMMA)
    np.random.seed(5)
    before = ours.sample(32)
    np.random.seed(5)
    after = loaded.sample(32)
    for name in ("phis", "discounts", "next_observations", "dones"):
        expected, got = getattr(before, name).numpy(), getattr(after, name).numpy()
        np.testing.assert_array_equal(expected, got, err_msg=name)


def test_an_n_step_model_saves_and_loads_as_one(tmp_path: Path) -> None:
    model = CPeSFASAC("MlpPolicy", LineEnv(), n_steps=3, gamma=0.9, learning_starts=10, seed=0,
                      policy_kwargs={"net_arch": [8], "repr_dim": 4, "encoder_arch": [4]})  # fmt: skip
    model.learn(20)
    model.save(tmp_path / "model.zip")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        loaded = CPeSFASAC.load(tmp_path / "model.zip", env=LineEnv())
    assert loaded.n_steps == 3 and isinstance(loaded.replay_buffer, NStepPhiReplayBuffer)
    assert (loaded.replay_buffer.n_steps, loaded.replay_buffer.gamma) == (3, 0.9)
    loaded.learn(20, reset_num_timesteps=False)


def test_an_n_step_sac_relabel_loads_without_the_n_steps_warning(tmp_path: Path) -> None:
    model = SACRelabel("MlpPolicy", LineEnv(), n_steps=3, gamma=0.9, learning_starts=10, seed=0,
                       policy_kwargs={"net_arch": [8]})  # fmt: skip
    model.learn(20)
    model.save(tmp_path / "model.zip")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # SB3 warns that n_steps is ignored unless the class sets it up
        loaded = SACRelabel.load(tmp_path / "model.zip", env=LineEnv())
    assert isinstance(loaded.replay_buffer, NStepPhiReplayBuffer)
    assert (loaded.replay_buffer.n_steps, loaded.replay_buffer.gamma) == (3, 0.9)
    loaded.learn(20, reset_num_timesteps=False)
