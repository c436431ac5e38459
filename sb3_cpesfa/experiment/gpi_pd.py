"""GPI-PD (Alegre et al. 2023, morl-baselines' ``GPIPDContinuousAction``) as a peer on this package's
successor-feature task envs, through the optional ``morl`` extra (``pip install 'sb3-cpesfa[morl]'``).

GPI-PD learns a w-conditioned TD3 actor and a vector critic ``Q(s, a, w) ∈ R^d`` and acts by GPI over
the weights it was trained for (its *weight support*). Here it trains on a task list in order, as
``cpesfa train`` does (``steps_per_task`` env steps per task, the replay buffer, the networks and the
step counter carried over), with the settings of :data:`AGENT_KWARGS` (:data:`PROTOCOL` says them in
words). morl-baselines is imported only when GPI-PD is used; without it, :func:`require_morl_baselines`
raises a :class:`~sb3_cpesfa.experiment.errors.ConfigError` naming the extra.
"""

from __future__ import annotations

import importlib.util
import os
import random
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
import torch as th

from sb3_cpesfa.experiment.env_specs import EnvSpec
from sb3_cpesfa.experiment.errors import ConfigError

#: The extra that installs morl-baselines.
MORL_EXTRA = "morl"

#: The agent's settings that differ from morl-baselines' defaults (or that the protocol pins).
AGENT_KWARGS: dict[str, Any] = {
    "learning_rate": 1e-3,
    "gamma": 0.95,
    "batch_size": 128,
    "net_arch": [256, 256],
    "gradient_updates": 1,
    "dyna": False,
    "use_gpi": True,
    "log": False,
}

#: The protocol of :func:`train_gpi_pd` and :func:`evaluate_gpi_pd`, in words.
PROTOCOL = (
    "morl-baselines GPIPDContinuousAction, dyna=False (no model-based rollouts), gradient_updates=1 "
    "(one gradient step per env step), gamma=0.95, learning_rate=1e-3, batch_size=128, "
    "net_arch=[256,256], use_gpi=True (GPI action selection), log=False; other settings at the "
    "library defaults (per=True, num_q_nets=2, delay_policy_update=2, tau=0.005, learning_starts=100, "
    "policy_noise=0.2). Tasks trained in order, steps_per_task env steps each with "
    "train_iteration(weight=w_k, weight_support=[w_1..w_k]); buffer, networks and step counter carry "
    "over. Evaluation: `episodes` deterministic episodes per task (actor without noise, GPI over the "
    "weight support, critic dropout off while evaluating), first reset seeded with the eval seed; "
    "score = mean return / the env's upper bound of w."
)
#: The few-shot phase of :func:`gpi_pd_transfer`, in words.
FEW_SHOT_PROTOCOL = (
    "Few-shot: for each new w, the trained agent (networks, optimizers, replay buffer, step count) put back, "
    "then trained on w with weight_support=[w_1..w_k, w], one train_iteration (a new episode) per "
    "evaluation interval, evaluated by GPI over [w_1..w_k, w] after each."
)


def morl_baselines_available() -> bool:
    """Whether morl-baselines (the ``morl`` extra) is installed."""
    return importlib.util.find_spec("morl_baselines") is not None


def require_morl_baselines() -> None:
    """
    :raises ConfigError: if morl-baselines is not installed, naming the extra that installs it.
    """
    if not morl_baselines_available():
        raise ConfigError(
            "`gpi_pd` needs morl-baselines, which is not installed here: install the extra with "
            f"pip install 'sb3-cpesfa[{MORL_EXTRA}]' (or pip install morl-baselines)."
        )


