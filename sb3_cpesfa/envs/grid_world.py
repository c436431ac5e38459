"""Grid World with three object types and a goal as a successor-feature task env (paper appendix A, Fig. 6a).

The dynamics run on minigrid (its grid, objects and renderer). The exact optimum of every task is found by
finite-horizon dynamic programming over (cell, picked set), see :func:`grid_world_upper_bound`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np
from gymnasium import spaces
from minigrid.core.grid import Grid
from minigrid.core.mission import MissionSpace
from minigrid.core.world_object import Ball, Box, Goal, Key, Wall, WorldObj
from minigrid.minigrid_env import MiniGridEnv

from sb3_cpesfa.envs.core import SFTaskMixin
from sb3_cpesfa.tasks import task_table, validate_task

#: The 15x15 walkable area, row ``y`` from the top, column ``x`` from the left (minigrid adds the outer
#: walls). ``.`` free, ``S`` start, ``G`` goal, ``1``/``2``/``3`` an object of that type, ``#`` a wall.
GRID_WORLD_MAP: tuple[str, ...] = (
    "..............G",
    "...2......1....",
    ".......3.......",
    "...............",
    ".1...........3.",
    ".......2.......",
    "...............",
    "....3......1...",
    "...............",
    "..2............",
    "...............",
    ".....1......2..",
    "...............",
    "........3......",
    "S..............",
)
#: Episode length: the registered time limit and minigrid's ``max_steps``.
GRID_WORLD_HORIZON = 200
#: Number of object types; the features are one entry per type plus the goal.
N_OBJECT_TYPES = 3


class Move(IntEnum):
    """The four absolute actions of the Grid World (paper appendix A)."""

    UP = 0
    RIGHT = 1
    DOWN = 2
    LEFT = 3


#: Cell offset (dx, dy) of each action; y grows downwards as in minigrid.
MOVE_OFFSETS: tuple[tuple[int, int], ...] = ((0, -1), (1, 0), (0, 1), (-1, 0))
#: minigrid's direction index (0 right, 1 down, 2 left, 3 up) of each action, so the rendered agent
#: points where it last moved.
_MINIGRID_DIRECTION = (3, 0, 1, 2)
#: The minigrid object drawn for each object type (types 1, 2, 3).
OBJECT_STYLES: tuple[tuple[type[WorldObj], str], ...] = ((Ball, "red"), (Box, "blue"), (Key, "yellow"))


@dataclass(frozen=True)
class GridLayout:
    """
    A parsed map: cells are (x, y) with x the column and y the row from the top, both 0-based.

    :param width: Number of columns.
    :param height: Number of rows.
    :param walls: The wall cells.
    :param start: The agent's start cell.
    :param goal: The goal cell.
    :param objects: ``(cell, type)`` of every object in reading order (row by row); ``type`` is 0-based,
        so it is the object's feature index. The index in this tuple is the object's index in the
        observation's picked flags.
    """

    width: int
    height: int
    walls: frozenset[tuple[int, int]]
    start: tuple[int, int]
    goal: tuple[int, int]
    objects: tuple[tuple[tuple[int, int], int], ...]

    def free_cells(self) -> list[tuple[int, int]]:
        """The cells that are not walls, in reading order."""
        return [(x, y) for y in range(self.height) for x in range(self.width) if (x, y) not in self.walls]

    def destination(self, cell: tuple[int, int], action: int) -> tuple[int, int]:
        """
        The cell reached by one move; a move into a wall or off the map stays put.

        :param cell: The current cell.
        :param action: A :class:`Move`.
        :return: The next cell.
        """
        dx, dy = MOVE_OFFSETS[action]
        nxt = (cell[0] + dx, cell[1] + dy)
        inside = 0 <= nxt[0] < self.width and 0 <= nxt[1] < self.height
        return nxt if inside and nxt not in self.walls else cell


def parse_grid_map(rows: Sequence[str]) -> GridLayout:
    """
    Parse a map given as strings (see :data:`GRID_WORLD_MAP` for the legend).

    :param rows: The map rows, all of the same length.
    :return: The layout.
    :raises ValueError: for a ragged map, an unknown character, or not exactly one start and one goal.
    """
    if not rows or len({len(row) for row in rows}) != 1:
        raise ValueError("A grid map needs at least one row and rows of equal length.")
    walls: set[tuple[int, int]] = set()
    starts: list[tuple[int, int]] = []
    goals: list[tuple[int, int]] = []
    objects: list[tuple[tuple[int, int], int]] = []
    object_chars = {str(k + 1): k for k in range(N_OBJECT_TYPES)}
    for y, row in enumerate(rows):
        for x, char in enumerate(row):
            if char == "#":
                walls.add((x, y))
            elif char == "S":
                starts.append((x, y))
            elif char == "G":
                goals.append((x, y))
            elif char in object_chars:
                objects.append(((x, y), object_chars[char]))
            elif char != ".":
                raise ValueError(f"Unknown map character {char!r} at (x={x}, y={y}); use . # S G 1 2 3.")
    if len(starts) != 1 or len(goals) != 1:
        raise ValueError(f"A grid map needs exactly one S and one G, got {len(starts)} and {len(goals)}.")
    return GridLayout(len(rows[0]), len(rows), frozenset(walls), starts[0], goals[0], tuple(objects))


class SFGridWorldEnv(MiniGridEnv, SFTaskMixin):
    """
    ## Description
    A 15x15 grid (17x17 with minigrid's outer walls) with a fixed start (bottom left), a fixed goal
    (top right) and 12 objects of 3 types, 4 of each, at fixed cells (:data:`GRID_WORLD_MAP`;
    paper appendix A, after Barreto et al. 2017). The agent picks an object up by entering its cell;
    the object then disappears for the rest of the episode. Objects are drawn as minigrid's red balls
    (type 1), blue boxes (type 2) and yellow keys (type 3); the goal is minigrid's green square.

    ## Action Space
    ``Discrete(4)``: :class:`Move` UP, RIGHT, DOWN, LEFT (absolute moves; into a wall = stay).

    ## Observation Space
    ``Box(0, 1, (43,), float32)``: one-hot of the column x (15), one-hot of the row y (15), the picked
    flags of the 12 objects (in :class:`GridLayout` order) and, last, the fraction of the time limit
    elapsed, ``step / max_steps``. The paper lists the first 42; the time fraction makes the state
    Markov under the time limit, so a value function can be exact near the end of an episode.

    ## Features and Rewards
    ``phi`` (4,): entry ``k`` is 1 when an object of type ``k + 1`` was picked up this step, entry 4 is 1
    when the goal was reached; ``info["phi"]``. The reward is ``phi @ w``, so ``w_4`` (10 in every
    task of paper Table 1) is the goal reward.

    ## Starting State
    The start cell, every object in place. The env is deterministic: ``np_random`` is never drawn from.

    ## Episode End
    Terminates on entering the goal cell. Truncated after ``max_steps`` steps (minigrid's own limit,
    matching the registered ``max_episode_steps`` of 200 by default; change both together).

    ## Rendering
    ``render_mode="rgb_array"`` returns minigrid's full-grid picture.

    :param task: Initial task weights (default: task 1 of the ``"objects"`` table).
    :param max_steps: The time limit in steps.
    :param grid_map: The map, see :data:`GRID_WORLD_MAP`.
    :param kwargs: Passed to ``MiniGridEnv`` (``render_mode``, ``tile_size``, ``highlight``, ...).
    """

    phi_dim = N_OBJECT_TYPES + 1

    def __init__(
        self,
        task: object | None = None,
        max_steps: int = GRID_WORLD_HORIZON,
        grid_map: Sequence[str] = GRID_WORLD_MAP,
        **kwargs: Any,
    ) -> None:
        if int(max_steps) < 1:
            raise ValueError(f"max_steps must be at least 1, got {max_steps}.")
        self._grid_map = tuple(grid_map)
        self.layout = parse_grid_map(self._grid_map)
        self._object_index = {cell: j for j, (cell, _) in enumerate(self.layout.objects)}
        self._picked = np.zeros(len(self.layout.objects), dtype=bool)
        kwargs.setdefault("highlight", False)
        super().__init__(
            mission_space=MissionSpace(mission_func=self._gen_mission),
            width=self.layout.width + 2,
            height=self.layout.height + 2,
            max_steps=int(max_steps),
            see_through_walls=True,
            **kwargs,
        )
        self._n_obs = self.layout.width + self.layout.height + len(self.layout.objects) + 1
        self.observation_space = spaces.Box(low=0.0, high=1.0, shape=(self._n_obs,), dtype=np.float32)
        self.action_space = spaces.Discrete(len(Move))
        # minigrid says (0, 1); a task's weights can be anything
        self.reward_range = (-np.inf, np.inf)  # type: ignore[assignment]
        self._init_task(task, task_table("objects")[0])

    @staticmethod
    def _gen_mission() -> str:
        return "pick up the valuable objects, then reach the green goal"

    def _gen_grid(self, width: int, height: int) -> None:
        self.grid = Grid(width, height)
        self.grid.wall_rect(0, 0, width, height)
        for x, y in self.layout.walls:
            self.grid.set(x + 1, y + 1, Wall())
        gx, gy = self.layout.goal
        self.put_obj(Goal(), gx + 1, gy + 1)
        for (x, y), kind in self.layout.objects:
            obj_class, color = OBJECT_STYLES[kind]
            self.put_obj(obj_class(color), x + 1, y + 1)  # type: ignore[call-arg]
        self._picked[:] = False
        self.agent_pos = (self.layout.start[0] + 1, self.layout.start[1] + 1)
        self.agent_dir = _MINIGRID_DIRECTION[Move.RIGHT]

    @property
    def agent_cell(self) -> tuple[int, int]:
        """The agent's cell in map coordinates (0-based, without the outer walls)."""
        return int(self.agent_pos[0]) - 1, int(self.agent_pos[1]) - 1

    @property
    def picked(self) -> np.ndarray:
        """The picked flags of the objects this episode (a copy)."""
        return self._picked.copy()

    def reset(  # type: ignore[override]
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed, options=options)
        return self._get_obs(), {}

    def step(self, action: int | np.integer) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:  # type: ignore[override]
        """
        Move one cell (into a wall: stay), picking up the object of the cell entered.

        :param action: 0-3: UP, RIGHT, DOWN, LEFT.
        :return: Observation, reward ``φᵀw``, terminated (the goal reached), truncated (the time limit)
            and an info dict with ``"phi"`` (φ).
        :raises ValueError: for an action outside 0-3.
        """
        if not self.action_space.contains(action):
            raise ValueError(f"Invalid action {action!r}; expected one of 0-3 (UP, RIGHT, DOWN, LEFT).")
        move = int(action)
        self.step_count += 1
        self.agent_dir = _MINIGRID_DIRECTION[move]
        dx, dy = MOVE_OFFSETS[move]
        target = (int(self.agent_pos[0]) + dx, int(self.agent_pos[1]) + dy)
        content = self.grid.get(*target)
        if content is None or content.type != "wall":
            self.agent_pos = target
        phi = np.zeros(self.phi_dim)
        j = self._object_index.get(self.agent_cell)
        if j is not None and not self._picked[j]:  # pick up: the object leaves the grid
            self._picked[j] = True
            self.grid.set(target[0], target[1], None)
            phi[self.layout.objects[j][1]] = 1.0
        terminated = content is not None and content.type == "goal"
        if terminated:
            phi[N_OBJECT_TYPES] = 1.0
        truncated = self.step_count >= self.max_steps
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), self.sf_reward(phi), terminated, truncated, {"phi": phi}

    def _get_obs(self) -> np.ndarray:
        x, y = self.agent_cell
        obs = np.zeros(self._n_obs, dtype=np.float32)
        obs[x] = 1.0
        obs[self.layout.width + y] = 1.0
        flags = self.layout.width + self.layout.height
        obs[flags : flags + len(self._picked)] = self._picked
        obs[-1] = self.step_count / self.max_steps
        return obs

    def upper_bound(self, w: object | None = None) -> float:
        """
        The optimal return of an episode under a task, see :func:`grid_world_upper_bound`.

        :param w: Task weights (default: the current task).
        :return: The optimal undiscounted return within ``max_steps``.
        """
        return grid_world_upper_bound(self._task if w is None else w, self.max_steps, self._grid_map)


