"""``cpesfa benchmark``: planning, parallel jobs as real processes, skipping, resuming, failures."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import os
import shlex
import shutil
import time
from pathlib import Path

import pytest
import yaml
from benchmark_scripts import benchmark_script
from sb3_cpesfa_cli.main import app
from typer.testing import CliRunner, Result

from sb3_cpesfa.experiment.benchmark import (
    JOB_LOG_FOLDER,
    SUMMARY_FILE,
    BenchmarkOptions,
    plan_benchmark,
    run_benchmark,
)
from sb3_cpesfa.experiment.checkpoints import latest_checkpoint
from sb3_cpesfa.experiment.errors import ConfigError
from sb3_cpesfa.experiment.locks import RunLock

ENV = "cpesfa-Reacher-v0"
TINY_NETS = "policy_kwargs:{net_arch: [16]}"  # a space: the recorded command must quote it
#: Two algorithms x two seeds, 2 tasks of 60 steps: a few seconds per job.
TINY = [
    "--env", "reacher", "--algos", "cpesfa_sac,sac", "--seeds", "2", "--tasks", "1-2",
    "--steps-per-task", "60", "--eval-episodes", "1", "-j", "2",
    "-params", TINY_NETS, "learning_starts:20", "batch_size:16",
]  # fmt: skip


def invoke(*args: str | os.PathLike[str]) -> Result:
    return CliRunner().invoke(app, [os.fspath(arg) for arg in args], env={"COLUMNS": "200"})


def tiny_options(log_folder: Path, **changes: object) -> BenchmarkOptions:
    options = BenchmarkOptions(
        env="reacher",
        algos=["cpesfa_sac"],
        seeds=1,
        tasks="1-2",
        steps_per_task=60,
        eval_episodes=1,
        log_folder=log_folder,
        hyperparams=[TINY_NETS, "learning_starts:20", "batch_size:16"],
    )
    return dataclasses.replace(options, **changes)  # type: ignore[arg-type]


def test_an_eval_freq_given_in_params_or_as_option_is_kept(tmp_path: Path) -> None:
    """A tenth of a task is the benchmark's default, not a value that overrides the user's."""
    assert [j.train.options.eval_freq for j in plan_benchmark(tiny_options(tmp_path)).jobs] == [6]
    given = tiny_options(tmp_path, hyperparams=[*tiny_options(tmp_path).hyperparams, "eval_freq:20"])
    assert [j.train.options.eval_freq for j in plan_benchmark(given).jobs] == [20]
    assert [j.train.options.eval_freq for j in plan_benchmark(tiny_options(tmp_path, eval_freq=30)).jobs] == [
        30
    ]


@pytest.fixture(scope="module")
def benchmark_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    logs = tmp_path_factory.mktemp("bench")
    result = invoke("benchmark", *TINY, "-f", logs)
    assert result.exit_code == 0, result.output
    return logs


def test_every_algorithm_and_seed_is_an_ordinary_run_folder(benchmark_folder: Path) -> None:
    for algo in ("cpesfa_sac", "sac"):
        for seed in (0, 1):
            folder = benchmark_folder / algo / f"{ENV}_{seed + 1}"
            assert (folder / f"{ENV}.zip").is_file()
            assert (folder / "evaluations.npz").is_file()
            args = (folder / ENV / "args.yml").read_text()
            assert args.count(f"seed: {seed}\n") == 1
            assert "eval_freq: 6\n" in args  # a tenth of a task: the jumpstart window has an evaluation
            assert (benchmark_folder / JOB_LOG_FOLDER / f"{algo}_{ENV}_seed{seed}.log").is_file()
    summary = json.loads((benchmark_folder / SUMMARY_FILE).read_text())
    assert summary["command"].startswith("cpesfa benchmark --env reacher")
    command = ["cpesfa", "benchmark", *TINY, "-f", os.fspath(benchmark_folder)]
    assert shlex.split(summary["command"]) == command
    assert summary["provenance"]["command"] == summary["command"] and summary["provenance"]["cpu"]
    assert [job["outcome"] for job in summary["jobs"]] == ["finished"] * 4
    assert all(job["wall_time_s"] > 0 for job in summary["jobs"])


def test_a_rerun_skips_finished_runs(benchmark_folder: Path) -> None:
    before = {p: p.stat().st_mtime_ns for p in benchmark_folder.glob(f"*/{ENV}_*/{ENV}.zip")}
    result = invoke("benchmark", *TINY, "-f", benchmark_folder)
    assert result.exit_code == 0, result.output
    assert result.stdout.count("skipped") == 4
    assert result.stderr.count("skipped (finished before, trained in ") == 4  # not "skipped in N s"
    assert {p: p.stat().st_mtime_ns for p in before} == before
    summary = json.loads((benchmark_folder / SUMMARY_FILE).read_text())
    assert [job["outcome"] for job in summary["jobs"]] == ["finished"] * 4  # the command that ran them


def test_the_report_names_the_benchmark_command_and_its_wall_time(
    benchmark_folder: Path, tmp_path: Path
) -> None:
    result = invoke("report", benchmark_folder, "-o", tmp_path)
    assert result.exit_code == 0, result.output
    text = (tmp_path / "report.md").read_text()
    assert "- Made by: `cpesfa benchmark --env reacher --algos cpesfa_sac,sac" in text
    assert "- Wall time: " in text and "(2 jobs at once)" in text


def test_the_reports_provenance_is_the_benchmarks(benchmark_folder: Path, tmp_path: Path) -> None:
    """A report of benchmark log folders records the code, CPU and threads its runs were measured with,
    and the benchmark's command before its own."""
    benchmark = json.loads((benchmark_folder / SUMMARY_FILE).read_text())["provenance"]
    assert benchmark["torch_threads"] == 1  # the runs' (--num-threads), not the benchmark process's
    result = invoke("report", benchmark_folder, "-o", tmp_path)
    assert result.exit_code == 0, result.output
    made = json.loads((tmp_path / "summary.json").read_text())["provenance"]
    assert {key: made[key] for key in ("commit", "cpu", "torch_threads", "versions")} == {
        key: benchmark[key] for key in ("commit", "cpu", "torch_threads", "versions")
    }
    first, report = made["command"].split("\n")
    assert first == benchmark["command"] and report.startswith("cpesfa report ")


