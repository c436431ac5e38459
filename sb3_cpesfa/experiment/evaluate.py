"""Evaluate a saved model on each task, with the model's own value estimate next to the measured return.

The value estimate of an episode is the model's critic at the episode's first state and first action,
``Q(s0, a0)`` with ``a0`` the action the evaluated policy took there: for models with ``q_values``
(CPeSFA-SAC, SF-SAC: ``ψ(s0, a0, χπ)ᵀ[w, 1]``) the minimum over the critic heads, for SB3 SAC the
minimum of its critic's heads (the same clipped double-Q SAC trains with). It is compared with the
measured discounted return ``Σ_t γ^t r_t`` of the same episode (γ of the model). Both critics estimate
SAC's *soft* value, which includes the discounted entropy bonus of the stochastic policy, so even a
perfect critic sits a little above the measured return of the deterministic policy. Plain SAC's critic
knows no task: its estimate is the same for every w.
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_cpesfa.common.io import atomic_write
from sb3_cpesfa.common.library import switching_share
from sb3_cpesfa.common.value_estimates import gpi_value_estimate, value_estimate
from sb3_cpesfa.experiment.algos import AlgoSpec, algo_of_saved_model, get_algo, library_algo_names
from sb3_cpesfa.experiment.env_specs import (
    EnvSpec,
    import_env_module,
    normalised_score,
    phi_dim,
    resolve_env,
    resolve_run_env,
    same_space,
    set_env_task,
    upper_bound,
)
from sb3_cpesfa.experiment.errors import ConfigError
from sb3_cpesfa.experiment.folders import (
    RunArgs,
    check_output,
    final_model_file,
    find_args_file,
    read_run_args,
)
from sb3_cpesfa.experiment.options import check_device
from sb3_cpesfa.experiment.saved_models import damage_of, damaged_model, read_saved_model
from sb3_cpesfa.experiment.schedule import TaskList, resolve_tasks
from sb3_cpesfa.experiment.values import check_seed

#: What :attr:`TaskEvaluation.value_estimates` holds, for reports.
VALUE_ESTIMATE = (
    "min over critic heads (SF-DQN: max over its stored policies, GPI) of Q(s0, a0), "
    "a0 = the evaluated policy's first action"
)
#: What :attr:`TaskEvaluation.value_estimates` holds when GPI acted.
GPI_VALUE_ESTIMATE = (
    "max over the policy library and the current policy of min over critic heads of Q_j(s0, a0), "
    "a0 = GPI's first action"
)
#: What :attr:`TaskEvaluation.value_estimates` holds when policy switching acted.
SWITCHING_VALUE_ESTIMATE = (
    "max over the policy library and the current policy of min over critic heads of Q_j(s0, a_j), "
    "a_j = policy j's deterministic first action (the value policy switching acted on)"
)
#: What :attr:`TaskEvaluation.value_estimates` holds when the model acted between GPI and policy
#: switching (``{share}``: its share, ``gpi_predict(..., switching=share)``).
SHARE_VALUE_ESTIMATE = (
    "max over the policy library and the current policy of {share:g}·Q_j(s0, a_j) + (1 - {share:g})·"
    "max_k Q_k(s0, a_j), min over critic heads, a_j = policy j's deterministic first action (the value "
    "it acted on)"
)
#: Most frames a video keeps (longer episodes are subsampled).
MAX_VIDEO_FRAMES = 300
#: Step limit of an evaluation episode in an env without a time limit.
MAX_EPISODE_STEPS = 100_000


@dataclass(frozen=True)
class TaskEvaluation:
    """
    Evaluation of one task.

    :param position: 0-based position in the task list.
    :param task_id: Id in the env's task table (``None`` for a literal task).
    :param w: The task weights.
    :param returns: Undiscounted return of each episode.
    :param discounted_returns: Discounted return of each episode (γ of the model).
    :param value_estimates: The model's value estimate of each episode's start (``None`` for a model
        without a critic).
    :param upper_bound: The env's bound on the return (``None`` if it has none).
    """

    position: int
    task_id: int | None
    w: list[float]
    returns: list[float]
    discounted_returns: list[float]
    value_estimates: list[float] | None
    upper_bound: float | None

    @property
    def mean(self) -> float:
        """Mean return."""
        return float(np.mean(self.returns))

    @property
    def std(self) -> float:
        """Standard deviation of the return over episodes."""
        return float(np.std(self.returns))

    @property
    def score(self) -> float | None:
        """Mean return / upper bound."""
        return normalised_score(self.mean, self.upper_bound)

    @property
    def discounted_mean(self) -> float:
        """Mean discounted return."""
        return float(np.mean(self.discounted_returns))

    @property
    def value_mean(self) -> float | None:
        """Mean value estimate."""
        return None if self.value_estimates is None else float(np.mean(self.value_estimates))

    @property
    def estimation_error(self) -> float | None:
        """Mean value estimate minus mean discounted return."""
        value = self.value_mean
        return None if value is None else value - self.discounted_mean

    def to_dict(self) -> dict[str, Any]:
        """The fields and the derived statistics, as JSON-ready data."""
        data = asdict(self)
        data.update(
            mean=self.mean,
            std=self.std,
            score=self.score,
            discounted_mean=self.discounted_mean,
            value_mean=self.value_mean,
            estimation_error=self.estimation_error,
        )
        return data


def acting_of(gpi: bool, switching: bool | float) -> str:
    """:return: How a model acts: ``"policy"`` (its actor), ``"gpi"`` or ``"switching"`` over its library
    (any share of policy switching above 0: ``gpi_predict(..., switching=share)``)."""
    return ("switching" if switching else "gpi") if gpi else "policy"


@dataclass(frozen=True)
class Evaluation:
    """
    Evaluation of a saved model on a task list.

    :param model_path: The model zip.
    :param algo: The algorithm's CLI name.
    :param env_id: The env id.
    :param gamma: The model's discount factor.
    :param deterministic: Whether the deterministic policy was evaluated.
    :param n_episodes: Episodes per task.
    :param seed: Seed of each task's first reset (``None``: unseeded).
    :param tasks: One evaluation per task.
    :param video: The video written, if any.
    :param gpi: Whether the model acted over its policy library (``gpi_predict``) instead of by its actor.
    :param switching: With ``gpi``, whether it acted by policy switching instead of GPI, or the share
        of policy switching it acted with (``gpi_predict(..., switching=share)``; 1: policy switching).
    """

    model_path: Path
    algo: str
    env_id: str
    gamma: float
    deterministic: bool
    n_episodes: int
    seed: int | None
    tasks: list[TaskEvaluation]
    video: Path | None = None
    gpi: bool = False
    switching: bool | float = False

    @property
    def acting(self) -> str:
        """How the model acted: ``"policy"`` (its actor), ``"gpi"`` or ``"switching"``."""
        return acting_of(self.gpi, self.switching)

    @property
    def value_estimate(self) -> str:
        """What the value estimates are (:data:`VALUE_ESTIMATE` and its GPI and switching versions)."""
        if self.acting == "switching" and float(self.switching) < 1:
            return SHARE_VALUE_ESTIMATE.format(share=float(self.switching))
        return {"policy": VALUE_ESTIMATE, "gpi": GPI_VALUE_ESTIMATE, "switching": SWITCHING_VALUE_ESTIMATE}[
            self.acting
        ]

    @property
    def switching_share(self) -> float | None:
        """The share of policy switching it acted with (1: policy switching), ``None`` unless it switched."""
        return float(self.switching) if self.acting == "switching" else None

    def to_dict(self) -> dict[str, Any]:
        """The evaluation as JSON-ready data."""
        return {
            "model": str(self.model_path),
            "algo": self.algo,
            "env": self.env_id,
            "gamma": self.gamma,
            "deterministic": self.deterministic,
            "n_episodes": self.n_episodes,
            "seed": self.seed,
            "acting": self.acting,
            "switching_share": self.switching_share,
            "value_estimate": self.value_estimate,
            "video": None if self.video is None else str(self.video),
            "tasks": [task.to_dict() for task in self.tasks],
        }


def _episode(
    model: BaseAlgorithm,
    env: gym.Env,
    w: np.ndarray,
    gamma: float,
    deterministic: bool,
    seed: int | None,
    acting: str = "policy",
    share: float = 1.0,
) -> tuple[float, float, float | None]:
    obs, _ = env.reset(seed=seed)
    total, discounted, discount = 0.0, 0.0, 1.0
    value = None
    limit = (
        env.spec.max_episode_steps
        if env.spec is not None and env.spec.max_episode_steps
        else MAX_EPISODE_STEPS
    )
    act = _predict(model, acting, share)
    for step in range(limit):
        action, _ = act(obs, deterministic=deterministic)
        if step == 0:
            value = _first_value(model, obs, action, w, deterministic, acting, share)
        obs, reward, terminated, truncated, _ = env.step(action)
        total += float(reward)
        discounted += discount * float(reward)
        discount *= gamma
        if terminated or truncated:
            break
    return total, discounted, value


def _predict(model: BaseAlgorithm, acting: str, share: float = 1.0) -> Callable[..., tuple[np.ndarray, Any]]:
    """The model's ``predict`` for how it acts (:attr:`Evaluation.acting`; ``share``: of switching)."""
    if acting == "policy":
        return model.predict
    return partial(model.gpi_predict, switching=share if acting == "switching" else False)  # type: ignore[attr-defined]


