"""Successor-feature task environments, registered with Gymnasium under the ``cpesfa/`` namespace.

Each env is one :class:`~sb3_cpesfa.env_records.EnvRecord` given to
:func:`~sb3_cpesfa.env_records.register_env`: its id, entry point, time limit, task table, CLI alias,
run settings and upper bound. Point Maze's module (and so gymnasium-robotics, which is slow to import)
is imported only when the env is first made or one of its names is first read.
"""

import dataclasses
import importlib
from typing import Any

from sb3_cpesfa.env_records import (
    ENV_FAMILIES,
    ENV_RECORDS,
    EnvRecord,
    register_env,
    register_recorded_envs,
)
from sb3_cpesfa.envs.core import SFTaskMixin
from sb3_cpesfa.envs.grid_world import (
    GRID_WORLD_HORIZON,
    SFGridWorldEnv,
    grid_world_optimal_return,
    grid_world_upper_bound,
)
from sb3_cpesfa.envs.mo_adapter import MOTaskWrapper, make_mo_env
from sb3_cpesfa.envs.reacher import (
    REACHER_HORIZON,
    SFReacherDiscreteEnv,
    SFReacherEnv,
    reacher_features,
    reacher_upper_bound,
)
from sb3_cpesfa.tasks import OBJECT_TASKS, REACHER_TASKS

# The run settings of `cpesfa train` (steps per task, evaluations) are settings of the run, not of the
# model, and the same for every algorithm, so that runs of different algorithms compare step for step;
# `--steps-per-task`, `--eval-freq`, `--eval-episodes` (or the same keys in `-conf` or `-params`)
# override them. The paper gives no step counts. Reacher: task 1's learning curve levels off before
# 5000 steps (docs/benchmarks.md, "Reacher task 1 at the defaults"); Point Maze: at least 25 episodes
# of its 800-step limit per task; Grid World: 30000 (docs/benchmarks.md, "Learning curves behind the
# `steps_per_task` defaults"), one evaluation episode, as the env and the deterministic policy are
# deterministic.
# The hyperparameter files' n_timesteps (for rl_zoo3) are the env's 9 tasks x steps_per_task;
# tests/test_zoo.py checks that the two agree.
#: The record of ``cpesfa/Reacher-v0`` (alias ``reacher``): torques, Table 1's Reacher tasks.
REACHER = register_env(
    EnvRecord(
        env_id="cpesfa/Reacher-v0",
        entry_point="sb3_cpesfa.envs.reacher:SFReacherEnv",
        max_episode_steps=REACHER_HORIZON,
        tasks=REACHER_TASKS,
        task_family="reacher",
        alias="reacher",
        steps_per_task=5000,
        eval_freq=1000,
        eval_episodes=5,
        upper_bound="sb3_cpesfa.envs.reacher:reacher_upper_bound",
    )
)
#: The record of ``cpesfa/ReacherDiscrete-v0`` (alias ``reacher-discrete``): 9 discrete torque pairs,
#: every other field as Reacher's.
REACHER_DISCRETE = register_env(
    dataclasses.replace(
        REACHER,
        env_id="cpesfa/ReacherDiscrete-v0",
        entry_point="sb3_cpesfa.envs.reacher:SFReacherDiscreteEnv",
        alias="reacher-discrete",
    )
)
#: The record of ``cpesfa/GridWorld-v0`` (alias ``grid-world``): four moves, the object tasks.
GRID_WORLD = register_env(
    EnvRecord(
        env_id="cpesfa/GridWorld-v0",
        entry_point="sb3_cpesfa.envs.grid_world:SFGridWorldEnv",
        max_episode_steps=GRID_WORLD_HORIZON,
        tasks=OBJECT_TASKS,
        task_family="objects",
        alias="grid-world",
        steps_per_task=30000,
        eval_freq=3000,
        eval_episodes=1,
        upper_bound="sb3_cpesfa.envs.grid_world:grid_world_upper_bound",
    )
)
#: The record of ``cpesfa/PointMaze-v0`` (alias ``point-maze``): a force on a ball, the object tasks.
POINT_MAZE = register_env(
    EnvRecord(
        env_id="cpesfa/PointMaze-v0",
        entry_point="sb3_cpesfa.envs.point_maze:SFPointMazeEnv",
        # point_maze.POINT_MAZE_HORIZON, written out so that the module is not imported here;
        # tests/test_point_maze.py checks that the two agree.
        max_episode_steps=800,
        tasks=OBJECT_TASKS,
        task_family="objects",
        alias="point-maze",
        steps_per_task=20000,
        eval_freq=2000,
        eval_episodes=5,
        upper_bound="sb3_cpesfa.envs.point_maze:point_maze_upper_bound",
    )
)

#: The record of ``cpesfa/PointMazeDiscrete-v0`` (alias ``point-maze-discrete``): Point Maze with the 9
#: discrete forces {-1, 0, 1}^2, for the discrete-action algorithms; every other field as Point Maze's.
POINT_MAZE_DISCRETE = register_env(
    dataclasses.replace(
        POINT_MAZE,
        env_id="cpesfa/PointMazeDiscrete-v0",
        entry_point="sb3_cpesfa.envs.point_maze:SFPointMazeDiscreteEnv",
        alias="point-maze-discrete",
    )
)

_LAZY = {"POINT_MAZE_HORIZON", "SFPointMazeEnv", "SFPointMazeDiscreteEnv", "point_maze_upper_bound"}


def __getattr__(name: str) -> Any:
    # The Point Maze names load gymnasium-robotics only when first used.
    if name in _LAZY:
        return getattr(importlib.import_module("sb3_cpesfa.envs.point_maze"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def register_envs() -> None:
    """Register every env record with Gymnasium where Gymnasium's registry lacks it (idempotent)."""
    register_recorded_envs()


__all__ = [
    "ENV_FAMILIES",
    "ENV_RECORDS",
    "GRID_WORLD",
    "POINT_MAZE",
    "POINT_MAZE_DISCRETE",
    "POINT_MAZE_HORIZON",
    "REACHER",
    "REACHER_DISCRETE",
    "EnvRecord",
    "MOTaskWrapper",
    "SFGridWorldEnv",
    "SFPointMazeDiscreteEnv",
    "SFPointMazeEnv",
    "SFReacherDiscreteEnv",
    "SFReacherEnv",
    "SFTaskMixin",
    "grid_world_optimal_return",
    "grid_world_upper_bound",
    "make_mo_env",
    "point_maze_upper_bound",
    "reacher_features",
    "reacher_upper_bound",
    "register_env",
    "register_envs",
]