@dataclass(frozen=True)
class _Model:
    """
    Index tables for :func:`_solve`; cells are flat indices ``y * width + x``.

    :param start: The start cell.
    :param goal: The goal cell.
    :param object_cells: The cell of each object.
    :param blocked: The free cells next to an inner wall, whose blocked moves stay put.
    :param blocked_next: (4, n) the padded index ``(y + 1) * (width + 2) + x + 1`` each action leads
        to from each blocked cell.
    """

    start: int
    goal: int
    object_cells: np.ndarray
    blocked: np.ndarray
    blocked_next: np.ndarray


def _build_model(layout: GridLayout) -> _Model:
    def index(cell: tuple[int, int]) -> int:
        return cell[1] * layout.width + cell[0]

    blocked = [
        cell
        for cell in layout.free_cells()
        if any((cell[0] + dx, cell[1] + dy) in layout.walls for dx, dy in MOVE_OFFSETS)
    ]
    blocked_next = np.array(
        [
            [
                (nxt[1] + 1) * (layout.width + 2) + nxt[0] + 1
                for nxt in (layout.destination(c, a) for c in blocked)
            ]
            for a in Move
        ],
        dtype=np.intp,
    ).reshape(len(Move), len(blocked))
    return _Model(
        index(layout.start),
        index(layout.goal),
        np.array([index(cell) for cell, _ in layout.objects], dtype=np.intp),
        np.array([index(cell) for cell in blocked], dtype=np.intp),
        blocked_next,
    )