def _first_value(
    model: BaseAlgorithm,
    obs: np.ndarray,
    action: np.ndarray,
    w: np.ndarray,
    deterministic: bool,
    acting: str,
    share: float = 1.0,
) -> float | None:
    """The model's value of an episode's first state and action (:attr:`Evaluation.value_estimate`);
    ``None`` for stochastic policy switching (its value is of a draw the episode did not take)."""
    if acting == "policy":
        return value_estimate(model, obs, action, w)
    if acting == "gpi":
        return gpi_value_estimate(model, obs, action, w)
    if not deterministic:
        return None
    values = model.library.switching_q_values(np.asarray(obs)[None], w=w, share=share)  # type: ignore[attr-defined]
    return float(values.max())


def _env_spec(env: str | None, run_args: RunArgs | None) -> EnvSpec:
    """The env to evaluate on: ``env`` (its ``module:`` imported), or the run's
    (:func:`~sb3_cpesfa.experiment.env_specs.resolve_run_env`)."""
    if env is not None:
        return resolve_env(import_env_module(env))
    assert run_args is not None, "checked by the caller"
    return resolve_run_env(run_args)


def _all_or_none(values: list[float | None]) -> list[float] | None:
    kept = [float(value) for value in values if value is not None]
    return kept if len(kept) == len(values) else None


