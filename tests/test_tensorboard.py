"""What a run writes to SB3's logger, and so to TensorBoard: every evaluation at its own step, the
per-task score, Q(s0, a0) beside the measured discounted return, GPI's evaluations, ψ's loss by part
and the library."""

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
from stable_baselines3.common.vec_env import DummyVecEnv
from tensorboard.backend.event_processing.event_accumulator import SCALARS, EventAccumulator
from toy_envs import Corridor, LineEnv
from typer.testing import CliRunner

from sb3_cpesfa import SFDQN, CPeSFASAC, PeSFA, TaskScheduleCallback
from sb3_cpesfa.common.buffers import PhiReplayBufferSamples
from sb3_cpesfa.common.gradient_step import Steps
from sb3_cpesfa.common.soft_sf import critic_loss
from sb3_cpesfa.common.value_estimates import EpisodeStarts
from sb3_cpesfa.cpesfa_sac.cpesfa_sac import TRAIN_LOGS

ENV = "cpesfa-Reacher-v0"
TINY = {"net_arch": [16], "repr_dim": 4, "encoder_arch": [8]}
TINY_NETS = "policy_kwargs:{net_arch:[16],repr_dim:4,encoder_arch:[8]}"


def _scalars(accumulator: EventAccumulator, tag: str) -> tuple[list[int], np.ndarray]:
    events = accumulator.Scalars(tag)
    return [event.step for event in events], np.array([event.value for event in events])


@pytest.fixture(scope="module")
def tb_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, EventAccumulator]:
    """``cpesfa train --env reacher --tasks 1-2 --steps-per-task 300 --eval-freq 100 -tb DIR
    --eval-gpi`` (tiny networks): its run folder and its TensorBoard event file, read."""
    root = tmp_path_factory.mktemp("tb")
    args = [
        "train", "--env", "reacher", "--tasks", "1-2", "--steps-per-task", "300", "--eval-freq", "100",
        "--eval-episodes", "2", "--eval-gpi", "--seed", "0", "--no-progress",
        "-f", os.fspath(root / "logs"), "-tb", os.fspath(root / "tb"),
        "-params", TINY_NETS, "learning_starts:50", "batch_size:32",
    ]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    event_files = sorted((root / "tb").rglob("events.out.tfevents.*"))
    assert len(event_files) == 1, event_files
    accumulator = EventAccumulator(os.fspath(event_files[0]), size_guidance={SCALARS: 0})
    accumulator.Reload()
    return root / "logs" / "cpesfa_sac" / f"{ENV}_1", accumulator


def test_every_evaluation_is_in_tensorboard_at_its_own_step(tb_run: tuple[Path, EventAccumulator]) -> None:
    folder, accumulator = tb_run
    with np.load(folder / "evaluations.npz") as data:
        timesteps, results, results_gpi = data["timesteps"], data["results"], data["results_gpi"]
    assert timesteps.tolist() == [100, 200, 300, 400, 500, 600]
    steps, means = _scalars(accumulator, "eval/mean_reward")
    assert steps == timesteps.tolist()
    np.testing.assert_allclose(means, results.mean(axis=1), rtol=1e-5)
    steps, means = _scalars(accumulator, "eval/mean_reward_gpi")
    assert steps == timesteps.tolist()
    np.testing.assert_allclose(means, results_gpi.mean(axis=1), rtol=1e-5)
    steps, positions = _scalars(accumulator, "task/index")
    assert positions[np.isin(steps, timesteps)].tolist() == [0, 0, 0, 1, 1, 1]


def test_the_score_of_each_task_is_its_mean_return_over_its_bound(
    tb_run: tuple[Path, EventAccumulator],
) -> None:
    _, accumulator = tb_run
    env = gym.make("cpesfa/Reacher-v0")
    bounds = [env.unwrapped.upper_bound(w) for w in ([1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0])]  # type: ignore[attr-defined]
    env.close()
    steps, means = _scalars(accumulator, "eval/mean_reward")
    score_steps, scores = _scalars(accumulator, "eval/score")
    assert score_steps == steps
    np.testing.assert_allclose(scores, means / np.repeat(bounds, 3), rtol=1e-5)
    assert _scalars(accumulator, "eval/score_task_1")[0] == [100, 200, 300]
    assert _scalars(accumulator, "eval/score_task_2")[0] == [400, 500, 600]
    np.testing.assert_allclose(_scalars(accumulator, "eval/score_task_2")[1], scores[3:], rtol=1e-6)
    assert _scalars(accumulator, "eval/score_gpi")[0] == steps