def _solve(
    w: np.ndarray, horizon: int, layout: GridLayout, keep_policy: bool
) -> tuple[float, list[np.ndarray], _Model]:
    """
    Backward induction ``V_k = max_a [r + V_{k-1}]`` over ``k`` remaining steps, ``V_0 = 0``.

    States are ``(mask, cell)`` with ``mask`` the bit set of picked objects (bit ``j`` = object ``j``).
    Entering the goal pays ``w_4`` and ends the episode; entering an unpicked object's cell pays its
    type's weight and sets its bit. The iteration stops early once ``V_k == V_{k-1}``: the Bellman
    operator is the same at every step, so the values (and greedy policies) stay the same from then on.

    The array holds *entry values* ``E_k(mask, cell)``, the return of moving into ``cell`` holding
    ``mask`` with ``k`` steps left after the move: ``V_k`` itself, except ``w_4`` at the goal and
    ``w_type + V_k(mask | bit_j, c_j)`` at object ``j``'s cell ``c_j`` when ``mask`` lacks bit ``j``
    (states the agent never occupies). Then every move is a plain lookup, ``Q_k(s, a) = E_{k-1}(s')``,
    and with a padded border repeating the edge cells the four moves are views of one array (a move off
    the map stays put). Moves into inner walls stay put too; the cells next to one are recomputed.

    :return: The optimal return from the start, the greedy policies ``pi_k`` (``int8``, shape
        (2^n, height * width), for ``k = 1..K``, empty unless ``keep_policy``) and the model.
    """
    model = _build_model(layout)
    h, wd = layout.height, layout.width
    n_masks = 1 << len(layout.objects)
    masks = np.arange(n_masks)
    kinds = np.array([kind for _, kind in layout.objects], dtype=np.intp)
    unpicked = [masks[(masks >> j) & 1 == 0] for j in range(len(layout.objects))]
    padded = np.zeros((n_masks, h + 2, wd + 2))
    flat_padded = padded.reshape(n_masks, -1)
    moved = [padded[:, 1 + dy : 1 + dy + h, 1 + dx : 1 + dx + wd] for dx, dy in MOVE_OFFSETS]
    best = np.zeros((n_masks, h, wd))  # V_0
    flat_best = best.reshape(n_masks, h * wd)
    policies: list[np.ndarray] = []
    for k in range(horizon + 1):
        if k > 0:  # the backup V_k = max_a E_{k-1}(next cell)
            np.maximum(moved[0], moved[1], out=best)
            np.maximum(best, moved[2], out=best)
            np.maximum(best, moved[3], out=best)
            q = np.take(flat_padded, model.blocked_next, axis=1)  # (masks, actions, blocked cells)
            flat_best[:, model.blocked] = q.max(axis=1)
            if keep_policy:
                policy = np.zeros((n_masks, h, wd), dtype=np.int8)
                for a in Move:
                    np.copyto(policy, np.int8(a), where=moved[a] == best)
                flat_policy = policy.reshape(n_masks, h * wd)
                flat_policy[:, model.blocked] = q.argmax(axis=1)
                policies.append(flat_policy)
        start_value = float(flat_best[0, model.start])
        # V_k -> E_k: the entry rewards at the goal and at the objects not yet picked.
        flat_best[:, model.goal] = w[N_OBJECT_TYPES]
        for j, (cell, kind) in enumerate(zip(model.object_cells, kinds, strict=True)):
            flat_best[unpicked[j], cell] = w[kind] + flat_best[unpicked[j] | (1 << j), cell]
        if k > 0 and np.array_equal(best, padded[:, 1:-1, 1:-1]):
            break
        padded[:, 1:-1, 1:-1] = best
        padded[:, 1:-1, 0], padded[:, 1:-1, -1] = best[:, :, 0], best[:, :, -1]
        padded[:, 0, 1:-1], padded[:, -1, 1:-1] = best[:, 0, :], best[:, -1, :]
    return start_value, policies, model


