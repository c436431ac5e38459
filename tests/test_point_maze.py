"""The Point Maze SF task env (cpesfa/PointMaze-v0) and its upper bound."""

import collections
import itertools
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.utils.passive_env_checker import env_render_passive_checker
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import sb3_cpesfa  # noqa: F401  (registers the envs)
from sb3_cpesfa.envs import ENV_FAMILIES
from sb3_cpesfa.envs.grid_world import parse_grid_map
from sb3_cpesfa.envs.point_maze import (
    GOAL_RADIUS,
    OBJECT_MARKERS,
    OBJECT_RADIUS,
    POINT_MAZE_HORIZON,
    POINT_MAZE_MAP,
    START_NOISE,
    SFPointMazeEnv,
    point_maze_upper_bound,
)
from sb3_cpesfa.tasks import task_table

ENV_ID = "cpesfa/PointMaze-v0"
TASKS = task_table("objects")
LAYOUT = parse_grid_map(POINT_MAZE_MAP)
# The check_env warnings about the unbounded position/velocity part of the observation are expected.
pytestmark = pytest.mark.filterwarnings("ignore:.*Box observation space m.*infinity")


def _teleport(env, xy):
    """Put the ball at ``xy`` at rest (a test hook through the inner gymnasium-robotics PointEnv)."""
    env.unwrapped.point_env.set_state(np.asarray(xy, dtype=np.float64), np.zeros(2))


def _colour_pixels(frame, rgba):
    return int((np.abs(frame.astype(int) - 255 * np.array(rgba[:3])).max(axis=-1) < 60).sum())


def test_map_has_4_objects_of_each_type_spaced_for_one_pick_per_step():
    assert sorted(kind for _, kind in LAYOUT.objects) == [0] * 4 + [1] * 4 + [2] * 4
    env = SFPointMazeEnv()
    # The ball moves at most ~0.07 m a step (5 m/s, 0.01 s, plus contact pushes), so two pick discs never
    # open in the same step, nor a pick disc and the goal disc.
    gaps = [np.linalg.norm(a - b) - 2 * OBJECT_RADIUS for a, b in itertools.combinations(env.object_xy, 2)]
    assert min(gaps) >= 0.3
    assert np.linalg.norm(env.object_xy - env.goal_xy, axis=1).min() - OBJECT_RADIUS - GOAL_RADIUS >= 0.2


def test_registration_and_wrapper_attributes():
    assert ENV_FAMILIES[ENV_ID] == "objects"
    env = gym.make(ENV_ID)
    assert env.spec is not None and env.spec.max_episode_steps == POINT_MAZE_HORIZON
    assert env.unwrapped.max_steps == POINT_MAZE_HORIZON
    assert env.observation_space.shape == (17,)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    assert env.get_wrapper_attr("phi_dim") == 4
    np.testing.assert_array_equal(env.get_wrapper_attr("task"), TASKS[0])
    env.get_wrapper_attr("set_task")(TASKS[5])
    np.testing.assert_array_equal(env.get_wrapper_attr("task"), TASKS[5])
    with pytest.raises(ValueError, match="finite"):
        env.get_wrapper_attr("set_task")([1.0, np.nan, 0.0, 10.0])
    env.close()


def test_gymnasium_and_sb3_env_checkers():
    check_env(gym.make(ENV_ID).unwrapped, skip_render_check=True)
    sb3_check_env(gym.make(ENV_ID))


def test_rgb_array_render_shows_objects_and_hides_picked_ones():
    env = gym.make(ENV_ID, render_mode="rgb_array", width=240, height=240)
    env.reset(seed=0)
    frame = env_render_passive_checker(env.unwrapped)
    assert frame.dtype == np.uint8 and frame.shape == (240, 240, 3)
    counts = [_colour_pixels(frame, rgba) for _, rgba in OBJECT_MARKERS]
    assert min(counts) > 40, counts  # every object type is drawn
    assert _colour_pixels(frame, (0.1, 0.8, 0.2)) > 200  # the goal disc
    red = next(j for j, (_, kind) in enumerate(LAYOUT.objects) if kind == 0)
    _teleport(env, env.unwrapped.object_xy[red])
    env.step(np.zeros(2))
    after = _colour_pixels(env.render(), OBJECT_MARKERS[0][1])
    assert counts[0] * 0.6 < after < counts[0] * 0.9  # one red object of four is gone
    env.close()


