"""rl-baselines3-zoo: the hyperparameter files are rl-zoo3's, ``python -m sb3_cpesfa.zoo`` trains with them,
rl-zoo3's enjoy and plot scripts read cpesfa runs, and ``cpesfa eval``/``plot`` read rl-zoo3 runs."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sb3_cpesfa_cli.main import app
from typer.testing import CliRunner

from sb3_cpesfa import CPeSFASAC
from sb3_cpesfa.env_records import ENV_RECORDS
from sb3_cpesfa.experiment.config import RUN_DEFAULTS, default_config_dir, read_config_file
from sb3_cpesfa.experiment.folders import read_run_args, read_yaml_mapping
from sb3_cpesfa.tasks import task_table

pytest.importorskip("rl_zoo3", reason="needs the `zoo` extra: pip install 'sb3-cpesfa[zoo]'")
import optuna  # rl_zoo3's dependency

from sb3_cpesfa.zoo import ZOO_ALGOS, register, thread_arguments, zoo_arguments

ENV_ID = "cpesfa/Reacher-v0"
ENV = "cpesfa-Reacher-v0"
#: rl-zoo3's -params are Python expressions.
ZOO_TINY = [
    "learning_starts:50",
    "batch_size:32",
    "policy_kwargs:dict(net_arch=[16], repr_dim=4, encoder_arch=[8])",
]
CPESFA_TINY = [
    "learning_starts:50",
    "batch_size:32",
    "policy_kwargs:{net_arch:[16],repr_dim:4,encoder_arch:[8]}",
]


def zoo(cwd: Path, *args: str, status: int = 0) -> subprocess.CompletedProcess[str]:
    """``python -m sb3_cpesfa.zoo ARGS`` in ``cwd``, which must end with exit status ``status``."""
    env = {**os.environ, "MPLBACKEND": "Agg"}
    command = [sys.executable, "-m", "sb3_cpesfa.zoo", *args]
    result = subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == status, result.stdout[-3000:] + result.stderr[-3000:]
    return result


def error_line(result: subprocess.CompletedProcess[str]) -> str:
    """The one ``Error:`` line a refused command ends with (no traceback before it)."""
    assert "Traceback" not in result.stderr, result.stderr[-3000:]
    return result.stderr.strip().splitlines()[-1]


def test_hyperparameter_files_are_rl_zoo_files_without_run_settings() -> None:
    files = sorted(default_config_dir().glob("*.yml"))
    assert {p.stem for p in files} >= set(ZOO_ALGOS)
    for file in files:
        for env_id, entry in read_config_file(file).items():
            assert not set(entry) & set(RUN_DEFAULTS) - {"n_envs"}, (file, env_id)
            assert entry["policy"] == "MlpPolicy"
            assert entry["callback"] == "sb3_cpesfa.zoo.TaskSchedule"
            # rl_zoo3's length: the env's whole task table at cpesfa train's steps per task (its record)
            record = ENV_RECORDS[env_id]
            assert record.tasks is not None and record.steps_per_task is not None
            assert entry["n_timesteps"] == len(record.tasks) * record.steps_per_task, (file, env_id)


def test_register_and_conf_file() -> None:
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER
    from rl_zoo3.utils import ALGOS

    register()
    assert ALGOS["cpesfa_sac"] is CPeSFASAC and ALGOS["ppo"].__name__ == "PPO"
    for algo in ("cpesfa_sac", "sf_sac", "cpesfa_discrete", "sf_discrete", "sac_relabel"):
        assert algo in HYPERPARAMS_SAMPLER and algo in HYPERPARAMS_CONVERTER, algo
    assert HYPERPARAMS_SAMPLER["sac_relabel"] is HYPERPARAMS_SAMPLER["sac"]
    assert "sfdqn" not in HYPERPARAMS_SAMPLER and HYPERPARAMS_SAMPLER["ppo"].__name__ == "sample_ppo_params"
    args = zoo_arguments(["--algo", "cpesfa_sac", "--env", ENV_ID])
    assert args[-2:] == ["-conf", str(default_config_dir() / "cpesfa_sac.yml")]
    assert zoo_arguments(["--algo", "sac", "--env", ENV_ID])[-1].endswith("sac.yml")  # the package's env
    assert zoo_arguments(["--algo", "ppo", "--env", "CartPole-v1"]) == [
        "--algo",
        "ppo",
        "--env",
        "CartPole-v1",
    ]
    assert "-conf" not in zoo_arguments(["--algo", "cpesfa_sac", "-conf", "mine.yml"])[3:]


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An rl-zoo3 run (``<logs>/cpesfa_sac/<ENV>_1``) and a cpesfa run (``_2``) in one log folder."""
    work = tmp_path_factory.mktemp("zoo")
    zoo(
        work, "train", "--algo", "cpesfa_sac", "--env", ENV_ID, "-n", "180", "--eval-freq", "40",
        "--eval-episodes", "2", "--seed", "0", "--verbose", "0", "-f", "logs", "-params", *ZOO_TINY,
    )  # fmt: skip
    result = CliRunner().invoke(
        app,
        ["train", "--env", "reacher", "--tasks", "1-2", "-n", "200", "--eval-freq", "50", "--eval-episodes",
         "2", "--seed", "0", "--no-progress", "-f", str(work / "logs"), "-params", *CPESFA_TINY],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    return work / "logs"


def test_zoo_train_trains_the_task_schedule(logs: Path) -> None:
    folder = logs / "cpesfa_sac" / f"{ENV}_1"
    with np.load(folder / "evaluations.npz") as data:
        assert data["timesteps"].tolist() == [40, 80, 120, 160]
    model = CPeSFASAC.load(folder / f"{ENV}.zip")
    assert model.num_timesteps == 180
    np.testing.assert_array_equal(model.task, task_table("reacher")[8])  # 9 tasks of 20 steps: ends on task 9
    args = read_run_args(folder / ENV / "args.yml")  # rl-zoo3's OrderedDict YAML
    assert (args.algo, args.env_id, args.steps_per_task, args.task_ids) == (
        "cpesfa_sac",
        ENV_ID,
        20,
        tuple(range(1, 10)),
    )
    assert args.from_zoo
    # the command gave no --num-threads: one thread, as cpesfa train
    assert read_yaml_mapping(folder / ENV / "args.yml")["num_threads"] == 1


def test_zoo_scripts_run_with_one_thread_unless_told_otherwise() -> None:
    assert thread_arguments("train", ["--algo", "sf_sac"]) == ["--algo", "sf_sac", "--num-threads", "1"]
    assert thread_arguments("enjoy", []) == ["--num-threads", "1"]
    for given in (["--num-threads", "4"], ["--num-threads=4"], ["--num-thr", "4"], ["--num-threads", "-1"]):
        assert thread_arguments("train", given) == given
    assert thread_arguments("plot_train", ["-a", "sf_sac"]) == ["-a", "sf_sac"]  # it has no such option


def test_cpesfa_eval_and_plot_read_the_zoo_run(logs: Path, tmp_path: Path) -> None:
    folder = logs / "cpesfa_sac" / f"{ENV}_1"
    result = CliRunner().invoke(app, ["eval", str(folder / f"{ENV}.zip"), "--n-episodes", "1", "--json"])
    assert result.exit_code == 0, result.output
    tasks = json.loads(result.stdout)["tasks"]
    assert [task["task_id"] for task in tasks] == list(range(1, 10))
    result = CliRunner().invoke(app, ["plot", str(folder), "-o", str(tmp_path / "zoo.png")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "zoo.png").stat().st_size > 0


def test_rl_zoo_enjoy_and_plots_read_both_runs(logs: Path) -> None:
    for exp_id in ("1", "2"):  # rl-zoo3's run, cpesfa's run
        result = zoo(
            logs.parent, "enjoy", "--algo", "cpesfa_sac", "--env", ENV_ID, "-f", "logs", "--exp-id", exp_id,
            "--no-render", "-n", "60", "--deterministic",
        )  # fmt: skip
        assert f"{ENV}_{exp_id}" in result.stdout and "Mean reward" in result.stdout
    zoo(logs.parent, "plot_train", "-a", "cpesfa_sac", "-e", ENV_ID, "-f", "logs")
    result = zoo(
        logs.parent, "all_plots", "-a", "cpesfa_sac", "-e", ENV, "-f", "logs", "--no-display", "-o", "all"
    )
    assert f"|{ENV}|" in result.stdout and (logs.parent / "all.pkl").is_file()  # both runs, one row


def test_zoo_trains_an_env_added_with_one_record(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, scratch_records: list[str]
) -> None:
    """An env of ``--gym-packages`` declared by one record (docs/tasks.md's recipe), named by no
    hyperparameter file: rl_zoo3 trains its task table with the record's hyperparameters, and the
    run's args.yml is read with the module it names imported."""
    from test_env_records import recipe

    (tmp_path / "mytasks.py").write_text(recipe(), encoding="utf-8")
    zoo(
        tmp_path, "train", "--algo", "cpesfa_sac", "--env", "TwoTargetLine-v0", "--gym-packages",
        "mytasks", "-n", "80", "--eval-freq", "40", "--eval-episodes", "1", "--seed", "0", "--verbose", "0",
        "-f", "logs", "-params", "learning_starts:10", "batch_size:8",
    )  # fmt: skip
    folder = tmp_path / "logs" / "cpesfa_sac" / "TwoTargetLine-v0_1"
    model = CPeSFASAC.load(folder / "TwoTargetLine-v0.zip")
    assert model.num_timesteps == 80 and model.gamma == 0.9 and model.policy.repr_dim == 8
    np.testing.assert_array_equal(model.task, [1.0, -1.0])  # 4 tasks of 20 steps: ends on task 4
    monkeypatch.syspath_prepend(tmp_path)
    scratch_records.append("mytasks")
    args = read_run_args(folder / "TwoTargetLine-v0" / "args.yml")
    assert (args.env_id, args.steps_per_task, args.task_ids) == ("TwoTargetLine-v0", 20, (1, 2, 3, 4))


def test_mo_env_as_rl_zoo_env_wrapper() -> None:
    """rl-zoo3's ``env_wrapper: sb3_cpesfa.envs.MOTaskWrapper`` (Monitor inside the wrapper)."""
    pytest.importorskip("mo_gymnasium")
    from rl_zoo3.utils import create_test_env

    register()  # imports mo_gymnasium: its ids
    hyperparams = {"env_wrapper": "sb3_cpesfa.envs.MOTaskWrapper"}
    env = create_test_env("mo-reacher-v5", n_envs=1, seed=0, hyperparams=hyperparams, should_render=False)
    w = np.array([0.5, -0.25, 0.25, 1.0])
    env.env_method("set_task", w)
    env.reset()
    for _ in range(55):  # past the end of the first episode
        _, reward, _, infos = env.step(np.array([env.action_space.sample()]))
        assert reward[0] == pytest.approx(float(infos[0]["phi"] @ w), abs=1e-5)
    env.close()


def test_zoo_trains_sac_relabel_with_the_phi_buffer(tmp_path: Path) -> None:
    from stable_baselines3 import SAC

    from sb3_cpesfa.common.buffers import PhiReplayBuffer
    from sb3_cpesfa.sac_relabel import SACRelabel

    zoo(
        tmp_path, "train", "--algo", "sac_relabel", "--env", ENV_ID, "-n", "90", "--eval-freq", "0",
        "--seed", "0", "--verbose", "0", "-f", "logs", "-params", "learning_starts:50", "batch_size:32",
        "policy_kwargs:dict(net_arch=[16])", "--save-replay-buffer",
    )  # fmt: skip
    folder = tmp_path / "logs" / "sac_relabel" / f"{ENV}_1"
    model = SACRelabel.load(folder / f"{ENV}.zip")
    assert isinstance(model, SAC) and model.replay_buffer_class is PhiReplayBuffer
    model.load_replay_buffer(folder / "replay_buffer.pkl")
    buffer = model.replay_buffer
    assert isinstance(buffer, PhiReplayBuffer) and buffer.phi_dim == 4
    # 9 tasks of 10 steps: sampled rewards are phi . w of the last task, whatever task they were seen in
    np.testing.assert_allclose(buffer.task, task_table("reacher")[8])
    sample = buffer.sample(16)
    expected = sample.phis.numpy() @ task_table("reacher")[8].astype(np.float32)
    np.testing.assert_allclose(sample.rewards.numpy()[:, 0], expected, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("search", [[], ["-optimize", "--n-trials", "2"]], ids=["train", "optimize"])
def test_a_schedule_that_does_not_fit_is_one_error_line(tmp_path: Path, search: list[str]) -> None:
    """``python -m sb3_cpesfa.zoo train`` with n_timesteps not a multiple of the tasks: exit 2, one line
    naming the lengths that fit, no traceback, and no run folder: it is checked before rl_zoo3 starts."""
    result = zoo(
        tmp_path, "train", "--algo", "cpesfa_sac", "--env", ENV_ID, "-n", "300", "--seed", "0", "-f", "logs",
        *search, "-params", *ZOO_TINY, status=2,
    )  # fmt: skip
    assert error_line(result) == (
        "Error: n_timesteps 300 is not a multiple of the 9 tasks of the schedule: give -n 306 or 297, "
        "or the callback's steps_per_task."
    )
    assert not (tmp_path / "logs").exists()


def test_a_zoo_run_with_a_bad_schedule_names_the_folder_to_leave_out(tmp_path: Path) -> None:
    """A zoo run that failed at its start (its TaskSchedule's tasks out of range) leaves its folder."""
    import yaml

    from sb3_cpesfa.experiment.errors import ConfigError

    config_folder = tmp_path / "cpesfa_sac" / "cpesfa-Reacher-v0_3" / "cpesfa-Reacher-v0"
    config_folder.mkdir(parents=True)
    args = {"algo": "cpesfa_sac", "env": "cpesfa/Reacher-v0", "n_timesteps": 300, "seed": 0}
    (config_folder / "args.yml").write_text(yaml.safe_dump(args))
    config = {"callback": [{"sb3_cpesfa.zoo.TaskSchedule": {"tasks": "1-30"}}]}
    (config_folder / "config.yml").write_text(yaml.safe_dump(config))
    with pytest.raises(
        ConfigError, match=r"of a schedule \(Task 30 .*out of range.*\): a run that failed"
    ) as info:
        read_run_args(config_folder / "args.yml")
    assert f"leave {config_folder.parent} out, or remove it" in str(info.value)
    assert "ValueError(" not in str(info.value)


def sample(algo: str, seed: int) -> tuple[optuna.Trial, dict[str, Any]]:
    """A trial of a random search and what the algorithm's rl_zoo3 sampler draws on it."""
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_SAMPLER

    register()
    trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=seed)).ask()
    her = {"using_her_replay_buffer": False, "her_kwargs": {}}
    return trial, HYPERPARAMS_SAMPLER[algo](trial, 2, 1, her)


@pytest.mark.parametrize(
    ("algo", "env_id"),
    [
        ("cpesfa_sac", ENV_ID),
        ("sf_sac", ENV_ID),
        ("cpesfa_discrete", "cpesfa/ReacherDiscrete-v0"),
        ("sf_discrete", "cpesfa/ReacherDiscrete-v0"),
    ],
)
def test_a_sampled_trial_builds_its_algorithm_with_the_drawn_values(algo: str, env_id: str) -> None:
    """Each drawn value lands on the model; the converter gives the same arguments from the trial's
    params (rl_zoo3's ``--trial-id``); sf_sac keeps repr_dim 0 whatever the search."""
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER

    from sb3_cpesfa.zoo_samplers import ENCODER_ARCHS, NET_ARCHS, SEARCH_SPACES

    trial, hyperparams = sample(algo, seed=3)
    assert set(trial.params) == set(SEARCH_SPACES[algo])
    assert HYPERPARAMS_CONVERTER[algo](trial.params) == hyperparams
    hyperparams["buffer_size"] = min(hyperparams["buffer_size"], 10_000)  # a test need not allocate more
    model = ZOO_ALGOS[algo]("MlpPolicy", env_id, **hyperparams)
    params = trial.params
    assert model.gamma == pytest.approx(1 - params["one_minus_gamma"])
    assert model.batch_size == 2 ** params["batch_size_pow"] == trial.user_attrs["batch_size"]
    assert (model.tau, model.sf_loss) == (params["tau"], params["sf_loss"])
    assert model.learning_rate == params["learning_rate"]
    assert model.policy.net_arch == NET_ARCHS[params["net_arch"]]
    if algo in ("sf_sac", "sf_discrete"):
        assert model.policy.repr_dim == 0 and "repr_dim" not in params
    else:
        assert model.policy.repr_dim == params["repr_dim"]
        assert model.policy.encoder_arch == ENCODER_ARCHS[params["encoder_arch"]]
        assert (model.library_size, model.library_batch) == (params["library_size"], params["library_batch"])
    if algo in ("cpesfa_discrete", "sf_discrete"):
        assert model.target_entropy_ratio == params["target_entropy_ratio"]


@pytest.mark.parametrize(
    ("algo", "env_id"),
    [("cpesfa_sac", ENV_ID), ("sf_sac", ENV_ID), ("cpesfa_discrete", "cpesfa/ReacherDiscrete-v0")],
)
def test_optimize_runs_two_trials_of_the_schedule(tmp_path: Path, algo: str, env_id: str) -> None:
    """rl-zoo3's hyperparameter search through ``python -m sb3_cpesfa.zoo``: two trials, each the whole
    task schedule (9 tasks of 5 steps) and an evaluation at its end, in rl-zoo3's report."""
    import pandas as pd

    zoo(
        tmp_path, "train", "--algo", algo, "--env", env_id, "-optimize", "--n-trials", "2", "-n", "45",
        "--n-evaluations", "1", "--eval-episodes", "1", "--sampler", "random", "--pruner", "none",
        "--no-optim-plots", "--seed", "0", "--verbose", "0", "-f", "logs", "-params", "learning_starts:30",
    )  # fmt: skip
    (report,) = (tmp_path / "logs" / algo).glob("report_*_2-trials-45-random-none_*.csv")
    trials = pd.read_csv(report)
    assert trials["state"].tolist() == ["COMPLETE", "COMPLETE"]
    assert np.isfinite(trials["value"]).all()
    assert ("params_repr_dim" in trials) is (algo != "sf_sac")


def test_a_schedule_that_fails_in_a_trial_stops_the_search_with_one_error_line(tmp_path: Path) -> None:
    """A schedule that only training can check (w of 2 weights on an env of 4 features): the first trial
    fails, the search stops, and the error is one line, with no traceback (not a pruned trial)."""
    callback = "callback:[{'sb3_cpesfa.zoo.TaskSchedule': {'w': [[1, 0]]}}]"
    result = zoo(
        tmp_path, "train", "--algo", "sf_sac", "--env", ENV_ID, "-optimize", "--n-trials", "2", "-n", "45",
        "--no-optim-plots", "-f", "logs", "-params", callback, status=2,
    )  # fmt: skip
    assert error_line(result) == (
        "Error: The TaskSchedule callback does not fit the run on cpesfa/Reacher-v0: The tasks have 2 "
        "weights but the env has 4 features."
    )
    assert "Trial 1" not in result.stderr and "pruned" not in result.stdout + result.stderr


def test_optimize_without_a_sampler_is_one_error_line(tmp_path: Path) -> None:
    result = zoo(
        tmp_path, "train", "--algo", "sfdqn", "--env", "cpesfa/GridWorld-v0", "-optimize", "-f", "logs",
        status=2,
    )  # fmt: skip
    line = error_line(result)
    assert line.startswith("Error: -optimize has no hyperparameter sampler for sfdqn: the package's ")
    assert "cpesfa_sac, sf_sac, cpesfa_discrete" in line and not (tmp_path / "logs").exists()


def test_a_zoo_run_that_failed_at_its_start_is_named_as_such(tmp_path: Path) -> None:
    """A run whose schedule fails when training starts (w of 2 weights on an env of 4 features, given on
    the command line, so checked only then) leaves rl-zoo3's folder: eval, resume and plot each say what
    it is in one line."""
    callback = "callback:[{'sb3_cpesfa.zoo.TaskSchedule': {'w': [[1, 0]]}}]"
    result = zoo(
        tmp_path, "train", "--algo", "cpesfa_sac", "--env", ENV_ID, "-n", "60", "--seed", "0", "-f", "logs",
        "-params", *ZOO_TINY, callback, status=2,
    )  # fmt: skip
    assert error_line(result).startswith("Error: The TaskSchedule callback does not fit the run on")
    folder = tmp_path / "logs" / "cpesfa_sac" / f"{ENV}_1"
    assert (folder / ENV / "args.yml").is_file()
    runner = CliRunner()
    for args, message in (
        (["eval", str(folder)], f"Error: {folder} is an rl-zoo3 run without its final model {ENV}.zip"),
        (["train", "--resume", str(folder)], f"Error: {folder} is a run of rl-zoo3 "),
        (
            ["plot", str(tmp_path / "logs"), "-o", str(tmp_path / "p.png")],
            f"Error: {folder} is an rl-zoo3 run",
        ),
    ):
        out = runner.invoke(app, args)
        assert out.exit_code == 2, out.output
        (line,) = out.stderr.strip().splitlines()
        assert line.startswith(message), line
        assert "--resume completes it" not in line and "KeyError" not in line
    assert "it holds no model: leave it out, or remove it" in runner.invoke(app, ["eval", str(folder)]).stderr
