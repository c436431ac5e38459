"""``cpesfa report`` and its scores: the metrics on hand-made numbers, the command on tiny real runs."""

from __future__ import annotations

import json
import os
import shlex
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sb3_cpesfa_cli.main import app
from typer.testing import CliRunner, Result

from sb3_cpesfa.experiment import figures
from sb3_cpesfa.experiment.algos import algo_defaults
from sb3_cpesfa.experiment.errors import ConfigError
from sb3_cpesfa.experiment.folders import RunArgs
from sb3_cpesfa.experiment.report import JUMPSTART_FALLBACK_NOTE, METRICS_HEADER, format_statistic
from sb3_cpesfa.experiment.run_data import RunData
from sb3_cpesfa.experiment.run_scores import group_runs, score_run
from sb3_cpesfa.experiment.scores import (
    Statistic,
    auc_scores,
    bootstrap_ci,
    dip_scores,
    end_scores,
    episode_tasks,
    interquartile_mean,
    jumpstart_scores,
    normalised_episode_rewards,
    summarise,
)
from sb3_cpesfa.experiment.throughput import load_throughput

ENV = "cpesfa-Reacher-v0"
TINY = [
    "--env", "reacher", "--tasks", "1-2", "--steps-per-task", "100", "--eval-episodes", "1", "--no-progress",
    "--num-threads", "1", "-params", "learning_starts:50", "batch_size:32",
]  # fmt: skip
TINY_CPESFA = "policy_kwargs:{net_arch:[16],repr_dim:4,encoder_arch:[8]}"
THROUGHPUT = {
    "runs": {"sac": [300.0, 310.0, 305.0], "cpesfa_sac": [150.0, 155.0, 149.0]},
    "median": {"sac": 305.0, "cpesfa_sac": 150.0},
    "ratio": 150.0 / 305.0,
    "threads": 1,
    "steps": 2000,
    "repeats": 3,
    "fused_adam": True,
    "command": "python benchmarks/throughput.py",
}

runner = CliRunner()


def invoke(*args: str | os.PathLike[str]) -> Result:
    return runner.invoke(app, [os.fspath(arg) for arg in args], env={"COLUMNS": "200"})


