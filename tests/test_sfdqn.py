"""SF-DQN: one ψ head per task, GPI acting, save/load of every head (smoke, tasks, GPI, learning)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from torch import nn
from toy_envs import Corridor, random_return, sample_obs

import sb3_cpesfa  # noqa: F401  (registers the environments)
from sb3_cpesfa import PhiReplayBuffer, TaskScheduleCallback, task_table
from sb3_cpesfa.pesfa import PeSFA
from sb3_cpesfa.sfdqn import SFDQN, GPISFNetwork

ENVS = [("cpesfa/ReacherDiscrete-v0", "reacher"), ("cpesfa/GridWorld-v0", "objects")]
OBJECTS = task_table("objects")


def make_model(env: gym.Env | str, **kwargs: Any) -> SFDQN:
    kwargs.setdefault("policy_kwargs", {"net_arch": [32]})
    return SFDQN(
        "MlpPolicy",
        env,
        seed=0,
        learning_starts=50,
        batch_size=32,
        train_freq=1,
        target_update_interval=50,
        **kwargs,
    )


def head_params(model: SFDQN, index: int) -> list[th.Tensor]:
    return [p.detach().clone() for p in model.q_net.heads[index].parameters()]


@pytest.mark.parametrize(("env_id", "family"), ENVS)
@pytest.mark.parametrize("target_action", ["gpi", "greedy"])
def test_smoke(env_id: str, family: str, target_action: str) -> None:
    model = make_model(env_id, target_action=target_action)
    model.learn(150)
    assert isinstance(model.q_net, GPISFNetwork) and isinstance(model.replay_buffer, PhiReplayBuffer)
    n_actions, d = int(model.action_space.n), model.phi_dim
    obs = sample_obs(model)
    model.set_task(task_table(family)[1])  # a second head
    psi, q = model.successor_features(obs), model.q_values(obs)
    assert psi.shape == (6, 2, n_actions, d) and q.shape == (6, 2, n_actions)
    np.testing.assert_allclose(q, psi @ model.task, rtol=1e-5)
    actions, _ = model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(actions, q.max(axis=1).argmax(axis=1))  # GPI
    np.testing.assert_allclose(model.q_values(obs, actions), q[np.arange(6), :, actions], rtol=1e-6)
    with pytest.raises(ValueError, match="integer actions"):
        model.q_values(obs, np.zeros(3, dtype=np.int64))


def test_new_tasks_add_heads_and_known_tasks_reuse_them() -> None:
    model = make_model("cpesfa/GridWorld-v0", task=OBJECTS[0])
    assert (model.n_heads, model.head) == (1, 0)
    model.learn(100)
    obs = sample_obs(model)
    model.set_task(OBJECTS[1])  # new: a copy of the head of the task being left
    assert (model.n_heads, model.head) == (2, 1)
    psi = model.successor_features(obs)
    np.testing.assert_array_equal(psi[:, 1], psi[:, 0])
    np.testing.assert_array_equal(model.sf_tasks, OBJECTS[:2])
    assert len(model.policy.optimizer.param_groups) == 2  # the new head is trained
    model.set_task(OBJECTS[0].tolist())  # known (any array-like): its own head again
    assert (model.n_heads, model.head) == (2, 0)
    model.set_task(OBJECTS[1] + 1e-12)  # equal up to float rounding
    assert (model.n_heads, model.head) == (2, 1)
    for bad in ([1.0, 2.0], [np.inf, 0, 0, 0], "abcd"):
        with pytest.raises(ValueError, match="Task weights"):
            model.set_task(bad)
        with pytest.raises(ValueError, match="Task weights"):
            model.task_index(bad)
    assert (model.n_heads, model.head) == (2, 1)
    assert (model.task_index(OBJECTS[0]), model.task_index(OBJECTS[2])) == (0, None)
    with pytest.raises(ValueError, match="target_action"):
        make_model("cpesfa/GridWorld-v0", target_action="max")


def set_head_output(head: nn.Module, psi: np.ndarray) -> None:
    """Make a ψ head output ``psi`` (shape (n_actions, d)) at every state."""
    last = [m for m in head.modules() if isinstance(m, nn.Linear)][-1]
    with th.no_grad():
        last.weight.zero_()
        last.bias.copy_(th.as_tensor(psi.reshape(-1), dtype=th.float32))


def test_gpi_picks_the_best_stored_policy() -> None:
    model = make_model("cpesfa/GridWorld-v0", task=OBJECTS[0])
    model.set_task(OBJECTS[1])
    w = np.array([1.0, 1.0, 0.0, 0.0])
    model.set_task(w)  # three heads
    # Head i's ψ at every state, one row per action (UP, RIGHT, DOWN, LEFT).
    heads = [
        np.array([[2.0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]]),  # Q under w: [2, 0, 0, 0]
        np.array([[0.0, 0, 0, 0], [0, 0, 0, 0], [1, 2, 0, 0], [0, 0, 0, 0]]),  # [0, 0, 3, 0]
        np.array(
            [[1.0, 0, 0, 0], [1, 1, 0, 0], [0, 0, 0, 0], [0, 0, 1, 0]]
        ),  # [1, 2, 0, 0]: the current head
    ]
    for head, psi in zip(model.q_net.heads, heads, strict=True):
        set_head_output(head, psi)
    obs = sample_obs(model, 3)
    # The current head alone would go RIGHT; GPI takes DOWN from head 1 (max_i Q_i = [2, 2, 3, 0]).
    assert (model.q_values(obs)[:, model.head].argmax(axis=1) == 1).all()
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], [2, 2, 2])
    model.set_task(
        OBJECTS[0]
    )  # known task, w = [1, 0, 0, 10]: Q_i = [2, 0, 0, 0], [0, 0, 1, 0], [1, 1, 0, 0]
    assert model.n_heads == 3
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], [0, 0, 0])
    np.testing.assert_allclose(
        model.q_values(obs, w=[0, 0, 1, 0])[0], [[0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1]]
    )


def test_task_switch_inside_learn_trains_only_the_current_head() -> None:
    tasks = OBJECTS[[0, 1, 0]]
    model = make_model("cpesfa/GridWorld-v0")
    snapshots: dict[int, list[th.Tensor]] = {}
    schedule = TaskScheduleCallback(
        tasks,
        steps_per_task=100,
        eval_env=Monitor(gym.make("cpesfa/GridWorld-v0")),
        eval_freq=100,
        n_eval_episodes=1,
        on_task_end=lambda index: snapshots.update({index: head_params(model, model.head)}),
    )
    model.learn(schedule.total_timesteps, callback=schedule)
    assert schedule.evaluations_tasks == [0, 1, 2]
    assert (model.n_heads, model.head) == (2, 0)
    np.testing.assert_array_equal(model.sf_tasks, OBJECTS[:2])
    # Head 1 was trained during task 2 only: it is unchanged by the last task.
    for before, after in zip(snapshots[1], head_params(model, 1), strict=True):
        assert th.equal(before, after)
    assert any(not th.equal(a, b) for a, b in zip(snapshots[0], head_params(model, 0), strict=True))


def test_save_load_round_trip(tmp_path: Any) -> None:
    model = make_model("cpesfa/ReacherDiscrete-v0", task=task_table("reacher")[0])
    model.learn(100)
    model.set_task(task_table("reacher")[1])
    model.learn(100, reset_num_timesteps=False)
    obs = sample_obs(model)
    model.save(tmp_path / "model.zip")
    loaded = SFDQN.load(tmp_path / "model.zip", env=gym.make("cpesfa/ReacherDiscrete-v0"))
    assert (loaded.n_heads, loaded.head) == (2, 1)
    np.testing.assert_array_equal(loaded.sf_tasks, model.sf_tasks)
    np.testing.assert_array_equal(loaded.task, model.task)
    np.testing.assert_array_equal(loaded.q_values(obs), model.q_values(obs))
    np.testing.assert_array_equal(
        loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0]
    )
    saved_state = model.policy.optimizer.state_dict()["state"]
    assert loaded.policy.optimizer.state_dict()["state"].keys() == saved_state.keys()
    loaded.learn(100, reset_num_timesteps=False)
    loaded.set_task(task_table("reacher")[2])  # a third head after loading
    assert loaded.n_heads == 3
    loaded.learn(60, reset_num_timesteps=False)


def test_learns_a_corridor_and_transfers_by_gpi() -> None:
    model = make_model(Corridor(task=[1.0, -1.0]), gamma=0.9, exploration_fraction=0.5)
    model.learn(800)
    returns, _ = evaluate_policy(model, Monitor(Corridor(task=[1.0, -1.0])), return_episode_rewards=True)
    # Optimum 9 (two steps left, then stay at the left end); a random walk gets about 0.
    assert np.mean(returns) >= 8.0 > random_return(Corridor(task=[1.0, -1.0])) + 5.0
    # A new task whose best policy is the stored one: GPI acts well before any training on it.
    model.set_task([1.0, 0.0])
    returns, _ = evaluate_policy(model, Monitor(Corridor(task=[1.0, 0.0])), return_episode_rewards=True)
    assert np.mean(returns) >= 8.0


class EpsilonLog(BaseCallback):
    """ε after every env step (SB3's DQN updates it in ``_on_step``, before the callbacks)."""

    def __init__(self) -> None:
        super().__init__()
        self.eps: list[float] = []

    def _on_step(self) -> bool:
        self.eps.append(float(self.model.exploration_rate))  # type: ignore[attr-defined]
        return True


@pytest.mark.parametrize("algo", [SFDQN, PeSFA])
@pytest.mark.parametrize("restart", [True, False])
def test_epsilon_restarts_at_every_task_switch(algo: type, restart: bool) -> None:
    model = algo(
        "MlpPolicy",
        "cpesfa/GridWorld-v0",
        policy_kwargs={"net_arch": [16]},
        learning_starts=1000,  # no training: only the schedule matters here
        exploration_fraction=0.1,  # a decay over 30 of the 300 steps
        exploration_restart=restart,
        seed=0,
    )
    assert model.exploration_restart is restart
    schedule = TaskScheduleCallback(OBJECTS[[0, 1, 2]], steps_per_task=100)
    log = EpsilonLog()
    model.learn(schedule.total_timesteps, callback=[schedule, log])
    eps = np.array(log.eps)  # eps[k]: ε after env step k (the callbacks run before DQN's _on_step)
    assert eps[1] > 0.95 and eps[31:100].max() == pytest.approx(0.05)  # task 1: 1 -> 0.05 by step 30
    if restart:  # each switch starts the decay again from 1, counted from the task's first step
        assert model.task_start_timestep == 200
        for start in (100, 200):
            assert eps[start] == pytest.approx(1.0)  # the switch's step: 0 steps into the new task
            np.testing.assert_allclose(eps[start + 1 : start + 100], eps[1:100], atol=1e-6)
    else:  # SB3's DQN: one decay over the whole learn()
        assert eps[31:].max() == pytest.approx(0.05)


def test_exploration_restart_must_be_a_bool() -> None:
    with pytest.raises(ValueError, match="exploration_restart must be True or False"):
        SFDQN("MlpPolicy", "cpesfa/GridWorld-v0", exploration_restart="yes")  # type: ignore[arg-type]
