"""One training run in a process of its own: ``python -m sb3_cpesfa.experiment.job JOB``, where ``JOB``
is a :class:`TrainJob` as JSON. ``cpesfa benchmark`` runs each of its jobs so, and so may any scheduler.

The process prints the run's notes, its final evaluation and its run folder; a failure is one
``Error: ...`` line. Its exit status is 0 for a complete run, 2 for bad input, 1 when training diverged,
a write failed or the run folder was lost, 130 or 143 after SIGINT or SIGTERM (a checkpoint is saved first:
:mod:`~sb3_cpesfa.experiment.errors`).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from sb3_cpesfa.experiment.build import prepare
from sb3_cpesfa.experiment.errors import (
    EXIT_BAD_INPUT,
    EXIT_DIVERGED,
    EXIT_INTERRUPTED,
    ConfigError,
    RunFolderLost,
    TrainingDiverged,
    WriteFailed,
)
from sb3_cpesfa.experiment.interrupt import ignore_stop_signals
from sb3_cpesfa.experiment.options import (
    RESUME_OPTIONS,
    TrainOptions,
    options_from_plain,
    plain_options,
)
from sb3_cpesfa.experiment.prepared import Experiment
from sb3_cpesfa.experiment.results import RunResult
from sb3_cpesfa.experiment.resume import prepare_resume, resume_options
from sb3_cpesfa.experiment.run import run
from sb3_cpesfa.tasks import format_task

#: The module that runs a job (``python -m``).
MODULE = "sb3_cpesfa.experiment.job"


@dataclass(frozen=True)
class TrainJob:
    """
    A training run to do in a process of its own.

    :param options: The options of a new run; of a resumed run only the
        :data:`~sb3_cpesfa.experiment.options.RESUME_OPTIONS` and the ``hyperparams`` (after the run's
        own: they may give back what it trained with, never change it) are used (its ``args.yml`` gives
        the others). Its ``command`` is replaced by the job's own command line.
    :param resume: Continue this run folder from its latest checkpoint (``None``: a new run).
    """

    options: TrainOptions
    resume: Path | None = None

    def to_json(self) -> str:
        """:return: The job as JSON (:meth:`from_json` reads it)."""
        options = {k: v for k, v in plain_options(self.options).items() if k != "command"}
        return json.dumps({"options": options, "resume": None if self.resume is None else str(self.resume)})

    @classmethod
    def from_json(cls, text: str) -> TrainJob:
        """
        :param text: A job as :meth:`to_json` writes it.
        :return: The job.
        :raises ConfigError: for text that is not such a job.
        """
        try:
            data = json.loads(text)
            resume = data["resume"]
            options = options_from_plain(data["options"])
        except (ValueError, KeyError, TypeError) as err:
            raise ConfigError(f"Not a train job (JSON of TrainJob.to_json): {err}") from err
        return cls(options, None if resume is None else Path(resume))

    def command(self, python: str = "python") -> list[str]:
        """
        :param python: The Python interpreter.
        :return: The command line that runs the job.
        """
        return [python, "-m", MODULE, self.to_json()]

    def resume_changes(self) -> dict[str, Any]:
        """:return: The options that a resumed run takes from this job (those that are set)."""
        return {name: value for name in RESUME_OPTIONS if (value := getattr(self.options, name)) is not None}


def _print_result(result: RunResult) -> None:
    for task in result.tasks:
        label = "—" if task.task_id is None else task.task_id
        mean = "—" if task.mean is None else f"{task.mean:.2f} ± {task.std:.2f}"
        score = "—" if task.score is None else f"{task.score:.3f}"
        print(f"task {label} (w = {format_task(task.w)}): return {mean}, score {score}")
    print(f"{result.timesteps} steps in {result.wall_time_s:.1f} s ({result.steps_per_second:.1f} steps/s)")
    print(f"Run folder: {result.run_folder}")
    if result.signal is not None:
        state = (
            "checkpoint saved; run the job again to resume" if result.interrupted else "the run is complete"
        )
        print(f"Interrupted ({state}): {result.model_path}", file=sys.stderr)


def run_train_job(job: TrainJob) -> int:
    """
    Do a job in this process, without the live progress display; its output goes to stdout, its
    notes and errors to stderr.

    :param job: The job.
    :return: The exit status of a process that does it.
    """
    command = job.command()
    try:
        if job.resume is None:
            exp = prepare(replace(job.options, command=command))
        else:
            options = resume_options(job.resume, command, job.resume_changes(), job.options.hyperparams)
            exp = prepare_resume(options, job.resume)
            print(f"Resuming {job.resume} at step {exp.model.num_timesteps}.", file=sys.stderr)
        shown = len(exp.notes)
        for note in exp.notes:
            print(f"Note: {note}", file=sys.stderr)
        result = run(exp, progress=False)
    except ConfigError as err:
        print(f"Error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as err:
        where = f"{err.filename}: " if err.filename else ""
        print(f"Error: {where}{err.strerror or err}.", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (TrainingDiverged, WriteFailed) as err:
        _print_new_notes(exp, shown)
        last = err.last_good if err.last_good is not None else "none"
        print(f"Error: training stopped: {err}. Last good checkpoint: {last}", file=sys.stderr)
        return EXIT_DIVERGED
    except RunFolderLost as err:
        _print_new_notes(exp, shown)
        print(f"Error: {err}.", file=sys.stderr)
        return EXIT_DIVERGED
    except KeyboardInterrupt:
        print("Stopped at once (second Ctrl-C): nothing more is saved.", file=sys.stderr)
        return EXIT_INTERRUPTED
    _print_new_notes(exp, shown)
    _print_result(result)
    return result.exit_status


def _print_new_notes(exp: Experiment, shown: int) -> None:
    """Print the notes a run made after the first ``shown`` (e.g. about a lock file it left)."""
    for note in exp.notes[shown:]:
        print(f"Note: {note}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """
    ``python -m sb3_cpesfa.experiment.job JOB``: do the job.

    :param argv: The arguments (default: ``sys.argv[1:]``): one, the job as JSON.
    :return: The exit status.
    """
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 1:
        print(f"Usage: python -m {MODULE} JOB (a TrainJob as JSON)", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        job = TrainJob.from_json(args[0])
    except ConfigError as err:
        print(f"Error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return run_train_job(job)


if __name__ == "__main__":
    status = main()
    ignore_stop_signals()  # the job is done: a signal while the interpreter shuts down changes nothing
    sys.exit(status)