#: Optimal returns already computed, keyed by (task, horizon, map).
_OPTIMA: dict[tuple[tuple[float, ...], int, tuple[str, ...]], float] = {}


def _optimum_key(
    w: object, horizon: int, grid_map: Sequence[str]
) -> tuple[tuple[float, ...], int, tuple[str, ...]]:
    if int(horizon) < 1:
        raise ValueError(f"The horizon must be at least 1 step, got {horizon}.")
    return tuple(float(x) for x in validate_task(w, N_OBJECT_TYPES + 1)), int(horizon), tuple(grid_map)


def grid_world_upper_bound(
    w: object, horizon: int = GRID_WORLD_HORIZON, grid_map: Sequence[str] = GRID_WORLD_MAP
) -> float:
    """
    The exact optimal undiscounted return of one Grid World episode under task ``w``.

    Finite-horizon dynamic programming over (picked set, cell): 2^12 picked sets x 225 cells, one
    vectorised Bellman backup per step of the horizon until the values stop changing (see
    :func:`_solve`); well under a second per task, cached per (task, horizon, map). Being the optimum,
    it is both an upper bound and attained.

    :param w: Task weights, shape (4,).
    :param horizon: Steps per episode (the time limit).
    :param grid_map: The map, see :data:`GRID_WORLD_MAP`.
    :return: The optimal return.
    """
    key = _optimum_key(w, horizon, grid_map)
    if key not in _OPTIMA:
        _OPTIMA[key] = _solve(np.array(key[0]), key[1], parse_grid_map(key[2]), keep_policy=False)[0]
    return _OPTIMA[key]


