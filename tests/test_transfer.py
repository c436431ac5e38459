"""``cpesfa transfer``: zero-shot and few-shot transfer to weights never trained, through the real entry
point on a tiny budget, and its inputs' checks."""

from __future__ import annotations

import json
import os
import shlex
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sb3_cpesfa_cli.main import app
from sb3_cpesfa_cli.transfer import COLUMNS
from typer.testing import CliRunner, Result

from sb3_cpesfa.experiment.checkpoints import tasks_trained
from sb3_cpesfa.experiment.env_specs import resolve_env, upper_bound
from sb3_cpesfa.experiment.errors import ConfigError
from sb3_cpesfa.experiment.transfer import (
    MEASURES,
    draw_weights,
    evaluation_weights,
    few_shot_eval_freq,
    gpi_algo_names,
    weight_space,
)

TINY_NETS = "policy_kwargs:{net_arch:[16],repr_dim:4,encoder_arch:[8]}"
#: Two Reacher tasks of 100 steps, one evaluation episode: seconds.
TINY = [
    "--env", "reacher", "--tasks", "1-2", "--steps-per-task", "100", "--eval-episodes", "1", "--seed", "0",
    "--no-progress", "-params", TINY_NETS, "learning_starts:50", "batch_size:32",
]  # fmt: skip
UNSEEN = "0.25,0.25,0.25,0.25"

runner = CliRunner()


def invoke(*args: str | os.PathLike[str]) -> Result:
    return runner.invoke(app, [os.fspath(arg) for arg in args], env={"COLUMNS": "240"})


def assert_bad_input(result: Result, message: str) -> None:
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    assert message in result.stderr, result.stderr


