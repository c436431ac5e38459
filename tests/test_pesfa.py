"""PeSFA: ψ(s, a, χπ) with a surface policy representation (smoke, SPR, save/load, tasks, learning)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from toy_envs import Corridor, random_return, sample_obs

import sb3_cpesfa  # noqa: F401  (registers the environments)
from sb3_cpesfa import PhiReplayBuffer, TaskScheduleCallback, task_table
from sb3_cpesfa.pesfa import PeSFA, PeSFANetwork

ENVS = [("cpesfa/ReacherDiscrete-v0", "reacher"), ("cpesfa/GridWorld-v0", "objects")]
SMALL = {"net_arch": [32], "repr_dim": 8, "encoder_arch": [16], "decoder_arch": [16]}


def make_model(env: gym.Env | str, **kwargs: Any) -> PeSFA:
    kwargs.setdefault("policy_kwargs", SMALL)
    kwargs.setdefault("repr_batch_size", 16)
    return PeSFA(
        "MlpPolicy",
        env,
        seed=0,
        learning_starts=50,
        batch_size=32,
        train_freq=1,
        target_update_interval=50,
        **kwargs,
    )


@pytest.mark.parametrize(("env_id", "family"), ENVS)
def test_smoke(env_id: str, family: str) -> None:
    model = make_model(env_id)
    model.learn(150)
    assert isinstance(model.q_net, PeSFANetwork) and isinstance(model.replay_buffer, PhiReplayBuffer)
    n_actions, d = int(model.action_space.n), model.phi_dim
    obs = sample_obs(model)
    psi, q = model.successor_features(obs), model.q_values(obs)
    assert psi.shape == (6, 1, n_actions, d) and q.shape == (6, 1, n_actions)
    np.testing.assert_allclose(q, psi @ model.task, rtol=1e-5)
    actions, _ = model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(actions, q[:, 0].argmax(axis=1))
    w = task_table(family)[5]
    np.testing.assert_allclose(model.q_values(obs, w=w), psi @ w, rtol=1e-5)
    np.testing.assert_allclose(model.q_values(obs, actions), q[np.arange(6), :, actions], rtol=1e-6)
    assert model.q_net.chi.abs().sum() > 0  # the acting policy's χπ, set by training
    assert {"train/sf_loss", "train/aux_loss"} <= set(model.logger.name_to_value)


def test_spr_representation_depends_on_the_policy() -> None:
    model = make_model("cpesfa/GridWorld-v0", policy_kwargs={**SMALL, "repr_dim": 32})
    assert model.q_net.repr_dim == 32
    obs, _ = model.policy.obs_to_tensor(sample_obs(model, 10))
    assert isinstance(obs, th.Tensor)
    with th.no_grad():
        chi_up = model.q_net.represent(obs, th.zeros(10, dtype=th.long))
        chi_right = model.q_net.represent(obs, th.ones(10, dtype=th.long))
        assert chi_up.shape == (32,) and not th.allclose(chi_up, chi_right)
        # ψ and the decoder's action logits see χπ.
        assert not th.allclose(model.q_net.psi(obs, chi_up), model.q_net.psi(obs, chi_right))
        assert model.q_net.decode(obs, chi_up).shape == (10, 4)
    # Default sizes are the paper's Table 3.
    default = PeSFA("MlpPolicy", "cpesfa/GridWorld-v0", learning_starts=0)
    sizes = [m.out_features for m in default.q_net.encoder if isinstance(m, th.nn.Linear)]
    assert sizes == [64, 64, 32]
    assert [m.out_features for m in default.q_net.decoder if isinstance(m, th.nn.Linear)] == [128, 128, 4]
    assert [m.out_features for m in default.q_net.psi_net if isinstance(m, th.nn.Linear)] == [256, 256, 16]


def test_save_load_round_trip(tmp_path: Any) -> None:
    model = make_model("cpesfa/GridWorld-v0", task=task_table("objects")[3])
    model.learn(150)
    obs = sample_obs(model)
    model.save(tmp_path / "model.zip")
    loaded = PeSFA.load(tmp_path / "model.zip", env=gym.make("cpesfa/GridWorld-v0"))
    np.testing.assert_array_equal(loaded.task, model.task)
    assert th.equal(loaded.q_net.chi, model.q_net.chi)
    np.testing.assert_array_equal(loaded.q_values(obs), model.q_values(obs))
    np.testing.assert_array_equal(
        loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0]
    )
    assert (loaded.repr_batch_size, loaded.aux_coef) == (16, 1.0)
    loaded.learn(100, reset_num_timesteps=False)
    assert loaded.num_timesteps == 250


def test_set_task() -> None:
    model = make_model(Corridor())
    model.set_task([0.5, 1.0])
    np.testing.assert_array_equal(model.task, [0.5, 1.0])
    np.testing.assert_array_equal(model.replay_buffer.task, [0.5, 1.0])
    np.testing.assert_array_equal(model.q_net.task.cpu(), [0.5, 1.0])
    np.testing.assert_array_equal(model.get_env().get_attr("task")[0], [0.5, 1.0])  # type: ignore[union-attr]
    for bad in ([1.0, 2.0, 3.0], [1.0, np.nan], None, "ab"):
        with pytest.raises(ValueError, match="Task weights"):
            model.set_task(bad)
    with pytest.raises(ValueError, match="repr_batch_size"):
        make_model(Corridor(), repr_batch_size=0)


def test_task_switch_inside_learn() -> None:
    tasks = task_table("objects")[[0, 4]]
    model = make_model("cpesfa/GridWorld-v0")
    eval_env = Monitor(gym.make("cpesfa/GridWorld-v0"))
    schedule = TaskScheduleCallback(
        tasks, steps_per_task=100, eval_env=eval_env, eval_freq=100, n_eval_episodes=1
    )
    model.learn(schedule.total_timesteps, callback=schedule)
    assert schedule.evaluations_tasks == [0, 1]
    np.testing.assert_array_equal(model.task, tasks[1])
    np.testing.assert_array_equal(model.q_net.task.cpu(), tasks[1])
    np.testing.assert_array_equal(eval_env.get_wrapper_attr("task"), tasks[1])


def test_learns_a_corridor() -> None:
    model = make_model(Corridor(), gamma=0.9, exploration_fraction=0.5)
    model.learn(800)
    returns, _ = evaluate_policy(model, Monitor(Corridor()), n_eval_episodes=3, return_episode_rewards=True)
    # Optimum 9 (two steps right, then stay at the right end); a random walk gets about 0.
    assert np.mean(returns) >= 8.0 > random_return(Corridor()) + 5.0
