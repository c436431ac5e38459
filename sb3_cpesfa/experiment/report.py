"""``cpesfa report``: the benchmark report of finished run folders — ``report.md``, ``summary.json`` and
figures — with the metrics of continual transfer (:mod:`~sb3_cpesfa.experiment.run_scores`), per env and
task schedule, per algorithm.

Over the runs (seeds) of an algorithm, as rliable (Agarwal et al., 2021) does: the mean of the per-run
means over tasks with a 95% percentile-bootstrap confidence interval, and the interquartile mean (IQM)
of the runs x tasks matrix of scores. rliable itself is not used: it is broken with current pandas, so
the same statistics come from :func:`scipy.stats.bootstrap` and :func:`scipy.stats.trim_mean`
(:mod:`~sb3_cpesfa.experiment.scores`).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sb3_cpesfa.experiment.errors import ConfigError
from sb3_cpesfa.experiment.figures import cumulative_figure, scores_figure
from sb3_cpesfa.experiment.folders import COMMAND_FILE, PROVENANCE_FILE, check_output, write_text
from sb3_cpesfa.experiment.locks import is_locked
from sb3_cpesfa.experiment.provenance import KEYS, derived, provenance
from sb3_cpesfa.experiment.run_data import GPI_SUFFIX, BenchmarkRecord, RunData, load_benchmark_records
from sb3_cpesfa.experiment.run_scores import (
    AlgoResult,
    DefaultsOf,
    GroupResult,
    RunScores,
    SkippedRun,
    group_runs,
    load_finished_runs,
)
from sb3_cpesfa.experiment.scores import (
    BOOTSTRAP_RESAMPLES,
    CONFIDENCE,
    DECIMALS,
    JUMPSTART_FRACTION,
    Statistic,
)
from sb3_cpesfa.experiment.throughput import Throughput, load_throughput, throughput_figure
from sb3_cpesfa.tasks import format_task

#: Where ``cpesfa report`` writes by default.
DEFAULT_OUTPUT = Path("report")
REPORT_FILE = "report.md"
SUMMARY_FILE = "summary.json"
THROUGHPUT_FIGURE = "throughput.png"
#: How a jumpstart is marked when a task had no evaluation in its first :data:`JUMPSTART_FRACTION`.
JUMPSTART_FALLBACK_NOTE = (
    f"first evaluation after the switch (eval_freq > {JUMPSTART_FRACTION:.0%} of a task)"
)


def _num(value: float | None) -> str:
    return "—" if value is None else f"{value:.{DECIMALS}f}"


def format_statistic(stat: Statistic) -> str:
    """
    :param stat: A statistic.
    :return: ``"mean [low, high]"``, ``"mean [n/a]"`` for a single run, ``"—"`` if undefined.
    """
    if stat.mean is None:
        return "—"
    ci = "n/a" if stat.ci is None else f"{_num(stat.ci[0])}, {_num(stat.ci[1])}"
    return f"{_num(stat.mean)} [{ci}]"


def _definitions() -> str:
    return (
        "Scores are normalised: a mean return divided by the env's upper bound of the task. "
        "*End score*: the score of a task's last evaluation (at its end, before the switch). "
        "*AUC*: the mean score of a task's evaluations (the normalised area under its learning "
        "curve: higher when the task is learned sooner). "
        f"*Jumpstart*: the mean score of a task's evaluations in its first {JUMPSTART_FRACTION:.0%} "
        "(tasks after the first; — for a single task). "
        "*Dip*: how far a task's evaluations fell below its first one (0 if never); a run's largest "
        "dip is the largest over its tasks, its largest dip after a switch the largest over the tasks after "
        "the first (— for a single task). "
        "*Cumulative avg*: the mean normalised return of all training episodes, each normalised by the "
        "bound of the task it ended in. Per run the mean over tasks; over runs the mean with a "
        f"{CONFIDENCE:.0%} percentile-bootstrap confidence interval ({BOOTSTRAP_RESAMPLES} resamples, "
        "n/a for a single run) and the interquartile mean (IQM) of the runs x tasks scores, "
        "as rliable defines them (computed with scipy)."
    )


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return lines


#: Header of the metrics table of report.md.
METRICS_HEADER = (
    "algorithm", "runs",
    *(f"{metric} {kind}" for metric in ("end score", "AUC", "jumpstart", "cumulative avg")
      for kind in (f"mean [{CONFIDENCE:.0%} CI]", "IQM")),
)  # fmt: skip


def _group_markdown(group: GroupResult, output: Path) -> list[str]:
    seeds = ", ".join(f"{a.algo} {len(a.runs)}" for a in group.algos)
    tasks = "; ".join(
        f"{label}: w = {format_task(w)} (bound {_num(b)})"
        for label, w, b in zip(group.task_labels, group.task_weights, group.bounds, strict=True)
    )
    lines = [f"## {group.title}", ""]
    lines += [f"- Tasks: {tasks}", f"- Steps per task: {group.steps_per_task}", f"- Seeds: {seeds}"]
    for record in group.benchmarks:
        folders = group.run_folders
        runs = [t for folder, t in record.run_wall_times_s.items() if str(Path(folder).resolve()) in folders]
        n = record.jobs_at_once
        at_once = "on Ray" if n is None else f"{n} job{'' if n == 1 else 's'} at once"
        if not record.complete:
            running = sum(is_locked(Path(folder)) for folder in record.pending_run_folders)
            at_once += (
                f"; still running, {running} of its runs now"
                if running
                else "; stopped before all its runs ended"
            )
        lines.append(f"- Made by: `{record.command}` ({at_once})")
        lines += [f"- Earlier in the same folder: `{command}`" for command in record.earlier_commands]
        if runs:
            lines.append(
                f"- Wall time: {record.wall_time_s / 60:.1f} min for the command; per run "
                f"{min(runs):.0f}-{max(runs):.0f} s, {sum(runs) / 60:.1f} min in all"
            )
    lines += [""]
    rows = []
    for algo in group.algos:
        mark = "*" if algo.jumpstart_fallback else ""
        rows.append([
            algo.algo, str(len(algo.runs)),
            format_statistic(algo.end_score), _num(algo.end_score.iqm),
            format_statistic(algo.auc), _num(algo.auc.iqm),
            format_statistic(algo.jumpstart) + mark, _num(algo.jumpstart.iqm) + mark,
            format_statistic(algo.cumulative_average), _num(algo.cumulative_average.iqm),
        ])  # fmt: skip
    lines += _md_table(METRICS_HEADER, rows)
    if any(algo.jumpstart_fallback for algo in group.algos):
        lines += ["", f"\\* jumpstart: {JUMPSTART_FALLBACK_NOTE}."]
    lines += ["", "End score of each task (mean over runs):", ""]
    per_task = [[a.algo, *(_num(float(s)) for s in a.task_end_scores)] for a in group.algos]
    lines += _md_table(["algorithm", *group.task_labels], per_task)
    lines += ["", "AUC of each task (its mean evaluation score, mean over runs):", ""]
    per_task = [[a.algo, *(_num(float(s)) for s in a.task_aucs)] for a in group.algos]
    lines += _md_table(["algorithm", *group.task_labels], per_task)
    lines += ["", "Dips: how far a task's evaluations fell below its first one (0 if never).", ""]
    dips = [
        [
            a.algo,
            format_statistic(a.largest_dip),
            format_statistic(a.largest_switch_dip),
            *(_num(float(s)) for s in a.task_dips),
        ]
        for a in group.algos
    ]
    header = [
        f"largest dip per run, mean [{CONFIDENCE:.0%} CI]",
        f"largest after a switch, mean [{CONFIDENCE:.0%} CI]",
    ]
    lines += _md_table(["algorithm", *header, *group.task_labels], dips)
    lines += [""]
    for kind, path in group.figures.items():
        link = os.path.relpath(path, output)
        lines += [f"[{kind} figure]({link})", "", f"![{group.env_id} {kind}]({link})", ""]
    return lines


def _throughput_markdown(throughput: Throughput, figure: Path, output: Path) -> list[str]:
    lines = ["## Throughput", ""]
    lines += _md_table(
        ["algorithm", "median steps/s", "repeats (steps/s)"],
        [
            [algo, f"{throughput.median[algo]:.1f}", ", ".join(f"{x:.1f}" for x in throughput.runs[algo])]
            for algo in throughput.runs
        ],
    )
    adam = "fused Adam" if throughput.fused_adam else "plain Adam"
    lines += [
        "",
        f"Ratio: {throughput.ratio:.{DECIMALS}f}. {throughput.steps} env steps per repeat, "
        f"{throughput.repeats} repeats, {throughput.threads} PyTorch thread(s), {adam}, device "
        f"{throughput.device}.",
        "",
        f"Command: `{throughput.command}`",
        "",
        f"![throughput]({os.path.relpath(figure, output)})",
        "",
    ]
    return lines


@dataclass
class Report:
    """
    What :func:`write_report` wrote.

    :param groups: The results per env and task schedule.
    :param skipped: The runs left out.
    :param throughput: The throughput measurement (``None`` if none was given).
    :param files: The files written.
    """

    groups: list[GroupResult]
    skipped: list[SkippedRun]
    throughput: Throughput | None
    files: list[Path]


def report_markdown(report: Report, output: Path) -> str:
    """
    :param report: The report.
    :param output: The folder of ``report.md`` (links are relative to it).
    :return: The text of ``report.md``.
    """
    n_runs = sum(len(a.runs) for g in report.groups for a in g.algos if not a.by_gpi)
    lines = ["# Benchmark report", "", f"{n_runs} finished run(s), made by `cpesfa report`.", ""]
    lines += [_definitions(), ""]
    if any(a.by_gpi for g in report.groups for a in g.algos):
        lines += [
            f"A row `<algorithm>{GPI_SUFFIX}` is the same runs' evaluations acted by GPI over the policy "
            "library (runs trained with `--eval-gpi`), beside those of the actor; their training "
            "episodes (the cumulative average) are the same.",
            "",
        ]
    for group in report.groups:
        lines += _group_markdown(group, output)
    if report.throughput is not None:
        lines += _throughput_markdown(report.throughput, output / THROUGHPUT_FIGURE, output)
    if report.skipped:
        lines += ["## Skipped runs", ""]
        lines += [f"- `{run.folder}`: {run.reason}" for run in report.skipped]
        lines += [""]
    return "\n".join(lines).rstrip("\n") + "\n"


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _algo_summary(algo: AlgoResult) -> dict[str, Any]:
    return {
        "runs": len(algo.runs),
        "seeds": algo.seeds,
        "run_folders": [str(run.data.args.run_folder) for run in algo.runs],
        "end_score": algo.end_score.to_dict(),
        "jumpstart": {**algo.jumpstart.to_dict(), "first_evaluation_fallback": algo.jumpstart_fallback},
        "cumulative_average": algo.cumulative_average.to_dict(),
        "end_score_per_task": [_finite(s) for s in algo.task_end_scores],
        "auc": algo.auc.to_dict(),
        "auc_per_task": [_finite(s) for s in algo.task_aucs],
        "largest_dip": algo.largest_dip.to_dict(),
        "largest_dip_after_a_switch": algo.largest_switch_dip.to_dict(),
        "dip_per_task": [_finite(s) for s in algo.task_dips],
    }


def _unrecorded(command: str) -> dict[str, Any]:
    """The block of a measurement that recorded no provenance: its command, every other field unknown."""
    return {**dict.fromkeys(KEYS), "command": command}


def _benchmark_blocks(records: list[BenchmarkRecord]) -> list[dict[str, Any]]:
    """The ``provenance`` blocks of the benchmarks whose runs a report reads, each with the commands of
    the earlier benchmarks of its log folder before its own; a benchmark of an earlier version, which
    recorded none, gives its commands and ``None`` for the rest."""
    blocks = []
    for record in records:
        if record.provenance:
            commands = "\n".join([*record.earlier_commands, str(record.provenance["command"])])
            blocks.append({**record.provenance, "command": commands})
        else:
            blocks.append(_unrecorded("\n".join([*record.earlier_commands, record.command])))
    return blocks


def measurement_blocks(
    paths: Sequence[str | os.PathLike[str]], records: list[BenchmarkRecord], runs: Sequence[RunScores]
) -> list[dict[str, Any]]:
    """
    The ``provenance`` blocks of what measured the runs a result reads: the benchmarks' when every path
    is a benchmark log folder, else the runs' own (for :func:`~sb3_cpesfa.experiment.provenance.derived`).

    :param paths: The paths the runs were read from.
    :param records: Their benchmark records (:func:`~sb3_cpesfa.experiment.run_data.load_benchmark_records`).
    :param runs: The runs read.
    :return: The blocks.
    """
    if len(records) == len(paths):
        return _benchmark_blocks(records)
    return _run_blocks([run.data for run in runs])


def _run_blocks(runs: Sequence[RunData]) -> list[dict[str, Any]]:
    """The ``provenance`` blocks the runs wrote when they started (``<EnvName>/provenance.json``); a run
    that wrote none (of an earlier version, or of rl-zoo3) gives the command of its ``command.txt``, if
    any, and ``None`` for the rest."""
    blocks = []
    for run in runs:
        folder = run.args.path.parent
        try:
            block = json.loads((folder / PROVENANCE_FILE).read_text(encoding="utf-8"))
            blocks.append(dict(block["provenance"]))
        except (OSError, ValueError, KeyError, TypeError):
            try:
                command = (folder / COMMAND_FILE).read_text(encoding="utf-8").strip()
            except OSError:
                command = f"(no command recorded for run {folder.parent.name})"
            blocks.append(_unrecorded(command))
    return blocks


def report_summary(report: Report, made: dict[str, Any]) -> dict[str, Any]:
    """
    :param report: The report.
    :param made: Its :func:`~sb3_cpesfa.experiment.provenance.provenance` block.
    :return: Its numbers as JSON-ready data (``summary.json``).
    """
    return {
        "provenance": made,
        "definitions": _definitions(),
        "confidence": CONFIDENCE,
        "bootstrap_resamples": BOOTSTRAP_RESAMPLES,
        "jumpstart_fraction": JUMPSTART_FRACTION,
        "groups": [
            {
                "name": group.name,
                "env_id": group.env_id,
                "task_ids": list(group.task_ids),
                "task_weights": [list(w) for w in group.task_weights],
                "steps_per_task": group.steps_per_task,
                "upper_bounds": list(group.bounds),
                "figures": {kind: path.name for kind, path in group.figures.items()},
                "algorithms": {algo.algo: _algo_summary(algo) for algo in group.algos},
            }
            for group in report.groups
        ],
        "throughput": None if report.throughput is None else report.throughput.to_dict(),
        "skipped": [{"run_folder": str(run.folder), "reason": run.reason} for run in report.skipped],
    }


def _reported(summary: Path) -> tuple[set[str], bool] | None:
    """
    What the report in a folder holds, from its ``summary.json``.

    :param summary: The file.
    :return: The run folders it reports and whether it has a throughput section, or ``None`` when the
        file is missing, unreadable or not a report's summary.
    """
    try:
        data = json.loads(summary.read_text(encoding="utf-8"))
        folders = {
            str(folder)
            for group in data["groups"]
            for algo in group["algorithms"].values()
            for folder in algo["run_folders"]
        }
        return folders, data.get("throughput") is not None
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def check_replaceable(out: Path, groups: Sequence[GroupResult], with_throughput: bool) -> None:
    """
    Refuse to write a report over one that holds more: runs this report lacks, or a throughput section
    it would drop. Writing again over a report of the same runs (or of fewer, as a benchmark goes on)
    is allowed.

    :param out: The output folder.
    :param groups: The runs of the new report.
    :param with_throughput: Whether the new report has a throughput section.
    :raises ConfigError: if the folder holds a report that writing would lose (``force`` replaces it).
    """
    if not (out / REPORT_FILE).exists() and not (out / SUMMARY_FILE).exists():
        return
    then = "choose another `output` folder, or give `force` to replace it."
    held = _reported(out / SUMMARY_FILE)
    if held is None:
        raise ConfigError(
            f"`output` {out} holds a report whose {SUMMARY_FILE} is missing or unreadable; {then}"
        )
    folders, had_throughput = held
    new = {str(run.data.args.run_folder) for group in groups for algo in group.algos for run in algo.runs}
    lost = sorted(folders - new)
    if lost:
        raise ConfigError(
            f"`output` {out} holds the report of other runs: {len(lost)} of its run folders "
            f"{'is' if len(lost) == 1 else 'are'} not in this report (e.g. {lost[0]}); {then}"
        )
    if had_throughput and not with_throughput:
        raise ConfigError(
            f"`output` {out} holds a report with a throughput section and this one has none (give "
            f"`throughput`); {then}"
        )


def write_report(
    paths: Iterable[str | os.PathLike[str]],
    output: str | os.PathLike[str] = DEFAULT_OUTPUT,
    throughput: str | os.PathLike[str] | None = None,
    defaults_of: DefaultsOf | None = None,
    force: bool = False,
    command: Sequence[str] = ("cpesfa", "report"),
) -> Report:
    """
    Write the benchmark report of finished runs into a folder: ``report.md``, ``summary.json``,
    ``<env>_scores.png`` and ``<env>_cumulative.png`` per env and task schedule, and with a throughput
    file also ``throughput.png``. Other files in the folder are left alone; unfinished runs are skipped
    and listed. A report already in the folder is replaced only when this one reports all its runs (and
    its throughput section), or with ``force`` (:func:`check_replaceable`).

    :param paths: Run folders, or folders holding them (``logs/``, ``logs/<algo>``).
    :param output: The folder (created if missing).
    :param throughput: A JSON file of ``benchmarks/throughput.py`` (``None``: no throughput section).
    :param defaults_of: The constructor defaults of an algorithm by name (:func:`group_runs`; the CLI
        gives ``AlgoSpec.constructor_defaults``).
    :param force: Replace the folder's report even when it holds runs this one lacks.
    :param command: The command line that writes it, for the provenance block of ``summary.json``
        (the block also gives the code, CPU, threads and versions the runs were measured with
        (:func:`~sb3_cpesfa.experiment.provenance.derived`): the benchmarks' when every path is a
        benchmark log folder, else the runs' own; ``None`` among them for a benchmark or run that
        recorded none).
    :return: What was written.
    :raises ConfigError: for missing or corrupt inputs, no finished run, a bad output folder, or one
        holding a report of other runs (without ``force``).
    """
    paths = list(paths)  # read twice: for the runs and for the benchmark records
    out = Path(output)
    check_output(out, "output", folder=True)
    measured = None if throughput is None else load_throughput(throughput)
    runs, skipped = load_finished_runs(paths)
    groups = group_runs(runs, defaults_of)
    if not force:
        check_replaceable(out, groups, measured is not None)
    records = load_benchmark_records(paths)
    measured_by = measurement_blocks(paths, records, runs)
    for record in records:
        for group in groups:
            if group.env_id == record.env_id and group.steps_per_task == record.steps_per_task:
                group.benchmarks.append(record)
    files = [out / REPORT_FILE, out / SUMMARY_FILE]
    for group in groups:
        group.figures["scores"] = scores_figure(group, out / f"{group.name}_scores.png")
        group.figures["cumulative"] = cumulative_figure(group, out / f"{group.name}_cumulative.png")
        files += group.figures.values()
    if measured is not None:
        files.append(throughput_figure(measured, out / THROUGHPUT_FIGURE))
    report = Report(groups, skipped, measured, files)
    write_text(out / REPORT_FILE, report_markdown(report, out))
    made = derived(provenance(command), measured_by)
    write_text(out / SUMMARY_FILE, json.dumps(report_summary(report, made), indent=2) + "\n")
    return report