def test_observation_layout():
    env = SFPointMazeEnv()
    obs, info = env.reset(seed=0)
    assert info == {}
    assert obs.shape == (17,) and obs.dtype == np.float32
    np.testing.assert_allclose(obs[:2], env.start_xy, atol=START_NOISE)
    np.testing.assert_array_equal(obs[2:], np.zeros(15))  # at rest, nothing picked, t = 0
    obs, *_ = env.step(np.array([1.0, 0.0]))
    np.testing.assert_array_equal(obs[:4], np.concatenate([env.data.qpos, env.data.qvel]).astype(np.float32))
    assert obs[2] > 0 and obs[-1] == pytest.approx(1 / POINT_MAZE_HORIZON)


def test_object_is_picked_once_per_episode():
    env = SFPointMazeEnv(task=TASKS[3])
    j = 5
    kind = LAYOUT.objects[j][1]
    for _ in range(2):  # the second episode proves reset puts the object back
        env.reset(seed=1)
        _teleport(env, env.object_xy[j])
        obs, reward, terminated, _, info = env.step(np.zeros(2))
        np.testing.assert_array_equal(info["phi"], np.eye(4)[kind])
        assert reward == 1.0 and obs[4 + j] == 1.0 and not terminated
        assert env.model.site_rgba[env.model.site(f"object{j}").id][3] == 0.0  # hidden
        for _ in range(3):  # stay on it, leave, come back: no second pick-up
            _teleport(env, env.object_xy[j] + np.array([0.0, 0.05]))
            obs, reward, _, _, info = env.step(np.zeros(2))
            np.testing.assert_array_equal(info["phi"], np.zeros(4))
            assert reward == 0.0 and obs[4 + j] == 1.0
            _teleport(env, env.start_xy)
            env.step(np.zeros(2))
        assert env.picked.sum() == 1


def test_goal_terminates_with_phi_4():
    env = SFPointMazeEnv(task=TASKS[6])
    env.reset(seed=0)
    _teleport(env, env.goal_xy + np.array([GOAL_RADIUS - 0.05, 0.0]) / np.sqrt(2))
    _, reward, terminated, truncated, info = env.step(np.zeros(2))
    assert terminated and not truncated
    np.testing.assert_array_equal(info["phi"], [0, 0, 0, 1])
    assert reward == 10.0


@pytest.mark.parametrize(
    "make", [lambda: SFPointMazeEnv(), lambda: gym.make(ENV_ID)], ids=["env", "gym.make"]
)
def test_truncation_at_the_time_limit(make):
    env = make()
    env.reset(seed=0)
    for t in range(1, POINT_MAZE_HORIZON + 1):
        obs, _, terminated, truncated, _ = env.step(np.zeros(2, dtype=np.float32))
        assert not terminated and truncated == (t == POINT_MAZE_HORIZON)
    assert obs[-1] == 1.0


def test_reward_is_phi_dot_w_and_tasks_do_not_change_dynamics():
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(600, 2)).astype(np.float32)
    runs = []
    for w in (TASKS[3], TASKS[8]):
        env = gym.make(ENV_ID, task=w)
        obs, _ = env.reset(seed=11)
        trace = [obs]
        for action in actions:
            obs, reward, terminated, truncated, info = env.step(action)
            assert reward == float(info["phi"] @ w)
            assert info["phi"].shape == (4,) and info["phi"].sum() <= 1
            trace.append(obs)
            if terminated or truncated:
                obs, _ = env.reset()
                trace.append(obs)
        runs.append(np.array(trace))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_seeding_is_reproducible_and_uses_np_random():
    a, b = SFPointMazeEnv(), SFPointMazeEnv()
    first = a.reset(seed=5)[0]
    np.testing.assert_array_equal(first, b.reset(seed=5)[0])
    assert not np.array_equal(first[:2], a.reset(seed=6)[0][:2])  # the start noise comes from np_random
    a.reset(seed=5)
    for action in np.random.default_rng(1).uniform(-1, 1, size=(50, 2)):
        np.testing.assert_array_equal(a.step(action)[0], b.step(action)[0])


@pytest.mark.parametrize("task_id", range(1, 10))
def test_upper_bound_of_the_paper_tasks(task_id):
    w = TASKS[task_id - 1]
    expected = 4 * np.clip(w[:3], 0, None).sum() + 10
    assert point_maze_upper_bound(w) == expected
    assert SFPointMazeEnv(task=w).upper_bound() == expected