def test_the_stability_scripts_provenance_is_the_benchmarks(benchmark_folder: Path, tmp_path: Path) -> None:
    """``benchmarks/stability.py`` records what its runs were measured with, as a report does."""
    stability = benchmark_script("stability")
    out = tmp_path / "stability.json"
    assert stability.main([str(benchmark_folder), "-o", str(out)]) == 0
    benchmark = json.loads((benchmark_folder / SUMMARY_FILE).read_text())["provenance"]
    made = json.loads(out.read_text())["provenance"]
    assert {key: made[key] for key in ("commit", "cpu", "torch_threads", "versions")} == {
        key: benchmark[key] for key in ("commit", "cpu", "torch_threads", "versions")
    }
    first, script = made["command"].split("\n")
    assert first == benchmark["command"] and script.startswith("python benchmarks/stability.py ")


def test_a_benchmark_that_recorded_no_provenance_leaves_its_fields_unknown(
    benchmark_folder: Path, tmp_path: Path
) -> None:
    """Reported beside one that recorded it, a benchmark folder of an earlier version (no provenance in
    its benchmark.json) gives its command and ``None`` for its code, CPU, threads and versions: the
    report does not claim the other's for it."""
    older = tmp_path / "older"
    shutil.copytree(benchmark_folder, older)
    summary = json.loads((older / SUMMARY_FILE).read_text())
    del summary["provenance"]
    (older / SUMMARY_FILE).write_text(json.dumps(summary))
    benchmark = json.loads((benchmark_folder / SUMMARY_FILE).read_text())["provenance"]
    result = invoke("report", benchmark_folder, older, "-o", tmp_path / "out", "--force")
    assert result.exit_code == 0, result.output
    made = json.loads((tmp_path / "out" / "summary.json").read_text())["provenance"]
    for key in ("commit", "cpu", "torch_threads", "versions"):
        assert made[key] == [benchmark[key], None], key
    assert made["dirty"] is None
    assert made["command"].split("\n")[:2] == [benchmark["command"], summary["command"]]


