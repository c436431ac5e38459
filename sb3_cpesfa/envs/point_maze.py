"""Point Maze with three object types and a goal as a successor-feature task env (paper appendix A, Fig. 6c).

The ball, its physics and the maze walls are gymnasium-robotics' (``PointEnv`` on ``point.xml``, walls built
by ``Maze.make_maze``); this module adds the objects, the goal, the features and a flat observation.
"""

from __future__ import annotations

import collections
import os
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from sb3_cpesfa.envs.core import NINE_ACTIONS, SFTaskMixin
from sb3_cpesfa.envs.grid_world import N_OBJECT_TYPES, GridLayout, parse_grid_map
from sb3_cpesfa.envs.robotics import GOAL, RESET, Maze, PointEnv, point_maze
from sb3_cpesfa.tasks import task_table, validate_task

#: The maze, outer walls included, in the legend of :data:`~sb3_cpesfa.envs.grid_world.GRID_WORLD_MAP`
#: (``#`` wall, ``S`` start, ``G`` goal, ``1``/``2``/``3`` an object of that type at the cell's centre).
#: Cells are 1 m squares; row 0 is the top (largest y), column 0 the left (smallest x).
POINT_MAZE_MAP: tuple[str, ...] = (
    "########",
    "#S.1#2.#",
    "#.#..#3#",
    "#2..#..#",
    "#.#3.1.#",
    "#1.2#3##",
    "#3.2.1G#",
    "########",
)
#: Episode length (the registered time limit). At the ball's top speed (5 m/s per axis, 0.01 s a step)
#: a cell takes at least 20 steps; a simple waypoint controller needs about 630 steps for the shortest
#: tour of all 12 objects and the goal (28 cells).
POINT_MAZE_HORIZON = 800
#: An object is picked up when the ball's centre comes within this distance (m) of the object's centre.
OBJECT_RADIUS = 0.3
#: The goal is reached within this distance (m) of its centre (gymnasium-robotics' success distance).
GOAL_RADIUS = 0.45
#: Half-width (m) of the uniform noise added to the start position, per axis, at every reset.
START_NOISE = 0.1
#: Marker shape and colour of each object type (types 1, 2, 3), as in the Grid World: red sphere,
#: blue box, yellow cylinder.
OBJECT_MARKERS: tuple[tuple[mujoco.mjtGeom, tuple[float, float, float, float]], ...] = (
    (mujoco.mjtGeom.mjGEOM_SPHERE, (0.9, 0.15, 0.15, 1.0)),
    (mujoco.mjtGeom.mjGEOM_BOX, (0.15, 0.35, 0.95, 1.0)),
    (mujoco.mjtGeom.mjGEOM_CYLINDER, (0.95, 0.85, 0.1, 1.0)),
)
#: Size of an object marker (m).
MARKER_SIZE = 0.15
#: Top-down camera over the whole maze.
_CAMERA = {"distance": 9.5, "elevation": -90.0, "azimuth": 90.0, "lookat": np.zeros(3)}
#: Wall height and cell size, as gymnasium-robotics' ``PointMazeEnv``.
_MAZE_HEIGHT, _MAZE_SCALING = 0.4, 1.0
_POINT_XML = os.path.join(os.path.dirname(point_maze.__file__), "..", "assets", "point", "point.xml")


def _reachable(layout: GridLayout) -> set[tuple[int, int]]:
    """The free cells connected to the start by 4-neighbour moves (the ball cannot cross a wall cell)."""
    seen = {layout.start}
    queue = collections.deque([layout.start])
    while queue:
        x, y = queue.popleft()
        for nxt in ((x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)):
            inside = 0 <= nxt[0] < layout.width and 0 <= nxt[1] < layout.height
            if inside and nxt not in layout.walls and nxt not in seen:
                seen.add(nxt)
                queue.append(nxt)
    return seen