def assert_bad_input(result: Result, message: str) -> None:
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    errors = [line for line in result.stderr.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1 and message in errors[0], result.stderr


# ------------------------------------------------------------------------------------------ metrics


def test_end_score_is_the_task_end_evaluation() -> None:
    steps = np.array([50, 100, 150, 200])
    tasks = np.array([0, 0, 1, 1])  # the evaluation at step 100 is task 0's end, made before the switch
    np.testing.assert_array_equal(end_scores(steps, np.array([0.1, 0.2, 0.3, 0.4]), tasks, 2), [0.2, 0.4])
    order = np.array([1, 0, 3, 2])  # by step, not by position in the file
    np.testing.assert_array_equal(
        end_scores(steps[order], np.array([0.2, 0.1, 0.4, 0.3]), tasks, 2), [0.2, 0.4]
    )
    with pytest.raises(ValueError, match="task 3 of the schedule has no evaluation"):
        end_scores(steps, np.zeros(4), tasks, 3)


def test_auc_is_each_tasks_mean_evaluation_score() -> None:
    tasks = np.array([0, 0, 0, 1, 1])
    np.testing.assert_allclose(auc_scores(np.array([0.0, 0.3, 0.6, 0.5, 1.0]), tasks, 2), [0.3, 0.75])
    with pytest.raises(ValueError, match="task 3 of the schedule has no evaluation"):
        auc_scores(np.zeros(5), tasks, 3)


def test_dip_is_the_largest_fall_below_a_tasks_first_evaluation() -> None:
    steps = np.array([10, 20, 30, 40, 50, 60, 70])
    tasks = np.array([0, 0, 0, 1, 1, 1, 2])
    scores = np.array([0.5, 0.9, 0.2, 0.8, 0.9, 0.95, 0.4])  # task 1 never falls; task 2 has one
    np.testing.assert_allclose(dip_scores(steps, scores, tasks, 3), [0.3, 0.0, 0.0])
    order = np.array([2, 0, 1, 5, 3, 4, 6])  # by step, not by position in the file
    np.testing.assert_allclose(dip_scores(steps[order], scores[order], tasks[order], 3), [0.3, 0.0, 0.0])
    with pytest.raises(ValueError, match="task 4 of the schedule has no evaluation"):
        dip_scores(steps, scores, tasks, 4)


def test_jumpstart_averages_the_first_tenth_of_each_later_task() -> None:
    steps = np.arange(5, 301, 5)  # S = 100, an evaluation every 5 steps
    tasks = np.minimum((steps - 1) // 100, 2)
    scores = steps / 1000.0
    values, fallback = jumpstart_scores(steps, scores, tasks, 100, 3)
    np.testing.assert_allclose(values, [np.mean([0.105, 0.110]), np.mean([0.205, 0.210])])
    assert not fallback


def test_jumpstart_falls_back_to_the_first_evaluation_after_the_switch() -> None:
    steps = np.array([50, 100, 150, 200])  # eval_freq 50 > 10% of S = 100
    tasks = np.array([0, 0, 1, 1])
    values, fallback = jumpstart_scores(steps, np.array([0.1, 0.2, 0.3, 0.4]), tasks, 100, 2)
    np.testing.assert_array_equal(values, [0.3])
    assert fallback
    single, fallback = jumpstart_scores(steps[:2], np.array([0.1, 0.2]), tasks[:2], 100, 1)
    assert single.shape == (0,) and not fallback


def test_cumulative_average_normalises_each_episode_by_its_task_bound() -> None:
    lengths = np.array([60, 60, 80, 50])  # ends at 60, 120, 200, 250 with S = 100 and 2 tasks
    np.testing.assert_array_equal(episode_tasks(lengths, 100, 2), [0, 1, 1, 1])  # past the end: last task
    scores = normalised_episode_rewards(lengths, np.array([10.0, 10.0, 5.0, 20.0]), [50.0, 25.0], 100)
    np.testing.assert_allclose(scores, [0.2, 0.4, 0.2, 0.8])


def _run(eval_means: list[float], rewards: list[float], seed: int, algo: str = "sac") -> RunData:
    args = RunArgs(
        Path(f"r{seed}/{ENV}/args.yml"), algo, "cpesfa/Reacher-v0", (1, 2), ((1.0,), (0.0,)), 100, seed
    )
    return RunData(
        args,
        eval_steps=np.array([10, 50, 100, 110, 150, 200]),
        eval_means=np.array(eval_means),
        eval_tasks=np.array([0, 0, 0, 1, 1, 1]),
        episode_lengths=np.array([50, 50, 50, 50]),
        episode_rewards=np.array(rewards),
    )


def test_score_run_combines_the_three_metrics() -> None:
    run = score_run(_run([1, 2, 4, 5, 6, 8], [2, 4, 1, 3], seed=0), bounds=[10.0, 5.0])
    np.testing.assert_allclose(run.end_scores, [0.4, 1.6])
    np.testing.assert_allclose(run.jumpstart, [1.0])  # the evaluation at 110 = 100 + 10% of 100
    assert not run.jumpstart_fallback
    assert run.cumulative_average == pytest.approx(np.mean([0.2, 0.4, 0.2, 0.6]))


def test_iqm_and_bootstrap_ci() -> None:
    assert interquartile_mean(np.arange(8.0)) == pytest.approx(3.5)  # mean of 2, 3, 4, 5
    assert interquartile_mean(np.array([[0.0, 100.0], [1.0, 2.0]])) == pytest.approx(1.5)  # outliers cut
    matrix = np.array([[0.0, 1.0], [2.0, 3.0], [4.0, 5.0], [6.0, 7.0]])
    stat = summarise(matrix)
    assert stat.mean == pytest.approx(3.5) and stat.iqm == pytest.approx(3.5) and stat.runs == 4
    assert stat.ci is not None and 0.5 <= stat.ci[0] < 3.5 < stat.ci[1] <= 6.5
    assert summarise(matrix) == stat  # a fixed seed: the same interval every time
    assert bootstrap_ci(np.array([0.7])) is None
    single = summarise(np.array([[0.25, 0.75]]))
    assert single.ci is None and format_statistic(single) == "0.500 [n/a]"
    assert format_statistic(summarise(np.zeros((3, 0)))) == "—"  # no jumpstart of a single task
    assert format_statistic(Statistic(0.5, (0.25, 0.75), 0.5, 2)) == "0.500 [0.250, 0.750]"
    assert summarise(np.array([[1.0], [np.nan]])).runs == 1  # a run without episodes is left out


def test_groups_by_schedule_get_their_own_names() -> None:
    a = score_run(_run([1, 2, 4, 5, 6, 8], [2, 4, 1, 3], seed=0), [10.0, 5.0])
    data = _run([1, 2, 4, 5, 6, 8], [2, 4, 1, 3], seed=1)
    other = replace(data, args=replace(data.args, steps_per_task=200))
    b = score_run(other, [10.0, 5.0])
    groups = group_runs([a, b, a])
    assert [g.name for g in groups] == [f"{ENV}_tasks-1-2_100-steps", f"{ENV}_tasks-1-2_200-steps"]
    assert [len(g.algos[0].runs) for g in groups] == [2, 1]


def test_runs_with_other_overrides_are_their_own_rows() -> None:
    """Runs of one algorithm with other -params are reported apart, labelled by their overrides."""
    plain = _run([1, 2, 4, 5, 6, 8], [2, 4, 1, 3], seed=0)
    tuned = replace(plain, args=replace(plain.args, hyperparams=("n_steps:10", "gamma:0.9")))
    assert tuned.label == "sac" and tuned.label_for(with_overrides=True) == "sac [n_steps:10 gamma:0.9]"
    gpi = replace(tuned, eval_means_gpi=tuned.eval_means).gpi_view()
    assert gpi is not None and gpi.label_for(with_overrides=True) == "sac [n_steps:10 gamma:0.9] (GPI)"
    (group,) = group_runs([score_run(run, [10.0, 5.0]) for run in (plain, tuned, plain)])
    assert [(a.algo, len(a.runs)) for a in group.algos] == [("sac", 2), ("sac [n_steps:10 gamma:0.9]", 1)]
    (same,) = group_runs([score_run(run, [10.0, 5.0]) for run in (tuned, tuned)])
    assert [(a.algo, len(a.runs)) for a in same.algos] == [("sac", 2)]  # one setting: the plain name


def test_rows_follow_the_settings_a_run_trained_with_not_how_they_were_spelt() -> None:
    """With config.yml known: a run made before a default changed is its own row even without
    -params, a run whose -params repeat its algorithm's value is not, and neither evaluation settings
    nor how the schedule is stated (rl-zoo3's n_timesteps) split a row."""
    plain = _run([1, 2, 4, 5, 6, 8], [2, 4, 1, 3], seed=0)
    before = replace(plain, config={"target_entropy": "auto", "gamma": 0.99, "eval_freq": 10})
    after = replace(plain, config={"target_entropy": 0, "gamma": 0.99, "eval_freq": 50})
    spelt = replace(
        before,
        args=replace(plain.args, hyperparams=("target_entropy:auto",)),
        config={"gamma": 0.99, "n_timesteps": 200},
    )
    (group,) = group_runs([score_run(run, [10.0, 5.0]) for run in (before, after, spelt)], algo_defaults)
    assert [(a.algo, len(a.runs)) for a in group.algos] == [
        ("sac [target_entropy:auto]", 2),  # SB3's SAC's own default is "auto": spelt out or left out
        ("sac [target_entropy:0]", 1),
    ]
    (same,) = group_runs([score_run(run, [10.0, 5.0]) for run in (before, spelt)], algo_defaults)
    assert [(a.algo, len(a.runs)) for a in same.algos] == [("sac", 2)]


def test_rows_compare_setting_values_not_their_yaml_spelling() -> None:
    """0 and 0.0 are one value (as resuming and the benchmark's plan compare them), so they are one row;
    a value that differs still splits it, and a bool is not the number 1."""
    plain = _run([1, 2, 4, 5, 6, 8], [2, 4, 1, 3], seed=0)
    integer = replace(plain, config={"target_entropy": 0, "net_arch": [64, 64], "use_sde": True})
    real = replace(plain, config={"target_entropy": 0.0, "net_arch": [64.0, 64], "use_sde": True})
    (group,) = group_runs([score_run(run, [10.0, 5.0]) for run in (integer, real)], algo_defaults)
    assert [(a.algo, len(a.runs)) for a in group.algos] == [("sac", 2)]
    other = replace(plain, config={"target_entropy": 0.5, "net_arch": [64, 64], "use_sde": 1})
    (group,) = group_runs([score_run(run, [10.0, 5.0]) for run in (integer, other)], algo_defaults)
    assert [a.algo for a in group.algos] == [
        "sac [target_entropy:0 use_sde:true]",
        "sac [target_entropy:0.5 use_sde:1]",
    ]


def test_both_cumulative_figures_draw_with_the_one_curve_function(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``cpesfa plot`` (raw returns, ± std) and the report (normalised, min-max): one running mean."""
    calls: list[tuple[dict[str, list[tuple[np.ndarray, np.ndarray]]], int, str]] = []
    draw = figures.cumulative_curves

    def spy(ax: Any, episodes: Any, total: int, colors: Any, spread: str) -> None:
        calls.append((episodes, total, spread))
        draw(ax, episodes, total, colors, spread)

    monkeypatch.setattr(figures, "cumulative_curves", spy)
    data = [_run([1, 2, 4, 5, 6, 8], [2, 4, 1, 3], seed=k) for k in (0, 1)]
    (group,) = group_runs([score_run(run, [10.0, 5.0]) for run in data])
    figures.cumulative_figure(group, tmp_path / "cumulative.png")
    reacher = ((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0))  # the plot draws the env's bounds of the tasks
    figures.plot_figure([replace(run, args=replace(run.args, task_weights=reacher)) for run in data])
    (report_episodes, total, spread), (plot_episodes, plot_total, plot_spread) = calls
    assert (total, spread, plot_total, plot_spread) == (200, "minmax", 200, "std")
    np.testing.assert_allclose(report_episodes["sac"][0][1], [0.2, 0.4, 0.2, 0.6])  # normalised
    np.testing.assert_allclose(plot_episodes["sac"][0][1], [2, 4, 1, 3])  # raw returns


def test_throughput_file_is_checked(tmp_path: Path) -> None:
    good = tmp_path / "good.json"
    good.write_text(json.dumps(THROUGHPUT))
    assert load_throughput(good).median == THROUGHPUT["median"]
    assert load_throughput(good).device == "cpu"  # a file from before the device was recorded
    good.write_text(json.dumps({**THROUGHPUT, "device": "cuda (NVIDIA H100 80GB HBM3)"}))
    assert load_throughput(good).device == "cuda (NVIDIA H100 80GB HBM3)"
    bad = tmp_path / "bad.json"
    bad.write_text(
        json.dumps({key: value for key, value in THROUGHPUT.items() if key not in ("ratio", "steps")})
    )
    with pytest.raises(ConfigError, match="it lacks ratio, steps"):
        load_throughput(bad)
    bad.write_text(json.dumps({**THROUGHPUT, "threads": "one"}))
    with pytest.raises(ConfigError, match="'threads' must be an integer"):
        load_throughput(bad)
    bad.write_text(json.dumps({**THROUGHPUT, "median": {"sac": 1.0}}))
    with pytest.raises(ConfigError, match="'median' must give one number for each algorithm"):
        load_throughput(bad)
    bad.write_text(json.dumps({**THROUGHPUT, "device": 0}))
    with pytest.raises(ConfigError, match="'device' must be a string"):
        load_throughput(bad)
    bad.write_text("{")
    with pytest.raises(ConfigError, match="not valid JSON"):
        load_throughput(bad)
    with pytest.raises(ConfigError, match="Throughput file not found"):
        load_throughput(tmp_path / "missing.json")


# ------------------------------------------------------------------------------------------ command


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("logs")
    for algo, seed, eval_freq, nets in [
        ("cpesfa_sac", "0", "10", TINY_CPESFA),
        ("cpesfa_sac", "1", "50", TINY_CPESFA),  # no evaluation in the first 10%: the fallback
        ("sac", "0", "10", "policy_kwargs:{net_arch:[16]}"),
    ]:
        result = invoke(
            "train", "--algo", algo, "--seed", seed, "--eval-freq", eval_freq, *TINY, nets, "-f", folder
        )
        assert result.exit_code == 0, result.output
    unfinished = folder / "sac" / f"{ENV}_2"
    shutil.copytree(folder / "sac" / f"{ENV}_1", unfinished)
    (unfinished / f"{ENV}.zip").unlink()
    return folder


def test_report_writes_markdown_json_and_figures(logs: Path, tmp_path: Path) -> None:
    out = tmp_path / "results"
    out.mkdir()
    (out / "keep.txt").write_text("other file")
    throughput = tmp_path / "throughput.json"
    throughput.write_text(json.dumps(THROUGHPUT))
    result = invoke("report", logs, "-o", out, "--throughput", throughput)
    assert result.exit_code == 0, result.output
    assert "cpesfa_sac" in result.stdout and "Wrote:" in result.stdout
    assert f"Warning: skipped {logs / 'sac' / f'{ENV}_2'}: unfinished" in result.stderr
    text = (out / "report.md").read_text()
    assert "| " + " | ".join(METRICS_HEADER) + " |" in text
    assert "| cpesfa_sac | 2 |" in text and "| sac | 1 |" in text and "[n/a]" in text
    assert "| algorithm | task 1 | task 2 |" in text and JUMPSTART_FALLBACK_NOTE in text
    assert "## Throughput" in text and "python benchmarks/throughput.py" in text
    assert "## Skipped runs" in text and f"{ENV}_2" in text
    for name in (f"{ENV}_scores.png", f"{ENV}_cumulative.png", "throughput.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"({name})" in text
    assert (out / "keep.txt").read_text() == "other file"
    summary = json.loads((out / "summary.json").read_text())
    made = summary["provenance"]
    assert made["recorded"] == "at measurement" and made["cpu"] and made["versions"]["torch"]
    *trained, reported = made["command"].split("\n")
    assert reported == shlex.join(
        ["cpesfa", "report", str(logs), "-o", str(out), "--throughput", str(throughput)]
    )
    # plain train runs: the code and commands are those each run recorded when it started
    runs = sorted(logs.glob(f"*/{ENV}_*/{ENV}/provenance.json"))
    unfinished = logs / "sac" / f"{ENV}_2"
    started = [json.loads(path.read_text())["provenance"] for path in runs if unfinished not in path.parents]
    assert sorted(trained) == sorted(block["command"] for block in started) and len(trained) == 3
    assert made["commit"] == started[0]["commit"]
    (group,) = summary["groups"]
    assert group["env_id"] == "cpesfa/Reacher-v0" and group["upper_bounds"] == [50.0, 50.0]
    cpesfa = group["algorithms"]["cpesfa_sac"]
    assert (
        cpesfa["runs"] == 2 and cpesfa["seeds"] == [0, 1] and cpesfa["jumpstart"]["first_evaluation_fallback"]
    )
    low, high = cpesfa["end_score"]["ci"]
    assert low <= cpesfa["end_score"]["mean"] <= high
    assert group["algorithms"]["sac"]["end_score"]["ci"] is None
    assert len(cpesfa["dip_per_task"]) == 2 and 0 <= cpesfa["largest_dip"]["mean"] <= 1
    assert "largest dip per run" in text and "largest after a switch" in text
    # two tasks: a run's largest dip after the switch is its task 2's dip, so the means agree exactly
    assert cpesfa["largest_dip_after_a_switch"]["mean"] == pytest.approx(cpesfa["dip_per_task"][1])
    assert summary["throughput"]["ratio"] == pytest.approx(THROUGHPUT["ratio"])
    assert [run["reason"] for run in summary["skipped"]] == [f"unfinished (no final model {ENV}.zip)"]


def test_a_report_of_other_runs_is_not_written_over(logs: Path, tmp_path: Path) -> None:
    out, grows = tmp_path / "results", tmp_path / "grows"
    throughput = tmp_path / "throughput.json"
    throughput.write_text(json.dumps(THROUGHPUT))
    assert invoke("report", logs, "-o", out, "--throughput", throughput).exit_code == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    fewer = invoke("report", logs / "cpesfa_sac", "-o", out, "--throughput", throughput)
    assert_bad_input(fewer, "holds the report of other runs: 1 of its run folders is not in this report")
    assert "--force" in fewer.stderr and "-o" in fewer.stderr
    assert_bad_input(invoke("report", logs, "-o", out), "holds a report with a throughput section")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # nothing written
    # the same runs again, or more of them (a benchmark that goes on), replace the report
    assert invoke("report", logs, "-o", out, "--throughput", throughput).exit_code == 0
    assert invoke("report", logs / "cpesfa_sac", "-o", grows).exit_code == 0
    assert invoke("report", logs, "-o", grows).exit_code == 0
    assert json.loads((grows / "summary.json").read_text())["groups"][0]["algorithms"].keys() == {
        "cpesfa_sac",
        "sac",
    }
    forced = invoke("report", logs / "cpesfa_sac", "-o", out, "--force")
    assert forced.exit_code == 0, forced.output
    assert "sac" not in json.loads((out / "summary.json").read_text())["groups"][0]["algorithms"]
    (out / "summary.json").write_text("{not json")
    assert_bad_input(invoke("report", logs, "-o", out), "summary.json is missing or unreadable")


def test_bad_report_input_exits_2(logs: Path, tmp_path: Path) -> None:
    out = tmp_path / "results"
    assert_bad_input(invoke("report", tmp_path / "missing", "-o", out), "Run folder not found")
    (tmp_path / "empty").mkdir()
    assert_bad_input(invoke("report", tmp_path / "empty", "-o", out), "not a run folder")
    assert_bad_input(invoke("report", logs / "sac" / f"{ENV}_2", "-o", out), "No finished run to report")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"runs": {}}))
    assert_bad_input(invoke("report", logs, "-o", out, "--throughput", bad), "it lacks median, ratio")
    corrupt = tmp_path / "corrupt"
    shutil.copytree(logs / "sac" / f"{ENV}_1", corrupt)
    (corrupt / "evaluations.npz").write_text("not an npz")
    assert_bad_input(invoke("report", corrupt, "-o", out), "evaluations.npz is corrupt")
    assert not out.exists()


def test_a_group_of_literal_tasks_is_titled_by_their_weights() -> None:
    from sb3_cpesfa.experiment.run_scores import GroupResult

    group = GroupResult(
        "cpesfa/Reacher-v0",
        (None, 2),
        ((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0)),
        200,
        (50.0, 50.0),
        [],
        "x",
    )
    assert group.title == "cpesfa/Reacher-v0 — tasks w = [1, 0, 0, 0], 2, 200 steps per task"