def test_the_report_says_when_the_benchmark_was_stopped_and_what_ran_before(
    benchmark_folder: Path, tmp_path: Path
) -> None:
    folder = tmp_path / "b"
    shutil.copytree(benchmark_folder, folder)
    summary = json.loads((folder / SUMMARY_FILE).read_text())
    first, *others = summary["jobs"]
    first_folder = folder / Path(first["run_folder"]).relative_to(benchmark_folder)
    pending = {**first, "outcome": "pending", "wall_time_s": None, "run_folder": str(first_folder)}
    earlier = ["cpesfa benchmark --env reacher -j 1"]
    (folder / SUMMARY_FILE).write_text(
        json.dumps({**summary, "jobs": [pending, *others], "complete": False, "earlier_commands": earlier})
    )
    result = invoke("report", folder, "-o", tmp_path / "out")
    assert result.exit_code == 0, result.output
    text = (tmp_path / "out" / "report.md").read_text()
    assert "(2 jobs at once; stopped before all its runs ended)" in text
    assert "- Earlier in the same folder: `cpesfa benchmark --env reacher -j 1`" in text
    with RunLock(first_folder):  # its job is training now: the benchmark is running, not stopped
        result = invoke("report", folder, "-o", tmp_path / "out2")
    assert result.exit_code == 0, result.output
    text = (tmp_path / "out2" / "report.md").read_text()
    assert "(2 jobs at once; still running, 1 of its runs now)" in text


def test_a_run_of_another_setup_in_the_folder_is_refused(benchmark_folder: Path) -> None:
    result = invoke("benchmark", *[a if a != "1-2" else "1-3" for a in TINY], "-f", benchmark_folder)
    assert result.exit_code == 2
    assert "holds a run of another setup (tasks differ)" in result.stderr


def test_a_run_of_other_hyperparameters_in_the_folder_is_refused(benchmark_folder: Path) -> None:
    """A rerun with other ``-params`` (or another evaluation frequency) would report the old runs as its
    own: refused, naming each key with both values, and nothing is written."""
    before = sorted(p.relative_to(benchmark_folder) for p in benchmark_folder.rglob("*"))
    changed = [a if a != "learning_starts:20" else "learning_starts:30" for a in TINY]
    result = invoke("benchmark", *changed, "-f", benchmark_folder)
    assert result.exit_code == 2, result.output
    assert "holds a run of other hyperparameters (learning_starts: 20 in the run, 30 now)" in result.stderr
    result = invoke("benchmark", *TINY, "--eval-freq", "30", "-f", benchmark_folder)
    assert result.exit_code == 2, result.output
    assert "(eval_freq: 6 in the run, 30 now)" in result.stderr
    assert sorted(p.relative_to(benchmark_folder) for p in benchmark_folder.rglob("*")) == before


def test_a_key_an_older_config_left_out_counts_as_the_algorithms_default(
    benchmark_folder: Path, tmp_path: Path
) -> None:
    """A run made before the Reacher config set ``target_entropy`` (its ``config.yml`` leaves the key
    out: SAC's ``"auto"``) differs from today's 0, and the message says what it trained with; giving
    that value back with ``-params`` makes it the same run again (skipped as finished, or resumed)."""
    folder = tmp_path / "bench"
    shutil.copytree(benchmark_folder, folder)
    for config_file in folder.glob("*/*/*/config.yml"):
        config = yaml.safe_load(config_file.read_text())
        assert config.pop("target_entropy") == 0
        config_file.write_text(yaml.safe_dump(config, sort_keys=False))
    result = invoke("benchmark", *TINY, "-f", folder)
    assert result.exit_code == 2, result.output
    assert "(target_entropy: (unset: auto) in the run, 0 now)" in result.stderr
    assert "or add target_entropy:auto to -params to go on with it as it trained." in result.stderr
    interrupted = folder / "sac" / f"{ENV}_1"
    (interrupted / f"{ENV}.zip").unlink()  # stopped after its first task: resumed from its checkpoint
    result = invoke("benchmark", *TINY, "target_entropy:auto", "-f", folder)
    assert result.exit_code == 0, result.output
    assert result.stdout.count("skipped") == 3 and "sac seed 0: finished" in result.stderr
    assert (
        "target_entropy:auto" in yaml.safe_load((interrupted / ENV / "args.yml").read_text())["hyperparams"]
    )


