"""The Reacher SF task envs ``cpesfa/Reacher-v0`` and ``cpesfa/ReacherDiscrete-v0`` (docs/tasks.md)."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env as gym_check_env
from gymnasium.utils.passive_env_checker import env_render_passive_checker
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.vec_env import DummyVecEnv

import sb3_cpesfa.envs  # noqa: F401  (registers the envs)
from sb3_cpesfa.envs import reacher_upper_bound
from sb3_cpesfa.envs.reacher import DISCRETE_TORQUES
from sb3_cpesfa.tasks import task_table

CONTINUOUS = "cpesfa/Reacher-v0"
DISCRETE = "cpesfa/ReacherDiscrete-v0"
ENV_IDS = [CONTINUOUS, DISCRETE]
HORIZON = 50
TASKS = task_table("reacher")
# The four fixed targets of docs/tasks.md, written out here independently of the package's constant.
TARGETS = np.array([[0.0, 0.14], [0.14, 0.0], [-0.14, 0.0], [0.0, -0.14]])
# Link lengths of Gymnasium's reacher.xml: shoulder -> elbow, elbow -> fingertip.
L1, L2 = 0.1, 0.11
RENDER_SIZE = {"width": 64, "height": 64}


def random_actions(env_id, n, seed=0):
    """A fixed sequence of ``n`` random actions valid for ``env_id``."""
    rng = np.random.default_rng(seed)
    if env_id == DISCRETE:
        return [int(k) for k in rng.integers(0, 9, size=n)]
    return [rng.uniform(-1.0, 1.0, size=2).astype(np.float32) for _ in range(n)]


def rollout(env, actions, seed):
    """Reset with ``seed``, take ``actions``; return the initial obs and the stacked obs, phi and rewards."""
    obs0, _ = env.reset(seed=seed)
    obs, phis, rewards = [], [], []
    for action in actions:
        o, r, _, _, info = env.step(action)
        obs.append(o)
        phis.append(info["phi"])
        rewards.append(r)
    return obs0, np.array(obs), np.array(phis), np.array(rewards)


def forward_kinematics(qpos):
    """Fingertip (x, y) from the two joint angles (vectorised over leading axes)."""
    q0, q1 = qpos[..., 0], qpos[..., 1]
    x = L1 * np.cos(q0) + L2 * np.cos(q0 + q1)
    y = L1 * np.sin(q0) + L2 * np.sin(q0 + q1)
    return np.stack([x, y], axis=-1)


def expected_phi(tip):
    return 1.0 - 4.0 * np.linalg.norm(np.asarray(tip)[..., None, :] - TARGETS, axis=-1)


@pytest.fixture(params=ENV_IDS)
def env_id(request):
    return request.param


@pytest.fixture
def env(env_id):
    env = gym.make(env_id)
    yield env
    env.close()


# ---------------------------------------------------------------------------------------------------
# API checkers
# ---------------------------------------------------------------------------------------------------


def test_gymnasium_env_checker(env_id):
    # render_mode="human" would need a window, which a headless machine cannot open, so the checker
    # skips its render check and the rgb_array render is checked with the passive checker below.
    env = gym.make(env_id, render_mode="rgb_array", **RENDER_SIZE)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(env.unwrapped, skip_render_check=True)
        env.reset(seed=0)
        frame = env_render_passive_checker(env.unwrapped)
    # The joint velocities are unbounded, so the observation Box is (-inf, inf), as in Gymnasium's own
    # Reacher; the checker's note about that is expected, anything else is a failure.
    unexpected = [str(w.message) for w in caught if "infinity" not in str(w.message)]
    assert unexpected == []
    assert isinstance(frame, np.ndarray) and frame.shape == (64, 64, 3)
    env.close()


def test_sb3_env_checker(env_id):
    env = gym.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(env)
    assert [str(w.message) for w in caught] == []
    env.close()


# ---------------------------------------------------------------------------------------------------
# Spaces, observations and episodes
# ---------------------------------------------------------------------------------------------------


def test_spaces(env_id, env):
    assert env.observation_space.shape == (6,)
    if env_id == CONTINUOUS:
        assert isinstance(env.action_space, spaces.Box)
        assert env.action_space.shape == (2,)
        np.testing.assert_array_equal(env.action_space.low, [-1, -1])
        np.testing.assert_array_equal(env.action_space.high, [1, 1])
    else:
        assert env.action_space == spaces.Discrete(9)


def test_observation_is_cos_sin_and_scaled_velocity(env_id, env):
    obs, _ = env.reset(seed=3)
    for action in random_actions(env_id, 5):
        data = env.unwrapped.data
        q, qd = data.qpos[:2], data.qvel[:2]
        np.testing.assert_allclose(obs, np.concatenate([np.cos(q), np.sin(q), 0.1 * qd]), atol=1e-12)
        assert obs.shape == (6,) and env.observation_space.contains(obs)
        obs, *_ = env.step(action)


def test_initial_state_is_near_start_configuration(env):
    for seed in range(5):
        env.reset(seed=seed)
        qpos, qvel = env.unwrapped.data.qpos, env.unwrapped.data.qvel
        assert np.all(np.abs(qpos - [0.0, np.pi / 2]) <= 0.1)
        assert np.all(np.abs(qvel) <= 0.005)


def test_episode_truncates_after_50_steps(env_id, env):
    env.reset(seed=0)
    for t, action in enumerate(random_actions(env_id, HORIZON), start=1):
        _, _, terminated, truncated, _ = env.step(action)
        assert not terminated
        assert truncated == (t == HORIZON)


# ---------------------------------------------------------------------------------------------------
# Features and rewards
# ---------------------------------------------------------------------------------------------------


def test_phi_is_measured_at_the_fingertip_after_the_step(env_id, env):
    env.reset(seed=1)
    for action in random_actions(env_id, 30, seed=1):
        _, _, _, _, info = env.step(action)
        data = env.unwrapped.data
        tip_mujoco = data.body("fingertip").xpos[:2]
        tip_fk = forward_kinematics(data.qpos[:2])
        np.testing.assert_allclose(tip_mujoco, tip_fk, atol=1e-9)
        np.testing.assert_allclose(info["fingertip"], tip_fk, atol=1e-9)
        assert info["phi"].shape == (4,)
        np.testing.assert_allclose(info["phi"], expected_phi(tip_fk), atol=1e-9)


@pytest.mark.parametrize("task_id", [1, 4, 5, 6, 9])
def test_reward_is_phi_dot_w(env_id, task_id):
    w = TASKS[task_id - 1]
    env = gym.make(env_id, task=w)
    np.testing.assert_array_equal(env.get_wrapper_attr("task"), w)
    env.reset(seed=2)
    for action in random_actions(env_id, 20, seed=2):
        _, reward, _, _, info = env.step(action)
        assert isinstance(reward, float)
        assert reward == float(info["phi"] @ w)
    env.close()


def test_default_task_is_task_1(env):
    np.testing.assert_array_equal(env.get_wrapper_attr("task"), [1, 0, 0, 0])


def test_task_changes_only_the_reward(env_id, env):
    actions = random_actions(env_id, 40, seed=4)
    results = []
    for task_id in (1, 6):
        env.get_wrapper_attr("set_task")(TASKS[task_id - 1])
        results.append(rollout(env, actions, seed=7))
    (obs0_a, obs_a, phi_a, rew_a), (obs0_b, obs_b, phi_b, rew_b) = results
    np.testing.assert_array_equal(obs0_a, obs0_b)
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(phi_a, phi_b)
    assert rew_a.tolist() == [float(phi @ TASKS[0]) for phi in phi_a]
    assert rew_b.tolist() == [float(phi @ TASKS[5]) for phi in phi_b]
    assert not np.allclose(rew_a, rew_b)


def test_set_task_mid_episode_leaves_state_spaces_and_rng_untouched(env_id, env):
    actions = random_actions(env_id, 20, seed=5)
    _, reference_obs, reference_phi, _ = rollout(env, actions, seed=11)

    env.reset(seed=11)
    observed = []
    for t, action in enumerate(actions):
        if t == 10:
            unwrapped = env.unwrapped
            before = (
                unwrapped.data.qpos.copy(),
                unwrapped.data.qvel.copy(),
                unwrapped.np_random.bit_generator.state,
                env.observation_space,
                env.action_space,
            )
            env.get_wrapper_attr("set_task")(TASKS[8])
            after = (
                unwrapped.data.qpos.copy(),
                unwrapped.data.qvel.copy(),
                unwrapped.np_random.bit_generator.state,
                env.observation_space,
                env.action_space,
            )
            np.testing.assert_array_equal(before[0], after[0])
            np.testing.assert_array_equal(before[1], after[1])
            assert before[2:] == after[2:]
        obs, reward, _, _, info = env.step(action)
        observed.append(obs)
        assert reward == float(info["phi"] @ (TASKS[0] if t < 10 else TASKS[8]))
    np.testing.assert_array_equal(np.array(observed), reference_obs)
    np.testing.assert_array_equal(info["phi"], reference_phi[-1])


# ---------------------------------------------------------------------------------------------------
# Seeding
# ---------------------------------------------------------------------------------------------------


def test_same_seed_same_trajectory(env_id, env):
    actions = random_actions(env_id, 25, seed=6)
    obs0_a, obs_a, phi_a, _ = rollout(env, actions, seed=42)
    obs0_b, obs_b, phi_b, _ = rollout(env, actions, seed=42)
    np.testing.assert_array_equal(obs0_a, obs0_b)
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(phi_a, phi_b)
    # A second env instance gives the same trajectory too.
    other = gym.make(env_id)
    _, obs_c, _, _ = rollout(other, actions, seed=42)
    np.testing.assert_array_equal(obs_a, obs_c)
    other.close()


def test_different_seeds_different_initial_obs(env):
    initial = [env.reset(seed=seed)[0] for seed in range(5)]
    for i in range(len(initial)):
        for j in range(i + 1, len(initial)):
            assert not np.array_equal(initial[i], initial[j])


# ---------------------------------------------------------------------------------------------------
# Task access through wrappers and SB3 vec envs
# ---------------------------------------------------------------------------------------------------


def test_wrapper_attr_access(env):
    assert env.get_wrapper_attr("phi_dim") == 4
    w = TASKS[6]
    env.get_wrapper_attr("set_task")(w)
    np.testing.assert_array_equal(env.get_wrapper_attr("task"), w)
    # `task` is a copy: writing to it does not change the env's task.
    env.get_wrapper_attr("task")[0] = 99.0
    np.testing.assert_array_equal(env.get_wrapper_attr("task"), w)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(env.action_space.sample())
    assert reward == float(info["phi"] @ w)


def test_dummy_vec_env_set_task(env_id):
    vec_env = DummyVecEnv([lambda: gym.make(env_id)])
    w = TASKS[4]
    vec_env.env_method("set_task", w)
    np.testing.assert_array_equal(vec_env.get_attr("task")[0], w)
    assert vec_env.get_attr("phi_dim") == [4]
    vec_env.seed(0)
    vec_env.reset()
    for _ in range(3):
        _, rewards, _, infos = vec_env.step(np.array([vec_env.action_space.sample()]))
        assert rewards[0] == pytest.approx(float(infos[0]["phi"] @ w), abs=1e-6)
    vec_env.close()


def test_dummy_vec_env_two_envs(env_id):
    vec_env = DummyVecEnv([lambda: gym.make(env_id), lambda: gym.make(env_id)])
    vec_env.env_method("set_task", TASKS[1])
    vec_env.env_method("set_task", TASKS[7], indices=[1])
    tasks = vec_env.get_attr("task")
    np.testing.assert_array_equal(tasks[0], TASKS[1])
    np.testing.assert_array_equal(tasks[1], TASKS[7])
    bounds = vec_env.env_method("upper_bound")
    assert len(bounds) == 2
    assert bounds[0] == pytest.approx(50.0, abs=1e-9)
    assert bounds[1] == pytest.approx(reacher_upper_bound(TASKS[7]), abs=1e-12)
    vec_env.reset()
    _, rewards, _, infos = vec_env.step(np.array([vec_env.action_space.sample() for _ in range(2)]))
    for i, w in enumerate((TASKS[1], TASKS[7])):
        assert rewards[i] == pytest.approx(float(infos[i]["phi"] @ w), abs=1e-6)
    vec_env.close()


@pytest.mark.parametrize(
    "bad",
    [[1, 0, 0], [1, 0, 0, 0, 0], [[1, 0, 0, 0]], ["a", 1, 2, 3], "1,0,0,0", None, [np.nan, 0, 0, 0]],
)
def test_bad_set_task_is_rejected_and_task_kept(env, bad):
    w = TASKS[5]
    env.get_wrapper_attr("set_task")(w)
    rgba = env.unwrapped.model.geom_rgba.copy()
    with pytest.raises(ValueError, match=r"\(4,\)"):
        env.get_wrapper_attr("set_task")(bad)
    np.testing.assert_array_equal(env.get_wrapper_attr("task"), w)
    np.testing.assert_array_equal(env.unwrapped.model.geom_rgba, rgba)


def test_bad_initial_task_is_rejected(env_id):
    with pytest.raises(ValueError, match=r"\(4,\)"):
        gym.make(env_id, task=[1, 0])


# ---------------------------------------------------------------------------------------------------
# Upper bound
# ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("task_id", [1, 2, 3, 4])
def test_upper_bound_one_hot_tasks_is_50(env, task_id):
    # Every target is reachable (radius 0.14 < 0.21), where its feature is exactly 1.
    w = TASKS[task_id - 1]
    assert reacher_upper_bound(w) == pytest.approx(50.0, abs=1e-9)
    assert env.unwrapped.upper_bound(w) == pytest.approx(50.0, abs=1e-9)
    env.get_wrapper_attr("set_task")(w)
    assert env.get_wrapper_attr("upper_bound")() == pytest.approx(50.0, abs=1e-9)


@pytest.mark.parametrize(
    ("bad", "message"),
    [([1, 0, 0], r"shape \(4,\)"), ([np.nan, 0, 0, 0], "must be finite"), ("abc", "must be 4 numbers")],
)
def test_upper_bound_refuses_bad_weights(env, bad, message):
    for bound in (reacher_upper_bound, env.unwrapped.upper_bound):
        with pytest.raises(ValueError, match=message):
            bound(bad)


def test_upper_bound_method_defaults_to_current_task(env):
    for task_id in (5, 9):
        env.get_wrapper_attr("set_task")(TASKS[task_id - 1])
        assert env.unwrapped.upper_bound() == reacher_upper_bound(TASKS[task_id - 1])


def test_upper_bound_exceeds_random_rollouts():
    env = gym.make(CONTINUOUS)
    rng = np.random.default_rng(0)
    phis = []
    for episode in range(20):
        env.reset(seed=episode)
        episode_phi = []
        for _ in range(HORIZON):
            _, reward, _, truncated, info = env.step(rng.uniform(-1, 1, size=2).astype(np.float32))
            assert reward == float(info["phi"] @ TASKS[0])
            episode_phi.append(info["phi"])
        assert truncated
        phis.append(episode_phi)
    phis = np.array(phis)  # (episodes, steps, 4)
    step_rewards = phis @ TASKS.T  # (episodes, steps, tasks): the dynamics do not depend on the task
    returns = step_rewards.sum(axis=1)  # (episodes, tasks)
    bounds = np.array([reacher_upper_bound(w) for w in TASKS])
    assert np.all(returns <= bounds)
    assert np.all(HORIZON * step_rewards.max(axis=(0, 1)) <= bounds + 1e-9)
    env.close()


def test_upper_bound_holds_with_the_elbow_pushed_into_its_soft_limit():
    # MuJoCo's joint limits are soft: full elbow torque folds the arm past the +-3 rad range, bringing
    # the fingertip closer to the base (and to all four targets) than the nominal range allows.
    w = TASKS[4]
    env = gym.make(CONTINUOUS, task=w)
    env.reset(seed=0)
    rewards, elbow = [], []
    for _ in range(HORIZON):
        _, reward, _, _, _ = env.step(np.array([0.0, 1.0], dtype=np.float32))
        rewards.append(reward)
        elbow.append(env.unwrapped.data.qpos[1])
    assert max(elbow) > 3.0  # the scenario this test is about
    bound = reacher_upper_bound(w)
    assert HORIZON * max(rewards) <= bound
    assert sum(rewards) <= bound
    env.close()


def test_step_bound_is_tight_over_the_reachable_set():
    # Dense grid over the joint space (both joints over a full turn, as the elbow limit is soft): the
    # best per-step reward at any fingertip position is at most the bound / 50, and the bound is not loose.
    q0, q1 = np.meshgrid(np.linspace(-np.pi, np.pi, 720), np.linspace(-np.pi, np.pi, 721), indexing="ij")
    tips = forward_kinematics(np.stack([q0, q1], axis=-1).reshape(-1, 2))
    phi = expected_phi(tips)
    for w in TASKS:
        step_bound = reacher_upper_bound(w) / HORIZON
        best_on_grid = float((phi @ w).max())
        assert best_on_grid <= step_bound + 1e-9
        assert best_on_grid >= step_bound - 3e-3  # the grid's resolution (0.5 degree per joint)


def test_upper_bound_horizon_scales_linearly():
    w = TASKS[5]
    assert reacher_upper_bound(w, horizon=10) == pytest.approx(reacher_upper_bound(w) / 5, rel=1e-12)


# ---------------------------------------------------------------------------------------------------
# Rendering
# ---------------------------------------------------------------------------------------------------


def test_rgb_array_frame_shows_the_task(env_id):
    env = gym.make(env_id, render_mode="rgb_array", **RENDER_SIZE)
    env.reset(seed=0)
    frame_task1 = env.render()
    assert frame_task1.shape == (64, 64, 3)
    assert frame_task1.dtype == np.uint8
    np.testing.assert_array_equal(env.render(), frame_task1)  # rendering is deterministic

    env.get_wrapper_attr("set_task")(TASKS[5])  # same state, the targets recoloured
    frame_task6 = env.render()
    assert not np.array_equal(frame_task6, frame_task1)

    env.get_wrapper_attr("set_task")(TASKS[0])
    np.testing.assert_array_equal(env.render(), frame_task1)
    env.close()


def test_target_colours_follow_weight_signs(env):
    model = env.unwrapped.model
    ids = [model.geom(f"target{i}").id for i in range(1, 5)]
    env.get_wrapper_attr("set_task")(TASKS[5])  # [-0.25, 0.25, 0.25, 0.25]
    red, green = model.geom_rgba[ids, 0], model.geom_rgba[ids, 1]
    assert red[0] > green[0]
    assert np.all(green[1:] > red[1:])
    env.get_wrapper_attr("set_task")(TASKS[0])  # [1, 0, 0, 0]: zero weights are grey
    rgba = model.geom_rgba[ids]
    assert rgba[0, 1] > rgba[0, 0]
    for i in (1, 2, 3):
        assert rgba[i, 0] == rgba[i, 1] == rgba[i, 2]


# ---------------------------------------------------------------------------------------------------
# Discrete actions
# ---------------------------------------------------------------------------------------------------


def test_discrete_torques_are_the_grid():
    assert DISCRETE_TORQUES.shape == (9, 2)
    expected = {(a, b) for a in (-1.0, 0.0, 1.0) for b in (-1.0, 0.0, 1.0)}
    assert {tuple(map(float, row)) for row in DISCRETE_TORQUES} == expected


def test_discrete_action_applies_its_torques():
    actions = random_actions(DISCRETE, 40, seed=8)
    assert len(set(actions)) > 5
    discrete, continuous = gym.make(DISCRETE), gym.make(CONTINUOUS)
    obs0_d, obs_d, phi_d, rew_d = rollout(discrete, actions, seed=9)
    obs0_c, obs_c, phi_c, rew_c = rollout(continuous, [DISCRETE_TORQUES[k] for k in actions], seed=9)
    np.testing.assert_array_equal(obs0_d, obs0_c)
    np.testing.assert_array_equal(obs_d, obs_c)
    np.testing.assert_array_equal(phi_d, phi_c)
    np.testing.assert_array_equal(rew_d, rew_c)
    discrete.close()
    continuous.close()


def test_discrete_actions_differ():
    env = gym.make(DISCRETE)
    final = []
    for k in range(9):
        env.reset(seed=0)
        for _ in range(5):
            obs, *_ = env.step(k)
        final.append(obs)
    for i in range(9):
        for j in range(i + 1, 9):
            assert not np.allclose(final[i], final[j])
    env.close()
