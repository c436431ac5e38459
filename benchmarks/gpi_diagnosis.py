"""Why GPI scores what it scores on a weight: each stored policy alone, and how well the critic ranks them.

For every model zip given (a model with a policy library: cpesfa-sac, cpesfa-discrete, sf-sac-gpi;
e.g. a run's final model, or its task-end model ``task_<k>_<EnvName>.zip`` to look at the transfer
from tasks 1..k) and every weight of ``--w``:

* **GPI**: the score of deterministic episodes acting by GPI (``cpesfa eval --gpi``), and with
  ``--spread S`` also GPI whose candidates add each actor's sigma points at spread S
  (``gpi_predict(..., spread=S)``);
* **policy switching, the best-valued policy's own action** (``gpi_predict(..., switching=True)``,
  here with episodes that continue the env's random stream after the others): at each state, the action
  of the policy whose own value ``Q_j(s, a_j)`` is highest (GPI's choice among the candidates, each
  valued only under the policy it came from: no policy's critic values another policy's action);
* **each policy alone**: the score of every stored policy and of the current actor acting alone, and
  the best of them (the policy a hindsight choice would take: GPI can beat it, since it switches
  between the policies from state to state, and falls short of it when the critic misranks them);
* **the critic at the candidates GPI compares**: at each episode's first state s0, every policy j's
  action a_j is a candidate and the critic's value of it under policy j is ``Q_j(s0, a_j) =
  ψ_j(s0, a_j)ᵀ[w, 1]`` (min over heads; the soft value, which GPI acts on); beside it, the
  discounted return policy j then measures from s0 (``value_error``: their absolute difference,
  mean over the policies), whether the policy the critic values highest at s0 is one that measures
  the highest discounted return from s0 (``ranks_best_first``), and the rank correlation of the
  critic's values with the measured returns over the policies (``rank_correlation``); the candidate
  GPI takes at s0 is recorded too (``gpi_pick``: it may be another policy's action than the best
  one's, valued under the best one);
* **distance**: the Euclidean distance from the weight to the nearest task the library's policies
  were trained for.

Scores are return / the env's upper bound of w; the episodes of every policy and of GPI start from
the same seeded first state (``--seed``), as in ``cpesfa eval``. Prints a table per model and the mean
over models, and writes everything as JSON with ``--json``::

    python benchmarks/gpi_diagnosis.py RUN/task_4_cpesfa-Reacher-v0.zip --w 0.25,0.25,0.25,0.25 --json d.json
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from outputs import add_force_argument, refuse_existing, write_result

import sb3_cpesfa  # noqa: F401  (registers the environments)
from sb3_cpesfa.experiment.algos import algo_of_saved_model
from sb3_cpesfa.experiment.env_specs import normalised_score, resolve_run_env, set_env_task, upper_bound
from sb3_cpesfa.experiment.folders import find_args_file, read_run_args
from sb3_cpesfa.experiment.saved_models import read_saved_model
from sb3_cpesfa.experiment.scores import summarise

#: The per-weight measures averaged over weights and models, with their labels.
MEASURES = {
    "gpi": "GPI",
    "gpi_spread": "GPI, sigma points",
    "own_action": "policy switching (best-valued policy's own action)",
    "best_alone": "best policy alone",
    "current_alone": "current actor alone",
    "value_error": "value error at s0",
    "ranks_best_first": "critic ranks the best first",
    "rank_correlation": "rank correlation",
    "distance": "distance",
}


def _parse_w(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"a weight is numbers separated by commas, got {text!r}") from None


def _action(model: Any, obs: np.ndarray, index: int | None) -> np.ndarray:
    """Policy ``index``'s deterministic action at ``obs`` (``None``: the current actor)."""
    if index is None:
        return model.predict(obs, deterministic=True)[0]
    return model.library_predict(obs, index, deterministic=True)[0]


