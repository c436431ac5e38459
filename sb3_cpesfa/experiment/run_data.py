"""Reading what runs left on disk, without building any model: a run folder's evaluations and training
episodes (:class:`RunData`) and the summary that ``cpesfa benchmark`` writes in a log folder
(:class:`BenchmarkRecord`)."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sb3_cpesfa.common.callbacks import EVALUATIONS_FILE
from sb3_cpesfa.experiment.errors import ConfigError
from sb3_cpesfa.experiment.folders import (
    CONFIG_FILE,
    RunArgs,
    read_run_args,
    read_yaml_mapping,
    run_args_file,
)

#: What :attr:`RunData.label` adds to the algorithm's name for evaluations acted by GPI.
GPI_SUFFIX = " (GPI)"
#: The summary of the latest ``cpesfa benchmark`` in a log folder.
SUMMARY_FILE = "benchmark.json"


@dataclass(frozen=True)
class RunData:
    """
    What a plot needs from one run folder.

    :param args: The run's ``args.yml``.
    :param eval_steps: Env step of each evaluation.
    :param eval_means: Mean return of each evaluation.
    :param eval_tasks: Schedule position (0-based) of each evaluation.
    :param episode_lengths: Length of each training episode, in the order they ended.
    :param episode_rewards: Return of each training episode, in the same order.
    :param eval_means_gpi: Mean return of each evaluation acted by GPI (a run trained with
        ``eval_gpi``), else ``None``.
    :param acting: What acted in the evaluations of ``eval_means``: ``"policy"`` (the model's
        ``predict``) or ``"gpi"`` (:meth:`gpi_view`).
    :param config: The run's ``config.yml`` (the hyperparameters it trained with), ``None`` for a run
        without one.
    """

    args: RunArgs
    eval_steps: np.ndarray
    eval_means: np.ndarray
    eval_tasks: np.ndarray
    episode_lengths: np.ndarray
    episode_rewards: np.ndarray
    eval_means_gpi: np.ndarray | None = None
    acting: str = "policy"
    config: Mapping[str, Any] | None = None

    @property
    def label(self) -> str:
        """The algorithm's name, with ``" (GPI)"`` for the GPI evaluations."""
        return self.label_for(with_overrides=False)

    def label_for(self, with_overrides: bool) -> str:
        """
        :param with_overrides: Put the run's ``-params`` overrides in brackets after the algorithm's name
            (what tells apart runs of one algorithm trained with other settings).
        :return: The label, with ``" (GPI)"`` for the GPI evaluations.
        """
        label = self.args.algo
        if with_overrides and self.args.hyperparams:
            label += f" [{' '.join(self.args.hyperparams)}]"
        return label if self.acting == "policy" else label + GPI_SUFFIX

    def gpi_view(self) -> RunData | None:
        """:return: The same run with the GPI evaluations as its evaluations (``None``: it has none)."""
        if self.eval_means_gpi is None:
            return None
        return dataclasses.replace(self, eval_means=self.eval_means_gpi, eval_means_gpi=None, acting="gpi")

    @property
    def total_timesteps(self) -> int:
        """Env steps of the whole schedule."""
        return self.args.steps_per_task * len(self.args.task_weights)


def read_monitor(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    """
    Read the episodes of every ``*.monitor.csv`` (SB3 ``Monitor``/``VecMonitor``) in a folder.

    :param folder: The run folder.
    :return: Episode lengths and returns, ordered by the time each episode ended.
    :raises ConfigError: for a malformed file.
    """
    rows: list[tuple[float, int, float]] = []
    for file in sorted(folder.glob("*monitor.csv")):
        with open(file, encoding="utf-8", newline="") as handle:
            header = handle.readline()
            if not header.startswith("#") or not isinstance(json.loads(header[1:]), dict):
                raise ConfigError(f"{file} is not an SB3 monitor file.")
            try:
                rows.extend((float(r["t"]), int(r["l"]), float(r["r"])) for r in csv.DictReader(handle))
            except (KeyError, TypeError, ValueError) as err:
                raise ConfigError(f"{file} is corrupt: {err}") from err
    rows.sort()
    lengths = np.array([length for _, length, _ in rows], dtype=np.int64)
    return lengths, np.array([reward for _, _, reward in rows], dtype=np.float64)


def load_run(folder: str | os.PathLike[str]) -> RunData:
    """
    Read a run folder's ``args.yml``, ``evaluations.npz`` and monitor files.

    :param folder: The run folder.
    :return: The run's data.
    :raises ConfigError: for a folder that is not a run folder or holds corrupt files.
    """
    path = Path(folder)
    args_file = run_args_file(path)
    if args_file is None:
        raise ConfigError(f"{path} is not a run folder (no <EnvName>/args.yml).")
    args = read_run_args(args_file)
    steps, means, tasks = np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0, dtype=np.int64)
    gpi_means: np.ndarray | None = None
    evaluations = path / EVALUATIONS_FILE
    if evaluations.is_file():
        try:
            with np.load(evaluations) as data:
                steps = data["timesteps"]
                # rl-zoo3's EvalCallback writes no tasks: an evaluation at a task's last step is of that task
                tasks = data["tasks"] if "tasks" in data else _tasks_of_steps(steps, args)
                means = data["results"].mean(axis=1) if len(steps) else means
                if "results_gpi" in data:
                    gpi_means = data["results_gpi"].mean(axis=1) if len(steps) else np.zeros(0)
                    if len(gpi_means) != len(steps):
                        raise ValueError(f"{len(gpi_means)} GPI evaluations for {len(steps)} evaluations")
        except (OSError, KeyError, ValueError) as err:
            raise ConfigError(f"{evaluations} is corrupt: {err}") from err
    lengths, rewards = read_monitor(path)
    config_file = args_file.parent / CONFIG_FILE
    config = read_yaml_mapping(config_file) if config_file.is_file() else None
    return RunData(args, steps, means, tasks, lengths, rewards, gpi_means, config=config)


