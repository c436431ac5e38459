"""The outputs of ``cpesfa transfer`` (:mod:`~sb3_cpesfa.experiment.transfer`): ``transfer.json`` (every
score, the summaries and how they were made: the seeds, the weights, and the
:func:`~sb3_cpesfa.experiment.provenance.provenance` block of the command, the commit, the CPU and the
versions) and ``transfer.png`` (a heatmap of measure x evaluated weight).

Each summary is over the evaluated weights of one trained model: the mean with a 95% percentile-bootstrap
confidence interval (:func:`~sb3_cpesfa.experiment.scores.summarise`, as ``cpesfa report`` computes them
over runs), the interquartile mean and the worst weight's score.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from sb3_cpesfa.experiment.errors import ConfigError
from sb3_cpesfa.experiment.figures import new_figure, save_png
from sb3_cpesfa.experiment.folders import check_output, write_text
from sb3_cpesfa.experiment.provenance import provenance
from sb3_cpesfa.experiment.scores import CONFIDENCE, Statistic, summarise
from sb3_cpesfa.experiment.transfer import TransferResult
from sb3_cpesfa.tasks import format_task

#: The files a transfer writes into its output folder.
JSON_FILE = "transfer.json"
FIGURE_FILE = "transfer.png"
#: The run folder a transfer trains in, inside its output folder.
RUN_FOLDER = "run"
#: What a score is, for the JSON and the docs.
SCORE_DEFINITION = (
    "mean return of deterministic episodes / the env's upper bound of the task w (its best possible "
    "return, or a bound on it; the package's envs define it for any w)"
)


@dataclass(frozen=True)
class Summary:
    """
    One measure over the evaluated weights.

    :param stat: Mean, bootstrap CI and IQM over the weights with a defined score.
    :param worst: The lowest score (``None`` if none is defined).
    :param undefined: How many weights have no score (an upper bound that is not positive).
    """

    stat: Statistic
    worst: float | None
    undefined: int

    def to_dict(self) -> dict[str, Any]:
        """:return: As JSON-ready data."""
        return {**self.stat.to_dict(), "n": self.stat.runs, "worst": self.worst, "undefined": self.undefined}


def summaries(result: TransferResult) -> dict[str, Summary]:
    """
    :param result: A transfer.
    :return: The :class:`Summary` of each of its measures, in the order of
        :data:`~sb3_cpesfa.experiment.transfer.MEASURES`.
    """
    out = {}
    for name, row in zip(result.measures(), result.score_matrix(), strict=True):
        defined = row[np.isfinite(row)]
        worst = float(defined.min()) if len(defined) else None
        out[name] = Summary(summarise(defined[:, None]), worst, int(len(row) - len(defined)))
    return out


def check_transfer_output(output: str | os.PathLike[str]) -> Path:
    """
    Check, before any work, that a transfer can write its output folder: new, or empty.

    :param output: The folder.
    :return: It.
    :raises ConfigError: for a file, a folder with anything in it, or one that cannot be written.
    """
    folder = check_output(output, "output", folder=True)
    if folder.is_dir() and any(folder.iterdir()):
        raise ConfigError(
            f"`output` {folder} is not empty (nothing in it is replaced): give a new or empty folder."
        )
    return folder


def _trained_record(result: TransferResult) -> dict[str, Any]:
    trained = result.trained
    args = trained.run_args
    return {
        "run_folder": str(args.run_folder),
        "model": str(trained.model_path),
        "task_ids": list(args.task_ids),
        "task_weights": [list(w) for w in args.task_weights],
        "steps_per_task": args.steps_per_task,
        "seed": args.seed,
        "replay_buffer": None if trained.buffer_path is None else str(trained.buffer_path),
    }


def distance_to_trained(w: Sequence[float], trained: Sequence[Sequence[float]]) -> float:
    """
    :param w: A weight.
    :param trained: The trained tasks' weights.
    :return: The Euclidean distance from ``w`` to the nearest trained task.
    """
    return float(np.min(np.linalg.norm(np.asarray(trained, dtype=np.float64) - np.asarray(w), axis=1)))


def _weight_record(result: TransferResult, k: int) -> dict[str, Any]:
    row = result.rows[k]
    return {
        "w": row.w,
        "source": row.source,
        "distance_to_trained": distance_to_trained(row.w, result.trained.run_args.task_weights),
        "upper_bound": row.upper_bound,
        "scores": row.scores(),
        "zero_shot": row.zero_shot.to_dict(),
        "switching_zero_shot": None if row.switching is None else row.switching.to_dict(),
        "actor_zero_shot": None if row.actor is None else row.actor.to_dict(),
        "few_shot": None if row.few_shot is None else row.few_shot.to_dict(),
        "gpi_pd_zero_shot_returns": row.gpi_pd,
        "gpi_pd_few_shot": None if row.gpi_pd_few_shot is None else row.gpi_pd_few_shot.to_dict(),
    }


def transfer_record(result: TransferResult, command: Sequence[str]) -> dict[str, Any]:
    """
    :param result: A transfer.
    :param command: The command line that measured it.
    :return: What ``transfer.json`` holds.
    """
    weights = result.weights
    space = (
        None
        if weights.space is None
        else {"low": weights.space[0].tolist(), "high": weights.space[1].tolist()}
    )
    return {
        "command": list(command),
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "provenance": provenance(command),
        "algo": result.trained.algo.name,
        "env": result.trained.env.env_id,
        "acting": result.trained.acting,
        "trained": _trained_record(result),
        "seed": result.seed,
        "w_seed": weights.w_seed,
        "weight_space": space,
        "eval_episodes": result.eval_episodes,
        "few_shot_steps": result.few_shot_steps,
        "few_shot_eval_freq": result.few_shot_eval_freq,
        "gpi_pd_seed": result.gpi_pd_seed,
        "gpi_pd_protocol": None if result.gpi_pd_seed is None else gpi_pd_protocol(result.few_shot_steps > 0),
        "switching_share": result.switching_share,
        "score": SCORE_DEFINITION,
        "measures": {name: result.label(name) for name in result.measures()},
        "confidence": CONFIDENCE,
        "summary": {name: s.to_dict() for name, s in summaries(result).items()},
        "weights": [_weight_record(result, k) for k in range(len(result.rows))],
    }


def gpi_pd_protocol(few_shot: bool) -> str:
    """:return: How GPI-PD was trained and evaluated, in words (with its few-shot phase or without)."""
    from sb3_cpesfa.experiment.gpi_pd import FEW_SHOT_PROTOCOL, PROTOCOL

    return f"{PROTOCOL} {FEW_SHOT_PROTOCOL}" if few_shot else PROTOCOL


def _trained_label(result: TransferResult) -> str:
    args = result.trained.run_args
    ids = [str(t) for t in args.task_ids if t is not None]
    what = f"tasks {','.join(ids)}" if len(ids) == len(args.task_ids) else f"{len(args.task_ids)} tasks"
    return f"trained on {what} x {args.steps_per_task} steps"


def transfer_figure(result: TransferResult, path: Path) -> Path:
    """
    A heatmap of the scores: one row per measure, one column per evaluated weight, each cell written.

    :param result: A transfer.
    :param path: The PNG.
    :return: Its path.
    """
    matrix = result.score_matrix()
    labels = [result.label(name) for name in result.measures()]
    columns = [format_task(row.w) for row in result.rows]
    fig = new_figure(max(6.0, 1.1 * len(columns) + 3.0), 1.0 + 0.55 * len(labels) + 1.2)
    ax = fig.add_subplot()
    image = ax.imshow(np.ma.masked_invalid(matrix), cmap="viridis", vmin=0.0, vmax=1.0, aspect="auto")
    ax.set_xticks(range(len(columns)), columns, rotation=45, ha="right", fontsize=8)
    ax.set_yticks(range(len(labels)), labels, fontsize=9)
    for (i, j), value in np.ndenumerate(matrix):
        text = "—" if not np.isfinite(value) else f"{value:.2f}"
        ax.text(j, i, text, ha="center", va="center", fontsize=8, color="w" if value < 0.6 else "k")
    fig.colorbar(image, ax=ax, label="score (return / upper bound)")
    trained = result.trained
    ax.set_title(f"{trained.algo.name} on {trained.env.env_id}, {_trained_label(result)}", fontsize=10)
    ax.set_xlabel("evaluated weight w")
    return save_png(fig, path)


def write_transfer(result: TransferResult, output: Path, command: Sequence[str]) -> list[Path]:
    """
    Write ``transfer.json`` and ``transfer.png`` into the output folder.

    :param result: A transfer.
    :param output: The folder.
    :param command: The command line that measured it.
    :return: The files written.
    """
    record = transfer_record(result, command)
    json_path = output / JSON_FILE
    write_text(json_path, json.dumps(record, indent=1) + "\n")
    return [json_path, transfer_figure(result, output / FIGURE_FILE)]