def _episodes(
    model: Any, env: Any, act: Callable[[np.ndarray], np.ndarray], n_episodes: int, seed: int
) -> tuple[list[float], list[float]]:
    """Returns and discounted returns of episodes that take ``act(obs)``, the first one seeded."""
    gamma = float(model.gamma)
    returns, discounted_returns = [], []
    for episode in range(n_episodes):
        obs, _ = env.reset(seed=seed if episode == 0 else None)
        total, discounted, discount, done = 0.0, 0.0, 1.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(act(obs))
            total += float(reward)
            discounted += discount * float(reward)
            discount *= gamma
            done = terminated or truncated
        returns.append(total)
        discounted_returns.append(discounted)
    return returns, discounted_returns


def _spearman(x: np.ndarray, y: np.ndarray) -> float | None:
    """Spearman's rank correlation (``None`` for fewer than 3 points or a constant side)."""
    if len(x) < 3:
        return None
    rx, ry = np.argsort(np.argsort(x)), np.argsort(np.argsort(y))
    if rx.std() == 0 or ry.std() == 0:
        return None
    return float(np.corrcoef(rx, ry)[0, 1])


def diagnose_weight(
    model: Any, env: Any, w: np.ndarray, trained: np.ndarray, n_episodes: int, seed: int, spread: float
) -> dict[str, Any]:
    """Every measurement of one model on one weight (see the module docstring)."""
    set_env_task(env, w)
    model.set_task(w)
    bound = upper_bound(env, w)

    def gpi_score(width: float) -> float | None:
        act = lambda obs: model.gpi_predict(obs, w, deterministic=True, spread=width)[0]  # noqa: E731
        return normalised_score(float(np.mean(_episodes(model, env, act, n_episodes, seed)[0])), bound)

    indices: list[int | None] = [*range(len(model.policy_library)), None]  # the current actor last
    alone: list[float | None] = []
    measured = []
    for index in indices:
        act = lambda obs, index=index: _action(model, obs, index)  # noqa: E731
        returns, discounted = _episodes(model, env, act, n_episodes, seed)
        alone.append(normalised_score(float(np.mean(returns)), bound))
        measured.append(discounted[0])  # from the seeded first state, as the values below
    obs, _ = env.reset(seed=seed)
    candidates = np.stack([_action(model, obs, index) for index in indices])
    values = model.library.switching_q_values(obs[None], w)[0].tolist()  # Q_j(s0, a_j), in `indices` order
    many = np.repeat(obs[None], len(candidates), axis=0)
    pick = int(np.argmax(model.library.gpi_q_values(many, candidates, w=w)))
    valued, returns_s0 = np.array(values), np.array(measured)
    switch = lambda obs: model.gpi_predict(obs, w, deterministic=True, switching=True)[0]  # noqa: E731
    own_returns = _episodes(model, env, switch, n_episodes, seed)[0]
    scores = np.array([np.nan if s is None else s for s in alone], dtype=float)
    best = int(np.nanargmax(scores)) if np.isfinite(scores).any() else None
    return {
        "w": [float(x) for x in w],
        "gpi": gpi_score(0.0),
        "gpi_spread": gpi_score(spread) if spread else None,
        "own_action": normalised_score(float(np.mean(own_returns)), bound),
        "alone": alone,
        "best_alone": None if best is None else float(scores[best]),
        "best_policy": best,
        "current_alone": alone[-1],
        "values_s0": values,
        "discounted_returns_s0": measured,
        "value_error": float(np.nanmean(np.abs(valued - returns_s0))),
        "gpi_pick": pick,
        "ranks_best_first": float(returns_s0[int(np.nanargmax(valued))] >= returns_s0.max() - 1e-9),
        "rank_correlation": _spearman(valued, returns_s0),
        "distance": float(np.min(np.linalg.norm(trained - w, axis=1))),
    }


