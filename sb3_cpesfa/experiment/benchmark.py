"""``cpesfa benchmark``: every (algorithm, seed) of one env and task schedule as an ordinary run folder.

Each job is one training run in a process of its own (:mod:`~sb3_cpesfa.experiment.job`, its own log
file, one PyTorch thread by default), so that a crash of one run cannot take the others with it. Jobs
run in parallel on this machine (:class:`concurrent.futures.ThreadPoolExecutor` driving the processes,
one per core by default) or on a Ray cluster (``ray_address``; Ray is the optional extra
``sb3-cpesfa[ray]``, and the log folder must be on a file system that every node sees). Locally, each
job runs in a session of its own and hears SIGINT and SIGTERM through the benchmark
(:mod:`~sb3_cpesfa.experiment.job_processes`).

The run folder of a job is ``<log_folder>/<algo>/<EnvName>_<seed + 1>``. On a rerun, a finished run
(its final model ``<EnvName>.zip`` exists) is skipped, an interrupted one resumes from its latest
checkpoint (jobs save one at every task end), and one that died without a checkpoint is moved aside to
``<folder>.incomplete-<k>`` (nothing is deleted) and started again. A run folder that holds a run of a
different setup stops the benchmark before anything starts.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shlex
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

from sb3_cpesfa.experiment.algos import get_algo, keeps_policy_library, library_algo_names
from sb3_cpesfa.experiment.build import prepare
from sb3_cpesfa.experiment.checkpoints import latest_checkpoint
from sb3_cpesfa.experiment.errors import EXIT_INTERRUPTED, EXIT_TERMINATED, ConfigError
from sb3_cpesfa.experiment.folders import (
    CONFIG_FILE,
    config_change,
    final_model_path,
    plain_config,
    read_run_args,
    read_yaml_mapping,
    run_args_file,
    write_text,
)
from sb3_cpesfa.experiment.job import TrainJob
from sb3_cpesfa.experiment.job_processes import JobProcesses, relay_stop_signals
from sb3_cpesfa.experiment.locks import check_not_in_use, is_locked
from sb3_cpesfa.experiment.options import TrainOptions, option_names
from sb3_cpesfa.experiment.provenance import provenance
from sb3_cpesfa.experiment.run_data import SUMMARY_FILE, BenchmarkRecord, read_summary

#: Where the jobs' output goes, inside the log folder.
JOB_LOG_FOLDER = "benchmark_logs"
#: Share of a task that the default evaluation interval is (jumpstart: the first 10% of a task).
EVALS_PER_TASK = 10

JobStatus = Literal["new", "resume", "finished", "running"]


@dataclass
class BenchmarkOptions:
    """
    The inputs of a benchmark.

    :param env: Env alias or id.
    :param algos: Algorithm names.
    :param seeds: Number of seeds per algorithm (seeds ``0 .. seeds - 1``).
    :param tasks: Task spec (default: the env's whole table).
    :param w: Literal tasks instead of ``tasks`` (``"1,0,0,0"`` each, in order), e.g. for an env
        without a task table.
    :param steps_per_task: Env steps per task (default: each algorithm's config).
    :param eval_freq: Evaluate every N steps (default: the ``eval_freq`` that ``hyperparams`` or the
        config entry give, else a tenth of a task when that divides it, else the env's run setting).
    :param eval_episodes: Episodes per evaluation (default: the config's).
    :param eval_gpi: Evaluate by GPI too (:class:`~sb3_cpesfa.experiment.options.TrainOptions`'s
        ``eval_gpi``), for every algorithm whose model keeps a policy library; the others are evaluated
        as usual.
    :param log_folder: Root of the run folders.
    :param jobs: Jobs at once on this machine (default: the number of cores).
    :param num_threads: PyTorch threads of each job.
    :param hyperparams: ``key:value`` overrides for every job.
    :param conf_file: Config file for every job instead of ``zoo_configs/<algo>.yml``.
    :param ray_address: Run the jobs on this Ray cluster (``"local"``: start one on this machine).
    """

    env: str
    algos: Sequence[str]
    seeds: int = 3
    tasks: str | None = None
    w: Sequence[str] | None = None
    steps_per_task: int | None = None
    eval_freq: int | None = None
    eval_episodes: int | None = None
    eval_gpi: bool = False
    log_folder: str | os.PathLike[str] = Path("logs")
    jobs: int | None = None
    num_threads: int = 1
    hyperparams: Sequence[str] = ()
    conf_file: str | os.PathLike[str] | None = None
    ray_address: str | None = None


@dataclass(frozen=True)
class BenchmarkJob:
    """
    One (algorithm, seed) of a benchmark.

    :param algo: Algorithm name.
    :param seed: Seed.
    :param run_folder: Its run folder.
    :param status: ``"new"``, ``"resume"`` (from its latest checkpoint), ``"finished"`` (skipped), or in a
        dry run's plan only, ``"running"`` (a live process is training it now).
    :param train: The training run that does it.
    :param log_file: Where its output goes.
    """

    algo: str
    seed: int
    run_folder: Path
    status: JobStatus
    train: TrainJob
    log_file: Path


@dataclass
class JobResult:
    """
    What became of a job.

    :param algo: Algorithm name.
    :param seed: Seed.
    :param run_folder: Its run folder.
    :param outcome: ``"finished"``, ``"skipped"`` (finished before), ``"failed"`` or ``"interrupted"``;
        in ``benchmark.json`` also ``"pending"`` (not ended when the summary was written).
    :param returncode: The process's exit status (``None`` if skipped).
    :param wall_time_s: Seconds the job's processes ran, over every benchmark that ran it (a stopped
        and resumed run adds up; for a skipped job: from the earlier summary, if any).
    :param log_file: The job's output.
    """

    algo: str
    seed: int
    run_folder: Path
    outcome: str
    returncode: int | None
    wall_time_s: float | None
    log_file: Path


@dataclass
class BenchmarkPlan:
    """
    A validated benchmark: its jobs, and what the runs will be.

    :param options: The inputs.
    :param env_id: The env id.
    :param env_name: Its name in run folders.
    :param steps_per_task: Steps per task of every job.
    :param n_tasks: Tasks in the schedule.
    :param jobs: Every (algorithm, seed), in order.
    :param moved: Incomplete run folders moved aside (old path, new path; in a dry run, where they
        would go).
    :param dry_run: A dry run's plan (nothing was moved; :func:`run_benchmark` refuses it).
    """

    options: BenchmarkOptions
    env_id: str
    env_name: str
    steps_per_task: int
    n_tasks: int
    jobs: list[BenchmarkJob]
    moved: list[tuple[Path, Path]] = field(default_factory=list)
    dry_run: bool = False


def _check_options(options: BenchmarkOptions) -> None:
    if not options.algos:
        raise ConfigError("`algos` names no algorithm: give a comma-separated list, e.g. cpesfa_sac,sac.")
    options.algos = [get_algo(name).name for name in options.algos]  # cpesfa-sac is cpesfa_sac
    if len(set(options.algos)) != len(options.algos):
        raise ConfigError(f"`algos` names an algorithm twice: {','.join(options.algos)}.")
    for name in ("seeds", "jobs", "num_threads"):
        value = getattr(options, name)
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise ConfigError(f"`{name}` must be an integer >= 1, got {value!r}.")


#: The fields of :class:`BenchmarkOptions` that every job's :class:`TrainOptions` takes as they are.
SHARED_OPTIONS: tuple[str, ...] = tuple(
    f.name for f in dataclasses.fields(BenchmarkOptions) if f.name in option_names()
)


def _train_options(options: BenchmarkOptions, algo: str, seed: int, run_folder: Path | None) -> TrainOptions:
    shared = {name: getattr(options, name) for name in SHARED_OPTIONS}
    return TrainOptions(**shared, algo=algo, seed=seed, run_folder=run_folder)


def _existing_status(
    folder: Path, env_name: str, expected: dict[str, Any], config: Mapping[str, Any]
) -> JobStatus | None:
    """
    The status of a job whose folder exists (``None``: died without a checkpoint).

    :param folder: The job's run folder.
    :param env_name: The env's file name.
    :param expected: The job's algorithm, env, seed, tasks and steps per task.
    :param config: The hyperparameters the job would write to its ``config.yml``.
    :raises ConfigError: if the folder holds a run of another setup (another schedule or other
        hyperparameters), which a rerun would otherwise report as this benchmark's, or a run that a
        live process is training (not to be moved aside as dead, or resumed twice).
    """
    check_not_in_use(folder)
    args_file = run_args_file(folder)
    if args_file is None:
        return None if any(folder.iterdir()) else "new"
    args = read_run_args(args_file)
    found = {
        "algo": args.algo,
        "env": args.env_id,
        "seed": args.seed,
        "tasks": [list(w) for w in args.task_weights],
        "steps_per_task": args.steps_per_task,
    }
    if found != expected:
        differs = ", ".join(k for k in expected if found[k] != expected[k])
        raise ConfigError(
            f"{folder} holds a run of another setup ({differs} differ): give the benchmark another "
            "`log_folder`, or move that run away."
        )
    config_file = args_file.parent / CONFIG_FILE
    if config_file.is_file():
        defaults = get_algo(expected["algo"]).constructor_defaults()
        differences, restore = config_change(read_yaml_mapping(config_file), plain_config(config), defaults)
        if differences:
            hint = (
                f", or add {shlex.join(restore)} to -params to go on with it as it trained" if restore else ""
            )
            raise ConfigError(
                f"{folder} holds a run of other hyperparameters ({differences}): give the benchmark "
                f"another `log_folder`, move that run away{hint}."
            )
    if final_model_path(folder, env_name).is_file():
        return "finished"
    return "resume" if latest_checkpoint(folder) is not None else None


def _aside_target(folder: Path) -> Path:
    """Where an incomplete run folder goes: ``<folder>.incomplete-<k>``, the first ``k`` free."""
    k = 1
    while (target := folder.with_name(f"{folder.name}.incomplete-{k}")).exists():
        k += 1
    return target


def _move_aside(folder: Path) -> Path:
    target = _aside_target(folder)
    folder.rename(target)
    return target


def plan_benchmark(options: BenchmarkOptions, dry_run: bool = False) -> BenchmarkPlan:
    """
    Validate a benchmark and plan its jobs. Every algorithm's run is fully prepared once (env, config,
    model) so that bad input stops here, before any job starts; nothing is written except that run
    folders of dead runs without a checkpoint are moved aside.

    :param options: The inputs.
    :param dry_run: Only say what the runs would do: write nothing (:attr:`BenchmarkPlan.moved` says
        where those folders would go), and show a run that a live process is training as
        ``"running"`` instead of refusing it (e.g. to look at a benchmark while it runs).
    :return: The plan.
    :raises ConfigError: for bad input, or a run folder holding a run of another setup.
    """
    _check_options(options)
    log_folder = Path(options.log_folder).absolute()
    options.log_folder = log_folder
    settings: dict[str, tuple[int, int, list[list[float]]]] = {}
    configs: dict[str, dict[str, Any]] = {}  # per algorithm, what its jobs write to config.yml
    gpi_algos: set[str] = set()  # the algorithms evaluated by GPI too (``eval_gpi``)
    env_id = env_name = ""
    for algo in options.algos:
        try:
            exp = prepare(dataclasses.replace(_train_options(options, algo, 0, None), eval_gpi=False))
        except ConfigError as err:
            if len(options.algos) == 1:
                raise
            # (`hyperparams` apply to every algorithm: one may not know a key another takes)
            raise ConfigError(f"For {algo}, one of the benchmark's algorithms: {err}") from err
        try:
            steps = exp.steps_per_task
            eval_freq = exp.config.run_setting("eval_freq")
            if "eval_freq" not in exp.config.given and steps % EVALS_PER_TASK == 0:  # (nor -params, ...)
                eval_freq = steps // EVALS_PER_TASK
            settings[algo] = (steps, eval_freq, exp.tasks.weights.tolist())
            configs[algo] = {**exp.config.hyperparams, "steps_per_task": steps, "eval_freq": eval_freq}
            env_id, env_name = exp.env.env_id, exp.env.name
            if options.eval_gpi and keeps_policy_library(exp.model):
                gpi_algos.add(algo)
        finally:
            exp.train_env.close()
            exp.eval_env.close()
    if options.eval_gpi and not gpi_algos:
        raise ConfigError(
            f"`eval_gpi` needs an algorithm with a policy library ({', '.join(library_algo_names())}); "
            f"none of {', '.join(options.algos)} keeps one."
        )
    steps_per_task = {steps for steps, _, _ in settings.values()}
    if len(steps_per_task) > 1:
        raise ConfigError(
            "The algorithms' configs give different steps per task "
            f"({', '.join(f'{a}: {s[0]}' for a, s in settings.items())}): set `steps_per_task`."
        )
    jobs: list[BenchmarkJob] = []
    plan_moves: list[Path] = []
    for algo, (steps, eval_freq, weights) in settings.items():
        for seed in range(options.seeds):
            folder = log_folder / algo / f"{env_name}_{seed + 1}"
            expected = {"algo": algo, "env": env_id, "seed": seed, "tasks": weights, "steps_per_task": steps}
            status: JobStatus | None = "new"
            if dry_run and is_locked(folder):
                status = "running"
            elif folder.exists():
                status = _existing_status(folder, env_name, expected, configs[algo])
            if status is None:
                plan_moves.append(folder)
                status = "new"
            train_options = dataclasses.replace(
                _train_options(options, algo, seed, folder),
                eval_gpi=algo in gpi_algos,
                steps_per_task=steps,
                eval_freq=eval_freq,
                # A checkpoint at every task end: an interrupted or killed job resumes there on a rerun.
                save_freq=steps,
                keep_checkpoints=1,
            )
            train = TrainJob(train_options, folder if status == "resume" else None)
            log_file = log_folder / JOB_LOG_FOLDER / f"{algo}_{env_name}_seed{seed}.log"
            jobs.append(BenchmarkJob(algo, seed, folder, status, train, log_file))
    moved = [(folder, _aside_target(folder) if dry_run else _move_aside(folder)) for folder in plan_moves]
    n_tasks = len(next(iter(settings.values()))[2])
    return BenchmarkPlan(options, env_id, env_name, steps_per_task.pop(), n_tasks, jobs, moved, dry_run)


def run_job(job: TrainJob, log_file: str, processes: JobProcesses | None = None) -> tuple[int, float]:
    """
    Run a job in a new process (``python -m sb3_cpesfa.experiment.job``) with the Python running this
    function (on a Ray worker: the worker's), its output going to ``log_file``.

    :param job: The job.
    :param log_file: The log file (appended to).
    :param processes: The benchmark's job processes, which relay its stop signals to the job (run in
        a session of its own); ``None`` (on Ray): a plain child process.
    :return: The exit status and the wall time in seconds.
    :raises NotStarted: if ``processes`` is stopping.
    """
    Path(log_file).parent.mkdir(parents=True, exist_ok=True)
    command = job.command(sys.executable)
    start = time.perf_counter()
    with open(log_file, "a", encoding="utf-8") as log:
        log.write(f"$ {shlex.join(job.command())}\n")
        log.flush()
        if processes is not None:
            returncode = processes.run(command, log)
        else:
            returncode = subprocess.run(
                command, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT
            ).returncode
    return returncode, time.perf_counter() - start


def _outcome(returncode: int) -> str:
    if returncode == 0:
        return "finished"
    return "interrupted" if returncode in (EXIT_INTERRUPTED, EXIT_TERMINATED) else "failed"


def _previous_record(log_folder: Path) -> BenchmarkRecord | None:
    """The log folder's summary, if it has a readable one (an unreadable one only loses what it held)."""
    try:
        return read_summary(log_folder)
    except ConfigError:
        return None


def _result(job: BenchmarkJob, returncode: int, wall_time_s: float) -> JobResult:
    return JobResult(
        job.algo, job.seed, job.run_folder, _outcome(returncode), returncode, wall_time_s, job.log_file
    )


def _run_local(jobs: list[BenchmarkJob], workers: int, report: Callable[[JobResult], None]) -> None:
    processes = JobProcesses()
    with relay_stop_signals(processes), ThreadPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(run_job, job.train, os.fspath(job.log_file), processes): job for job in jobs}
        reported = set()
        try:
            for future in as_completed(futures):
                reported.add(future)
                report(_result(futures[future], *future.result()))
        except BaseException:
            # Ctrl-C or SIGTERM (relayed to the running jobs, which save a checkpoint, so a rerun
            # resumes every job): start no queued job, wait for the running ones, report them.
            processes.stop()
            pool.shutdown(wait=True, cancel_futures=True)
            for future, job in futures.items():
                if future not in reported and future.done() and not future.cancelled():
                    if future.exception() is None:
                        report(_result(job, *future.result()))
            raise


def _run_ray(jobs: list[BenchmarkJob], address: str, report: Callable[[JobResult], None]) -> None:
    try:
        import ray
    except ImportError as err:
        raise ConfigError("`ray_address` needs Ray: pip install 'sb3-cpesfa[ray]'.") from err
    ray.init(address=None if address == "local" else address, log_to_driver=False)
    try:
        remote = ray.remote(num_cpus=1)(run_job)
        pending = {remote.remote(job.train, os.fspath(job.log_file)): job for job in jobs}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            job = pending.pop(done[0])
            try:
                returncode, wall = ray.get(done[0])
            except ray.exceptions.RayError as err:  # the worker died: report the job as failed
                with open(job.log_file, "a", encoding="utf-8") as log:
                    log.write(f"Ray: {err}\n")
                returncode, wall = -1, 0.0
            report(_result(job, returncode, wall))
    finally:
        ray.shutdown()


def run_benchmark(
    plan: BenchmarkPlan,
    report: Callable[[JobResult], None] = lambda result: None,
    command: Sequence[str] = (),
) -> list[JobResult]:
    """
    Run a plan's jobs (the finished ones are skipped) and write ``<log_folder>/benchmark.json``: the
    command, the setup, and each job's outcome and wall time (unless every job was finished before).
    It is rewritten as each job ends (``"complete": false`` and the jobs not ended ``"pending"`` until
    the last), so a benchmark stopped in any way keeps what its ended jobs took. A failed job does not
    stop the others.

    :param plan: The plan (:func:`plan_benchmark`).
    :param report: Called with each job's result as it ends (skipped jobs first). If it raises an
        ``Exception``, it is not called again; the jobs go on, are recorded, and the error is raised
        when they have ended.
    :param command: The command line, recorded in the summary.
    :return: Every job's result, in the plan's order.
    :raises ValueError: for a dry run's plan (its folders were not moved aside, its running runs not
        refused).
    """
    if plan.dry_run:
        raise ValueError(
            "This plan is a dry run's (plan_benchmark(dry_run=True)): plan again without it to run it."
        )
    options = plan.options
    log_folder = Path(options.log_folder)
    before = _previous_record(log_folder)
    previous = {} if before is None else before.run_wall_times_s
    stopped = {} if before is None else before.stopped_wall_times_s
    # A resumed run's wall time counts the time it ran before it was stopped.
    earlier = {
        job.run_folder: stopped.get(os.fspath(job.run_folder), 0.0)
        for job in plan.jobs
        if job.status == "resume"
    }
    this_command = shlex.join(command)
    earlier_commands = [] if before is None else [*before.earlier_commands, before.command]
    earlier_commands = [c for c in dict.fromkeys(earlier_commands) if c != this_command]
    results: dict[Path, JobResult] = {}
    for job in plan.jobs:
        if job.status == "finished":
            wall = previous.get(os.fspath(job.run_folder))
            results[job.run_folder] = JobResult(
                job.algo, job.seed, job.run_folder, "skipped", None, wall, job.log_file
            )
            report(results[job.run_folder])
    todo = [job for job in plan.jobs if job.status != "finished"]
    if not todo:
        return [results[job.run_folder] for job in plan.jobs]  # the summary of the run that ran them stays
    start = time.perf_counter()
    report_errors: list[Exception] = []

    def record(result: JobResult) -> None:
        # Rewritten at every job's end, so that a benchmark stopped in any way (Ctrl-C, SIGTERM, a
        # kill) keeps the wall times and outcomes of the jobs that ended.
        if result.wall_time_s is not None and result.run_folder in earlier:
            result = dataclasses.replace(result, wall_time_s=result.wall_time_s + earlier[result.run_folder])
        results[result.run_folder] = result
        _write_summary(plan, results, earlier, command, earlier_commands, time.perf_counter() - start)
        if report_errors:
            return
        try:
            report(result)
        except Exception as err:
            # E.g. an OSError printing to a terminal that went away: the jobs go on and are recorded,
            # and the error is raised once they have ended. Ctrl-C and SIGTERM are BaseExceptions.
            report_errors.append(err)

    if options.ray_address is not None:
        _run_ray(todo, options.ray_address, record)
    else:
        _run_local(todo, options.jobs or os.cpu_count() or 1, record)
    if report_errors:
        raise report_errors[0]
    return [results[job.run_folder] for job in plan.jobs]


def _write_summary(
    plan: BenchmarkPlan,
    results: dict[Path, JobResult],
    earlier: dict[Path, float],
    command: Sequence[str],
    earlier_commands: list[str],
    wall_time_s: float,
) -> None:
    options = plan.options
    jobs = []
    for job in plan.jobs:
        result = results.get(job.run_folder)
        if result is None:  # not ended yet: what it ran before it was stopped, if it was
            wall = earlier.get(job.run_folder) or None
            result = JobResult(job.algo, job.seed, job.run_folder, "pending", None, wall, job.log_file)
        paths = {"run_folder": os.fspath(result.run_folder), "log_file": os.fspath(result.log_file)}
        jobs.append({**asdict(result), **paths})
    summary = {
        "provenance": provenance(command, threads=options.num_threads),  # each job a process of its own
        "command": shlex.join(command),
        "env": plan.env_id,
        "algos": list(options.algos),
        "seeds": options.seeds,
        "tasks": options.tasks,
        "w": None if options.w is None else list(options.w),
        "steps_per_task": plan.steps_per_task,
        "jobs_at_once": None if options.ray_address else options.jobs or os.cpu_count(),
        "ray_address": options.ray_address,
        "complete": len(results) == len(plan.jobs),
        "earlier_commands": earlier_commands,
        "wall_time_s": wall_time_s,
        "jobs": jobs,
    }
    write_text(Path(options.log_folder) / SUMMARY_FILE, json.dumps(summary, indent=2) + "\n")