def _set_model_task(model: BaseAlgorithm, w: np.ndarray) -> None:
    set_task = getattr(model, "set_task", None)
    if callable(set_task):
        set_task(w)


def _check_video_path(video: str | os.PathLike[str] | None, env: EnvSpec) -> Path | None:
    if video is None:
        return None
    path = Path(video)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ConfigError(f"`video` must end in .gif or .mp4, got {path.name!r}.")
    if suffix == ".mp4" and not any(importlib.util.find_spec(m) for m in ("imageio_ffmpeg", "av")):
        raise ConfigError("Writing MP4 needs imageio-ffmpeg (pip install imageio-ffmpeg); or write a .gif.")
    if importlib.util.find_spec("imageio") is None:
        raise ConfigError("Writing a video needs imageio (pip install imageio).")
    check_output(path, "video")
    probe = env.make()
    try:
        modes = probe.metadata.get("render_modes", [])
    finally:
        probe.close()
    if "rgb_array" not in modes:
        raise ConfigError(f"{env.env_id} cannot render pictures (render modes: {modes}), so no video.")
    return path


def record_video(
    model: BaseAlgorithm,
    env: EnvSpec,
    w: np.ndarray,
    path: Path,
    deterministic: bool,
    seed: int | None,
    acting: str = "policy",
    share: float = 1.0,
) -> Path:
    """
    Write one episode of the model on task ``w`` as a GIF or MP4 (at most :data:`MAX_VIDEO_FRAMES` frames).

    :param model: The model.
    :param env: The env.
    :param w: The task weights.
    :param path: The ``.gif`` or ``.mp4`` file.
    :param deterministic: Use the deterministic policy.
    :param seed: Seed of the episode's reset.
    :param acting: How the model acts: ``"policy"`` (its actor), ``"gpi"`` or ``"switching"`` over its
        policy library (:attr:`Evaluation.acting`).
    :param share: With ``"switching"``, its share (:attr:`Evaluation.switching_share`).
    :return: ``path``.
    """
    import imageio.v3 as iio

    render_env = env.make(render_mode="rgb_array")
    try:
        set_env_task(render_env, w)
        _set_model_task(model, w)
        obs, _ = render_env.reset(seed=seed)
        frames = [render_env.render()]
        done = False
        act = _predict(model, acting, share)
        while not done:
            action, _ = act(obs, deterministic=deterministic)
            obs, _, terminated, truncated, _ = render_env.step(action)
            frames.append(render_env.render())
            done = terminated or truncated or len(frames) > MAX_EPISODE_STEPS
        fps = float(render_env.metadata.get("render_fps") or 30)
    finally:
        render_env.close()
    stride = max(1, -(-len(frames) // MAX_VIDEO_FRAMES))
    kept = np.stack([np.asarray(frame) for frame in frames[::stride]])
    fps = max(fps / stride, 1.0)
    suffix = path.suffix.lower()
    if suffix == ".gif":
        atomic_write(
            path, lambda tmp: iio.imwrite(tmp, kept, extension=".gif", duration=1000.0 / fps, loop=0)
        )
    else:
        atomic_write(path, lambda tmp: iio.imwrite(tmp, kept, extension=suffix, fps=fps), keep_suffix=True)
    return path


def _load(algo: AlgoSpec, path: Path, device: str) -> BaseAlgorithm:
    try:
        return algo.algo_class.load(path, device=device)
    except Exception as err:  # a damaged zip can fail anywhere inside SB3/PyTorch
        damage = damage_of(err)
        if damage is not None:
            raise damaged_model(path, damage) from err
        why = str(err).removeprefix("Error: ") or type(err).__name__
        raise ConfigError(f"Cannot load {path} as a {algo.name} model: {why}") from err


def _resolve_algo(path: Path, algo: str | None, run_args: RunArgs | None) -> AlgoSpec:
    saved = read_saved_model(path)
    found = algo_of_saved_model(saved)
    if run_args is not None and run_args.algo != found.name:
        raise ConfigError(
            f"{path} holds a {found.name} model, but {run_args.path} records the algorithm {run_args.algo}."
        )
    if algo is not None and get_algo(algo).name != found.name:
        raise ConfigError(f"{path} holds a {found.name} model, not {algo}.")
    return found


def _check_evaluation(
    n_episodes: int, seed: int | None, both: bool, gpi: bool, switching: bool | float
) -> float:
    """
    :return: The share of policy switching ``switching`` gives (0: GPI).
    :raises ConfigError: for a bad ``n_episodes``, ``seed`` or ``switching``, both ``tasks`` and ``w``
        (``both``), or ``switching`` without ``gpi``.
    """
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, int) or n_episodes < 1:
        raise ConfigError(f"`n_episodes` must be an integer >= 1, got {n_episodes!r}.")
    if seed is not None:
        check_seed(seed)
    if both:
        raise ConfigError("Give either `tasks` or `w`, not both.")
    try:
        share = switching_share(switching)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"`switching`: {err}.") from err
    if share and not gpi:
        raise ConfigError(
            "`switching` is a way of acting over the policy library: give it together with `gpi`."
        )
    return share