class VectorRewardWrapper(gym.Wrapper):
    """
    MO-Gymnasium view of an SF task env: the reward is the feature vector ``info["phi"]``.

    morl-baselines reads ``env.unwrapped.reward_space``, so the wrapper sets it on the wrapped env
    as well as on itself. The scalar reward of the current task stays in ``info["scalar_reward"]``.

    :param env: An env of this package (it returns ``info["phi"]`` and has ``phi_dim``).
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        dim = int(env.unwrapped.phi_dim)  # type: ignore[attr-defined]
        self.reward_space = gym.spaces.Box(low=-np.inf, high=np.inf, shape=(dim,), dtype=np.float32)
        env.unwrapped.reward_space = self.reward_space  # type: ignore[attr-defined]

    def step(self, action: Any) -> tuple[Any, np.ndarray, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        scalar: SupportsFloat = reward
        info = dict(info, scalar_reward=float(scalar))
        return obs, np.asarray(info["phi"], dtype=np.float32), terminated, truncated, info


def check_gpi_pd_env(env: EnvSpec) -> None:
    """
    :param env: The env GPI-PD would train on.
    :raises ConfigError: for an env GPI-PD's continuous-action agent cannot act in (its actions are
        not a ``Box``).
    """
    probe = env.make()
    try:
        space = probe.action_space
    finally:
        probe.close()
    if not isinstance(space, gym.spaces.Box):
        raise ConfigError(
            f"`gpi_pd` runs morl-baselines' continuous-action GPI-PD, and {env.env_id} has "
            f"{type(space).__name__} actions: leave `gpi_pd` out for this env."
        )


def make_agent(env: gym.Env, seed: int) -> Any:
    """
    A fresh GPI-PD agent (:data:`AGENT_KWARGS`, on the CPU) on a vector-reward env, with python's,
    NumPy's and PyTorch's global generators seeded first (morl-baselines draws from them).

    :param env: A :class:`VectorRewardWrapper`.
    :param seed: The seed.
    :return: The agent.
    """
    require_morl_baselines()
    os.environ.setdefault("WANDB_MODE", "disabled")
    from morl_baselines.multi_policy.gpi_pd.gpi_pd_continuous_action import GPIPDContinuousAction

    random.seed(seed)
    np.random.seed(seed)
    th.manual_seed(seed)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    return GPIPDContinuousAction(env, seed=seed, device="cpu", **AGENT_KWARGS)


def train_task(agent: Any, env: gym.Env, w: np.ndarray, support: Sequence[np.ndarray], steps: int) -> None:
    """
    Train a GPI-PD agent on task ``w`` for ``steps`` env steps, its step counter carried on.

    :param agent: The agent.
    :param env: Its training env (a :class:`VectorRewardWrapper`).
    :param w: The task weights.
    :param support: The weight support GPI acts over while training (the weights seen, ``w`` included).
    :param steps: Env steps.
    """
    env.unwrapped.set_task(w)  # type: ignore[attr-defined]  # (the vector reward does not depend on it)
    agent.train_iteration(
        total_timesteps=steps,
        weight=np.asarray(w, dtype=np.float64),
        weight_support=[np.asarray(x, dtype=np.float64) for x in support],
        change_weight_every_episode=False,
        eval_env=None,
        reset_num_timesteps=False,
    )


def evaluate_gpi_pd(
    agent: Any,
    env: gym.Env,
    w: np.ndarray,
    support: Sequence[np.ndarray],
    episodes: int,
    seed: int,
) -> list[float]:
    """
    Deterministic episodes of ``agent.eval`` on task ``w``, GPI over ``support``. The critics' dropout
    is switched off while evaluating (GPI reads ``q_nets[0]``) and back on after.

    :param agent: A GPI-PD agent.
    :param env: The evaluation env (a :class:`VectorRewardWrapper`).
    :param w: The task weights; the return of an episode is the sum of ``phi @ w``.
    :param support: The weight support GPI acts over.
    :param episodes: Number of episodes.
    :param seed: Seed of the first reset (later resets continue its random stream).
    :return: The return of each episode.
    """
    agent.set_weight_support([np.asarray(x, dtype=np.float64) for x in support])
    env.unwrapped.set_task(w)  # type: ignore[attr-defined]
    for net in agent.q_nets:
        net.eval()
    returns = []
    try:
        for episode in range(episodes):
            obs, _ = env.reset(seed=seed if episode == 0 else None)
            done, total = False, 0.0
            while not done:
                action = agent.eval(np.asarray(obs, dtype=np.float32), np.asarray(w, dtype=np.float32))
                obs, _, terminated, truncated, info = env.step(action)
                total += float(np.asarray(info["phi"], dtype=np.float64) @ w)
                done = terminated or truncated
            returns.append(total)
    finally:
        for net in agent.q_nets:
            net.train()
    return returns


def train_gpi_pd(env: EnvSpec, weights: np.ndarray, steps_per_task: int, seed: int) -> tuple[Any, gym.Env]:
    """
    Train GPI-PD on a task list in order, ``steps_per_task`` env steps per task.

    :param env: The env.
    :param weights: The tasks, shape (n_tasks, phi_dim), in training order.
    :param steps_per_task: Env steps per task.
    :param seed: The seed.
    :return: The trained agent and its training env (for further training).
    :raises ConfigError: without morl-baselines, or for an env without Box actions.
    """
    require_morl_baselines()
    check_gpi_pd_env(env)
    train_env = VectorRewardWrapper(env.make())
    agent = make_agent(train_env, seed)
    seen: list[np.ndarray] = []
    for w in weights:
        seen.append(np.asarray(w, dtype=np.float64))
        train_task(agent, train_env, seen[-1], seen, steps_per_task)
    return agent, train_env


@dataclass(frozen=True)
class PeerTransfer:
    """
    GPI-PD's transfer to one weight.

    :param zero_shot: The episode returns of its zero-shot evaluation.
    :param few_shot_steps: Env steps since the switch of each few-shot evaluation (empty without them).
    :param few_shot: The episode returns of each few-shot evaluation.
    """

    zero_shot: list[float]
    few_shot_steps: list[int]
    few_shot: list[list[float]]


def _few_shot(
    agent: Any,
    envs: tuple[gym.Env, gym.Env],
    snapshot: tuple[str, int, int],
    w: np.ndarray,
    support: list[np.ndarray],
    schedule: tuple[int, int, int],
    seed: int,
) -> tuple[list[int], list[list[float]]]:
    """Put the trained agent back (:meth:`save`'s file and its step and episode counts), then train it
    on ``w`` in chunks of ``eval_freq`` steps, evaluating it by GPI over the support and ``w`` after each."""
    path, step, episode = snapshot
    steps, eval_freq, episodes = schedule
    train_env, eval_env = envs
    agent.load(path, load_replay_buffer=True)
    agent.global_step, agent.num_episodes = step, episode
    seen = [*support, np.asarray(w, dtype=np.float64)]
    done: list[int] = []
    returns: list[list[float]] = []
    while not done or done[-1] < steps:
        train_task(agent, train_env, seen[-1], seen, eval_freq)
        done.append((done[-1] if done else 0) + eval_freq)
        returns.append(evaluate_gpi_pd(agent, eval_env, w, seen, episodes, seed))
    return done, returns


def gpi_pd_transfer(
    env: EnvSpec,
    trained: np.ndarray,
    steps_per_task: int,
    weights: np.ndarray,
    episodes: int,
    seed: int,
    few_shot: tuple[int, int] | None = None,
) -> list[PeerTransfer]:
    """
    Train GPI-PD on the tasks ``trained`` (:func:`train_gpi_pd`), then evaluate it on each of
    ``weights`` by GPI over the trained weights, without training on them; with ``few_shot =
    (steps, eval_freq)``, then train the trained agent (its networks, optimizers and replay buffer put
    back for each weight) ``steps`` env steps on each weight, evaluating it by GPI over the trained
    weights and the new one every ``eval_freq`` steps. Each chunk of ``eval_freq`` steps is one
    ``train_iteration``, which starts a new episode.

    :param env: The env.
    :param trained: The trained tasks, shape (n_trained, phi_dim), in training order.
    :param steps_per_task: Env steps per trained task.
    :param weights: The weights to evaluate, shape (n, phi_dim).
    :param episodes: Deterministic episodes per evaluation.
    :param seed: Seed of the training and of each evaluation's first reset.
    :param few_shot: ``(steps, eval_freq)`` of the few-shot phase (``None``: none).
    :return: One result per weight.
    :raises ConfigError: without morl-baselines, or for an env without Box actions.
    """
    agent, train_env = train_gpi_pd(env, trained, steps_per_task, seed)
    eval_env = VectorRewardWrapper(env.make())
    support = [np.asarray(w, dtype=np.float64) for w in trained]
    try:
        zero = [evaluate_gpi_pd(agent, eval_env, w, support, episodes, seed) for w in weights]
        if few_shot is None:
            return [PeerTransfer(returns, [], []) for returns in zero]
        with tempfile.TemporaryDirectory() as folder:
            agent.save(save_dir=folder, filename="trained", save_replay_buffer=True)
            snapshot = (os.path.join(folder, "trained.tar"), agent.global_step, agent.num_episodes)
            schedule = (few_shot[0], few_shot[1], episodes)
            curves = [
                _few_shot(agent, (train_env, eval_env), snapshot, w, support, schedule, seed) for w in weights
            ]
        return [PeerTransfer(returns, steps, few) for returns, (steps, few) in zip(zero, curves, strict=True)]
    finally:
        train_env.close()
        eval_env.close()
