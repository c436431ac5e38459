"""Transfer to tasks never trained on: a model trained on some tasks of an env, acting by GPI, is
evaluated on other task weights at once (*zero-shot*) and, optionally, after ``few_shot_steps`` further
env steps of training on each of them (*few-shot*: its *jumpstart*, the first evaluation after the
switch; its *AUC*, the mean score of the evaluations over those steps; its *final* score, at their end).

The algorithms that act by GPI: those with a policy library (``cpesfa_sac``, ``sf_sac_gpi``,
``cpesfa_discrete``: GPI over the stored actors and the current one, valued by the critic,
:meth:`~sb3_cpesfa.common.library.PolicyLibrary.gpi_predict`) and SF-DQN (``sfdqn``, whose own policy is
GPI over one ψ head per task seen). Scores are normalised as everywhere in the package: a mean return
divided by the env's upper bound of the task (:func:`~sb3_cpesfa.experiment.env_specs.upper_bound`), which
the package's envs define for any w. :mod:`~sb3_cpesfa.experiment.transfer_report` writes the results.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
from stable_baselines3.common.callbacks import CallbackList
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

from sb3_cpesfa.common.callbacks import TaskScheduleCallback
from sb3_cpesfa.common.library import switching_share
from sb3_cpesfa.common.safety import FiniteCheckCallback
from sb3_cpesfa.experiment.algos import ALGOS, AlgoSpec, algo_of_saved_model, get_algo
from sb3_cpesfa.experiment.checkpoints import list_checkpoints, task_model_file, tasks_trained
from sb3_cpesfa.experiment.env_specs import (
    EnvSpec,
    import_env_module,
    normalised_score,
    phi_dim,
    resolve_env,
    upper_bound,
)
from sb3_cpesfa.experiment.errors import ConfigError
from sb3_cpesfa.experiment.evaluate import TaskEvaluation, evaluate_model
from sb3_cpesfa.experiment.folders import (
    RunArgs,
    final_model_file,
    final_model_path,
    find_args_file,
    read_run_args,
)
from sb3_cpesfa.experiment.saved_models import read_saved_model
from sb3_cpesfa.experiment.schedule import parse_weights
from sb3_cpesfa.experiment.values import check_seed
from sb3_cpesfa.sfdqn import SFDQN
from sb3_cpesfa.tasks import format_task, task_table

#: How a model acts by GPI: over its policy library (``gpi_predict``) or over its ψ heads (SF-DQN's policy).
Acting = Literal["library", "heads"]
#: Share of ``few_shot_steps`` between two few-shot evaluations, by default.
FEW_SHOT_EVALUATIONS = 10
#: Decimals of a randomly drawn weight (so that ``w`` given back on the command line is the same task).
DRAW_DECIMALS = 3
#: Most draws tried for each random weight (a draw whose upper bound is not positive is drawn again).
MAX_DRAWS = 1000


def gpi_acting(algo: AlgoSpec) -> Acting | None:
    """
    :param algo: An algorithm.
    :return: How its models act by GPI, or ``None`` for an algorithm that does not act by GPI.
    """
    if algo.policy_library:
        return "library"
    if issubclass(algo.algo_class, SFDQN):
        return "heads"
    return None


def gpi_algo_names() -> list[str]:
    """:return: The registered algorithms that act by GPI."""
    return [name for name, spec in ALGOS.items() if gpi_acting(spec) is not None]


def check_transfer_algo(algo: str | AlgoSpec, model: Path | None = None) -> Acting:
    """
    :param algo: An algorithm or its name.
    :param model: The model zip it was read from (for the message; ``None``: the algorithm was given).
    :return: How its models act by GPI.
    :raises ConfigError: for an unknown algorithm or one that does not act by GPI.
    """
    spec = get_algo(algo) if isinstance(algo, str) else algo
    acting = gpi_acting(spec)
    if acting is None:
        what = f"`algo` {spec.name}" if model is None else f"`from_run` {model} is a {spec.name} model, which"
        raise ConfigError(
            f"{what} does not act by GPI ({spec.summary}), so it has nothing to transfer with: "
            f"transfer needs one of {', '.join(gpi_algo_names())}."
        )
    return acting


@dataclass(frozen=True)
class TrainedModel:
    """
    A trained model to transfer from.

    :param model_path: The model zip.
    :param run_args: Its run's ``args.yml`` (the trained tasks, their steps, the seed), its schedule cut
        to the tasks the model had trained on (a task-end model or a checkpoint holds the first ones).
    :param algo: The algorithm.
    :param env: The env it was trained on.
    :param acting: How it acts by GPI.
    :param buffer_path: The replay buffer saved with it (``None``: the few-shot phase starts with an
        empty one).
    """

    model_path: Path
    run_args: RunArgs
    algo: AlgoSpec
    env: EnvSpec
    acting: Acting
    buffer_path: Path | None


def _buffer_of(model_path: Path, run_args: RunArgs) -> Path | None:
    """The replay buffer saved at the same step as a model: a checkpoint's own, or for a run's final
    model or a task-end model, the checkpoint at the end of its last task (``run_args`` holds the
    model's tasks)."""
    folder = run_args.run_folder
    env_name = run_args.path.parent.name
    n_tasks = len(run_args.task_weights)
    for checkpoint in list_checkpoints(model_path.parent):
        if checkpoint.model_path == model_path:
            return checkpoint.buffer_path
    if model_path in (task_model_file(folder, env_name, n_tasks), final_model_path(folder, env_name)):
        for checkpoint in list_checkpoints(folder):
            if checkpoint.steps == run_args.steps_per_task * n_tasks:
                return checkpoint.buffer_path
    return None


def trained_model(path: str | os.PathLike[str]) -> TrainedModel:
    """
    The model of a finished run to transfer from.

    :param path: A run folder (its final model) or a model zip of a run: its final model, the model of
        task k (``task_<k>_<EnvName>.zip``, trained on the run's first k tasks) or a checkpoint.
    :return: The model, its run and its replay buffer (if one was saved at the same step).
    :raises ConfigError: for a path that is not a run's model, or a model that does not act by GPI.
    """
    model_path = Path(path)
    if model_path.is_dir():
        model_path = final_model_file(model_path)
    if not model_path.is_file():
        raise ConfigError(f"`from_run` {model_path}: no such run folder or model zip.")
    args_file = find_args_file(model_path)
    if args_file is None:
        raise ConfigError(
            f"`from_run` {model_path} has no args.yml beside it, so its trained tasks are unknown: "
            "give the run folder it was trained in."
        )
    run_args = read_run_args(args_file)
    n_tasks = len(run_args.task_weights)
    k = tasks_trained(model_path, args_file.parent.name, run_args.steps_per_task, n_tasks)
    if k < n_tasks:
        run_args = replace(run_args, task_ids=run_args.task_ids[:k], task_weights=run_args.task_weights[:k])
    algo = algo_of_saved_model(read_saved_model(model_path))
    acting = check_transfer_algo(algo, model_path)
    if run_args.env_arg is not None:
        import_env_module(run_args.env_arg)
    env = resolve_env(run_args.env_id)
    return TrainedModel(model_path, run_args, algo, env, acting, _buffer_of(model_path, run_args))


@dataclass(frozen=True)
class EvalWeights:
    """
    The weights a transfer is evaluated on.

    :param weights: Shape (n, phi_dim).
    :param sources: Where each came from: ``"w"`` (given), ``"random"`` (drawn) or ``"task k"`` (the
        env's table task ``k``, not trained).
    :param w_seed: The seed of the random draws (``None`` without any).
    :param space: The box the random weights were drawn from, ``(low, high)`` (``None`` without any).
    """

    weights: np.ndarray
    sources: tuple[str, ...]
    w_seed: int | None = None
    space: tuple[np.ndarray, np.ndarray] | None = None


def weight_space(env: EnvSpec) -> tuple[np.ndarray, np.ndarray]:
    """
    The weight space random weights are drawn from: per feature, the interval from the least to the
    largest weight of the env's task table (a weight that is the same in every task, as the goal's
    ``10`` of Grid World and Point Maze, stays fixed).

    :param env: The env.
    :return: ``(low, high)``, each of shape (phi_dim,).
    :raises ConfigError: for an env without a task table.
    """
    if env.family is None:
        raise ConfigError(
            f"{env.env_id} has no task table, so no weight space to draw `random_w` from: give the "
            "weights with `w`."
        )
    table = task_table(env.family)
    return table.min(axis=0), table.max(axis=0)


def draw_weights(
    space: tuple[np.ndarray, np.ndarray],
    k: int,
    seed: int,
    bound: Callable[[np.ndarray], float | None],
    exclude: np.ndarray,
) -> np.ndarray:
    """
    ``k`` weights drawn uniformly from a box, rounded to :data:`DRAW_DECIMALS` decimals; a draw whose
    upper bound is not positive (its score, return / bound, is undefined) or that is a task of
    ``exclude`` is drawn again.

    :param space: ``(low, high)``.
    :param k: How many.
    :param seed: Seed of the draws (the same seed gives the same weights).
    :param bound: The env's upper bound of a task.
    :param exclude: Tasks not to draw, shape (m, phi_dim).
    :return: Shape (k, phi_dim).
    :raises ConfigError: if :data:`MAX_DRAWS` draws in a row were refused.
    """
    rng = np.random.default_rng(seed)
    low, high = space
    drawn: list[np.ndarray] = []
    refused = 0
    while len(drawn) < k:
        w = np.round(rng.uniform(low, high), DRAW_DECIMALS) + 0.0  # (+ 0.0: no -0.0)
        value = bound(w)
        seen = any(np.allclose(w, other) for other in [*exclude, *drawn])
        if value is None or value <= 0 or seen:
            refused += 1
            if refused >= MAX_DRAWS:
                raise ConfigError(
                    f"No weight of {format_task(low)}..{format_task(high)} with a positive upper bound "
                    f"found in {MAX_DRAWS} draws: give the weights with `w`."
                )
            continue
        refused = 0
        drawn.append(w)
    return np.array(drawn, dtype=np.float64).reshape(k, len(low))


def _table_rest(env: EnvSpec, trained: np.ndarray) -> tuple[np.ndarray, tuple[str, ...]]:
    """The env's table tasks that are not among the trained ones."""
    if env.family is None:
        return np.zeros((0, trained.shape[1])), ()
    table = task_table(env.family)
    keep = [k for k, w in enumerate(table) if not any(np.allclose(w, t) for t in trained)]
    return table[keep], tuple(f"task {k + 1}" for k in keep)


def evaluation_weights(
    env: EnvSpec,
    trained: np.ndarray,
    w: Sequence[str] | None = None,
    random_w: int = 0,
    w_seed: int | None = None,
) -> EvalWeights:
    """
    The weights to evaluate a transfer on: those of ``w``, then ``random_w`` drawn from the env's
    :func:`weight_space`; with neither, the env's table tasks that were not trained.

    :param env: The env.
    :param trained: The trained tasks, shape (n_trained, phi_dim).
    :param w: Literal weights, e.g. ``["0.5,0.5,0,0"]``.
    :param random_w: How many weights to draw.
    :param w_seed: Seed of the draws (``None``: a random one, recorded).
    :return: The weights.
    :raises ConfigError: for a bad weight, ``random_w`` or ``w_seed``, or no weight left to evaluate.
    """
    d = trained.shape[1]
    if isinstance(random_w, bool) or not isinstance(random_w, int) or random_w < 0:
        raise ConfigError(f"`random_w` must be an integer >= 0, got {random_w!r}.")
    if w_seed is not None and random_w == 0:
        raise ConfigError("`w_seed` seeds the draws of `random_w`: give `random_w` too.")
    rows = [parse_weights(text, d) for text in (w or [])]
    sources = ["w (trained)" if any(np.allclose(x, t) for t in trained) else "w" for x in rows]
    space: tuple[np.ndarray, np.ndarray] | None = None
    seed: int | None = None
    if random_w > 0:
        space = weight_space(env)
        fresh = int(np.random.SeedSequence().generate_state(1)[0] % 2**31)
        seed = fresh if w_seed is None else check_seed(w_seed)
        probe = env.make()

        def bound(x: np.ndarray) -> float | None:
            return upper_bound(probe, x)

        try:
            exclude = np.concatenate([trained, np.array(rows).reshape(-1, d)])
            rows += list(draw_weights(space, random_w, seed, bound, exclude))
        finally:
            probe.close()
        sources += ["random"] * random_w
    if not rows:
        rest, names = _table_rest(env, trained)
        if len(rest) == 0:
            raise ConfigError(
                "Every task of the env's table was trained: give the weights to evaluate with `w` or "
                "`random_w`."
            )
        return EvalWeights(rest, names)
    return EvalWeights(np.stack(rows), tuple(sources), seed, space)


def few_shot_eval_freq(steps: int, eval_freq: int | None) -> int:
    """
    :param steps: ``few_shot_steps`` (> 0).
    :param eval_freq: Env steps between few-shot evaluations (``None``: a tenth of ``steps``).
    :return: The checked value.
    :raises ConfigError: unless it is an integer >= 1 that divides ``steps``.
    """
    if eval_freq is None:
        eval_freq = max(1, steps // FEW_SHOT_EVALUATIONS)
        if steps % eval_freq != 0:
            raise ConfigError(
                f"`few_shot_steps` {steps} is not a multiple of {FEW_SHOT_EVALUATIONS}: give "
                "`few_shot_eval_freq`, a number of steps that divides it."
            )
    if isinstance(eval_freq, bool) or not isinstance(eval_freq, int) or eval_freq < 1:
        raise ConfigError(f"`few_shot_eval_freq` must be an integer >= 1, got {eval_freq!r}.")
    if steps % eval_freq != 0:
        raise ConfigError(
            f"`few_shot_eval_freq` {eval_freq} must divide `few_shot_steps` {steps}, so that the last "
            "evaluation is at the end."
        )
    return eval_freq


@dataclass(frozen=True)
class FewShot:
    """
    The few-shot phase on one weight: its evaluations after the switch.

    :param timesteps: Env steps since the switch of each evaluation.
    :param returns: Mean return of each evaluation.
    :param scores: Normalised score of each (``None`` where the bound is not positive).
    """

    timesteps: list[int]
    returns: list[float]
    scores: list[float | None]

    @property
    def jumpstart(self) -> float | None:
        """The first evaluation after the switch."""
        return self.scores[0]

    @property
    def auc(self) -> float | None:
        """The mean score of the evaluations (the normalised area under the curve)."""
        return None if None in self.scores else float(np.mean([s for s in self.scores if s is not None]))

    @property
    def final(self) -> float | None:
        """The last evaluation, at the end of the few-shot steps."""
        return self.scores[-1]

    def to_dict(self) -> dict[str, Any]:
        """:return: The evaluations and the three scores, as JSON-ready data."""
        return {
            "timesteps": self.timesteps,
            "mean_returns": self.returns,
            "scores": self.scores,
            "jumpstart": self.jumpstart,
            "auc": self.auc,
            "final": self.final,
        }


def zero_shot(
    trained: TrainedModel,
    weights: np.ndarray,
    episodes: int,
    seed: int,
    device: str,
    gpi: bool = True,
    switching: bool | float = False,
) -> list[TaskEvaluation]:
    """
    Evaluate a trained model on each weight without training: by GPI (``gpi``), else by its current
    actor alone (for a model with a policy library).

    :param trained: The model.
    :param weights: Shape (n, phi_dim).
    :param episodes: Deterministic episodes per weight.
    :param seed: Seed of each weight's first reset.
    :param device: PyTorch device.
    :param gpi: Act by GPI.
    :param switching: With ``gpi``, act by policy switching over the library instead (a model with a
        policy library), or between GPI and policy switching at this share of switching.
    :return: One evaluation per weight.
    """
    evaluation = evaluate_model(
        trained.model_path,
        env=trained.run_args.env_arg or trained.env.env_id,
        w=[",".join(repr(float(x)) for x in w) for w in weights],
        n_episodes=episodes,
        seed=seed,
        device=device,
        gpi=gpi and trained.acting == "library",
        switching=switching,
    )
    return evaluation.tasks


def _load(trained: TrainedModel, device: str) -> Any:
    try:
        return trained.algo.algo_class.load(trained.model_path, device=device)
    except Exception as err:  # a damaged zip can fail anywhere inside SB3/PyTorch
        raise ConfigError(f"Cannot load {trained.model_path} as a {trained.algo.name} model: {err}") from err


def few_shot(
    trained: TrainedModel,
    w: np.ndarray,
    steps: int,
    eval_freq: int,
    episodes: int,
    seed: int,
    device: str = "auto",
) -> FewShot:
    """
    Train a copy of the trained model (with its replay buffer, if one was saved) on task ``w`` for
    ``steps`` env steps, evaluating every ``eval_freq`` steps (by GPI), as one more task of its
    schedule would; the model on disk is not changed.

    :param trained: The model.
    :param w: The new task.
    :param steps: Env steps of training.
    :param eval_freq: Env steps between evaluations (divides ``steps``).
    :param episodes: Deterministic episodes per evaluation.
    :param seed: Seed of the training and evaluation envs.
    :param device: PyTorch device.
    :return: The evaluations.
    :raises NonFiniteError: when training meets a non-finite number.
    """
    model = _load(trained, device)
    model.set_random_seed(seed)
    model.set_env(VecMonitor(DummyVecEnv([trained.env.make])))
    if trained.buffer_path is not None:
        model.load_replay_buffer(trained.buffer_path)
    eval_env = DummyVecEnv([lambda: Monitor(trained.env.make())])
    eval_env.seed(seed)
    bound = upper_bound(eval_env.envs[0], w)
    schedule = TaskScheduleCallback(
        w[None], steps, eval_env, eval_freq, episodes, eval_gpi=trained.acting == "library"
    )
    finite = FiniteCheckCallback()
    try:
        model.learn(steps, callback=CallbackList([finite, schedule]), reset_num_timesteps=False)
    finally:
        finite.on_training_end()
        model.get_env().close()
        eval_env.close()
    results = (
        schedule.evaluations_results_gpi if trained.acting == "library" else schedule.evaluations_results
    )
    start = schedule.start_timestep
    means = [float(np.mean(r)) for r in results]
    return FewShot(
        [int(t) - start for t in schedule.evaluations_timesteps],
        means,
        [normalised_score(m, bound) for m in means],
    )


#: The measures of a transfer, in the order the table, the JSON and the figure show them, with their labels.
MEASURES: dict[str, str] = {
    "zero_shot": "zero-shot (GPI)",
    "switching_zero_shot": "zero-shot, policy switching",
    "actor_zero_shot": "zero-shot, current actor alone",
    "jumpstart": "few-shot jumpstart",
    "auc": "few-shot AUC",
    "final": "few-shot final",
    "gpi_pd_zero_shot": "GPI-PD zero-shot",
    "gpi_pd_jumpstart": "GPI-PD few-shot jumpstart",
    "gpi_pd_auc": "GPI-PD few-shot AUC",
    "gpi_pd_final": "GPI-PD few-shot final",
}


@dataclass(frozen=True)
class WeightResult:
    """
    The transfer to one weight.

    :param w: The weights.
    :param source: Where they came from (:attr:`EvalWeights.sources`).
    :param upper_bound: The env's upper bound of the task (``None`` if it has none).
    :param zero_shot: The evaluation by GPI before any training on it.
    :param actor: The evaluation of the current actor alone (models with a policy library; else ``None``).
    :param switching: The evaluation by policy switching over the library (``None`` unless asked for).
    :param few_shot: The few-shot phase (``None`` without one).
    :param gpi_pd: GPI-PD's zero-shot episode returns (``None`` without the peer).
    :param gpi_pd_few_shot: GPI-PD's few-shot phase (``None`` without the peer or without one).
    """

    w: list[float]
    source: str
    upper_bound: float | None
    zero_shot: TaskEvaluation
    actor: TaskEvaluation | None = None
    few_shot: FewShot | None = None
    gpi_pd: list[float] | None = None
    gpi_pd_few_shot: FewShot | None = None
    switching: TaskEvaluation | None = None

    def scores(self) -> dict[str, float | None]:
        """:return: The score of each measure of :data:`MEASURES` that was measured (``None``: undefined)."""
        out: dict[str, float | None] = {"zero_shot": self.zero_shot.score}
        if self.switching is not None:
            out["switching_zero_shot"] = self.switching.score
        if self.actor is not None:
            out["actor_zero_shot"] = self.actor.score
        if self.few_shot is not None:
            out.update(jumpstart=self.few_shot.jumpstart, auc=self.few_shot.auc, final=self.few_shot.final)
        if self.gpi_pd is not None:
            out["gpi_pd_zero_shot"] = normalised_score(float(np.mean(self.gpi_pd)), self.upper_bound)
        if self.gpi_pd_few_shot is not None:
            peer = self.gpi_pd_few_shot
            out.update(gpi_pd_jumpstart=peer.jumpstart, gpi_pd_auc=peer.auc, gpi_pd_final=peer.final)
        return out


@dataclass(frozen=True)
class TransferResult:
    """
    A transfer measured on every evaluation weight.

    :param trained: The model transferred from.
    :param weights: The evaluation weights.
    :param rows: One result per weight, in the order of ``weights``.
    :param seed: Seed of the evaluations' first resets and of the few-shot training.
    :param eval_episodes: Deterministic episodes per evaluation.
    :param few_shot_steps: Env steps of the few-shot phase (0: none).
    :param few_shot_eval_freq: Env steps between few-shot evaluations (``None`` without a few-shot phase).
    :param gpi_pd_seed: Seed GPI-PD trained with (``None`` without the peer).
    :param switching_share: The share of policy switching its switching evaluation acted with
        (``gpi_predict(..., switching=share)``; 1: policy switching; ``None`` without one).
    """

    trained: TrainedModel
    weights: EvalWeights
    rows: list[WeightResult]
    seed: int
    eval_episodes: int
    few_shot_steps: int
    few_shot_eval_freq: int | None
    gpi_pd_seed: int | None = None
    switching_share: float | None = None

    def measures(self) -> list[str]:
        """:return: The measures of :data:`MEASURES` this result has, in order."""
        found = {name for row in self.rows for name in row.scores()}
        return [name for name in MEASURES if name in found]

    def label(self, measure: str) -> str:
        """:return: A measure's label (:data:`MEASURES`; the switching one names a share below 1)."""
        share = self.switching_share
        if measure == "switching_zero_shot" and share is not None and share < 1:
            return f"zero-shot, GPI and policy switching at share {share:g}"
        return MEASURES[measure]

    def score_matrix(self) -> np.ndarray:
        """:return: Measures (rows, :meth:`measures`) x weights, NaN where a score is undefined."""
        measures = self.measures()
        matrix = np.full((len(measures), len(self.rows)), np.nan)
        for j, row in enumerate(self.rows):
            scores = row.scores()
            for i, name in enumerate(measures):
                value = scores.get(name)
                if value is not None:
                    matrix[i, j] = value
        return matrix


def _check_episodes(episodes: int) -> int:
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ConfigError(f"`eval_episodes` must be an integer >= 1, got {episodes!r}.")
    return episodes


def check_few_shot_steps(steps: int) -> int:
    """
    :param steps: ``few_shot_steps``.
    :return: It.
    :raises ConfigError: unless it is an integer >= 0.
    """
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
        raise ConfigError(f"`few_shot_steps` must be an integer >= 0 (0: zero-shot only), got {steps!r}.")
    return steps


def measure_transfer(
    trained: TrainedModel,
    weights: EvalWeights,
    episodes: int,
    seed: int,
    few_shot_steps: int = 0,
    few_shot_eval_freq: int | None = None,
    gpi_pd: bool = False,
    device: str = "auto",
    report: Callable[[str], None] | None = None,
    switching: bool | float = False,
) -> TransferResult:
    """
    Measure the transfer of a trained model to each evaluation weight: zero-shot by GPI (and by the
    current actor alone, for a model with a policy library), then, with ``few_shot_steps``, the
    few-shot phase on each weight (:func:`few_shot`, from the trained model each time); with
    ``gpi_pd``, GPI-PD trained on the same tasks and steps and measured beside it, zero-shot and
    (with ``few_shot_steps``) few-shot.

    :param trained: The model.
    :param weights: The evaluation weights.
    :param episodes: Deterministic episodes per evaluation.
    :param seed: Seed of the evaluations (and of the few-shot training and GPI-PD).
    :param few_shot_steps: Env steps of training on each weight (0: zero-shot only).
    :param few_shot_eval_freq: Env steps between few-shot evaluations (``None``: a tenth).
    :param gpi_pd: Measure GPI-PD beside it (needs the ``morl`` extra).
    :param device: PyTorch device.
    :param report: Called with a line of progress as each part ends.
    :param switching: Also measure zero-shot by policy switching over the library (a model with one),
        or with a number in (0, 1] between GPI and policy switching at that share of switching
        (``gpi_predict(..., switching=share)``; 0: not measured).
    :return: The result.
    :raises ConfigError: for invalid input (before anything is trained).
    """
    say = report or (lambda line: None)
    episodes, seed = _check_episodes(episodes), check_seed(seed)
    steps = check_few_shot_steps(few_shot_steps)
    eval_freq = few_shot_eval_freq_or_none(steps, few_shot_eval_freq)
    share = check_switching(trained.acting, trained.algo.name, switching)
    if gpi_pd:
        from sb3_cpesfa.experiment.gpi_pd import check_gpi_pd_env, require_morl_baselines

        require_morl_baselines()
        check_gpi_pd_env(trained.env)
    gpi = zero_shot(trained, weights.weights, episodes, seed, device)
    say(f"zero-shot by GPI on {len(gpi)} weights: done")
    actor = None
    if trained.acting == "library":
        actor = zero_shot(trained, weights.weights, episodes, seed, device, gpi=False)
    switched: list[TaskEvaluation | None] = [None] * len(gpi)
    if share:
        switched = list(zero_shot(trained, weights.weights, episodes, seed, device, switching=share))
        how = "policy switching" if share == 1 else f"GPI and policy switching at share {share:g}"
        say(f"zero-shot by {how} on {len(switched)} weights: done")
    curves: list[FewShot | None] = [None] * len(gpi)
    if steps > 0 and eval_freq is not None:
        for k, w in enumerate(weights.weights):
            curve = curves[k] = few_shot(trained, w, steps, eval_freq, episodes, seed, device)
            say(
                f"few-shot {k + 1}/{len(curves)}, w = {format_task(w)}: jumpstart {_text(curve.jumpstart)}, "
                f"AUC {_text(curve.auc)}, final {_text(curve.final)}"
            )
    few = None if eval_freq is None else (steps, eval_freq)
    peer = _gpi_pd(trained, weights, episodes, seed, few, say) if gpi_pd else None
    rows = [
        WeightResult(
            w.tolist(),
            source,
            gpi[k].upper_bound,
            gpi[k],
            None if actor is None else actor[k],
            curves[k],
            gpi_pd=None if peer is None else peer[k][0],
            gpi_pd_few_shot=None if peer is None else peer[k][1],
            switching=switched[k],
        )
        for k, (w, source) in enumerate(zip(weights.weights, weights.sources, strict=True))
    ]
    return TransferResult(
        trained, weights, rows, seed, episodes, steps, eval_freq, seed if gpi_pd else None, share or None
    )


def check_switching(acting: Acting, algo: str, switching: bool | float) -> float:
    """
    :param acting: How the algorithm's models act by GPI (:func:`check_transfer_algo`).
    :param algo: The algorithm's name (for the message).
    :param switching: Whether policy switching is asked for, or its share (a number in [0, 1]).
    :return: The share of policy switching (1: policy switching, 0: none asked for).
    :raises ConfigError: for a ``switching`` that is no bool or number in [0, 1], and for policy
        switching with an algorithm that has no policy library.
    """
    try:
        share = switching_share(switching)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"`switching`: {err}.") from err
    if share and acting != "library":
        raise ConfigError(
            f"`switching` acts over a policy library; {algo} has none (its GPI over ψ heads "
            "already takes each head's own best action, which is what policy switching compares): leave "
            "out `switching`."
        )
    return share


def _text(score: float | None) -> str:
    return "—" if score is None else f"{score:.3f}"


def few_shot_eval_freq_or_none(steps: int, eval_freq: int | None) -> int | None:
    """
    :param steps: ``few_shot_steps``.
    :param eval_freq: ``few_shot_eval_freq``.
    :return: :func:`few_shot_eval_freq`, or ``None`` without a few-shot phase.
    :raises ConfigError: for a bad value, or ``few_shot_eval_freq`` given without ``few_shot_steps``.
    """
    if steps == 0:
        if eval_freq is not None:
            raise ConfigError("`few_shot_eval_freq` needs `few_shot_steps` > 0.")
        return None
    return few_shot_eval_freq(steps, eval_freq)


def _gpi_pd(
    trained: TrainedModel,
    weights: EvalWeights,
    episodes: int,
    seed: int,
    few: tuple[int, int] | None,
    say: Callable[[str], None],
) -> list[tuple[list[float], FewShot | None]]:
    """GPI-PD's zero-shot returns and few-shot phase on each weight, trained on the model's tasks."""
    from sb3_cpesfa.experiment.gpi_pd import gpi_pd_transfer

    args = trained.run_args
    peers = gpi_pd_transfer(
        trained.env, np.array(args.task_weights), args.steps_per_task, weights.weights, episodes, seed, few
    )
    say(f"GPI-PD trained on the same {len(args.task_weights)} tasks and evaluated: done")
    out: list[tuple[list[float], FewShot | None]] = []
    for peer, row in zip(peers, weights.weights, strict=True):
        curve = None
        if few is not None:
            probe = trained.env.make()
            try:
                bound = upper_bound(probe, row)
            finally:
                probe.close()
            means = [float(np.mean(r)) for r in peer.few_shot]
            curve = FewShot(peer.few_shot_steps, means, [normalised_score(m, bound) for m in means])
        out.append((peer.zero_shot, curve))
    return out


def trained_tasks(env: str, tasks: str | None) -> tuple[EnvSpec, np.ndarray]:
    """
    The env and the tasks a transfer will train on, before anything is built.

    :param env: Env alias or id.
    :param tasks: Task spec of the env's table (``None``: all of them).
    :return: The env and the tasks' weights, shape (n_tasks, phi_dim).
    :raises ConfigError: for an unknown env or a bad task spec.
    """
    from sb3_cpesfa.experiment.schedule import resolve_tasks

    spec = resolve_env(import_env_module(env))
    if spec.family is None:
        raise ConfigError(
            f"{spec.env_id} has no task table for `tasks` to name: train its tasks with cpesfa train "
            "(literal weights), then transfer with `from_run` set to that run."
        )
    probe = spec.make()
    try:
        d = phi_dim(probe)
    finally:
        probe.close()
    return spec, resolve_tasks(spec, d, tasks, None).weights


def default_eval_episodes(env_id: str) -> int:
    """:return: The episodes per evaluation of the env's record (the run default for an env without)."""
    from sb3_cpesfa.experiment.config import RUN_DEFAULTS, run_settings

    return int(run_settings(env_id).get("eval_episodes", RUN_DEFAULTS["eval_episodes"]))
