"""Render the Grid World and Point Maze envs at their start state to ``docs/grid_world.png`` and
``docs/point_maze.png``.

Run from the repository root: ``python docs/make_env_pictures.py``.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import matplotlib.image

import sb3_cpesfa  # noqa: F401  (registers the envs and picks a headless MuJoCo backend)

#: Env id -> picture file name, next to this script.
PICTURES = {"cpesfa/GridWorld-v0": "grid_world.png", "cpesfa/PointMaze-v0": "point_maze.png"}


def render_start(env_id: str, path: Path, seed: int = 0) -> None:
    """
    Reset an env and save its ``rgb_array`` frame.

    :param env_id: A registered env id.
    :param path: Where to write the PNG.
    :param seed: The reset seed.
    """
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=seed)
    frame = env.render()
    env.close()
    matplotlib.image.imsave(path, frame)


def main() -> None:
    """Write every picture of :data:`PICTURES`."""
    out_dir = Path(__file__).resolve().parent
    for env_id, name in PICTURES.items():
        render_start(env_id, out_dir / name)
        print(f"{env_id} -> {out_dir / name}")


if __name__ == "__main__":
    main()