def test_q_of_the_first_state_and_action_beside_the_measured_discounted_return(
    tb_run: tuple[Path, EventAccumulator],
) -> None:
    _, accumulator = tb_run
    for suffix in ("", "_gpi"):
        steps, measured = _scalars(accumulator, f"eval/discounted_return{suffix}")
        q_steps, estimated = _scalars(accumulator, f"eval/q_s0_a0{suffix}")
        error_steps, error = _scalars(accumulator, f"eval/q_s0_a0_error{suffix}")
        assert steps == q_steps == error_steps == [100, 200, 300, 400, 500, 600]
        np.testing.assert_allclose(error, estimated - measured, rtol=1e-4, atol=1e-5)
    # Reacher's rewards are at most 1 a step: a discounted return is below the undiscounted one's bound
    assert np.all(_scalars(accumulator, "eval/discounted_return")[1] < 50.0)


def test_the_losses_by_part_and_the_library(tb_run: tuple[Path, EventAccumulator]) -> None:
    _, accumulator = tb_run
    steps, _ = _scalars(accumulator, "sf/psi_loss_task")
    assert steps and min(steps) >= 50  # from the first gradient step on
    fit_steps, fit = _scalars(accumulator, "library/fit_loss")
    assert fit_steps and min(fit_steps) > 300 and np.all(fit >= 0)  # task 1's actor is fitted in task 2
    size_steps, sizes = _scalars(accumulator, "library/size")
    assert sizes[np.array(size_steps) <= 300].max() == 0 and sizes[np.array(size_steps) > 300].min() == 1
    assert "train/critic_loss" in accumulator.Tags()["scalars"]


def test_the_critic_loss_parts_are_the_task_and_the_library_losses() -> None:
    model = CPeSFASAC("MlpPolicy", LineEnv(), policy_kwargs=TINY, learning_starts=20, batch_size=16, seed=0)
    schedule = TaskScheduleCallback([[1.0, 0.0], [0.0, 1.0]], steps_per_task=40)
    model.learn(schedule.total_timesteps, callback=schedule)
    assert len(model.library) == 2
    data = model.replay_buffer.sample(16)
    ent_coef = th.tensor(0.1)
    rows = model.critic.actor_rows(model._actor_layers)
    target = model.sf_target(data, ent_coef)
    model.library.actors()
    th.manual_seed(3)
    library = model._library_batch_at(model.library.sample(2), len(data.observations))
    with th.no_grad():
        steps = Steps(model._step.module, functional=False)
        targets = type(model).library_target_function(
            steps, model, data, library, ent_coef, model._target_bounds()
        )
    joint, (_, library_part) = critic_loss(
        model.actor, model.critic, type(model).pairs_psi, rows, data.observations, data.actions, target,
        model._loss_metric, library, targets,
    )  # fmt: skip
    th.manual_seed(3)
    index = model.library.sample(2)
    chi = model.critic.represent(model._actor_layers)
    task_part = model.sf_critic_loss(
        type(model).pairs_psi(model.critic, data.observations, data.actions, chi), target
    )
    assert library_part.item() == pytest.approx(model.library_loss(data, ent_coef, index).item(), rel=1e-5)
    assert (joint - library_part).item() == pytest.approx(task_part.item(), rel=1e-5)
    assert not library_part.requires_grad


def _filled(compile_update: bool) -> CPeSFASAC:
    model = CPeSFASAC(
        "MlpPolicy", LineEnv(), policy_kwargs=TINY, learning_starts=64, batch_size=32, seed=0,
        compile_update=compile_update, library_train_freq=1,
    )  # fmt: skip
    model.learn(64)  # no gradient step yet
    model.snapshot_policy()  # one library policy to fit in every step
    return model