def grid_world_optimal_return(
    w: object, horizon: int = GRID_WORLD_HORIZON, grid_map: Sequence[str] = GRID_WORLD_MAP
) -> float:
    """
    Roll out the dynamic-programming optimal policy in a real :class:`SFGridWorldEnv` and return the
    return it collects. It should equal :func:`grid_world_upper_bound`; the two are computed
    independently (the DP's own transition model versus the env's ``step``), so comparing them checks both.

    :param w: Task weights, shape (4,).
    :param horizon: Steps per episode (the time limit).
    :param grid_map: The map, see :data:`GRID_WORLD_MAP`.
    :return: The undiscounted return of one episode of the optimal policy.
    """
    key = _optimum_key(w, horizon, grid_map)
    w_arr, layout = np.array(key[0]), parse_grid_map(grid_map)
    _OPTIMA[key], policies, _ = _solve(w_arr, horizon, layout, keep_policy=True)
    env = SFGridWorldEnv(task=w_arr, max_steps=horizon, grid_map=grid_map)
    obs, _ = env.reset(seed=0)
    n_flags = len(layout.objects)
    bits = 1 << np.arange(n_flags)
    total = 0.0
    for t in range(horizon):
        x = int(np.argmax(obs[: layout.width]))
        y = int(np.argmax(obs[layout.width : layout.width + layout.height]))
        flags = obs[layout.width + layout.height : layout.width + layout.height + n_flags] > 0.5
        mask = int(bits[flags].sum())
        policy = policies[min(horizon - t, len(policies)) - 1]
        obs, reward, terminated, truncated, _ = env.step(int(policy[mask, y * layout.width + x]))
        total += reward
        if terminated or truncated:
            break
    env.close()
    return total
