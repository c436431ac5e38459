"""gymnasium-robotics' maze parts, imported without the notice it prints on import.

gymnasium-robotics 1.2.1-1.4.2 print, on stderr at import, a Farama notice that the reward functions
of its Adroit hand envs changed. It concerns only those envs, not the maze that Point Maze is built
on, so this module imports the package with that one notice held back; anything else the import
prints is passed on.
"""

from __future__ import annotations

import contextlib
import io
import sys


def _import_without_notice() -> None:
    captured = io.StringIO()
    with contextlib.redirect_stderr(captured):
        import gymnasium_robotics  # noqa: F401  (registers its envs; prints the notice)
    try:
        from farama_notifications import notifications

        known = {str(text) for text in notifications.get("gymnasium_robotics", {}).values()}
    except ImportError:
        known = set()
    rest = [line for line in captured.getvalue().splitlines() if line.strip() and line not in known]
    if rest:
        print("\n".join(rest), file=sys.stderr)


_import_without_notice()

from gymnasium_robotics.envs.maze import point_maze  # noqa: E402
from gymnasium_robotics.envs.maze.maps import GOAL, RESET  # noqa: E402
from gymnasium_robotics.envs.maze.maze_v4 import Maze  # noqa: E402
from gymnasium_robotics.envs.maze.point import PointEnv  # noqa: E402

__all__ = ["GOAL", "RESET", "Maze", "PointEnv", "point_maze"]
