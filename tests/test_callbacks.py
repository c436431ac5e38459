"""The TaskScheduleCallback in a learn(): SB3's own EvalCallback follows its task, and each task
records its wall time."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv
from toy_envs import LineEnv

from sb3_cpesfa import TaskScheduleCallback

TASKS = [[1.0, 0.0], [0.0, 1.0]]


class _Record(BaseCallback):
    """EvalCallback's ``callback_after_eval``: what the parent evaluated, right after each evaluation."""

    def __init__(self) -> None:
        super().__init__()
        self.rows: list[dict[str, Any]] = []

    def _on_step(self) -> bool:
        parent = self.parent
        assert isinstance(parent, EvalCallback)
        task = parent.eval_env.get_attr("task")[0]
        self.rows.append(
            {
                "step": parent.num_timesteps,
                "task": list(task),
                "last": parent.last_mean_reward,
                "best": parent.best_mean_reward,
            }
        )
        return True


@pytest.mark.parametrize("eval_first", [True, False], ids=["eval-before-schedule", "eval-after-schedule"])
def test_sb3_eval_callback_follows_the_schedule(tmp_path: Path, eval_first: bool) -> None:
    model = SAC("MlpPolicy", DummyVecEnv([LineEnv]), learning_starts=10_000, seed=0)
    record = _Record()
    evaluation = EvalCallback(
        DummyVecEnv([lambda: Monitor(LineEnv())]),
        eval_freq=20,
        n_eval_episodes=1,
        best_model_save_path=str(tmp_path),
        callback_after_eval=record,
        verbose=0,
    )
    schedule = TaskScheduleCallback(TASKS, steps_per_task=40)
    callbacks = [evaluation, schedule] if eval_first else [schedule, evaluation]
    model.learn(schedule.total_timesteps, callback=callbacks)
    assert [row["step"] for row in record.rows] == [20, 40, 60, 80]
    # Each evaluation is of the task being trained; the one at step 40 is the end of task 1.
    assert [row["task"] for row in record.rows] == [TASKS[0], TASKS[0], TASKS[1], TASKS[1]]
    # The best model starts again with each task: the first evaluation of task 2 is its best so far.
    assert record.rows[2]["best"] == record.rows[2]["last"]
    assert schedule.followers == [(evaluation, eval_first)]
    assert (tmp_path / "best_model.zip").exists()


def test_callbacks_without_an_sf_eval_env_are_left_alone() -> None:
    model = SAC("MlpPolicy", DummyVecEnv([LineEnv]), learning_starts=10_000, seed=0)
    schedule = TaskScheduleCallback(TASKS, steps_per_task=20)
    other = EvalCallback(DummyVecEnv([lambda: Monitor(LineEnv())]), eval_freq=0)
    other.eval_env = None  # type: ignore[assignment]  # e.g. a callback that has none
    model.learn(schedule.total_timesteps, callback=[schedule, other])
    assert schedule.followers == []
    np.testing.assert_array_equal(model.get_env().get_attr("task")[0], TASKS[1])


def test_each_task_records_its_wall_time() -> None:
    model = SAC("MlpPolicy", DummyVecEnv([LineEnv]), learning_starts=10_000, seed=0)
    schedule = TaskScheduleCallback(TASKS, steps_per_task=40, on_task_end=lambda _: time.sleep(0.05))
    model.learn(schedule.total_timesteps, callback=schedule)
    ended = list(schedule.task_wall_times_s.values())
    assert sorted(schedule.task_wall_times_s) == list(range(len(TASKS)))
    assert all(seconds >= 0.05 for seconds in ended)  # the task-end hook's time counts to its task
