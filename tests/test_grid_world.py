"""The Grid World SF task env (cpesfa/GridWorld-v0) and its exact dynamic-programming optimum."""

import itertools

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.utils.passive_env_checker import env_render_passive_checker
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import sb3_cpesfa  # noqa: F401  (registers the envs)
from sb3_cpesfa.envs import ENV_FAMILIES
from sb3_cpesfa.envs.grid_world import (
    GRID_WORLD_HORIZON,
    GRID_WORLD_MAP,
    Move,
    SFGridWorldEnv,
    grid_world_optimal_return,
    grid_world_upper_bound,
    parse_grid_map,
)
from sb3_cpesfa.tasks import task_table

ENV_ID = "cpesfa/GridWorld-v0"
TASKS = task_table("objects")
LAYOUT = parse_grid_map(GRID_WORLD_MAP)
# From the start (0, 14): five moves up and two right enter the type-2 object at (2, 9).
TO_OBJECT = [Move.UP] * 5 + [Move.RIGHT] * 2
OBJECT_CELL = (2, 9)
# Along the bottom row, then up the right column: no object on the way, the 28th move enters the goal.
TO_GOAL = [Move.RIGHT] * 14 + [Move.UP] * 14


def test_map_is_15x15_with_4_objects_of_each_type():
    assert (LAYOUT.width, LAYOUT.height) == (15, 15)
    assert not LAYOUT.walls
    assert (LAYOUT.start, LAYOUT.goal) == ((0, 14), (14, 0))
    kinds = [kind for _, kind in LAYOUT.objects]
    assert sorted(kinds) == [0] * 4 + [1] * 4 + [2] * 4
    assert LAYOUT.objects[[cell for cell, _ in LAYOUT.objects].index(OBJECT_CELL)][1] == 1


def test_registration():
    assert ENV_FAMILIES[ENV_ID] == "objects"
    env = gym.make(ENV_ID)
    assert env.spec is not None and env.spec.max_episode_steps == GRID_WORLD_HORIZON
    assert env.unwrapped.max_steps == GRID_WORLD_HORIZON
    assert env.observation_space.shape == (43,)
    assert env.action_space == gym.spaces.Discrete(4)
    assert env.get_wrapper_attr("phi_dim") == 4
    np.testing.assert_array_equal(env.get_wrapper_attr("task"), TASKS[0])
    env.get_wrapper_attr("set_task")(TASKS[4])
    np.testing.assert_array_equal(env.get_wrapper_attr("task"), TASKS[4])
    with pytest.raises(ValueError, match="shape"):
        env.get_wrapper_attr("set_task")([1.0, 2.0])
    env.close()


def test_gymnasium_and_sb3_env_checkers():
    check_env(gym.make(ENV_ID).unwrapped, skip_render_check=True)
    sb3_check_env(gym.make(ENV_ID))


def test_rgb_array_render_shows_objects():
    env = gym.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=0)
    before = env_render_passive_checker(env.unwrapped)
    assert before.dtype == np.uint8 and before.shape == (17 * 32, 17 * 32, 3)

    def tile(frame, cell):
        x, y = cell[0] + 1, cell[1] + 1
        return frame[32 * y : 32 * (y + 1), 32 * x : 32 * (x + 1)]

    empty = tile(before, (6, 6))
    for cell, _ in LAYOUT.objects:
        assert np.abs(tile(before, cell).astype(int) - empty).sum() > 0, f"object at {cell} not drawn"
    assert tile(before, LAYOUT.goal)[..., 1].mean() > 100  # minigrid's green goal square
    for move in [*TO_OBJECT, Move.RIGHT]:
        env.step(move)
    after = env.render()
    np.testing.assert_array_equal(tile(after, OBJECT_CELL), empty)  # picked: the object is gone
    env.close()


def test_observation_layout_and_time_fraction():
    env = SFGridWorldEnv()
    obs, info = env.reset(seed=0)
    assert info == {}
    assert obs.dtype == np.float32 and obs.shape == (43,)
    assert obs[0] == 1 and obs[15 + 14] == 1 and obs.sum() == 2  # x = 0, y = 14, nothing picked, t = 0
    obs, *_ = env.step(Move.UP)
    assert obs[0] == 1 and obs[15 + 13] == 1
    assert obs[-1] == pytest.approx(1 / GRID_WORLD_HORIZON)


def test_moving_into_a_wall_stays():
    env = SFGridWorldEnv()
    start, _ = env.reset(seed=0)
    for move in (Move.LEFT, Move.DOWN):
        obs, reward, terminated, truncated, info = env.step(move)
        np.testing.assert_array_equal(obs[:-1], start[:-1])
        assert reward == 0.0 and not terminated and not truncated
        np.testing.assert_array_equal(info["phi"], np.zeros(4))
    with pytest.raises(ValueError, match="Invalid action"):
        env.step(4)


def test_object_is_picked_once_per_episode():
    env = SFGridWorldEnv(task=TASKS[3])
    flag = 30 + [cell for cell, _ in LAYOUT.objects].index(OBJECT_CELL)
    for _ in range(2):  # the second episode proves reset puts the object back
        env.reset()
        phis = []
        for move in TO_OBJECT:
            obs, reward, *_, info = env.step(move)
            phis.append(info["phi"])
        np.testing.assert_array_equal(phis[-1], [0, 1, 0, 0])
        assert reward == 1.0 and obs[flag] == 1.0
        assert np.sum(phis) == 1
        for move in (Move.RIGHT, Move.LEFT, Move.UP, Move.DOWN):  # leave and come back
            obs, reward, *_, info = env.step(move)
            np.testing.assert_array_equal(info["phi"], np.zeros(4))
            assert reward == 0.0 and obs[flag] == 1.0
        assert env.picked.sum() == 1