def _tasks_of_steps(steps: np.ndarray, args: RunArgs) -> np.ndarray:
    """The schedule position of evaluations at these env steps."""
    positions = (np.asarray(steps, dtype=np.int64) - 1) // args.steps_per_task
    return np.clip(positions, 0, len(args.task_weights) - 1)


@dataclass(frozen=True)
class BenchmarkRecord:
    """
    What a ``cpesfa benchmark`` recorded in its log folder (``benchmark.json``).

    :param path: The file.
    :param command: The command line.
    :param env_id: The env id.
    :param steps_per_task: Env steps per task.
    :param wall_time_s: Wall time of the (latest) command.
    :param jobs_at_once: Parallel jobs (``None`` on Ray).
    :param run_wall_times_s: Wall time of each finished run, by run folder (summed over the benchmarks
        that ran it, when it was stopped and resumed).
    :param stopped_wall_times_s: Wall time so far of each run that was stopped (interrupted, or not
        ended when the benchmark was stopped), by run folder: a benchmark that resumes it adds it.
    :param complete: Whether every run of the command had ended when the file was written.
    :param earlier_commands: The commands of earlier benchmarks in the same folder (oldest first),
        whose runs this one skipped or resumed.
    :param pending_run_folders: The run folders of the jobs that had not ended when the file was
        written (empty when ``complete``).
    :param provenance: Its ``provenance`` block (``None`` in files from before the key).
    """

    path: Path
    command: str
    env_id: str
    steps_per_task: int
    wall_time_s: float
    jobs_at_once: int | None
    run_wall_times_s: dict[str, float]
    stopped_wall_times_s: dict[str, float] = dataclasses.field(default_factory=dict)
    complete: bool = True
    earlier_commands: tuple[str, ...] = ()
    pending_run_folders: tuple[str, ...] = ()
    provenance: dict[str, Any] | None = None


def read_summary(log_folder: Path) -> BenchmarkRecord | None:
    """
    The summary that ``cpesfa benchmark`` wrote in a log folder.

    :param log_folder: The log folder.
    :return: Its record, ``None`` if it has no ``benchmark.json``.
    :raises ConfigError: for a corrupt file.
    """
    path = log_folder / SUMMARY_FILE
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        times: dict[str, dict[str, float]] = {"ended": {}, "stopped": {}}
        for job in data["jobs"]:
            if job["wall_time_s"]:
                kind = "ended" if job["outcome"] in ("finished", "skipped") else "stopped"
                times[kind][str(job["run_folder"])] = float(job["wall_time_s"])
        return BenchmarkRecord(
            path,
            str(data["command"]),
            str(data["env"]),
            int(data["steps_per_task"]),
            float(data["wall_time_s"]),
            None if data["jobs_at_once"] is None else int(data["jobs_at_once"]),
            times["ended"],
            times["stopped"],
            bool(data.get("complete", True)),  # files from before the key: written at the end
            tuple(str(command) for command in data.get("earlier_commands", [])),
            tuple(str(job["run_folder"]) for job in data["jobs"] if job["outcome"] == "pending"),
            data.get("provenance"),
        )
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ConfigError(f"{path} is not a benchmark summary of cpesfa benchmark: {err!r}") from err


def load_benchmark_records(paths: Iterable[str | os.PathLike[str]]) -> list[BenchmarkRecord]:
    """
    The ``benchmark.json`` files directly in the given folders.

    :param paths: Folders given to the report.
    :return: Their records.
    :raises ConfigError: for a corrupt file.
    """
    return [record for item in paths if (record := read_summary(Path(item))) is not None]
