"""Successor-feature task environments, registered with Gymnasium under the ``cpesfa/`` namespace."""

import importlib
from typing import Any

from gymnasium.envs.registration import register, registry

from sb3_cpesfa.envs.core import SFTaskMixin
from sb3_cpesfa.envs.grid_world import (
    GRID_WORLD_HORIZON,
    SFGridWorldEnv,
    grid_world_optimal_return,
    grid_world_upper_bound,
)
from sb3_cpesfa.envs.mo_adapter import MOTaskWrapper, make_mo_env
from sb3_cpesfa.envs.reacher import (
    SFReacherDiscreteEnv,
    SFReacherEnv,
    reacher_features,
    reacher_upper_bound,
)

#: Environment ids registered by this package, with the task family of each.
ENV_FAMILIES: dict[str, str] = {
    "cpesfa/Reacher-v0": "reacher",
    "cpesfa/ReacherDiscrete-v0": "reacher",
    "cpesfa/GridWorld-v0": "objects",
    "cpesfa/PointMaze-v0": "objects",
}

_ENTRY_POINTS = {
    "cpesfa/Reacher-v0": ("sb3_cpesfa.envs.reacher:SFReacherEnv", 50),
    "cpesfa/ReacherDiscrete-v0": ("sb3_cpesfa.envs.reacher:SFReacherDiscreteEnv", 50),
    "cpesfa/GridWorld-v0": ("sb3_cpesfa.envs.grid_world:SFGridWorldEnv", GRID_WORLD_HORIZON),
    # point_maze.POINT_MAZE_HORIZON; the module is imported lazily (importing gymnasium-robotics takes
    # about 0.7 s here), tests/test_point_maze.py checks the two agree.
    "cpesfa/PointMaze-v0": ("sb3_cpesfa.envs.point_maze:SFPointMazeEnv", 800),
}

_LAZY = {"POINT_MAZE_HORIZON", "SFPointMazeEnv", "point_maze_upper_bound"}


def __getattr__(name: str) -> Any:
    # The Point Maze names load gymnasium-robotics only when first used.
    if name in _LAZY:
        return getattr(importlib.import_module("sb3_cpesfa.envs.point_maze"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def register_envs() -> None:
    """Register the package's envs with Gymnasium (idempotent)."""
    for env_id, (entry_point, max_steps) in _ENTRY_POINTS.items():
        if env_id not in registry:
            register(id=env_id, entry_point=entry_point, max_episode_steps=max_steps)


register_envs()

__all__ = [
    "ENV_FAMILIES",
    "POINT_MAZE_HORIZON",
    "MOTaskWrapper",
    "SFGridWorldEnv",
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
    "register_envs",
]
