"""Train CPeSFA-SAC on Reacher tasks 1 and 2 in sequence and print the evaluations (minutes on a CPU)."""

import gymnasium as gym
import torch
from stable_baselines3.common.monitor import Monitor

import sb3_cpesfa  # noqa: F401  (registers the environments)
from sb3_cpesfa import CPeSFASAC, TaskScheduleCallback, tasks_from_spec
from sb3_cpesfa.tasks import format_task

torch.set_num_threads(1)  # small networks: one thread is fastest on a small CPU
ids, weights = tasks_from_spec("reacher", "1-2")
model = CPeSFASAC("MlpPolicy", gym.make("cpesfa/Reacher-v0"), gamma=0.95, seed=0)
schedule = TaskScheduleCallback(
    weights, steps_per_task=3_000, eval_env=Monitor(gym.make("cpesfa/Reacher-v0")), eval_freq=1_000, verbose=1
)
model.learn(schedule.total_timesteps, callback=schedule)
for step, task, returns in zip(
    schedule.evaluations_timesteps, schedule.evaluations_tasks, schedule.evaluations_results, strict=True
):
    w = format_task(weights[task])
    print(f"step {step:6d}  task {ids[task]} {w}: mean return {sum(returns) / len(returns):6.2f}")