def test_goal_terminates_with_phi_4():
    env = SFGridWorldEnv(task=TASKS[4])
    env.reset(seed=0)
    for t, move in enumerate(TO_GOAL):
        obs, reward, terminated, truncated, info = env.step(move)
        assert terminated == (t == len(TO_GOAL) - 1)
    np.testing.assert_array_equal(info["phi"], [0, 0, 0, 1])
    assert reward == 10.0 and not truncated
    assert obs[14] == 1 and obs[15] == 1  # x = 14, y = 0


@pytest.mark.parametrize(
    "make", [lambda: SFGridWorldEnv(), lambda: gym.make(ENV_ID)], ids=["env", "gym.make"]
)
def test_truncation_at_the_time_limit(make):
    env = make()
    env.reset(seed=0)
    for t in range(1, GRID_WORLD_HORIZON + 1):
        obs, _, terminated, truncated, _ = env.step(Move.LEFT)  # against the wall: the agent never moves
        assert not terminated and truncated == (t == GRID_WORLD_HORIZON)
    assert obs[-1] == 1.0


def test_reward_is_phi_dot_w_and_tasks_do_not_change_dynamics():
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 4, size=300)
    runs = []
    for w in (TASKS[3], TASKS[7]):
        env = gym.make(ENV_ID, task=w)
        obs, _ = env.reset(seed=7)
        trace = [obs]
        for action in actions:
            obs, reward, terminated, truncated, info = env.step(action)
            assert reward == float(info["phi"] @ w)
            assert info["phi"].shape == (4,) and set(np.unique(info["phi"])) <= {0.0, 1.0}
            assert info["phi"].sum() <= 1
            trace.append(obs)
            if terminated or truncated:
                obs, _ = env.reset()
                trace.append(obs)
        runs.append(np.array(trace))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_set_task_changes_only_the_reward():
    env = SFGridWorldEnv(task=TASKS[0])
    env.reset(seed=0)
    for move in TO_OBJECT[:-1]:
        env.step(move)
    env.set_task(TASKS[8])  # type-2 weight 1 instead of 0
    _, reward, *_, info = env.step(TO_OBJECT[-1])
    assert reward == 1.0 and info["phi"][1] == 1.0


def test_seeding_is_reproducible():
    a, b = SFGridWorldEnv(), SFGridWorldEnv()
    np.testing.assert_array_equal(a.reset(seed=3)[0], b.reset(seed=3)[0])
    for move in TO_OBJECT:
        np.testing.assert_array_equal(a.step(move)[0], b.step(move)[0])


def test_dp_matches_the_optimal_rollout_full_horizon():
    w = TASKS[4]  # [-1, 1, 1, 10]: collect the 8 positive objects, avoid the 4 negative ones
    rollout = grid_world_optimal_return(w)
    assert rollout == grid_world_upper_bound(w) == 18.0
    assert SFGridWorldEnv(task=w).upper_bound() == 18.0


@pytest.mark.parametrize(("task_id", "optimum"), [(4, 17.0), (8, 13.0)])
def test_dp_matches_the_optimal_rollout_when_time_binds(task_id, optimum):
    w = TASKS[task_id - 1]
    rollout = grid_world_optimal_return(w, horizon=40)
    bound = grid_world_upper_bound(w, horizon=40)
    assert rollout == bound == optimum
    assert bound < 10 + 4 * np.clip(w[:3], 0, None).sum()  # 40 steps are too few for every object


@pytest.mark.parametrize(
    "w",
    [[1.0, -1.0, 2.0, 3.0], [1.0, 1.0, 1.0, -5.0]],  # the second one avoids the goal
    ids=["goal", "no-goal"],
)
def test_dp_equals_brute_force_on_a_tiny_map(w):
    tiny = ("S.1", ".#2", "3.G")
    max_horizon = 6
    env = SFGridWorldEnv(task=w, max_steps=max_horizon, grid_map=tiny)
    assert env.observation_space.shape == (3 + 3 + 3 + 1,)
    best = np.full(max_horizon + 1, -np.inf)  # best[h]: the best return within h steps
    for actions in itertools.product(range(4), repeat=max_horizon):
        env.reset()
        returns = np.zeros(max_horizon + 1)
        for t, action in enumerate(actions, start=1):
            _, reward, terminated, _, _ = env.step(action)
            returns[t:] += reward
            if terminated:
                break
        best = np.maximum(best, returns)
    for horizon in range(1, max_horizon + 1):
        bound = grid_world_upper_bound(w, horizon, tiny)
        assert bound == best[horizon] == grid_world_optimal_return(w, horizon, tiny), horizon


def test_parse_grid_map_errors():
    with pytest.raises(ValueError, match="exactly one S"):
        parse_grid_map(["S..", "..."])
    with pytest.raises(ValueError, match="Unknown map character"):
        parse_grid_map(["S.x", "..G"])
    with pytest.raises(ValueError, match="equal length"):
        parse_grid_map(["S..", "G."])