def point_maze_upper_bound(w: object, grid_map: Sequence[str] = POINT_MAZE_MAP) -> float:
    """
    Upper bound on the return of one Point Maze episode under task ``w`` (the Grid-World-style bound).

    ``sum_j max(w_type(j), 0)`` over the objects ``j`` whose cell is connected to the start, plus
    ``max(w_4, 0)`` when the goal is. It is a bound because each object fires its feature at most once
    per episode (its flag stays set) and the goal at most once (reaching it ends the episode), so every
    return is a sum of distinct object weights plus at most one ``w_4``; objects the ball cannot reach
    never fire. It ignores the time limit and the cost of detours, so it is attained exactly when some
    path collects every positive object, avoids every negative one and reaches the goal in time (for
    task 4, all objects then the goal, a waypoint controller does so in about 630 of the 800 steps).

    :param w: Task weights, shape (4,).
    :param grid_map: The maze, see :data:`POINT_MAZE_MAP`.
    :return: The bound.
    """
    w_arr = validate_task(w, N_OBJECT_TYPES + 1)
    layout = parse_grid_map(grid_map)
    reachable = _reachable(layout)
    objects = sum(max(float(w_arr[kind]), 0.0) for cell, kind in layout.objects if cell in reachable)
    goal = max(float(w_arr[N_OBJECT_TYPES]), 0.0) if layout.goal in reachable else 0.0
    return objects + goal