def diagnose_model(
    path: Path, weights: list[np.ndarray], n_episodes: int, seed: int, spread: float = 0.0
) -> dict[str, Any]:
    """Every weight's measurements for one model zip."""
    spec = algo_of_saved_model(read_saved_model(path))
    model: Any = spec.algo_class.load(path, device="cpu")
    if not getattr(model, "keeps_library", False) or not len(model.policy_library):
        raise SystemExit(f"{path}: a model with a policy library is needed ({spec.name}, no stored policy)")
    args_file = find_args_file(path)
    if args_file is None:
        raise SystemExit(f"{path}: no args.yml next to the model or in its folder")
    env = resolve_run_env(read_run_args(args_file)).make()
    env.action_space.seed(seed)
    trained = np.array([entry.task for entry in model.policy_library], dtype=np.float64)
    try:
        rows = [diagnose_weight(model, env, w, trained, n_episodes, seed, spread) for w in weights]
    finally:
        env.close()
    return {"model": str(path), "algo": spec.name, "trained": trained.tolist(), "weights": rows}


def summary(models: list[dict[str, Any]]) -> dict[str, Any]:
    """
    Per measure of :data:`MEASURES`: the mean over models of each model's mean over the weights, with
    its 95% bootstrap CI over models, and the mean over models per weight.
    """
    out: dict[str, Any] = {}
    for key in MEASURES:
        if any(row[key] is None for model in models for row in model["weights"]):
            continue  # not measured (GPI with sigma points without --spread)
        matrix = np.array(
            [[np.nan if row[key] is None else row[key] for row in model["weights"]] for model in models],
            dtype=float,
        )
        stat = summarise(matrix)
        out[key] = {
            "mean": stat.mean,
            "ci": None if stat.ci is None else list(stat.ci),
            "per_weight": np.nanmean(matrix, axis=0).tolist(),
        }
    scores = np.array([[row["gpi"] for row in model["weights"]] for model in models], dtype=float).ravel()
    distances = np.array([[row["distance"] for row in model["weights"]] for model in models]).ravel()
    out["gpi_distance_correlation"] = _spearman(distances, scores)
    return out


def _statistic(entry: dict[str, Any]) -> str:
    """``mean [low, high]``; the mean alone without a CI (one model); a dash when undefined."""
    if entry["mean"] is None:
        return "—"
    if entry["ci"] is None:
        return f"{entry['mean']:.3f}"
    return f"{entry['mean']:.3f} [{entry['ci'][0]:.3f}, {entry['ci'][1]:.3f}]"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("models", nargs="+", type=Path, help="Model zips (with a policy library).")
    parser.add_argument("--w", action="append", type=_parse_w, required=True, help="a weight; repeat it")
    parser.add_argument("-n", "--n-episodes", type=int, default=5, help="episodes per evaluation")
    parser.add_argument("--seed", type=int, default=0, help="seed of each evaluation's first reset")
    parser.add_argument(
        "--spread", type=float, default=0.0, help="also GPI with each actor's sigma points at this spread"
    )
    parser.add_argument("--json", type=Path, help="write the measurements here")
    add_force_argument(parser)
    args = parser.parse_args()
    refuse_existing(parser, args.force, args.json)
    if args.n_episodes < 1:
        parser.error("--n-episodes must be positive")
    missing = [str(path) for path in args.models if not path.is_file()]
    if missing:
        parser.error(f"no such model zip: {', '.join(missing)}")
    th.set_num_threads(1)
    weights = [np.array(w, dtype=np.float64) for w in args.w]
    if args.spread < 0:
        parser.error("--spread must be >= 0")
    models = [diagnose_model(path, weights, args.n_episodes, args.seed, args.spread) for path in args.models]
    result = summary(models)
    shown = [key for key in MEASURES if key in result]
    print(" | ".join(["w", *(MEASURES[key] for key in shown)]))
    for j, w in enumerate(weights):
        cells = [f"{result[key]['per_weight'][j]:.3f}" for key in shown]
        print(" | ".join([np.array2string(w, precision=2, separator=","), *cells]))
    print(" | ".join(["mean [95% CI over models]", *(_statistic(result[key]) for key in shown)]))
    print(f"rank correlation of GPI's score with the distance: {result['gpi_distance_correlation']}")
    record = {"n_episodes": args.n_episodes, "seed": args.seed, "spread": args.spread, "models": models}
    write_result(args.json, {**record, "summary": result})


if __name__ == "__main__":
    main()