@pytest.fixture(scope="module")
def few_shot_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """cpesfa_sac trained on tasks 1-2, evaluated on a given weight and two random ones, with 40
    few-shot steps evaluated every 20."""
    out = tmp_path_factory.mktemp("transfer") / "out"
    result = invoke(
        "transfer", "--algo", "cpesfa_sac", *TINY, "--w", UNSEEN, "--random-w", "2", "--w-seed", "7",
        "--few-shot-steps", "40", "--few-shot-eval-freq", "20", "-o", out,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "mean [CI]" in result.stdout and f"Wrote: {out / 'transfer.json'}" in result.stdout
    return out


def _record(out: Path) -> dict[str, Any]:
    return json.loads((out / "transfer.json").read_text())


def test_transfer_records_how_it_was_made(few_shot_out: Path) -> None:
    record = _record(few_shot_out)
    assert record["command"][:2] == ["cpesfa", "transfer"] and "--random-w" in record["command"]
    made = record["provenance"]
    assert made["recorded"] == "at measurement" and made["command"] == shlex.join(record["command"])
    assert "commit" in made and made["versions"]["sb3-cpesfa"] is not None and made["cpu"]
    assert record["algo"] == "cpesfa_sac" and record["env"] == "cpesfa/Reacher-v0"
    assert record["acting"] == "library"
    assert record["seed"] == 0 and record["w_seed"] == 7 and record["eval_episodes"] == 1
    assert record["weight_space"] == {"low": [-0.25] * 4, "high": [1.0] * 4}
    trained = record["trained"]
    assert trained["task_ids"] == [1, 2] and trained["steps_per_task"] == 100 and trained["seed"] == 0
    assert trained["task_weights"] == [[1, 0, 0, 0], [0, 1, 0, 0]]
    assert trained["replay_buffer"].endswith("rl_model_replay_buffer_200_steps.pkl")
    assert Path(trained["replay_buffer"]).is_file()
    assert record["few_shot_steps"] == 40 and record["few_shot_eval_freq"] == 20
    assert list(record["measures"]) == ["zero_shot", "actor_zero_shot", "jumpstart", "auc", "final"]
    assert (few_shot_out / "transfer.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (few_shot_out / "run" / "cpesfa-Reacher-v0.zip").is_file()


def test_transfer_scores_are_normalised_returns_and_their_summary(few_shot_out: Path) -> None:
    record = _record(few_shot_out)
    weights = record["weights"]
    assert [row["source"] for row in weights] == ["w", "random", "random"]
    assert weights[0]["w"] == [0.25] * 4
    env = resolve_env("reacher").make()
    for row in weights:
        bound = upper_bound(env, np.array(row["w"]))
        zero = row["zero_shot"]
        assert row["upper_bound"] == pytest.approx(bound)
        nearest = min(np.linalg.norm(np.subtract(row["w"], t)) for t in ([1, 0, 0, 0], [0, 1, 0, 0]))
        assert row["distance_to_trained"] == pytest.approx(nearest)
        assert row["scores"]["zero_shot"] == pytest.approx(np.mean(zero["returns"]) / bound)
        assert row["scores"]["actor_zero_shot"] == pytest.approx(row["actor_zero_shot"]["score"])
        few = row["few_shot"]
        assert few["timesteps"] == [20, 40]
        assert few["scores"] == pytest.approx([m / bound for m in few["mean_returns"]])
        assert few["jumpstart"] == few["scores"][0] and few["final"] == few["scores"][-1]
        assert few["auc"] == pytest.approx(np.mean(few["scores"]))
        assert row["scores"]["jumpstart"] == few["jumpstart"]
    env.close()
    for measure, summary in record["summary"].items():
        scores = [row["scores"][measure] for row in weights]
        assert summary["mean"] == pytest.approx(np.mean(scores)) and summary["n"] == 3
        assert summary["worst"] == pytest.approx(min(scores))
        low, high = summary["ci"]
        assert min(scores) - 1e-12 <= low <= summary["mean"] <= high <= max(scores) + 1e-12


def test_random_weights_come_again_with_their_seed(few_shot_out: Path) -> None:
    env = resolve_env("reacher")
    trained = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
    again = evaluation_weights(env, trained, [UNSEEN], random_w=2, w_seed=7)
    drawn = [row["w"] for row in _record(few_shot_out)["weights"]]
    assert again.weights.tolist() == drawn and again.w_seed == 7
    other = evaluation_weights(env, trained, random_w=2, w_seed=8)
    assert other.weights.tolist() != drawn[1:]
    low, high = weight_space(env)
    assert np.all(other.weights >= low) and np.all(other.weights <= high)
    assert np.array_equal(np.round(other.weights, 3), other.weights)
    unseeded = evaluation_weights(env, trained, random_w=1)
    assert unseeded.w_seed is not None  # drawn, and recorded
    assert evaluation_weights(env, trained, random_w=1, w_seed=unseeded.w_seed).weights.tolist() == (
        unseeded.weights.tolist()
    )


def test_draws_without_a_positive_bound_are_drawn_again() -> None:
    space = (np.array([-1.0, -1.0]), np.array([1.0, 1.0]))
    drawn = draw_weights(space, 20, 0, lambda w: float(w[0]), exclude=np.zeros((0, 2)))
    assert drawn.shape == (20, 2) and np.all(drawn[:, 0] > 0)
    with pytest.raises(ConfigError, match="positive upper bound"):
        draw_weights(space, 1, 0, lambda w: -1.0, exclude=np.zeros((0, 2)))


def test_transfer_from_a_run_evaluates_the_table_tasks_not_trained(
    few_shot_out: Path, tmp_path: Path
) -> None:
    out = tmp_path / "from"
    result = invoke(
        "transfer", "--from", few_shot_out / "run", "--eval-episodes", "1", "--no-progress", "-o", out
    )
    assert result.exit_code == 0, result.output
    record = _record(out)
    assert [row["source"] for row in record["weights"]] == [f"task {k}" for k in range(3, 10)]
    assert record["seed"] == 0 and record["few_shot_steps"] == 0 and record["w_seed"] is None
    assert all(row["few_shot"] is None for row in record["weights"])
    assert list(record["measures"]) == ["zero_shot", "actor_zero_shot"]
    assert not (out / "run").exists()


def test_from_a_task_end_model_counts_only_the_tasks_it_trained_on(
    few_shot_out: Path, tmp_path: Path
) -> None:
    out = tmp_path / "task1"
    model = few_shot_out / "run" / "task_1_cpesfa-Reacher-v0.zip"
    result = invoke("transfer", "--from", model, "--eval-episodes", "1", "--no-progress", "-o", out)
    assert result.exit_code == 0, result.output
    record = _record(out)
    assert record["trained"]["task_ids"] == [1] and record["trained"]["model"] == str(model)
    assert [row["source"] for row in record["weights"]] == [f"task {k}" for k in range(2, 10)]
    assert record["weights"][0]["distance_to_trained"] == pytest.approx(np.sqrt(2.0))


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("task_2_E.zip", 2),
        ("task_9_E.zip", 3),
        ("rl_model_100_steps.zip", 1),
        ("rl_model_101_steps.zip", 2),
        ("rl_model_300_steps.zip", 3),
        ("E.zip", 3),
        ("task_2_Other.zip", 3),
    ],
)
def test_tasks_trained_by_a_model_of_a_run(name: str, expected: int) -> None:
    assert tasks_trained(Path("run") / name, "E", steps_per_task=100, n_tasks=3) == expected