class _MarkedPointEnv(PointEnv):
    """gymnasium-robotics' ``PointEnv`` on a maze model, plus visual-only sites for the objects and goal."""

    def __init__(self, xml_file: str, sites: list[dict[str, Any]], **kwargs: Any) -> None:
        self._sites = sites
        super().__init__(xml_file=xml_file, **kwargs)

    def _initialize_simulation(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        spec = mujoco.MjSpec.from_file(self.fullpath)
        spec.delete(spec.site("target"))  # Maze.make_maze's goal marker; we draw our own
        for site in self._sites:
            spec.worldbody.add_site(**site)
        model = spec.compile()
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
        return model, mujoco.MjData(model)


class SFPointMazeEnv(gym.Env, SFTaskMixin, EzPickle):
    """
    ## Description
    gymnasium-robotics' PointMaze ball (its ``point.xml``: a force-actuated 2-DoF point, 0.01 s a step,
    velocity clipped to 5 m/s per axis) in the fixed maze :data:`POINT_MAZE_MAP` (6x6 cells inside the
    outer walls; walls built by gymnasium-robotics' ``Maze.make_maze``), with a start (top left), a goal
    (bottom right) and 12 objects of 3 types, 4 of each, at cell centres (paper appendix A). An object is
    picked up when the ball's centre comes within :data:`OBJECT_RADIUS` of it, once per episode; the
    goal is reached within :data:`GOAL_RADIUS`. Same feature semantics as
    :class:`~sb3_cpesfa.envs.grid_world.SFGridWorldEnv`.

    ## Action Space
    ``Box(-1, 1, (2,), float32)``: the force on the ball along x and y (gear 100, as PointMaze).

    ## Observation Space
    ``Box(-inf, inf, (17,), float32)``: the ball's x, y (m, maze centred on the origin), vx, vy (m/s),
    the picked flags of the 12 objects (in map reading order) and, last, the fraction of the time limit
    elapsed, ``step / max_steps`` (so the state is Markov under the time limit). Flags and time lie in
    [0, 1].

    ## Features and Rewards
    ``phi`` (4,): entry ``k`` counts the objects of type ``k + 1`` picked up this step (objects are
    further apart than a step can move, so it is 0 or 1), entry 4 is 1 when the goal was reached;
    ``info["phi"]``. The reward is ``phi @ w``.

    ## Starting State
    The start cell's centre plus uniform noise of +-:data:`START_NOISE` m per axis from
    ``self.np_random``, at rest; every object in place.

    ## Episode End
    Terminates when the goal is reached. Truncated after ``max_steps`` steps (the env's own limit,
    matching the registered ``max_episode_steps`` of 800 by default; change both together).

    ## Rendering
    ``render_mode="rgb_array"`` gives a top-down picture: objects as red spheres, blue boxes and yellow
    cylinders (hidden once picked), the goal as a green disc of radius :data:`GOAL_RADIUS`, the ball as
    gymnasium-robotics draws it (green).

    :param task: Initial task weights (default: task 1 of the ``"objects"`` table).
    :param max_steps: The time limit in steps.
    :param grid_map: The maze, see :data:`POINT_MAZE_MAP`.
    :param render_mode: ``None``, ``"rgb_array"``, ``"depth_array"`` or ``"human"``.
    :param kwargs: Passed to gymnasium-robotics' ``PointEnv`` (``width``, ``height``,
        ``default_camera_config``, ...).
    """

    metadata = PointEnv.metadata  # render modes, and 100 fps for its 0.01 s step
    phi_dim = N_OBJECT_TYPES + 1

    def __init__(
        self,
        task: object | None = None,
        max_steps: int = POINT_MAZE_HORIZON,
        grid_map: Sequence[str] = POINT_MAZE_MAP,
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        EzPickle.__init__(self, task, max_steps, grid_map, render_mode, **kwargs)
        if int(max_steps) < 1:
            raise ValueError(f"max_steps must be at least 1, got {max_steps}.")
        self._grid_map = tuple(grid_map)
        self.layout = parse_grid_map(self._grid_map)
        self.max_steps = int(max_steps)
        self.render_mode = render_mode
        self.maze, maze_xml = Maze.make_maze(_POINT_XML, self._robotics_map(), _MAZE_SCALING, _MAZE_HEIGHT)
        self.start_xy = self.cell_xy(self.layout.start)
        self.goal_xy = self.cell_xy(self.layout.goal)
        self.object_xy = np.array([self.cell_xy(cell) for cell, _ in self.layout.objects]).reshape(-1, 2)
        self.object_types = np.array([kind for _, kind in self.layout.objects], dtype=np.intp)
        kwargs.setdefault("default_camera_config", dict(_CAMERA))
        try:
            self.point_env = _MarkedPointEnv(
                maze_xml, self._marker_sites(), render_mode=render_mode, **kwargs
            )
        finally:
            os.remove(maze_xml)  # Maze.make_maze leaves its temporary model file behind
        self._marker_ids = np.array([self.model.site(f"object{j}").id for j in range(len(self.object_xy))])
        self._marker_rgba = self.model.site_rgba[self._marker_ids].copy()
        self._picked = np.zeros(len(self.object_xy), dtype=bool)
        self._step_count = 0
        self.action_space = self.point_env.action_space
        n_obs = 4 + len(self.object_xy) + 1
        low = np.concatenate([np.full(4, -np.inf), np.zeros(n_obs - 4)]).astype(np.float32)
        high = np.concatenate([np.full(4, np.inf), np.ones(n_obs - 4)]).astype(np.float32)
        self.observation_space = spaces.Box(low=low, high=high, dtype=np.float32)
        self._init_task(task, task_table("objects")[0])

    def _robotics_map(self) -> list[list[int | str]]:
        """The maze in gymnasium-robotics' encoding: 1 wall, ``"r"`` start, ``"g"`` goal, 0 free."""
        codes: dict[str, int | str] = {"#": 1, "S": RESET, "G": GOAL}
        return [[codes.get(char, 0) for char in row] for row in self._grid_map]

    def cell_xy(self, cell: tuple[int, int]) -> np.ndarray:
        """
        The world (x, y) of a map cell's centre.

        :param cell: ``(column, row)`` in the map.
        :return: The position, shape (2,).
        """
        return self.maze.cell_rowcol_to_xy(np.array([cell[1], cell[0]]))

    def _marker_sites(self) -> list[dict[str, Any]]:
        """The visual-only sites: one marker per object (``object{j}``) and the goal disc (``goal``)."""
        sites = [
            {
                "name": f"object{j}",
                "type": OBJECT_MARKERS[kind][0],
                "size": [MARKER_SIZE, MARKER_SIZE, MARKER_SIZE],
                "pos": [*xy, 0.0],
                "rgba": list(OBJECT_MARKERS[kind][1]),
            }
            for j, (xy, kind) in enumerate(zip(self.object_xy, self.object_types, strict=True))
        ]
        sites.append(
            {
                "name": "goal",
                "type": mujoco.mjtGeom.mjGEOM_CYLINDER,
                "size": [GOAL_RADIUS, 0.005, 0.0],
                "pos": [*self.goal_xy, -0.095],
                "rgba": [0.1, 0.8, 0.2, 0.6],
            }
        )
        return sites

    @property
    def model(self) -> mujoco.MjModel:
        """The MuJoCo model (of the inner ``PointEnv``)."""
        return self.point_env.model

    @property
    def data(self) -> mujoco.MjData:
        """The MuJoCo data (of the inner ``PointEnv``)."""
        return self.point_env.data

    @property
    def picked(self) -> np.ndarray:
        """The picked flags of the objects this episode (a copy)."""
        return self._picked.copy()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        start = self.start_xy + self.np_random.uniform(-START_NOISE, START_NOISE, size=2)
        self.point_env.init_qpos[:2] = start
        self.point_env.init_qvel[:] = 0.0
        point_obs, _ = self.point_env.reset()
        self._picked[:] = False
        self.model.site_rgba[self._marker_ids] = self._marker_rgba
        self._step_count = 0
        return self._get_obs(point_obs), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """
        Push the ball for one step, picking up every object its centre comes near.

        :param action: The 2-D force, each component in [-1, 1].
        :return: Observation, reward ``φᵀw``, terminated (the goal reached), truncated (the time limit)
            and an info dict with ``"phi"`` (φ).
        """
        point_obs, _, _, _, _ = self.point_env.step(np.asarray(action, dtype=np.float64))
        self._step_count += 1
        xy = point_obs[:2]
        phi = np.zeros(self.phi_dim)
        new = ~self._picked & (np.linalg.norm(self.object_xy - xy, axis=1) <= OBJECT_RADIUS)
        if new.any():
            self._picked |= new
            np.add.at(phi, self.object_types[new], 1.0)
            self.model.site_rgba[self._marker_ids[new], 3] = 0.0  # hide the picked marker
        terminated = bool(np.linalg.norm(xy - self.goal_xy) <= GOAL_RADIUS)
        if terminated:
            phi[N_OBJECT_TYPES] = 1.0
        truncated = self._step_count >= self.max_steps
        if self.render_mode == "human":
            self.render()
        return self._get_obs(point_obs), self.sf_reward(phi), terminated, truncated, {"phi": phi}

    def _get_obs(self, point_obs: np.ndarray) -> np.ndarray:
        obs = np.concatenate([point_obs, self._picked, [self._step_count / self.max_steps]])
        return obs.astype(np.float32)

    def render(self) -> np.ndarray | None:
        return self.point_env.render()

    def close(self) -> None:
        self.point_env.close()

    def upper_bound(self, w: object | None = None) -> float:
        """
        Upper bound on an episode's return, see :func:`point_maze_upper_bound`.

        :param w: Task weights (default: the current task).
        :return: The bound.
        """
        return point_maze_upper_bound(self._task if w is None else w, self._grid_map)


class SFPointMazeDiscreteEnv(SFPointMazeEnv):
    """
    :class:`SFPointMazeEnv` with the 9 discrete actions {-1, 0, 1}^2 (Reacher's discretisation, paper
    appendix A; the paper discretises Point Maze without saying how): action ``k`` applies the force
    :data:`~sb3_cpesfa.envs.core.NINE_ACTIONS` ``[k]``. For the discrete-action algorithms
    (CPeSFA-Discrete, SF-DQN, PeSFA).

    :param task: Initial task weights (default: task 1 of the ``"objects"`` table).
    :param kwargs: Passed to :class:`SFPointMazeEnv`.
    """

    def __init__(self, task: object | None = None, **kwargs: Any) -> None:
        super().__init__(task=task, **kwargs)
        self.action_space = spaces.Discrete(len(NINE_ACTIONS))

    def step(self, action: np.integer | int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:  # type: ignore[override]
        """
        Push the ball with the force of discrete action ``action`` for one step.

        :param action: An index into :data:`~sb3_cpesfa.envs.core.NINE_ACTIONS`.
        :return: As :meth:`SFPointMazeEnv.step`.
        """
        return super().step(NINE_ACTIONS[int(action)])