def test_the_program_of_a_compiled_step_gives_the_library_part_too(monkeypatch: pytest.MonkeyPatch) -> None:
    """The functional path (``torch.func``, what ``compile_update`` compiles; run uncompiled here)
    returns the library's part of the critic loss as the eager step does."""
    eager, functional = _filled(False), _filled(True)
    ran: list[object] = []

    def uncompiled(key: object) -> Any:
        ran.append(key)
        return functional._step.function

    monkeypatch.setattr(functional._step, "_program", uncompiled)
    logs: list[dict[str, list[float]]] = [{key: [] for key in TRAIN_LOGS} for _ in range(2)]
    for _ in range(3):
        data = eager.replay_buffer.sample(eager.batch_size)
        assert isinstance(data, PhiReplayBufferSamples)
        for model, log in zip((eager, functional), logs, strict=True):
            with th.random.fork_rng():  # both models draw the same noise and library policies
                model._train_step(data, log)
    assert ran == [1, 1]  # the functional program (fitting one library policy) ran after the eager first step
    assert len(logs[0]["library/fit_loss"]) == len(logs[1]["library/fit_loss"]) == 3
    np.testing.assert_allclose(logs[1]["library/fit_loss"], logs[0]["library/fit_loss"], rtol=1e-4)
    np.testing.assert_allclose(logs[1]["sf/psi_loss_task"], logs[0]["sf/psi_loss_task"], rtol=1e-4)


class _Constant:
    """A policy that always takes the same action, seen through SB3's ``predict``."""

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> Any:
        return np.ones((len(observation), 1), dtype=np.float32), None


@pytest.mark.parametrize("gamma", [1.0, 0.5])
def test_episode_starts_measure_the_discounted_return_of_each_episode(gamma: float) -> None:
    venv = DummyVecEnv([lambda: Monitor(LineEnv(task=[1.0, 0.0]))])
    venv.seed(0)
    starts = EpisodeStarts(venv.num_envs, gamma)
    returns, _ = evaluate_policy(
        _Constant(), venv, n_eval_episodes=3, return_episode_rewards=True, callback=starts, warn=False
    )
    reference, env = [], LineEnv(task=[1.0, 0.0])
    first_obs = []
    for episode in range(3):
        obs, _ = env.reset(seed=0 if episode == 0 else None)
        first_obs.append(obs)
        total, discount, done = 0.0, 1.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(np.ones(1, dtype=np.float32))
            total, discount, done = (
                total + discount * float(reward),
                discount * gamma,
                terminated or truncated,
            )
        reference.append(total)
    np.testing.assert_allclose(starts.discounted_returns, reference, rtol=1e-6)  # float32 rewards
    if gamma == 1.0:
        np.testing.assert_allclose(starts.discounted_returns, returns, rtol=1e-5)  # Monitor rounds to 1e-6
    np.testing.assert_allclose([obs for obs, _ in starts.starts], first_obs)
    assert all(action.tolist() == [1.0] for _, action in starts.starts)


def test_upper_bounds_must_be_one_per_task() -> None:
    with pytest.raises(ValueError, match=r"upper_bounds must be one number \(or None\) per task \(2\)"):
        TaskScheduleCallback([[1.0, 0.0], [0.0, 1.0]], steps_per_task=10, upper_bounds=[1.0])
    schedule = TaskScheduleCallback([[1.0, 0.0], [0.0, 1.0]], steps_per_task=10, upper_bounds=[2, None])
    assert schedule.upper_bounds == [2.0, None]


TINY_PESFA = {"net_arch": [16], "repr_dim": 4, "encoder_arch": [8], "decoder_arch": [8]}


@pytest.mark.parametrize(
    ("cls", "kwargs", "parts"),
    [
        (SFDQN, {}, {"sf/psi_loss_task": "train/loss"}),
        (
            PeSFA,
            {"repr_batch_size": 8, "policy_kwargs": TINY_PESFA},
            {"sf/psi_loss_task": "train/sf_loss", "sf/representation_loss": "train/aux_loss"},
        ),
    ],
)
def test_value_based_models_log_their_loss_by_part(
    cls: type, kwargs: dict[str, Any], parts: dict[str, str]
) -> None:
    model = cls("MlpPolicy", Corridor(), learning_starts=20, batch_size=16, seed=0, **kwargs)
    model.learn(40)
    model.train(gradient_steps=2, batch_size=16)  # its values stay in the logger until the next dump
    logged = model.logger.name_to_value
    for sf_key, train_key in parts.items():
        assert logged[sf_key] == logged[train_key]


def test_a_schedule_without_bounds_takes_the_eval_envs_own() -> None:
    w = [[0.0, 1.0, 0.0, 0.0]]
    reacher = gym.make("cpesfa/Reacher-v0")
    schedule = TaskScheduleCallback(w, steps_per_task=10, eval_env=reacher)
    assert schedule._upper_bound(0) == pytest.approx(reacher.unwrapped.upper_bound(w[0]))  # type: ignore[attr-defined]
    assert TaskScheduleCallback([[1.0, 0.0]], steps_per_task=10, eval_env=LineEnv())._upper_bound(0) is None