def test_upper_bound_counts_only_reachable_positive_weights():
    walled = ("#######", "#S.#1.#", "#2.####", "#.3..G#", "#######")
    assert point_maze_upper_bound([1.0, 1.0, 1.0, 10.0], walled) == 12.0  # object 1 is walled off
    assert point_maze_upper_bound([-1.0, 2.0, 0.5, -10.0], walled) == 2.5  # avoid the goal


def _path(start, target):
    """The shortest 4-neighbour cell path from ``start`` to ``target``, through the goal only to end there."""
    parent = {start: start}
    queue = collections.deque([start])
    while queue:
        x, y = queue.popleft()
        for nxt in ((x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)):
            blocked = nxt in LAYOUT.walls or (nxt == LAYOUT.goal and nxt != target)
            if not blocked and nxt not in parent:
                parent[nxt] = (x, y)
                queue.append(nxt)
    path = [target]
    while path[-1] != start:
        path.append(parent[path[-1]])
    return path[::-1][1:]


def test_upper_bound_is_attained_for_task_4_within_the_time_limit():
    # The shortest tour over all objects (28 cells), then the goal, driven by a waypoint controller.
    tour = [(3, 1), (1, 3), (1, 5), (1, 6), (3, 6), (3, 5), (3, 4), (5, 4), (6, 2), (5, 1), (5, 5), (5, 6)]
    assert sorted(tour) == sorted(cell for cell, _ in LAYOUT.objects)
    cells, here = [], LAYOUT.start
    for target in [*tour, LAYOUT.goal]:
        cells += _path(here, target)
        here = target
    env = gym.make(ENV_ID, task=TASKS[3])
    obs, _ = env.reset(seed=0)
    waypoints = [env.unwrapped.cell_xy(cell) for cell in cells]
    total, k = 0.0, 0
    for t in range(POINT_MAZE_HORIZON):
        while k < len(waypoints) - 1 and np.linalg.norm(waypoints[k] - obs[:2]) < 0.4:
            k += 1
        action = np.clip(10.0 * (waypoints[k] - obs[:2]) - obs[2:4], -1.0, 1.0).astype(np.float32)
        obs, reward, terminated, truncated, _ = env.step(action)
        total, length = total + reward, t + 1
        if terminated or truncated:
            break
    assert terminated and length < 0.85 * POINT_MAZE_HORIZON, length
    assert total == env.unwrapped.upper_bound() == 22.0


def test_registered_time_limit_is_the_envs_horizon() -> None:
    # envs/__init__.py registers Point Maze without importing it (gymnasium-robotics is loaded lazily).
    from sb3_cpesfa.envs import POINT_MAZE_HORIZON

    assert gym.spec("cpesfa/PointMaze-v0").max_episode_steps == POINT_MAZE_HORIZON


def test_importing_point_maze_prints_nothing() -> None:
    """gymnasium-robotics' import-time notice (about its Adroit envs) is held back; a user of the
    Point Maze env sees a clean terminal."""
    code = "import gymnasium as gym, sb3_cpesfa; gym.make('cpesfa/PointMaze-v0').reset(seed=0)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stderr == "" and done.stdout == ""


def test_the_discrete_variant_applies_the_nine_forces():
    from gymnasium.utils.env_checker import check_env as gym_check_env

    from sb3_cpesfa.envs.core import NINE_ACTIONS
    from sb3_cpesfa.envs.point_maze import SFPointMazeDiscreteEnv

    env = gym.make("cpesfa/PointMazeDiscrete-v0")
    assert isinstance(env.unwrapped, SFPointMazeDiscreteEnv)
    assert env.action_space == gym.spaces.Discrete(9) and env.spec.max_episode_steps == POINT_MAZE_HORIZON
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped)
    continuous = SFPointMazeEnv()
    actions = [0, 8, 4, 2, 6, 1, 7, 3, 5, 8, 8]
    obs_d, _ = env.reset(seed=3)
    obs_c, _ = continuous.reset(seed=3)
    for k in actions:
        obs_d, reward_d, *_ = env.step(k)
        obs_c, reward_c, *_ = continuous.step(NINE_ACTIONS[k])
        np.testing.assert_array_equal(obs_d, obs_c)
        assert reward_d == reward_c
    assert env.unwrapped.upper_bound() == continuous.upper_bound()
