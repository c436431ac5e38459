"""GPI, policy switching and the shares between them, on the models of ``cpesfa transfer`` runs.

``gpi_predict(..., switching=s)`` values each candidate action ``a_j`` (policy j's action) as
``s·Q_j(s, a_j) + (1 - s)·max_k Q_k(s, a_j)``: 0 is GPI, 1 policy switching. For every output folder
of ``cpesfa transfer`` given (its ``transfer.json`` and the model it trained into ``run/``, or the
model it was given with ``--from``), this scores the
model zero-shot at each share of ``--shares`` as ``cpesfa transfer --switching-share`` does: the run's
seed for each weight's first reset, its episodes per weight, deterministic actions.

The weights are the run's own (those of its ``transfer.json``), or with ``--random-w K`` K weights drawn
from the env's weight space with ``--w-seed``, none of them a trained task or one of the run's own
weights: a validation set to choose a share on before it is scored on the run's weights. On the run's
own weights, shares 0 and 1 reproduce the GPI and policy-switching scores of its ``transfer.json``;
the script checks it and records the largest difference (``reproduced``), and each run's training
commit (``trained_at``, from its ``transfer.json``).

Prints the mean over runs of each run's mean score with a 95% bootstrap CI over runs and the mean over
runs of each run's worst weight, per share, and writes every score with ``--json``::

    python benchmarks/switching_share.py zs/seed_0 zs/seed_1 --shares 0,0.5,1 --random-w 10 --w-seed 1 \\
        --json validation.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from outputs import add_force_argument, refuse_existing, write_result

import sb3_cpesfa  # noqa: F401  (registers the environments)
from sb3_cpesfa.experiment.env_specs import upper_bound
from sb3_cpesfa.experiment.scores import summarise
from sb3_cpesfa.experiment.transfer import draw_weights, trained_model, weight_space, zero_shot

#: Largest difference from a ``transfer.json`` score that still counts as reproduced.
TOLERANCE = 1e-9


def _shares(text: str) -> list[float]:
    try:
        shares = [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"shares are numbers separated by commas, got {text!r}") from None
    if not shares or any(not 0.0 <= s <= 1.0 for s in shares):
        raise argparse.ArgumentTypeError(f"every share must be in [0, 1], got {text!r}")
    return shares


def _model_of(folder: Path, record: dict[str, Any]) -> Path:
    """The run's model: the ``run/`` it trained into, else the model its ``transfer.json`` names."""
    return folder / "run" if (folder / "run").is_dir() else Path(record["trained"]["model"])


def score_run(folder: Path, shares: list[float], random_w: int, w_seed: int | None) -> dict[str, Any]:
    """Every share's score on every weight for one transfer run (see the module docstring), each share
    evaluated as ``cpesfa transfer`` evaluates (:func:`~sb3_cpesfa.experiment.transfer.zero_shot`)."""
    record = json.loads((folder / "transfer.json").read_text(encoding="utf-8"))
    trained = trained_model(_model_of(folder, record))
    seed, episodes = int(record["seed"]), int(record["eval_episodes"])
    own = np.array([row["w"] for row in record["weights"]], dtype=np.float64)
    weights = own
    if random_w:
        assert w_seed is not None
        tasks = np.array(record["trained"]["task_weights"], dtype=np.float64)
        env = trained.env.make()
        try:
            bound = lambda w: upper_bound(env, w)  # noqa: E731
            weights = draw_weights(
                weight_space(trained.env), random_w, w_seed, bound, np.vstack([tasks, own])
            )
        finally:
            env.close()
    scores = {
        str(share): [
            task.score for task in zero_shot(trained, weights, episodes, seed, "cpu", switching=share)
        ]
        for share in shares
    }
    rows = [
        {"w": [float(x) for x in w], "scores": {share: values[k] for share, values in scores.items()}}
        for k, w in enumerate(weights)
    ]
    out: dict[str, Any] = {
        "folder": str(folder),
        "trained_at": record["provenance"].get("commit"),
        "seed": seed,
        "eval_episodes": episodes,
        "weights": rows,
    }
    if not random_w:
        out["reproduced"] = _reproduced(record, rows, shares)
    return out


def _reproduced(record: dict[str, Any], rows: list[dict[str, Any]], shares: list[float]) -> dict[str, Any]:
    """The largest difference of shares 0 and 1 from the run's recorded GPI and switching scores."""
    out: dict[str, Any] = {}
    for share, key in ((0.0, "zero_shot"), (1.0, "switching_zero_shot")):
        recorded = [row["scores"].get(key) for row in record["weights"]]
        if share not in shares or any(value is None for value in recorded):
            continue
        diff = max(abs(row["scores"][str(share)] - value) for row, value in zip(rows, recorded, strict=True))
        out[key] = {"max_difference": diff, "same": diff <= TOLERANCE}
    return out


def summary(runs: list[dict[str, Any]], shares: list[float]) -> dict[str, Any]:
    """Per share: mean over runs of each run's mean score, its 95% bootstrap CI over runs, the mean over
    runs of each run's worst weight, and the mean over runs per weight (when the runs share weights)."""
    out: dict[str, Any] = {}
    for share in shares:
        matrix = np.array(
            [[row["scores"][str(share)] for row in run["weights"]] for run in runs], dtype=float
        )
        stat = summarise(matrix)
        out[str(share)] = {
            "mean": stat.mean,
            "ci": None if stat.ci is None else list(stat.ci),
            "worst": float(matrix.min(axis=1).mean()),
            "per_weight": matrix.mean(axis=0).tolist(),
            "runs": stat.runs,
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("runs", nargs="+", type=Path, help="output folders of `cpesfa transfer`")
    parser.add_argument("--shares", type=_shares, default=[0.0, 0.25, 0.5, 0.75, 1.0], help="e.g. 0,0.5,1")
    parser.add_argument("--random-w", type=int, default=0, help="score K drawn weights instead of the run's")
    parser.add_argument("--w-seed", type=int, help="seed of the --random-w draws (needed with it)")
    parser.add_argument("--json", type=Path, help="write the scores here")
    add_force_argument(parser)
    args = parser.parse_args()
    refuse_existing(parser, args.force, args.json)
    if args.random_w < 0:
        parser.error("--random-w must be >= 0")
    if args.random_w and args.w_seed is None:
        parser.error("--random-w needs --w-seed (the same validation weights for every run)")
    missing = [str(p) for p in args.runs if not (p / "transfer.json").is_file()]
    if missing:
        parser.error(f"not a `cpesfa transfer` output folder (no transfer.json): {', '.join(missing)}")
    th.set_num_threads(1)
    runs = [score_run(folder, args.shares, args.random_w, args.w_seed) for folder in args.runs]
    result = summary(runs, args.shares)
    print("share | mean [95% CI over runs] | worst weight (run mean)")
    for share, entry in result.items():
        ci = "" if entry["ci"] is None else f" [{entry['ci'][0]:.3f}, {entry['ci'][1]:.3f}]"
        print(f"{share} | {entry['mean']:.4f}{ci} | {entry['worst']:.3f}")
    for run in runs:
        for key, check in run.get("reproduced", {}).items():
            if not check["same"]:
                print(f"{run['folder']}: {key} differs from transfer.json by {check['max_difference']:.3g}")
    record = {"shares": args.shares, "random_w": args.random_w, "w_seed": args.w_seed, "runs": runs}
    write_result(args.json, {**record, "summary": result})


if __name__ == "__main__":
    main()
