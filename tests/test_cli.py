"""The ``cpesfa`` CLI, through Typer's CliRunner and through the installed console script."""

from __future__ import annotations

import json
import os
import re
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

from sb3_cpesfa.env_records import ENV_RECORDS
from sb3_cpesfa.experiment import TrainOptions, prepare
from sb3_cpesfa.experiment.config import RUN_DEFAULTS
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
    assert "wall time" in result.stdout  # each task's seconds in the final table
    assert re.search(r"\d+\.\d s │\n", result.stdout), result.stdout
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
        f"{ENV}/provenance.json",
    }
    made = json.loads((run_folder / ENV / "provenance.json").read_text())["provenance"]
    assert made["command"] == (run_folder / ENV / "command.txt").read_text().strip()
    assert made["cpu"] and made["versions"]["torch"] and made["torch_threads"] == 1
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
    header = next(line for line in result.stdout.splitlines() if "action space" in line)
    assert [cell.strip() for cell in header.split("┃")[-4:-1]] == ["steps/task", "eval freq", "eval eps."]
    for record in ENV_RECORDS.values():  # the run settings each env's runs default to
        row = next(line for line in result.stdout.splitlines() if f" {record.env_id} " in line)
        settings = {**RUN_DEFAULTS, **record.run_settings()}
        expected = [str(settings[key]) for key in ("steps_per_task", "eval_freq", "eval_episodes")]
        assert [cell.strip() for cell in row.split("│")[-4:-1]] == expected, row


def help_text(*command: str) -> str:
    """A command's ``--help``, wide enough that no row wraps."""
    result = runner.invoke(app, [*command, "--help"], env={"COLUMNS": "400"})
    assert result.exit_code == 0, result.output
    return result.stdout


def help_row(text: str, option: str) -> str:
    """The row of an option in a help text (``│ [*] --option [--no-option] ...``)."""
    return next(line for line in text.splitlines() if option in line.split()[:3])


def test_help_shows_the_run_settings_defaults_of_each_env() -> None:
    """A run setting left out comes from the env's record, else the run default: the help says which."""
    train = help_text("train")
    benchmark = help_text("benchmark")
    for key in ("steps_per_task", "eval_freq", "eval_episodes"):
        by_env = ", ".join(
            f"{record.alias or record.env_id} {getattr(record, key)}"
            for record in ENV_RECORDS.values()
            if getattr(record, key) is not None
        )
        shown = f"the env's run setting: {by_env}; other envs {RUN_DEFAULTS[key]})]"
        option = "--" + key.replace("_", "-")
        assert shown in help_row(train, option), help_row(train, option)
        assert shown in help_row(benchmark, option), help_row(benchmark, option)
    assert "reacher 5000, " in help_row(train, "--steps-per-task")
    assert "a tenth of a task when that divides it, else the env's run setting: reacher 1000" in (
        help_row(benchmark, "--eval-freq")
    )
    assert "[default: (1)]" in help_row(train, "--n-envs")
    assert "[default: (the config's, else 0)]" in help_row(train, "--verbose")
    assert "sb3-cpesfa[ray]" in help_row(benchmark, "--ray-address")  # not eaten as markup


def test_flags_are_shown_and_parsed_as_flags(tmp_path: Path) -> None:
    for command in (["train"], ["eval"], ["benchmark"], ["plot"], ["report"], ["transfer"], ["list"], []):
        assert "<bool>" not in help_text(*command), command  # a flag takes no value
    assert "<list[" not in help_row(help_text("transfer"), "--w")  # named by what one value is
    train = help_text("train")
    assert "--no-eval-gpi" in help_row(train, "--eval-gpi") and "[default: no-eval-gpi]" in train
    assert "--no-gpi" in help_row(help_text("eval"), "--gpi")
    assert_bad_input(
        invoke("train", "--eval-gpi", "true"),
        "--eval-gpi is a flag and takes no value: give --eval-gpi to turn it on, --no-eval-gpi to turn it "
        "off.",
    )
    assert_bad_input(invoke("eval", "model.zip", "--json", "yes"), "--json is a flag and takes no value")
    assert_bad_input(invoke("eval", "model.zip", "--stochastic", "1"), "give --deterministic or --stochastic")
    logs = tmp_path / "logs"
    assert_bad_input(
        invoke("train", "--algo", "sac", "--eval-gpi", "-f", logs, "--no-progress"),
        "--eval-gpi needs an algorithm with a policy library",
    )
    tiny = ["--tasks", "1", "--steps-per-task", "40", "--eval-freq", "20", "--eval-episodes", "1", "-f", logs]
    params = ["-params", TINY_NETS, "learning_starts:10", "batch_size:8"]
    result = invoke("train", *tiny, "--eval-gpi", "--no-progress", "--seed", "0", *params)
    assert result.exit_code == 0, result.output
    with np.load(logs / "cpesfa_sac" / f"{ENV}_1" / "evaluations.npz") as data:
        assert data["results_gpi"].shape == (2, 1)  # each evaluation also acted by GPI
    result = invoke("train", *tiny, "--no-eval-gpi", "--no-progress", "--seed", "0", *params)
    assert result.exit_code == 0, result.output
    with np.load(logs / "cpesfa_sac" / f"{ENV}_2" / "evaluations.npz") as data:
        assert "results_gpi" not in data