def test_switching_is_measured_beside_gpi(few_shot_out: Path, tmp_path: Path) -> None:
    out = tmp_path / "switching"
    result = invoke(
        "transfer", "--from", few_shot_out / "run", "--w", UNSEEN, "--eval-episodes", "2", "--switching",
        "--no-progress", "-o", out,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "zero-shot switching" in result.stdout
    record = _record(out)
    assert list(record["measures"]) == ["zero_shot", "switching_zero_shot", "actor_zero_shot"]
    row = record["weights"][0]
    switching = row["switching_zero_shot"]
    score = np.mean(switching["returns"]) / row["upper_bound"]
    assert row["scores"]["switching_zero_shot"] == pytest.approx(score)
    assert len(switching["returns"]) == len(switching["value_estimates"]) == 2
    assert record["summary"]["switching_zero_shot"]["n"] == 1
    assert record["switching_share"] == 1.0


def test_a_share_between_gpi_and_switching_is_measured_and_named(few_shot_out: Path, tmp_path: Path) -> None:
    out = tmp_path / "share"
    result = invoke(
        "transfer", "--from", few_shot_out / "run", "--w", UNSEEN, "--eval-episodes", "2",
        "--switching-share", "0.5", "--no-progress", "-o", out,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "zero-shot share 0.5" in result.stdout
    record = _record(out)
    assert record["switching_share"] == 0.5
    assert record["measures"]["switching_zero_shot"] == "zero-shot, GPI and policy switching at share 0.5"
    evaluation = record["weights"][0]["switching_zero_shot"]
    assert len(evaluation["returns"]) == 2 and all(np.isfinite(evaluation["value_estimates"]))


@pytest.mark.parametrize(
    ("share", "message"),
    [("1.5", "switching must be a number in [0, 1]"), ("-0.1", "switching must be a number in [0, 1]"),
     ("0", "is GPI, which transfer measures anyway")],
)  # fmt: skip
def test_a_share_outside_zero_to_one_is_refused(
    few_shot_out: Path, tmp_path: Path, share: str, message: str
) -> None:
    out = tmp_path / "share"
    result = invoke("transfer", "--from", few_shot_out / "run", "--switching-share", share, "-o", out)
    assert_bad_input(result, message)
    assert not out.exists()


def test_switching_needs_a_policy_library(tmp_path: Path) -> None:
    out = tmp_path / "out"
    result = invoke(
        "transfer", "--algo", "sfdqn", "--env", "reacher-discrete", "--tasks", "1-2", "--switching", "-o", out
    )
    assert_bad_input(result, "--switching acts over a policy library; sfdqn has none")
    assert not out.exists()


def test_sfdqn_transfers_by_gpi_over_its_heads(tmp_path: Path) -> None:
    out = tmp_path / "sfdqn"
    result = invoke(
        "transfer", "--algo", "sfdqn", "--env", "reacher-discrete", "--tasks", "1-2",
        "--steps-per-task", "100", "--eval-episodes", "1", "--seed", "1", "--no-progress",
        "-params", "policy_kwargs:{net_arch:[16]}", "learning_starts:50", "batch_size:32",
        "--w", UNSEEN, "--few-shot-steps", "20", "-o", out,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    record = _record(out)
    assert record["acting"] == "heads" and record["few_shot_eval_freq"] == 2
    assert list(record["measures"]) == ["zero_shot", "jumpstart", "auc", "final"]
    assert record["weights"][0]["few_shot"]["timesteps"] == list(range(2, 21, 2))


@pytest.mark.parametrize(
    ("w", "message"),
    [
        ("1,0,0", "--w must be 4 finite numbers"),
        ("1,0,0,0,0", "--w must be 4 finite numbers"),
        ("a,b,c,d", "--w must be 4 comma-separated numbers"),
        ("1,nan,0,0", "--w must be 4 finite numbers"),
    ],
)
def test_bad_weights_are_refused_before_anything_is_trained(w: str, message: str, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert_bad_input(invoke("transfer", *TINY, "--w", w, "-o", out), message)
    assert not out.exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--algo", "sf_sac"], "--algo sf_sac does not act by GPI"),
        (["--algo", "sac"], "transfer needs one of cpesfa_sac, sf_sac_gpi, cpesfa_discrete, sfdqn"),
        (["--random-w", "-1"], "--random-w must be an integer >= 0"),
        (["--w-seed", "3"], "--w-seed seeds the draws of --random-w"),
        (["--random-w", "2", "--w-seed", "-3"], "The seed must be an integer >= 0"),
        (["--few-shot-steps", "-5"], "--few-shot-steps must be an integer >= 0"),
        (["--few-shot-steps", "25"], "--few-shot-steps 25 is not a multiple of 10"),
        (["--few-shot-steps", "30", "--few-shot-eval-freq", "7"], "must divide --few-shot-steps 30"),
        (["--few-shot-eval-freq", "10"], "--few-shot-eval-freq needs --few-shot-steps > 0"),
        (["--tasks", "1-9"], "Every task of the env's table was trained"),
    ],
)
def test_bad_transfer_options_are_refused(args: list[str], message: str, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert_bad_input(invoke("transfer", *TINY, *args, "-o", out), message)
    assert not out.exists()


def test_gpi_algorithms_are_those_that_act_by_gpi() -> None:
    assert gpi_algo_names() == ["cpesfa_sac", "sf_sac_gpi", "cpesfa_discrete", "sfdqn"]
    assert few_shot_eval_freq(1000, None) == 100
    assert set(COLUMNS) == set(MEASURES)  # the CLI's table heads every measure


def test_gpi_pd_without_morl_baselines_names_the_extra(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from sb3_cpesfa.experiment import gpi_pd

    monkeypatch.setattr(gpi_pd, "morl_baselines_available", lambda: False)
    out = tmp_path / "out"
    result = invoke("transfer", *TINY, "--gpi-pd", "-o", out)
    assert_bad_input(result, "--gpi-pd needs morl-baselines, which is not installed here")
    assert "pip install 'sb3-cpesfa[morl]'" in result.stderr
    assert not out.exists()


def test_gpi_pd_needs_continuous_actions(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from sb3_cpesfa.experiment import gpi_pd

    monkeypatch.setattr(gpi_pd, "morl_baselines_available", lambda: True)
    out = tmp_path / "out"
    result = invoke(
        "transfer", *TINY[:1], "reacher-discrete", *TINY[2:], "--algo", "sfdqn", "--gpi-pd", "-o", out
    )
    assert_bad_input(result, "and cpesfa/ReacherDiscrete-v0 has Discrete actions")


def test_from_refuses_training_options_and_a_full_output(few_shot_out: Path, tmp_path: Path) -> None:
    result = invoke("transfer", "--from", few_shot_out / "run", "--tasks", "1-3", "-o", tmp_path / "a")
    assert_bad_input(
        result, "--from transfers from a trained run, which fixes what was trained: drop --tasks"
    )
    before = sorted(p.name for p in few_shot_out.iterdir())
    result = invoke("transfer", "--from", few_shot_out / "run", "-o", few_shot_out)
    assert_bad_input(result, f"-o {few_shot_out} is not empty")
    assert sorted(p.name for p in few_shot_out.iterdir()) == before
    assert_bad_input(
        invoke("transfer", "--from", tmp_path / "nothing", "-o", tmp_path / "b"), "no such run folder"
    )


def test_gpi_pd_runs_beside_when_installed(tmp_path: Path) -> None:
    pytest.importorskip("morl_baselines")
    out = tmp_path / "peer"
    few = ["--few-shot-steps", "20", "--few-shot-eval-freq", "10"]
    result = invoke("transfer", *TINY, "--w", UNSEEN, "--gpi-pd", "--switching", *few, "-o", out)
    assert result.exit_code == 0, result.output
    record = _record(out)
    row = record["weights"][0]
    assert len(row["gpi_pd_zero_shot_returns"]) == 1 and record["gpi_pd_seed"] == 0
    assert "dyna=False" in record["gpi_pd_protocol"] and "Few-shot" in record["gpi_pd_protocol"]
    zero = row["gpi_pd_zero_shot_returns"][0] / row["upper_bound"]
    assert row["scores"]["gpi_pd_zero_shot"] == pytest.approx(zero)
    peer = row["gpi_pd_few_shot"]
    assert peer["timesteps"] == [10, 20]
    assert peer["scores"] == pytest.approx([m / row["upper_bound"] for m in peer["mean_returns"]])
    assert row["scores"]["gpi_pd_final"] == peer["final"] == peer["scores"][-1]
    assert list(record["measures"]) == list(MEASURES)  # every measure, the peer's included
    assert set(record["summary"]) == set(MEASURES)


def test_from_a_checkpoint_zip_takes_its_replay_buffer(few_shot_out: Path, tmp_path: Path) -> None:
    checkpoint = few_shot_out / "run" / "rl_model_200_steps.zip"
    out = tmp_path / "zip"
    result = invoke("transfer", "--from", checkpoint, "--w", UNSEEN, "--eval-episodes", "1", "-o", out)
    assert result.exit_code == 0, result.output
    trained = _record(out)["trained"]
    assert trained["model"] == str(checkpoint) and trained["task_ids"] == [1, 2]
    assert trained["replay_buffer"] == str(few_shot_out / "run" / "rl_model_replay_buffer_200_steps.pkl")


def test_from_a_run_that_does_not_act_by_gpi_is_refused(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    tiny = [
        *TINY[: TINY.index(TINY_NETS)],
        "policy_kwargs:{net_arch:[16]}",
        *TINY[TINY.index(TINY_NETS) + 1 :],
    ]
    trained = invoke("train", "--algo", "sf_sac", *tiny, "--eval-freq", "100", "-f", logs)
    assert trained.exit_code == 0, trained.output
    run = logs / "sf_sac" / "cpesfa-Reacher-v0_1"
    out = tmp_path / "out"
    result = invoke("transfer", "--from", run, "--w", UNSEEN, "-o", out)
    assert_bad_input(
        result, f"--from {run / 'cpesfa-Reacher-v0.zip'} is a sf_sac model, which does not act by GPI"
    )
    assert not out.exists()


@pytest.mark.parametrize(
    ("algo", "env", "nets"),
    [
        ("sf_sac_gpi", "reacher", "policy_kwargs:{net_arch:[16]}"),
        ("cpesfa_discrete", "reacher-discrete", "policy_kwargs:{net_arch:[16],repr_dim:4,encoder_arch:[8]}"),
    ],
)
def test_every_library_algorithm_transfers_by_gpi(algo: str, env: str, nets: str, tmp_path: Path) -> None:
    out = tmp_path / algo
    result = invoke(
        "transfer", "--algo", algo, "--env", env, "--tasks", "1-2", "--steps-per-task", "100",
        "--eval-episodes", "1", "--seed", "2", "--no-progress", "-params", nets, "learning_starts:50",
        "batch_size:32", "--w", UNSEEN, "--few-shot-steps", "20", "--few-shot-eval-freq", "10", "--switching",
        "-o", out,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    record = _record(out)
    assert record["algo"] == algo and record["acting"] == "library"
    assert list(record["measures"]) == [
        "zero_shot", "switching_zero_shot", "actor_zero_shot", "jumpstart", "auc", "final",
    ]  # fmt: skip
    assert record["weights"][0]["few_shot"]["timesteps"] == [10, 20]