def evaluate_model(
    model_path: str | os.PathLike[str],
    env: str | None = None,
    tasks: str | Sequence[int] | None = None,
    w: str | Sequence[str] | Sequence[float] | None = None,
    algo: str | None = None,
    n_episodes: int = 5,
    deterministic: bool = True,
    seed: int | None = 0,
    video: str | os.PathLike[str] | None = None,
    device: str = "auto",
    gpi: bool = False,
    switching: bool | float = False,
) -> Evaluation:
    """
    Evaluate a saved model on each task of a task list.

    The algorithm is read from the zip (and checked against the run's ``args.yml`` and ``algo``); the
    env and the task list default to the run's (``args.yml`` next to the model or in its parent).

    :param model_path: The model zip, or a run folder for its final model (``<EnvName>.zip``).
    :param env: Env alias or id (default: the run's).
    :param tasks: Task spec of the env's table (default: the run's schedule).
    :param w: Literal tasks instead of ``tasks``: one, or a sequence of them.
    :param algo: The algorithm the model must be from (default: whatever the zip holds).
    :param n_episodes: Episodes per task.
    :param deterministic: Evaluate the deterministic policy.
    :param seed: Seed of each task's first reset, so every task starts from the same states.
    :param video: Write one episode of the first task to this ``.gif``/``.mp4``.
    :param device: PyTorch device.
    :param gpi: Act by GPI over the model's policy library (``gpi_predict``) instead of its actor.
    :param switching: With ``gpi``, act by policy switching over the library instead of GPI
        (``gpi_predict(..., switching=True)``), or between the two with this share of policy switching
        (a number in [0, 1]: ``gpi_predict(..., switching=share)``).
    :return: The evaluation.
    :raises ConfigError: for invalid input (``gpi`` for a model without a policy library included, and
        ``switching`` without ``gpi``).
    """
    path = Path(model_path)
    if path.is_dir():
        path = final_model_file(path)
    check_device(device)
    share = _check_evaluation(n_episodes, seed, tasks is not None and w is not None, gpi, switching)
    acting = acting_of(gpi, share)
    args_file = find_args_file(path) if path.is_file() else None
    run_args = read_run_args(args_file) if args_file is not None else None
    spec = _resolve_algo(path, algo, run_args)
    if gpi and not callable(getattr(spec.algo_class, "gpi_predict", None)):
        raise ConfigError(
            f"`gpi` needs a model with a policy library ({', '.join(library_algo_names())}); "
            f"{path} holds a {spec.name} model ({spec.summary}): evaluate it without `gpi`."
        )
    if env is None and run_args is None:
        raise ConfigError(f"No args.yml found next to {path}: give the env with `env`.")
    env_spec = _env_spec(env, run_args)
    video_path = _check_video_path(video, env_spec)
    eval_env = env_spec.make()
    try:
        model = _load(spec, path, device)
        if not (
            same_space(model.observation_space, eval_env.observation_space)
            and same_space(model.action_space, eval_env.action_space)
        ):
            raise ConfigError(
                f"{path} was trained on other spaces than {env_spec.env_id}'s "
                f"(model: {model.observation_space}, {model.action_space}; "
                f"env: {eval_env.observation_space}, {eval_env.action_space})."
            )
        if gpi:
            _check_library(model, spec, path)
        d = phi_dim(eval_env)
        if tasks is None and w is None and run_args is not None and env_spec.env_id == run_args.env_id:
            task_list = TaskList(run_args.task_ids, np.array(run_args.task_weights))
        else:
            task_list = resolve_tasks(env_spec, d, tasks, w)
        gamma = float(model.gamma)  # type: ignore[attr-defined]
        results = []
        for position, (task_id, weights) in enumerate(zip(task_list.ids, task_list.weights, strict=True)):
            set_env_task(eval_env, weights)
            _set_model_task(model, weights)
            episodes = [
                _episode(
                    model, eval_env, weights, gamma, deterministic, seed if i == 0 else None, acting, share
                )
                for i in range(n_episodes)
            ]
            values = [value for _, _, value in episodes]
            results.append(
                TaskEvaluation(
                    position=position,
                    task_id=task_id,
                    w=weights.tolist(),
                    returns=[total for total, _, _ in episodes],
                    discounted_returns=[discounted for _, discounted, _ in episodes],
                    value_estimates=_all_or_none(values),
                    upper_bound=upper_bound(eval_env, weights),
                )
            )
        if video_path is not None:
            record_video(
                model, env_spec, task_list.weights[0], video_path, deterministic, seed, acting, share
            )
    finally:
        eval_env.close()
    return Evaluation(
        path,
        spec.name,
        env_spec.env_id,
        gamma,
        deterministic,
        n_episodes,
        seed,
        results,
        video_path,
        gpi,
        share,
    )


def _check_library(model: BaseAlgorithm, spec: AlgoSpec, path: Path) -> None:
    """:raises ConfigError: if the loaded model cannot act by GPI (no representation, empty library)."""
    if not getattr(model, "keeps_library", False):
        raise ConfigError(
            f"`gpi` needs a policy representation to tell policies apart; {path} is a {spec.name} model "
            "without one (repr_dim 0). Evaluate it without `gpi`, or train cpesfa_sac or sf_sac_gpi."
        )
    if not model.policy_library:  # type: ignore[attr-defined]
        why = (
            "it was trained with library_size 0"
            if getattr(model, "library_size", None) == 0
            else "saved before any task of a schedule ended, or by a version without libraries"
        )
        raise ConfigError(
            f"{path} has an empty policy library ({why}), so GPI has nothing to choose from: evaluate it "
            "without `gpi`."
        )
