"""The ``cpesfa`` CLI, through Typer's CliRunner and through the installed console script."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from sb3_cpesfa_cli.main import _expand_multi_value, app
from typer.testing import CliRunner, Result

from sb3_cpesfa.experiment import TrainOptions, prepare
from sb3_cpesfa.experiment.errors import ConfigError

ENV = "cpesfa-Reacher-v0"
#: Tiny but complete: 2 tasks, an evaluation halfway through each task and at its end.
TINY_NETS = "policy_kwargs:{net_arch:[16],repr_dim:4,encoder_arch:[8]}"
TINY_TRAIN = [
    "--env", "reacher", "--tasks", "1-2", "--steps-per-task", "100", "--eval-freq", "50",
    "--eval-episodes", "2", "--seed", "0", "--no-progress",
    "-params", TINY_NETS, "learning_starts:50", "batch_size:32",
]  # fmt: skip

runner = CliRunner()


def invoke(*args: str | os.PathLike[str]) -> Result:
    return runner.invoke(app, [os.fspath(arg) for arg in args], env={"COLUMNS": "200"})  # no wrapped tables


def console_script() -> str:
    found = shutil.which("cpesfa") or str(Path(sys.executable).parent / "cpesfa")
    assert Path(found).is_file(), "the cpesfa console script is not installed"
    return found


def assert_bad_input(result: Result, message: str) -> None:
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    assert message in result.stderr, result.stderr


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    logs = tmp_path_factory.mktemp("logs")
    result = invoke("train", *TINY_TRAIN, "-f", logs)
    assert result.exit_code == 0, result.output
    folder = logs / "cpesfa_sac" / f"{ENV}_1"
    assert f"Run folder: {folder}" in result.stdout
    return folder


def test_train_writes_an_rl_zoo_run_folder(run_folder: Path) -> None:
    names = {path.relative_to(run_folder).as_posix() for path in run_folder.rglob("*") if path.is_file()}
    assert names == {
        f"{ENV}.zip",
        f"task_1_{ENV}.zip",
        f"task_2_{ENV}.zip",
        "evaluations.npz",
        "0.monitor.csv",
        f"{ENV}/config.yml",
        f"{ENV}/args.yml",
        f"{ENV}/command.txt",
    }
    args = yaml.safe_load((run_folder / ENV / "args.yml").read_text())
    assert args["algo"] == "cpesfa_sac" and args["env"] == "cpesfa/Reacher-v0"
    assert args["tasks"] == [1, 2] and args["task_weights"] == [[1, 0, 0, 0], [0, 1, 0, 0]]
    assert args["steps_per_task"] == 100 and args["seed"] == 0
    config = yaml.safe_load((run_folder / ENV / "config.yml").read_text())
    assert config["gamma"] == 0.95 and config["learning_starts"] == 50  # zoo config + -params
    assert config["policy_kwargs"] == {"net_arch": [16], "repr_dim": 4, "encoder_arch": [8]}
    command = (run_folder / ENV / "command.txt").read_text()
    assert command.startswith("cpesfa train --env reacher") and "learning_starts:50" in command
    with np.load(run_folder / "evaluations.npz") as data:
        np.testing.assert_array_equal(data["timesteps"], [50, 100, 150, 200])
        np.testing.assert_array_equal(data["tasks"], [0, 0, 1, 1])
        assert data["results"].shape == (4, 2)
    monitor = (run_folder / "0.monitor.csv").read_text().splitlines()
    assert monitor[0].startswith("#") and monitor[1] == "r,l,t" and len(monitor) == 2 + 4  # 4 episodes of 50


def test_a_second_run_gets_the_next_folder(run_folder: Path) -> None:
    logs = run_folder.parent.parent
    options = TrainOptions(tasks="1", steps_per_task=1, eval_freq=0, log_folder=logs)
    from sb3_cpesfa.experiment import run

    result = run(prepare(options), progress=False)
    assert result.run_folder == run_folder.parent / f"{ENV}_2"
    assert (run_folder / f"{ENV}.zip").is_file()  # the first run is untouched


def test_eval_json_has_one_row_per_task(run_folder: Path) -> None:
    result = invoke("eval", run_folder / f"{ENV}.zip", "--n-episodes", "2", "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["algo"] == "cpesfa_sac" and data["gamma"] == 0.95
    assert [row["task_id"] for row in data["tasks"]] == [1, 2]
    for row in data["tasks"]:
        assert len(row["returns"]) == len(row["value_estimates"]) == 2
        assert row["upper_bound"] == 50.0 and row["score"] == pytest.approx(row["mean"] / 50.0)
        assert row["estimation_error"] == pytest.approx(row["value_mean"] - row["discounted_mean"])


def test_eval_takes_a_run_folder_for_its_final_model(run_folder: Path, tmp_path: Path) -> None:
    by_zip = invoke("eval", run_folder / f"{ENV}.zip", "--n-episodes", "1", "--json")
    by_folder = invoke("eval", run_folder, "--n-episodes", "1", "--json")
    assert by_folder.exit_code == 0, by_folder.output
    assert json.loads(by_folder.stdout)["tasks"] == json.loads(by_zip.stdout)["tasks"]
    copy = _copy_run(run_folder, tmp_path)
    (copy / f"{ENV}.zip").unlink()  # as a run still training has it
    assert_bad_input(invoke("eval", copy), f"no final model {ENV}.zip")
    assert_bad_input(invoke("eval", copy), f"task_1_{ENV}.zip, task_2_{ENV}.zip")
    assert_bad_input(invoke("eval", tmp_path / "empty_dir"), "Model file not found")
    (tmp_path / "plain").mkdir()
    assert_bad_input(invoke("eval", tmp_path / "plain"), "not a run folder")


def test_eval_table_literal_task_and_video(run_folder: Path, tmp_path: Path) -> None:
    video = tmp_path / "episode.gif"
    result = invoke(
        "eval", run_folder / f"task_1_{ENV}.zip", "--w", "0.25,0.25,0.25,0.25", "--n-episodes", "1",
        "--stochastic", "--video", video,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "Q(s0, a0)" in result.stdout and "disc. return" in result.stdout and "[0.25, 0.25" in result.stdout
    soft = "Q is SAC's soft value: it includes the discounted entropy bonus"
    assert soft in " ".join(result.stdout.split())
    import imageio.v3 as iio

    assert iio.imread(video, index=None).shape[0] == 51  # the reset frame and 50 steps


def test_eval_writes_an_mp4_video(run_folder: Path, tmp_path: Path) -> None:
    """ffmpeg picks the format by the file name: the temporary file of the atomic write ends in .mp4."""
    pytest.importorskip("imageio_ffmpeg")
    video = tmp_path / "in a folder" / "episode.mp4"
    result = invoke(
        "eval", run_folder / f"{ENV}.zip", "--w", "1,0,0,0", "--n-episodes", "1", "--video", video
    )
    assert result.exit_code == 0, result.output
    assert video.stat().st_size > 0 and list(video.parent.iterdir()) == [video]
    assert "Q(s0, a0)" in result.stdout


def test_plot_writes_a_png(run_folder: Path, tmp_path: Path) -> None:
    out = tmp_path / "curves.png"
    result = invoke("plot", run_folder, "-o", out)
    assert result.exit_code == 0, result.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_params_takes_several_values_as_in_rl_zoo3() -> None:
    assert _expand_multi_value(["-params", "a:1", "b:2", "--seed", "1"]) == [
        "--hyperparams", "a:1", "--hyperparams", "b:2", "--seed", "1",
    ]  # fmt: skip
    assert _expand_multi_value(["--seed", "1", "-params"]) == ["--seed", "1", "-params"]  # click: no value
    assert_bad_input(invoke("train", "--no-progress", "-params"), "requires an argument")


def test_list_shows_envs_algorithms_and_task_tables() -> None:
    result = invoke("list")
    assert result.exit_code == 0, result.output
    for text in ("cpesfa/Reacher-v0", "point-maze", "cpesfa_sac", "sf_sac", "sac_relabel", "[-0.25, 0.25"):
        assert text in result.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--env", "reachr"], "Did you mean 'reacher'"),
        (["--algo", "cpesfa-sak"], "Did you mean 'cpesfa_sac'"),
        (["--tasks", "1-12"], "out of range"),
        (["--tasks", "4-2"], "Reversed range"),
        (["--tasks", "one"], "Malformed task spec"),
        (["--w", "1,0,0"], "--w must be 4"),
        (["--w", "1,x,0,0"], "--w must be 4"),
        (["--tasks", "1", "--w", "1,0,0,0"], "not both"),
        (["--steps-per-task", "0"], "--steps-per-task must be an integer >= 1"),
        (["--steps-per-task", "-3"], "--steps-per-task must be an integer >= 1"),
        (["--eval-episodes", "0"], "--eval-episodes must be"),
        (["-params", "lerning_rate:0.1"], "Did you mean 'learning_rate'"),
        (["-params", "policy_kwargs:{foo:1}"], "policy_kwargs.foo"),
        (["-params", "gamma"], "write key:value"),
        (["--algo", "sf_sac", "-params", "policy_kwargs:{repr_dim:8}"], "fixes policy_kwargs.repr_dim"),
        (["--algo", "sac", "--env", "grid-world"], "does not support the Discrete action space"),
        (["--env", "CartPole-v1"], "not a successor-feature task env"),
        (["-conf", "missing.yml"], "Config file not found"),
        (["-conf", "."], "-conf . is a folder: give a YAML file"),
        (["--n-envs", "3", "--steps-per-task", "100"], "multiple of n_envs=3"),
        (["-params", "buffer_size:many"], "Bad value for hyperparameter buffer_size"),
        (["-params", "device:nonsense"], "Bad hyperparameter device 'nonsense'"),
        (["-params", "device:3"], "hyperparameter device: expected a string, got 3"),
        (["-params", "target_entropy:nan"], "target_entropy: it must be a finite number or 'auto'"),
        (["-params", "target_entropy:abc"], "target_entropy: it must be a finite number or 'auto'"),
        (["-params", "ent_coef:auto_x"], "ent_coef: it must be > 0 and finite, 'auto' or"),
        (["-params", "ent_coef:auto_-1"], "ent_coef: it must be > 0 and finite, 'auto' or"),
        (["--num-threads", "0"], "--num-threads must be"),
        (["--device", "gpu0"], "Bad --device"),
    ],
)
def test_bad_train_input_exits_2_and_writes_nothing(args: list[str], message: str, tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    assert_bad_input(invoke("train", "-f", logs, "--no-progress", *args), message)
    assert not logs.exists()


def test_bad_yaml_is_one_line_saying_what_and_where(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    result = invoke("train", "-f", logs, "-params", "policy_kwargs:{net_arch:[16}")
    assert_bad_input(
        result, "Bad value for hyperparameter 'policy_kwargs' ('{net_arch:[16}'): expected ',' or ']'"
    )
    assert len(result.stderr.strip().splitlines()) == 1
    config = tmp_path / "bad.yml"
    config.write_text("cpesfa/Reacher-v0:\n  gamma: [1,\n  tau: 0.1\n")
    result = invoke("train", "-f", logs, "-conf", config)
    assert_bad_input(
        result, "bad.yml is not valid YAML: expected ',' or ']', but got '<stream end>' (line 4, column 1)."
    )
    assert len(result.stderr.strip().splitlines()) == 1
    assert not logs.exists()


def test_mo_env_with_tasks_is_a_clear_error(tmp_path: Path) -> None:
    pytest.importorskip("mo_gymnasium")
    logs = tmp_path / "logs"
    result = invoke("train", "-f", logs, "--env", "mo-mountaincarcontinuous-v0", "--tasks", "1-2")
    assert_bad_input(result, "has no task table")
    assert not logs.exists()


def test_mo_env_trains_a_task_sequence_of_repeated_w(tmp_path: Path) -> None:
    pytest.importorskip("mo_gymnasium")
    logs = tmp_path / "logs"
    result = invoke(
        "train", "-f", logs, "--env", "mo-mountaincarcontinuous-v0", "--w", "1,0", "--w", "0.5,0.5",
        "--steps-per-task", "60", "--eval-freq", "0", "--eval-episodes", "1", "--seed", "0", "--no-progress",
        "-params", "policy_kwargs:{net_arch:[8],repr_dim:3,encoder_arch:[4]}", "learning_starts:30",
        "batch_size:16",
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    args = yaml.safe_load(
        (
            logs / "cpesfa_sac" / "mo-mountaincarcontinuous-v0_1" / "mo-mountaincarcontinuous-v0" / "args.yml"
        ).read_text()
    )
    assert args["task_weights"] == [[1.0, 0.0], [0.5, 0.5]] and args["tasks"] == [None, None]
    assert args["total_timesteps"] == 120
    assert_bad_input(
        invoke("train", "-f", logs, "--env", "mo-mountaincarcontinuous-v0", "--w", "1,0", "--w", "1,0,0"),
        "--w must be 2",
    )


def test_n_timesteps_splits_the_schedule(tmp_path: Path) -> None:
    options = TrainOptions(env="reacher", tasks="1-3", n_timesteps=300, log_folder=tmp_path)
    assert prepare(options).steps_per_task == 100
    for bad, message in ((301, "multiple of the number of tasks"), (2, ">= the number of tasks")):
        with pytest.raises(ConfigError, match=message):
            prepare(TrainOptions(env="reacher", tasks="1-3", n_timesteps=bad, log_folder=tmp_path))
    # with three envs: 402 steps over 2 tasks is 201 per task, a multiple of 3 (the default 5000 is not)
    split = TrainOptions(
        env="reacher", tasks="1,2", n_timesteps=402, n_envs=3, eval_freq=201, log_folder=tmp_path
    )
    assert prepare(split).steps_per_task == 201
    with pytest.raises(ConfigError, match="steps_per_task=200 must be a multiple of n_envs=3"):
        prepare(
            TrainOptions(
                env="reacher", tasks="1,2", n_timesteps=400, n_envs=3, eval_freq=201, log_folder=tmp_path
            )
        )
    with pytest.raises(ConfigError, match="either `n_timesteps` or `steps_per_task`"):
        prepare(
            TrainOptions(env="reacher", tasks="1-3", n_timesteps=300, steps_per_task=5, log_folder=tmp_path)
        )


def test_usage_errors_are_one_error_line() -> None:
    for args, line in (
        (["train", "--bogus"], "Error: No such option: --bogus"),
        (["eval"], "Error: Missing argument 'model'."),
        (["nope"], "Error: No such command 'nope'."),
    ):
        result = invoke(*args)
        assert result.exit_code == 2, result.output
        (only,) = result.stderr.strip().splitlines()  # one line (click may add a suggestion to it)
        assert only.startswith(line), result.stderr
        assert result.stdout == ""


def _copy_run(run_folder: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "copy"
    shutil.copytree(run_folder, copy)
    return copy


def test_bad_eval_input_exits_2(run_folder: Path, tmp_path: Path) -> None:
    model = run_folder / f"{ENV}.zip"
    assert_bad_input(invoke("eval", tmp_path / "missing.zip"), "Model file not found")
    (tmp_path / "text.zip").write_text("no zip")
    assert_bad_input(invoke("eval", tmp_path / "text.zip"), "not a zip file")
    with zipfile.ZipFile(tmp_path / "other.zip", "w") as archive:
        archive.writestr("data", json.dumps({"policy_class": {"__module__": "somewhere.else"}}))
    assert_bad_input(invoke("eval", tmp_path / "other.zip", "--env", "reacher"), "not saved by a supported")
    assert_bad_input(invoke("eval", model, "--algo", "sac"), "holds a cpesfa_sac model, not sac")
    assert_bad_input(invoke("eval", model, "--seed", "-1"), "The seed must be an integer >= 0, got -1.")
    assert_bad_input(invoke("eval", model, "--tasks", "1", "--w", "1,0,0,0"), "not both")
    assert_bad_input(invoke("eval", model, "--w", "1,0"), "--w must be 4")
    assert_bad_input(invoke("eval", model, "--n-episodes", "0"), "--n-episodes must be")
    assert_bad_input(invoke("eval", model, "--env", "point-maze"), "other spaces")
    assert_bad_input(invoke("eval", model, "--video", tmp_path / "episode.avi"), ".gif or .mp4")
    lone = tmp_path / "lone.zip"
    shutil.copy(model, lone)
    assert_bad_input(invoke("eval", lone), "give the env with --env")


def test_eval_rejects_a_model_of_another_algorithm_than_args_yml(run_folder: Path, tmp_path: Path) -> None:
    copy = _copy_run(run_folder, tmp_path)
    sac = prepare(TrainOptions(algo="sac", tasks="1", log_folder=tmp_path, hyperparams=["buffer_size:100"]))
    sac.model.save(copy / f"{ENV}.zip")
    assert_bad_input(invoke("eval", copy / f"{ENV}.zip"), "holds a sac model, but")


def test_bad_plot_input_exits_2(run_folder: Path, tmp_path: Path) -> None:
    assert_bad_input(invoke("plot", tmp_path / "missing"), "Run folder not found")
    assert_bad_input(invoke("plot", tmp_path), "not a run folder")
    assert_bad_input(invoke("plot", run_folder / f"{ENV}.zip"), "is a file, not a run folder")
    assert_bad_input(invoke("plot", run_folder, "-o", tmp_path / "plot.pdf"), "must end in .png")
    assert not (tmp_path / "plot.pdf").exists()


def test_console_script_train_eval_and_bad_input(tmp_path: Path) -> None:
    script = console_script()
    logs = tmp_path / "logs"
    tiny = [arg for arg in TINY_TRAIN if arg != "--no-progress"]
    tiny[tiny.index(TINY_NETS)] = "policy_kwargs:{net_arch:[16]}"  # plain SAC has no repr_dim
    train = subprocess.run(
        [script, "train", "--algo", "sac_relabel", *tiny, "--progress", "--num-threads", "1", "-f", logs],
        capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert train.returncode == 0, train.stderr
    # No terminal: plain progress lines (at the start, every 5% and at the task switch), not nothing.
    lines = [line for line in train.stderr.splitlines() if line.startswith("step ")]
    assert lines[0].startswith("step 0/200 (0%) | task 1/2 w=[1, 0, 0, 0]") and lines[-1].startswith(
        "step 200/200 (100%)"
    )
    assert any("task 2/2 w=[0, 1, 0, 0]" in line for line in lines) and 10 <= len(lines) <= 25
    ends = [line for line in train.stderr.splitlines() if " done in " in line]  # each task's wall time
    assert [line.split(" done in ")[0] for line in ends] == ["task 1/2", "task 2/2"]
    folder = logs / "sac_relabel" / f"{ENV}_1"
    assert (folder / f"{ENV}.zip").is_file() and (folder / ENV / "args.yml").is_file()
    evaluation = subprocess.run(
        [script, "eval", str(folder / f"{ENV}.zip"), "--n-episodes", "1", "--json"],
        capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert evaluation.returncode == 0, evaluation.stderr
    data = json.loads(evaluation.stdout)
    assert data["algo"] == "sac_relabel" and len(data["tasks"]) == 2
    bad = subprocess.run(
        [script, "train", "--env", "nope", "-f", str(tmp_path / "bad")],
        capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert bad.returncode == 2 and "Error: Unknown environment 'nope'" in bad.stderr
    unknown = subprocess.run(
        [script, "train", "--bogus"], capture_output=True, text=True, timeout=300, check=False
    )
    assert unknown.returncode == 2 and len(unknown.stderr.splitlines()) == 1
    assert unknown.stderr.startswith("Error: No such option: --bogus")
    assert "Traceback" not in bad.stderr + bad.stdout and not (tmp_path / "bad").exists()


def test_tables_written_to_a_pipe_are_not_wrapped_at_80_columns() -> None:
    """Without a terminal (a log file, a pipe) rich would wrap tables at 80 columns; the CLI writes them
    wider, and ``COLUMNS`` still decides when set."""
    what = "SB3 SAC as is: its buffer keeps old rewards after a task switch (naive baseline)"
    wide = CliRunner().invoke(app, ["list"], env={"COLUMNS": None})
    assert wide.exit_code == 0 and any(what in line for line in wide.output.splitlines())
    narrow = CliRunner().invoke(app, ["list"], env={"COLUMNS": "80"})
    assert narrow.exit_code == 0 and not any(what in line for line in narrow.output.splitlines())


def test_version_names_the_package_and_its_libraries() -> None:
    import sb3_cpesfa

    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0, result.output
    assert result.output.startswith(f"sb3-cpesfa {sb3_cpesfa.__version__}, stable-baselines3 ")
    assert "torch " in result.output and "gymnasium " in result.output


def test_a_run_given_twice_is_one_run(run_folder: Path) -> None:
    from sb3_cpesfa.experiment.folders import find_run_folders

    assert find_run_folders([run_folder, run_folder]) == [run_folder]
    found = find_run_folders([run_folder.parent, run_folder, run_folder / ".." / run_folder.name])
    assert [path.resolve() for path in found].count(run_folder.resolve()) == 1
