"""CPeSFA-Discrete: discrete SAC with the successor-feature critic (smoke, save/load, tasks, learning)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from sb3_cpesfa_cli.main import app
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from toy_envs import Corridor, random_return, sample_obs
from typer.testing import CliRunner

import sb3_cpesfa  # noqa: F401  (registers the environments)
from sb3_cpesfa import PhiReplayBuffer, TaskScheduleCallback, task_table
from sb3_cpesfa.common.encoders import linear_layers
from sb3_cpesfa.cpesfa_discrete import CPeSFADiscreteSAC, DiscreteActor, DiscreteSFCritic

ENVS = [("cpesfa/ReacherDiscrete-v0", "reacher"), ("cpesfa/GridWorld-v0", "objects")]
SMALL = {"net_arch": [32], "repr_dim": 8, "encoder_arch": [16]}


def make_model(env: gym.Env | str, **kwargs: Any) -> CPeSFADiscreteSAC:
    kwargs.setdefault("policy_kwargs", SMALL)
    return CPeSFADiscreteSAC("MlpPolicy", env, seed=0, learning_starts=50, batch_size=32, **kwargs)


@pytest.mark.parametrize(("env_id", "family"), ENVS)
def test_smoke(env_id: str, family: str) -> None:
    model = make_model(env_id)
    model.learn(200)
    assert isinstance(model.actor, DiscreteActor) and isinstance(model.critic, DiscreteSFCritic)
    assert isinstance(model.replay_buffer, PhiReplayBuffer)
    n_actions, d = int(model.action_space.n), model.phi_dim
    obs = sample_obs(model)
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (6,) and ((actions >= 0) & (actions < n_actions)).all()
    # Deterministic predictions are the actor's most likely actions.
    probs = model.action_probabilities(obs)
    np.testing.assert_allclose(probs.sum(axis=1), 1.0, rtol=1e-5)
    np.testing.assert_array_equal(actions, probs.argmax(axis=1))
    psi = model.successor_features(obs)
    q = model.q_values(obs)
    assert psi.shape == (6, 2, n_actions, d + 1) and q.shape == (6, 2, n_actions)
    np.testing.assert_allclose(q, psi @ np.append(model.task, 1.0), rtol=1e-5)
    np.testing.assert_allclose(model.q_values(obs, actions), q[np.arange(6), :, actions], rtol=1e-6)
    w = task_table(family)[4]
    np.testing.assert_allclose(model.q_values(obs, w=w), psi @ np.append(w, 1.0), rtol=1e-5)
    # OPR encodes the categorical actor's hidden layer and logits head.
    assert [layer.out_features for layer in linear_layers(model.actor)] == [32, n_actions]
    assert np.isclose(model.target_entropy, 0.98 * np.log(n_actions))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"sf_loss": "scalar"},
        {"sf_loss": "both", "actor_chi_grad": True},
        {"policy_kwargs": {"net_arch": [16], "repr_dim": 0}},
        {"ent_coef": 0.05, "target_entropy_ratio": 0.5},
    ],
)
def test_options(kwargs: dict[str, Any]) -> None:
    model = make_model(Corridor(), **kwargs)
    model.learn(120)
    assert np.isfinite(model.q_values(sample_obs(model))).all()


def test_save_load_round_trip(tmp_path: Any) -> None:
    model = make_model("cpesfa/GridWorld-v0", task=task_table("objects")[2])
    model.learn(150)
    obs = sample_obs(model)
    model.save(tmp_path / "model.zip")
    loaded = CPeSFADiscreteSAC.load(tmp_path / "model.zip", env=gym.make("cpesfa/GridWorld-v0"))
    np.testing.assert_array_equal(loaded.task, model.task)
    np.testing.assert_array_equal(
        loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0]
    )
    np.testing.assert_array_equal(loaded.q_values(obs), model.q_values(obs))
    assert loaded.target_entropy == model.target_entropy
    assert th.equal(loaded.log_ent_coef, model.log_ent_coef)  # type: ignore[arg-type]
    # The env the model was loaded with gets the model's task; learning goes on.
    np.testing.assert_array_equal(loaded.get_env().get_attr("task")[0], model.task)  # type: ignore[union-attr]
    loaded.learn(100, reset_num_timesteps=False)
    assert loaded.num_timesteps == 250


def test_set_task() -> None:
    model = make_model(Corridor())
    model.set_task([1.0, 0.5])
    np.testing.assert_array_equal(model.task, [1.0, 0.5])
    np.testing.assert_array_equal(model.replay_buffer.task, [1.0, 0.5])
    np.testing.assert_array_equal(model.get_env().get_attr("task")[0], [1.0, 0.5])  # type: ignore[union-attr]
    assert th.equal(model._task_bar.cpu(), th.tensor([1.0, 0.5, 1.0]))
    for bad in ([1.0], [1.0, np.nan], "ab", [[1.0, 2.0]]):
        with pytest.raises(ValueError, match="Task weights"):
            model.set_task(bad)
    np.testing.assert_array_equal(model.task, [1.0, 0.5])
    with pytest.raises(ValueError, match="target_entropy_ratio"):
        make_model(Corridor(), target_entropy_ratio=0.0)
    with pytest.raises(ValueError, match="sf_loss"):
        make_model(Corridor(), sf_loss="huber")


def test_task_switch_inside_learn() -> None:
    tasks = task_table("reacher")[:2]
    model = make_model("cpesfa/ReacherDiscrete-v0")
    eval_env = Monitor(gym.make("cpesfa/ReacherDiscrete-v0"))
    schedule = TaskScheduleCallback(
        tasks, steps_per_task=100, eval_env=eval_env, eval_freq=50, n_eval_episodes=1
    )
    model.learn(schedule.total_timesteps, callback=schedule)
    assert schedule.evaluations_tasks == [0, 0, 1, 1]
    np.testing.assert_array_equal(model.task, tasks[1])
    np.testing.assert_array_equal(model.replay_buffer.task, tasks[1])
    np.testing.assert_array_equal(eval_env.get_wrapper_attr("task"), tasks[1])


def test_learns_a_corridor() -> None:
    model = make_model(
        Corridor(), gamma=0.9, policy_kwargs={"net_arch": [32], "repr_dim": 4, "encoder_arch": [8]}
    )
    model.learn(1000)
    returns, _ = evaluate_policy(model, Monitor(Corridor()), n_eval_episodes=3, return_episode_rewards=True)
    # Optimum 9 (two steps right, then stay at the right end); a random walk gets about 0.
    assert np.mean(returns) >= 8.0 > random_return(Corridor()) + 5.0


def test_sf_discrete_is_the_ablation_without_policy_representation(tmp_path: Path) -> None:
    runner = CliRunner()
    train = [
        "train", "--algo", "sf_discrete", "--env", "reacher-discrete", "--tasks", "1-2",
        "--steps-per-task", "60", "--eval-episodes", "1", "--no-progress", "-f", os.fspath(tmp_path),
        "-params", "learning_starts:20", "batch_size:16",
    ]  # fmt: skip
    result = runner.invoke(app, train)
    assert result.exit_code == 0, result.output
    (run,) = (tmp_path / "sf_discrete").iterdir()
    model = CPeSFADiscreteSAC.load(run / "cpesfa-ReacherDiscrete-v0.zip")
    assert model.policy.repr_dim == 0 and model.num_timesteps == 120
    shown = runner.invoke(
        app, ["eval", os.fspath(run / "cpesfa-ReacherDiscrete-v0.zip"), "--n-episodes", "1"]
    )
    assert shown.exit_code == 0 and "sf_discrete" in shown.output, shown.output
    fixed = runner.invoke(app, [*train[:-2], "policy_kwargs:{repr_dim:8}"])
    assert fixed.exit_code == 2 and "fixes policy_kwargs.repr_dim" in fixed.output, fixed.output