def test_a_report_that_fails_stops_no_job_and_loses_no_outcome(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The CLI's report prints; printing to a terminal that went away raises OSError. The jobs go on
    and are recorded; the error comes once they have ended (before, it stopped every running job)."""
    import sb3_cpesfa.experiment.benchmark as benchmark

    monkeypatch.setattr(benchmark, "run_job", lambda job, log_file, processes=None: (0, 1.0))
    reported: list[object] = []

    def gone_terminal(result: object) -> None:
        reported.append(result)
        raise OSError(5, "Input/output error")

    plan = plan_benchmark(tiny_options(tmp_path / "b", seeds=3, jobs=1))
    with pytest.raises(OSError, match="Input/output error"):
        run_benchmark(plan, gone_terminal, ["cpesfa", "benchmark"])
    assert len(reported) == 1
    summary = json.loads((tmp_path / "b" / SUMMARY_FILE).read_text())
    assert summary["complete"] is True
    assert [job["outcome"] for job in summary["jobs"]] == ["finished"] * len(plan.jobs)


def test_a_dry_run_shows_what_each_run_would_do_and_changes_nothing(
    benchmark_folder: Path, tmp_path: Path
) -> None:
    folder = tmp_path / "bench"
    shutil.copytree(benchmark_folder, folder)
    (folder / "cpesfa_sac" / f"{ENV}_1" / f"{ENV}.zip").unlink()  # stopped after its last task-end checkpoint
    dead = folder / "sac" / f"{ENV}_2"
    for path in (dead / f"{ENV}.zip", *dead.glob("rl_model_*")):
        path.unlink()  # died without a checkpoint
    training = folder / "cpesfa_sac" / f"{ENV}_2"
    with RunLock(training):  # a live process trains it: shown, not refused as a real run would be
        before = sorted(p.relative_to(folder) for p in folder.rglob("*"))
        result = invoke("benchmark", *TINY, "--seeds", "3", "-f", folder, "--dry-run")
        assert sorted(p.relative_to(folder) for p in folder.rglob("*")) == before
    assert result.exit_code == 0, result.output
    out = result.stdout
    # cpesfa_sac: seed 0 resumes, 1 is training, 2 is new; sac: 0 finished, 1 dead, 2 new
    assert out.count("resume at step 120") == 1 and out.count("skip (finished)") == 1
    assert out.count(f"running now (process {os.getpid()} on host") == 1
    assert out.index("resume at step 120") < out.index("skip (finished)")
    assert out.count("start anew (its folder: moved aside first)") == 1
    assert f"Would move an incomplete run without checkpoint aside: {dead} -> {dead}.incomplete-1" in out
    assert "Dry run: nothing was run, moved or written." in result.stdout


def test_a_dry_runs_plan_is_not_run(tmp_path: Path) -> None:
    plan = plan_benchmark(tiny_options(tmp_path / "b"), dry_run=True)
    with pytest.raises(ValueError, match="dry run"):
        run_benchmark(plan)
    assert not (tmp_path / "b").exists()


def test_a_key_one_algorithm_lacks_names_that_algorithm(tmp_path: Path) -> None:
    result = invoke("benchmark", *TINY, "-params", "library_size:3", "-f", tmp_path, "--dry-run")
    assert result.exit_code == 2
    assert (
        "For sac, one of the benchmark's algorithms: Unknown hyperparameter 'library_size'" in result.output
    )


def test_literal_tasks_reach_every_job(tmp_path: Path) -> None:
    """``--w`` (an env without a task table needs it): every job trains the literal tasks."""
    plan = plan_benchmark(tiny_options(tmp_path, tasks=None, w=["1,0,0,0", "0,0,1,0"]), dry_run=True)
    assert plan.n_tasks == 2
    for job in plan.jobs:
        assert job.train.options.w == ["1,0,0,0", "0,0,1,0"] and job.train.options.tasks is None
    result = invoke(
        "benchmark", "--env", "mo-reacher-v5", "--algos", "cpesfa_discrete", "-f", tmp_path, "--dry-run"
    )
    assert result.exit_code == 2 and "give one task with --w" in result.output
    result = invoke(
        "benchmark", "--env", "mo-reacher-v5", "--algos", "cpesfa_discrete", "--w", "1,0,0,0", "-f", tmp_path,
        "--dry-run",
    )  # fmt: skip
    assert result.exit_code == 0, result.output


def test_a_run_another_process_is_training_is_refused_not_moved_aside(tmp_path: Path) -> None:
    """A second benchmark of the same folder while the first trains: the running job's folder has no
    checkpoint yet, like a dead run's, but its lock is held, so the plan stops with the holder named
    and the folder stays where it is."""
    folder = tmp_path / "cpesfa_sac" / f"{ENV}_1"
    folder.mkdir(parents=True)
    (folder / "0.monitor.csv").write_text("a run in progress\n")
    with RunLock(folder):
        with pytest.raises(ConfigError, match=rf"{folder} is in use by process {os.getpid()}"):
            plan_benchmark(tiny_options(tmp_path))
        left = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*"))
        run = f"cpesfa_sac/{ENV}_1"
        assert left == ["cpesfa_sac", run, f"{run}/0.monitor.csv", f"{run}/cpesfa.lock"]


def test_a_failed_job_is_reported_and_the_others_finish(tmp_path: Path) -> None:
    plan = plan_benchmark(tiny_options(tmp_path, seeds=2))
    missing = dataclasses.replace(plan.jobs[0].train, resume=tmp_path / "missing")
    broken = dataclasses.replace(plan.jobs[0], train=missing)
    plan.jobs[0] = broken
    outcomes = {result.seed: result.outcome for result in run_benchmark(plan)}
    assert outcomes == {0: "failed", 1: "finished"}
    assert "is not a run folder" in broken.log_file.read_text()
    assert (plan.jobs[1].run_folder / f"{ENV}.zip").is_file()


def test_an_interrupted_run_resumes_and_a_dead_one_is_moved_aside(tmp_path: Path) -> None:
    plan = plan_benchmark(tiny_options(tmp_path, seeds=2))
    run_benchmark(plan)
    resumable, dead = (job.run_folder for job in plan.jobs)
    (resumable / f"{ENV}.zip").unlink()  # as if stopped after its first task's checkpoint
    checkpoint = latest_checkpoint(resumable)
    assert checkpoint is not None and checkpoint.steps == 120
    for path in (dead / f"{ENV}.zip", *dead.glob("rl_model_*")):
        path.unlink()  # died without any checkpoint
    replan = plan_benchmark(tiny_options(tmp_path, seeds=2))
    assert [job.status for job in replan.jobs] == ["resume", "new"]
    assert replan.jobs[0].train.resume == resumable
    assert replan.moved == [(dead, dead.with_name(f"{dead.name}.incomplete-1"))]
    assert (dead.with_name(f"{dead.name}.incomplete-1") / ENV / "args.yml").is_file()  # nothing deleted


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--algos", ""], "--algos names no algorithm"),
        (["--algos", "sac,sac"], "names an algorithm twice"),
        (["--algos", "nope"], "nope"),
        (["--algos", "sfdqn"], "sfdqn"),
        (["--algos", "sac", "--seeds", "0"], "--seeds must be an integer >= 1"),
        (["--algos", "sac", "--ray-address", "local"], "pip install 'sb3-cpesfa[ray]'"),
    ],
)
def test_bad_input_exits_2_before_any_job(args: list[str], message: str, tmp_path: Path) -> None:
    if "--ray-address" in args and importlib.util.find_spec("ray") is not None:
        pytest.skip("Ray is installed: the missing-Ray message cannot show")
    result = invoke("benchmark", "--env", "reacher", *args, "--steps-per-task", "60", "-f", tmp_path / "b")
    assert result.exit_code == 2, result.output
    assert message in result.stderr
    assert "Traceback" not in result.output
    assert not (tmp_path / "b" / SUMMARY_FILE).exists()


def test_jobs_run_on_a_local_ray_cluster(tmp_path: Path) -> None:
    pytest.importorskip("ray", reason="Ray is the optional extra sb3-cpesfa[ray]")
    plan = plan_benchmark(tiny_options(tmp_path, ray_address="local"))
    (result,) = run_benchmark(plan)
    assert result.outcome == "finished", result.log_file.read_text()
    assert (plan.jobs[0].run_folder / f"{ENV}.zip").is_file()


def test_hyphenated_algorithm_names_are_the_rl_zoo_names(tmp_path: Path) -> None:
    """``cpesfa-sac`` (earlier versions) and ``cpesfa_sac`` are one algorithm, in one folder."""
    from sb3_cpesfa.experiment.benchmark import BenchmarkOptions, plan_benchmark
    from sb3_cpesfa.experiment.errors import ConfigError

    with pytest.raises(ConfigError, match="names an algorithm twice"):
        plan_benchmark(
            BenchmarkOptions(env="reacher", algos=["cpesfa-sac", "cpesfa_sac"], log_folder=tmp_path)
        )
    plan = plan_benchmark(
        BenchmarkOptions(env="reacher", algos=["sac-relabel"], seeds=1, tasks="1", log_folder=tmp_path)
    )
    assert [job.run_folder.parent.name for job in plan.jobs] == ["sac_relabel"]


def test_ctrl_c_starts_no_queued_job(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """An interrupt while jobs run lets the running ones end (they save a checkpoint on the same
    signal) but starts none of those still queued."""
    import sb3_cpesfa.experiment.benchmark as benchmark

    started: list[str] = []

    def fake_run_job(job: object, log_file: str, processes: object = None) -> tuple[int, float]:
        started.append(log_file)
        if len(started) > 1:
            # A real job runs for minutes; one that ended at once would let the worker start a third
            # before the main thread has even seen the first result (this test failed so under load).
            time.sleep(0.5)
        return 130, 0.0

    def interrupt(result: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(benchmark, "run_job", fake_run_job)
    jobs = [
        benchmark.BenchmarkJob("sac", seed, tmp_path / f"run_{seed}", "new", None, tmp_path / f"{seed}.log")  # type: ignore[arg-type]
        for seed in range(5)
    ]
    with pytest.raises(KeyboardInterrupt):
        benchmark._run_local(jobs, 1, interrupt)
    assert 1 <= len(started) <= 2  # the first, and the next if the worker took it before the interrupt


def test_ctrl_c_on_the_benchmark_exits_130_with_the_command_to_resume(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Ctrl-C while the jobs run: one line saying what was kept and the command that resumes, exit 130
    (as ``cpesfa train``), not a traceback or click's ``Aborted!``."""
    import sb3_cpesfa.experiment.benchmark as benchmark

    def interrupted(*args: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(benchmark, "run_benchmark", interrupted)
    result = invoke("benchmark", "--env", "reacher", "--algos", "sac", "--seeds", "1", "-f", tmp_path / "b")
    assert result.exit_code == 130, result.output
    assert "Interrupted: each running job saved a checkpoint" in result.output
    assert "Rerun the same command to resume: cpesfa benchmark --env reacher --algos sac" in result.output
    assert "Traceback" not in result.output and "Aborted" not in result.output


def test_a_stopped_benchmark_keeps_the_summary_of_the_jobs_that_ended(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """benchmark.json is rewritten as each job ends: a benchmark stopped after its first job still
    records that job's outcome and wall time (which a rerun carries over), the rest "pending"; a run
    stopped and resumed counts the time of both parts."""
    import sb3_cpesfa.experiment.benchmark as benchmark
    from sb3_cpesfa.experiment.run_data import read_summary

    calls: list[str] = []

    def fake_run_job(job: object, log_file: str, processes: object = None) -> tuple[int, float]:
        calls.append(log_file)
        if len(calls) > 1:
            time.sleep(0.5)
            return 130, 0.5
        return 0, 5.0

    def stop(result: object) -> None:
        deadline = time.monotonic() + 10
        while len(calls) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)  # Ctrl-C once the second job runs (the third is still queued)
        raise KeyboardInterrupt

    monkeypatch.setattr(benchmark, "run_job", fake_run_job)
    plan = plan_benchmark(tiny_options(tmp_path / "b", seeds=3, jobs=1))
    with pytest.raises(KeyboardInterrupt):
        run_benchmark(plan, stop, ["cpesfa", "benchmark"])
    summary = json.loads((tmp_path / "b" / SUMMARY_FILE).read_text())
    assert summary["complete"] is False
    first, *_, last = summary["jobs"]
    assert (first["outcome"], first["wall_time_s"]) == ("finished", 5.0)
    assert (last["outcome"], last["wall_time_s"]) == ("pending", None)
    record = read_summary(tmp_path / "b")
    assert record is not None and record.run_wall_times_s == {first["run_folder"]: 5.0}
    assert record.stopped_wall_times_s == {summary["jobs"][1]["run_folder"]: 0.5}  # it ran, then stopped
    assert not record.complete

    # The rerun: the first finished, the second resumes from its checkpoint, the third starts anew.
    statuses = ("finished", "resume", "new")
    plan.jobs[:] = [dataclasses.replace(job, status=s) for job, s in zip(plan.jobs, statuses, strict=True)]
    monkeypatch.setattr(benchmark, "run_job", lambda job, log_file, processes=None: (0, 2.0))
    run_benchmark(plan, command=["cpesfa", "benchmark", "-j", "2"])  # resumed by another command
    summary = json.loads((tmp_path / "b" / SUMMARY_FILE).read_text())
    assert summary["complete"] is True
    assert summary["earlier_commands"] == ["cpesfa benchmark"]  # kept: the report names both
    assert [job["outcome"] for job in summary["jobs"]] == ["skipped", "finished", "finished"]
    assert [job["wall_time_s"] for job in summary["jobs"]] == [5.0, 2.5, 2.0]