def test_an_unknown_env_suggests_each_env_once() -> None:
    """An env's alias and id, and an id both Gymnasium and the records hold, are one suggestion."""
    result = invoke("train", "--env", "cpesfa/Reacher-v1", "--no-progress")
    assert_bad_input(result, "Did you mean 'cpesfa/Reacher-v0' or ")
    suggested = re.search(r"Did you mean (.*?)\?", result.stderr)
    assert suggested is not None
    names = suggested[1].split(" or ")
    assert len(names) == len(set(names)) and names.count("'cpesfa/Reacher-v0'") == 1, names
    result = invoke("train", "--env", "reacher-v0", "--no-progress")
    assert_bad_input(result, "Did you mean 'reacher'")
    assert "'cpesfa/Reacher-v0'" not in result.stderr.split("Known:")[0]  # the alias names that env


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
        (
            ["--verbose", "-3"],
            "--verbose must be 0 (no output), 1 (info: SB3's log tables) or 2 (debug), got",
        ),
        (["--verbose", "3"], "or 2 (debug), got 3."),
        (["--device", "gpu0"], "Bad --device"),
    ],
)
def test_bad_train_input_exits_2_and_writes_nothing(args: list[str], message: str, tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    assert_bad_input(invoke("train", "-f", logs, "--no-progress", *args), message)
    assert not logs.exists()


def test_resume_checks_the_verbosity_it_is_given(run_folder: Path, tmp_path: Path) -> None:
    copy = _copy_run(run_folder, tmp_path)
    assert_bad_input(invoke("train", "--resume", copy, "--verbose", "-1"), "--verbose must be 0 (no output)")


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
        (["eval"], "Error: Missing argument 'MODEL'."),  # as the usage line names it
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


#: A module of one's own that registers an SF task env (the toy line of the tests) with Gymnasium.
OWN_ENV_MODULE = """from gymnasium.envs.registration import register

register(id="OwnLine-v0", entry_point="toy_envs:LineEnv", max_episode_steps=20)
"""


def test_an_own_env_module_not_found_is_named_with_the_folder_the_run_found_it_in(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, scratch_records: list[str]
) -> None:
    """A run on ``module:EnvId`` trained beside its module records that folder; eval, report and
    resume from elsewhere name the module and the folder, and work with it on the import path."""
    import sys

    from gymnasium.envs.registration import registry

    own = tmp_path / "own"
    own.mkdir()
    (own / "ownline.py").write_text(OWN_ENV_MODULE, encoding="utf-8")
    scratch_records.append("ownline")
    monkeypatch.setattr(sys, "path", list(sys.path))  # (the folder the import adds goes with the test)
    monkeypatch.chdir(own)
    train = ["train", "--env", "ownline:OwnLine-v0", "--w", "1,0", "--steps-per-task", "40",
             "--eval-freq", "0", "--eval-episodes", "1", "--seed", "0", "--no-progress",
             "-params", TINY_NETS, "learning_starts:10", "batch_size:8"]  # fmt: skip
    result = invoke(*train)
    assert result.exit_code == 0, result.output
    folder = own / "logs" / "cpesfa_sac" / "OwnLine-v0_1"
    args = yaml.safe_load((folder / "OwnLine-v0" / "args.yml").read_text())
    assert args["env_module_folder"] == str(own) and args["env_entry_point"] == "toy_envs:LineEnv"
    # as a new process in another folder: the module neither imported nor on the import path
    del registry["OwnLine-v0"], sys.modules["ownline"]
    sys.path.remove(str(own))
    monkeypatch.chdir(tmp_path)
    message = (
        f"Cannot import 'ownline' for the env 'ownline:OwnLine-v0' of {folder / 'OwnLine-v0' / 'args.yml'}: "
        f"No module named 'ownline'. The run imported it from {own}: run cpesfa from that folder, or add it "
        f"to PYTHONPATH (PYTHONPATH={own} cpesfa ...)."
    )
    assert_bad_input(invoke("eval", folder, "--n-episodes", "1"), message)
    assert_bad_input(invoke("train", "--resume", folder), message)
    report = invoke("report", folder, "-o", tmp_path / "report")
    assert report.exit_code == 2 and message in report.stderr, report.output
    assert_bad_input(
        invoke("eval", folder, "--env", "ownline:OwnLine-v0"),
        "Cannot import 'ownline' for the env 'ownline:OwnLine-v0': No module named 'ownline'. Run cpesfa "
        "from the folder that holds ownline.py (or the package ownline/), or add that folder to PYTHONPATH.",
    )
    monkeypatch.syspath_prepend(str(own))  # PYTHONPATH=<own>
    result = invoke("eval", folder, "--n-episodes", "1", "--json")
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["env"] == "OwnLine-v0"


def test_an_own_env_id_that_is_not_registered_names_its_code(run_folder: Path, tmp_path: Path) -> None:
    """A run on an env id that a script registered (through the library) is evaluated elsewhere: the
    message names the env's code and how to give the module that registers it."""
    copy = _copy_run(run_folder, tmp_path)
    args_file = copy / ENV / "args.yml"
    args = yaml.safe_load(args_file.read_text())
    args.update(env="Unregistered-v0", env_arg="Unregistered-v0", env_entry_point="myenvs:MyEnv")
    args.update(env_module_folder="/home/me/project")
    args_file.write_text(yaml.safe_dump(args))
    assert_bad_input(
        invoke("eval", copy / f"{ENV}.zip", "--n-episodes", "1"),
        f"{args_file} records the env 'Unregistered-v0', which is not registered here (its code: "
        "myenvs:MyEnv, in /home/me/project): the module that registers it was not imported. Give --env as "
        "'MODULE:Unregistered-v0', MODULE the module that registers it, from the folder that holds it (or "
        "with that folder on PYTHONPATH).",
    )
