"""The MO-Gymnasium adapter: a vector-reward env as an SF task env (the SF task contract, docs/tasks.md)."""

import gymnasium as gym
import numpy as np
import pytest

mo_gymnasium = pytest.importorskip(
    "mo_gymnasium", reason="needs the `mo` extra: pip install 'sb3-cpesfa[mo]'"
)

from gymnasium import spaces  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

from sb3_cpesfa.envs import MOTaskWrapper, make_mo_env  # noqa: E402

MO_ID = "mo-reacher-v5"
W = np.array([0.5, -0.25, 0.25, 1.0])


def actions(env, n, seed=0):
    """A fixed sequence of ``n`` random actions (mo-reacher-v5 has 9 discrete actions)."""
    space = env.action_space
    space.seed(seed)
    return [space.sample() for _ in range(n)]


@pytest.fixture
def env():
    env = make_mo_env(MO_ID)
    yield env
    env.close()


def test_phi_dim_and_default_task(env):
    assert isinstance(env, MOTaskWrapper)
    assert env.phi_dim == 4
    np.testing.assert_array_equal(env.task, np.full(4, 0.25))


def test_initial_task_argument():
    env = make_mo_env(MO_ID, task=W)
    np.testing.assert_array_equal(env.task, W)
    env.close()


def test_phi_is_the_vector_reward_and_reward_is_phi_dot_w():
    env = make_mo_env(MO_ID, task=W)
    reference = mo_gymnasium.make(MO_ID)
    obs, _ = env.reset(seed=3)
    ref_obs, _ = reference.reset(seed=3)
    np.testing.assert_array_equal(obs, ref_obs)
    for action in actions(env, 30, seed=3):
        obs, reward, terminated, truncated, info = env.step(action)
        ref_obs, vector_reward, ref_terminated, ref_truncated, _ = reference.step(action)
        np.testing.assert_array_equal(obs, ref_obs)
        assert (terminated, truncated) == (ref_terminated, ref_truncated)
        assert np.shape(vector_reward) == (4,)
        assert info["phi"].shape == (4,)
        assert info["phi"].dtype == np.float64
        np.testing.assert_array_equal(info["phi"], np.asarray(vector_reward, dtype=np.float64))
        assert isinstance(reward, float)
        assert reward == float(info["phi"] @ W)
    env.close()
    reference.close()


def test_set_task_changes_only_the_reward(env):
    acts = actions(env, 20, seed=1)
    runs = []
    for w in (np.eye(4)[0], W):
        env.set_task(w)
        env.reset(seed=5)
        runs.append([env.step(a) for a in acts])
    for (obs_a, rew_a, *_, info_a), (obs_b, rew_b, *_, info_b) in zip(*runs, strict=True):
        np.testing.assert_array_equal(obs_a, obs_b)
        np.testing.assert_array_equal(info_a["phi"], info_b["phi"])
        assert rew_a == float(info_a["phi"][0])
        assert rew_b == float(info_b["phi"] @ W)


@pytest.mark.parametrize("bad", [[1, 0, 0], ["a", 1, 2, 3], "1,0,0,0", None, [0, np.nan, 0, 0], [np.inf] * 4])
def test_bad_set_task_is_rejected_and_task_kept(env, bad):
    env.set_task(W)
    with pytest.raises(ValueError, match=r"\(4,\)"):
        env.set_task(bad)
    np.testing.assert_array_equal(env.task, W)


def test_wrapper_attr_access(env):
    assert env.get_wrapper_attr("phi_dim") == 4
    env.get_wrapper_attr("set_task")(W)
    np.testing.assert_array_equal(env.get_wrapper_attr("task"), W)


def test_wrapper_attr_access_under_another_wrapper():
    env = gym.wrappers.RecordEpisodeStatistics(make_mo_env(MO_ID))
    assert env.get_wrapper_attr("phi_dim") == 4
    env.get_wrapper_attr("set_task")(W)
    np.testing.assert_array_equal(env.get_wrapper_attr("task"), W)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(env.action_space.sample())
    assert reward == float(info["phi"] @ W)
    env.close()


def test_dummy_vec_env():
    vec_env = DummyVecEnv([lambda: make_mo_env(MO_ID), lambda: make_mo_env(MO_ID)])
    vec_env.env_method("set_task", W, indices=[1])
    tasks = vec_env.get_attr("task")
    np.testing.assert_array_equal(tasks[0], np.full(4, 0.25))
    np.testing.assert_array_equal(tasks[1], W)
    assert vec_env.get_attr("phi_dim") == [4, 4]
    vec_env.seed(0)
    vec_env.reset()
    _, rewards, _, infos = vec_env.step(np.array([vec_env.action_space.sample() for _ in range(2)]))
    for i, w in enumerate((np.full(4, 0.25), W)):
        assert rewards[i] == pytest.approx(float(infos[i]["phi"] @ w), abs=1e-6)
    vec_env.close()


def test_rejects_single_objective_env():
    env = gym.make("CartPole-v1")
    with pytest.raises(TypeError, match="reward_space"):
        MOTaskWrapper(env)
    env.close()


class _MatrixRewardEnv(gym.Env):
    """A stub whose reward space is not 1-D."""

    observation_space = spaces.Box(-1.0, 1.0, (1,))
    action_space = spaces.Discrete(2)
    reward_space = spaces.Box(-1.0, 1.0, (2, 2))


def test_rejects_non_vector_reward_space():
    with pytest.raises(TypeError, match="1-D"):
        MOTaskWrapper(_MatrixRewardEnv())


def test_make_vec_env_with_the_wrapper_class():
    """SB3 puts Monitor around the env before wrapper_class: the Monitor must see the scalar reward."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.monitor import Monitor

    vec_env = make_vec_env(MO_ID, n_envs=2, seed=0, wrapper_class=MOTaskWrapper)
    vec_env.env_method("set_task", W)
    vec_env.reset()
    for _ in range(60):  # past the end of the first episodes (50 steps)
        _, rewards, _, infos = vec_env.step(np.array([vec_env.action_space.sample() for _ in range(2)]))
        for i in range(2):
            assert rewards[i] == pytest.approx(float(infos[i]["phi"] @ W), abs=1e-5)
    monitor = vec_env.envs[0].env
    assert isinstance(monitor, Monitor)
    assert monitor.get_episode_rewards() and all(isinstance(r, float) for r in monitor.get_episode_rewards())
    np.testing.assert_array_equal(vec_env.get_attr("task")[0], W)
    np.testing.assert_array_equal(vec_env.envs[0].get_wrapper_attr("task"), W)
    vec_env.close()


def test_wrapper_inside_monitor_as_before():
    """Monitor outside the wrapper (the package's own order) still works."""
    from stable_baselines3.common.monitor import Monitor

    env = Monitor(MOTaskWrapper(mo_gymnasium.make(MO_ID), task=W))
    env.reset(seed=0)
    _, reward, *_, info = env.step(env.action_space.sample())
    assert reward == float(info["phi"] @ W)
    env.close()
