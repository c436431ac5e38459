"""Reliability of ``cpesfa train``: atomic saves, checkpoints, non-finite stops, SIGINT/SIGTERM, resume,
determinism. Runs the installed console script in subprocesses, with real signals."""

from __future__ import annotations

import errno
import importlib
import os
import pickle
import shlex
import shutil
import signal
import stat
import subprocess
import sys
import time
import warnings
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
import yaml
from reliability_envs import GATE_VARIABLE
from sb3_cpesfa_cli.main import app
from stable_baselines3 import SAC
from typer.testing import CliRunner, Result

from sb3_cpesfa.common.io import atomic_write
from sb3_cpesfa.common.safety import FiniteGuard, NonFiniteError
from sb3_cpesfa.experiment.algos import get_algo
from sb3_cpesfa.experiment.checkpoints import latest_checkpoint, list_checkpoints
from sb3_cpesfa.experiment.errors import ConfigError
from sb3_cpesfa.experiment.interrupt import StopSignals
from sb3_cpesfa.experiment.locks import LOCK_FILE, RunLock, is_locked, read_holder

TESTS = Path(__file__).parent
CLI = str(Path(sys.executable).parent / "cpesfa")
LINE = "reliability_envs:ReliableLine-v0"
NAN_LINE = "reliability_envs:NaNLine-v0"  # φ is NaN at step 120
#: 600 steps of one task; evaluations every 200 steps.
TINY = [
    "--algo", "cpesfa_sac", "--w", "1,0", "--steps-per-task", "600", "--eval-freq", "200",
    "--eval-episodes", "2", "--seed", "0", "--no-progress", "--num-threads", "1",
    "-params", "policy_kwargs:{net_arch:[16],repr_dim:4}", "learning_starts:50", "batch_size:32",
]  # fmt: skip
#: Measured on CPU (this config): runs interrupted at steps 83, 242 and 523 and resumed ended with a
#: final mean return 0.04, 1.03 and 0.55 away from the uninterrupted run's 15.02 (20 at most); see
#: docs/reliability.md.
RESUME_TOLERANCE = 3.0


def _env() -> dict[str, str]:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]))
    env["COLUMNS"] = "200"
    return env


def cpesfa(*args: str | os.PathLike[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [CLI, *map(os.fspath, args)], cwd=cwd, env=_env(), capture_output=True, text=True, timeout=120
    )


def _default_signals() -> None:
    """In the child: SIGINT and SIGHUP as at a terminal, even where the test runner was started with
    them ignored (a background job of a script, ``nohup``), which a training run leaves ignored."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGHUP, signal.SIG_DFL)


def start(
    *args: str | os.PathLike[str], cwd: Path, extra_env: dict[str, str] | None = None
) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [CLI, *map(os.fspath, args)],
        cwd=cwd,
        env={**_env(), **(extra_env or {})},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_default_signals,
    )


def monitor_rows(folder: Path) -> int:
    path = folder / "0.monitor.csv"
    return max(len(path.read_text().splitlines()) - 2, 0) if path.is_file() else 0


def interrupt_after_rows(proc: subprocess.Popen[str], folder: Path, rows: int, signum: int) -> None:
    """Send ``signum`` once the run's monitor file has ``rows`` episodes (training is under way)."""
    deadline = time.monotonic() + 60
    try:
        while monitor_rows(folder) < rows:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "training did not start"
            time.sleep(0.02)
    except BaseException:
        proc.kill()  # leave no training process behind
        proc.communicate()
        raise
    os.kill(proc.pid, signum)


def final_return(folder: Path) -> float:
    with np.load(folder / "evaluations.npz") as data:
        return float(np.mean(data["results"][-1]))


def assert_clean(folder: Path) -> None:
    assert not list(folder.glob(".*.tmp")), "a temporary file was left behind"
    for checkpoint in list_checkpoints(folder):
        assert zipfile.is_zipfile(checkpoint.model_path)
        assert checkpoint.buffer_path is not None and checkpoint.buffer_path.stat().st_size > 0


# 1. Atomic writes.


def test_atomic_write_respects_the_umask(tmp_path: Path) -> None:
    old = os.umask(0o027)
    try:
        atomic_write(tmp_path / "a.txt", lambda tmp: tmp.write_text("x"))
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o640


def test_atomic_write_keeps_the_old_file_when_writing_fails(tmp_path: Path) -> None:
    target = tmp_path / "model.zip"
    target.write_text("good")

    def fail(tmp: Path) -> None:
        tmp.write_text("half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(target, fail)
    assert target.read_text() == "good" and [p.name for p in tmp_path.iterdir()] == ["model.zip"]


def test_save_freq_keeps_the_last_k_checkpoints_and_a_finished_run_its_last(
    checkpointed: Path, tmp_path: Path
) -> None:
    # While training: the latest K (the fixture's run, whose pruning at the end is off).
    assert [c.steps for c in list_checkpoints(checkpointed)] == [400, 500, 600]
    assert sorted(p.name for p in checkpointed.glob("rl_model_replay_buffer_*")) == [
        f"rl_model_replay_buffer_{n}_steps.pkl" for n in (400, 500, 600)
    ]
    assert_clean(checkpointed)
    # Once finished: the last one only (the others were fallbacks for an interrupted run).
    result = cpesfa(
        "train", "--env", LINE, *TINY, "--save-freq", "100", "--keep-checkpoints", "3", cwd=tmp_path
    )
    assert result.returncode == 0, result.stderr
    folder = tmp_path / FOLDER
    assert sorted(p.name for p in folder.glob("rl_model_*")) == [
        "rl_model_600_steps.zip",
        "rl_model_replay_buffer_600_steps.pkl",
    ]
    assert_clean(folder)


# 2. Non-finite numbers.


def test_a_nan_phi_stops_training_with_exit_1_and_saves_nothing_after(tmp_path: Path) -> None:
    result = cpesfa("train", "--env", NAN_LINE, *TINY, "--save-freq", "50", cwd=tmp_path)
    assert result.returncode == 1, result.stderr
    assert "Traceback" not in result.stderr
    assert "Non-finite" in result.stderr and "at step 120" in result.stderr
    folder = tmp_path / "logs" / "cpesfa_sac" / "NaNLine-v0_1"
    assert (
        f"Last good checkpoint: {Path('logs/cpesfa_sac/NaNLine-v0_1/rl_model_100_steps.zip')}"
        in result.stderr
    )
    assert [c.steps for c in list_checkpoints(folder)] == [50, 100]  # none at or after the NaN
    assert not (folder / "NaNLine-v0.zip").exists() and not list(folder.glob("task_*.zip"))
    assert_clean(folder)


# 3-5. Signals, resume, determinism.


def test_stop_signals_flag_the_first_signal_and_let_the_second_act() -> None:
    # Python's own SIGINT handler, as at a terminal, even where the runner started with it ignored.
    outer = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
        with StopSignals() as signals:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.01)  # Python runs handlers between bytecodes of the main thread
            assert signals.signum == signal.SIGTERM and signals.requested
            with pytest.raises(KeyboardInterrupt):
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.01)
        assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before
    finally:
        signal.signal(signal.SIGINT, outer)


def test_stop_signals_leave_an_ignored_signal_ignored() -> None:
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)  # as a background job of a script starts
    try:
        with StopSignals() as signals:
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.01)
            assert not signals.requested
            os.kill(os.getpid(), signal.SIGTERM)  # still handled
            time.sleep(0.01)
            assert signals.signum == signal.SIGTERM
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, before)


def test_a_signal_while_the_cli_shuts_down_changes_nothing() -> None:
    # An exit handler that sends SIGINT and SIGTERM: as a Ctrl-C just after the command's work is done.
    code = (
        "import atexit, os, signal, sys\n"
        "atexit.register(lambda: [os.kill(os.getpid(), s) for s in (signal.SIGINT, signal.SIGTERM)])\n"
        "from sb3_cpesfa_cli.main import main\n"
        "sys.argv = ['cpesfa', 'list']\n"
        "main()\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr and "KeyboardInterrupt" not in done.stderr
    assert "Environments" in done.stdout


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two uninterrupted runs with the same seed, in one log folder (run 1 and run 2)."""
    cwd = tmp_path_factory.mktemp("reference")
    procs = [start("train", "--env", LINE, *TINY, cwd=cwd) for _ in range(2)]
    for proc in procs:
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
    return cwd / "logs" / "cpesfa_sac"


def test_same_seed_gives_identical_evaluations(reference: Path) -> None:
    with np.load(reference / "ReliableLine-v0_1" / "evaluations.npz") as a:
        with np.load(reference / "ReliableLine-v0_2" / "evaluations.npz") as b:
            assert a["timesteps"].tolist() == b["timesteps"].tolist() == [200, 400, 600]
            np.testing.assert_array_equal(a["results"], b["results"])


def test_eval_finds_an_env_given_as_module_and_id(reference: Path, tmp_path: Path) -> None:
    """A run on ``module:EnvId`` is evaluated from its folder (the module recorded in args.yml) or with
    ``--env module:EnvId``; a module beside the command is found without PYTHONPATH."""
    folder = reference / "ReliableLine-v0_1"
    result = cpesfa("eval", folder, "--n-episodes", "1", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    model = folder / "ReliableLine-v0.zip"
    result = cpesfa("eval", model, "--env", LINE, "--w", "0,1", "--n-episodes", "1", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    bare = {key: value for key, value in _env().items() if key != "PYTHONPATH"}
    command = [CLI, "eval", os.fspath(model), "--env", LINE, "--n-episodes", "1"]
    result = subprocess.run(command, cwd=TESTS, env=bare, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr


def test_sigint_saves_a_checkpoint_and_resume_finishes_the_run(tmp_path: Path, reference: Path) -> None:
    folder = tmp_path / "logs" / "cpesfa_sac" / "ReliableLine-v0_1"
    proc = start("train", "--env", LINE, *TINY, cwd=tmp_path)
    interrupt_after_rows(proc, folder, 4, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert f"Resume with: cpesfa train --resume {Path('logs/cpesfa_sac/ReliableLine-v0_1')}" in err
    checkpoint = latest_checkpoint(folder)
    assert checkpoint is not None and 80 <= checkpoint.steps < 600 and checkpoint.buffer_path is not None
    assert not (folder / "ReliableLine-v0.zip").exists()
    assert_clean(folder)
    rows_before = monitor_rows(folder)

    result = cpesfa("train", "--resume", folder, "--no-progress", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert f"Resuming {folder} at step {checkpoint.steps}" in result.stderr
    assert f"{600 - checkpoint.steps} steps in" in result.stdout
    assert (folder / "ReliableLine-v0.zip").is_file() and (folder / "task_1_ReliableLine-v0.zip").is_file()
    with np.load(folder / "evaluations.npz") as data:
        assert data["timesteps"].tolist() == [200, 400, 600]
    monitor = (folder / "0.monitor.csv").read_text().splitlines()
    assert sum(line.startswith("#") for line in monitor) == 1  # appended, not truncated
    assert monitor_rows(folder) >= rows_before + (600 - checkpoint.steps) // 20 - 1
    difference = abs(final_return(folder) - final_return(reference / "ReliableLine-v0_1"))
    assert difference <= RESUME_TOLERANCE, difference


def test_sigterm_saves_a_checkpoint_and_exits_143(tmp_path: Path) -> None:
    folder = tmp_path / "logs" / "cpesfa_sac" / "ReliableLine-v0_1"
    proc = start("train", "--env", LINE, *TINY, cwd=tmp_path)
    interrupt_after_rows(proc, folder, 3, signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "Resume with: cpesfa train --resume" in err
    assert latest_checkpoint(folder) is not None
    assert_clean(folder)


@pytest.mark.parametrize(
    ("signum", "status"), [(signal.SIGTERM, 143), (signal.SIGINT, 130), (signal.SIGHUP, 143)]
)
def test_a_signal_to_the_benchmark_alone_reaches_its_jobs(tmp_path: Path, signum: int, status: int) -> None:
    """``kill PID`` (or ``timeout``, or the terminal closing: SIGHUP) of a benchmark: its running job
    gets the signal once, through the benchmark, saves a checkpoint and stops; the benchmark records
    it and says how to resume. (Before, SIGTERM killed the benchmark and left the job training on,
    unwatched.)"""
    folder = tmp_path / "b" / "cpesfa_sac" / "cpesfa-Reacher-v0_1"
    proc = start(
        "benchmark", "--env", "reacher", "--algos", "cpesfa_sac", "--seeds", "1", "--tasks", "1-2",
        "--steps-per-task", "5000", "-j", "1", "-f", tmp_path / "b",
        "-params", "policy_kwargs:{net_arch:[16]}", "learning_starts:20", "batch_size:16",
        cwd=tmp_path,
    )  # fmt: skip
    interrupt_after_rows(proc, folder, 2, signum)
    try:
        _, err = proc.communicate(timeout=90)
    except subprocess.TimeoutExpired:
        pid = (read_holder(folder) or {}).get("pid")  # leave no training behind: the job, the benchmark
        if isinstance(pid, int):
            os.kill(pid, signal.SIGKILL)
        proc.kill()
        raise
    assert proc.returncode == status, err
    assert "each running job saved a checkpoint" in err and "Rerun the same command to resume" in err
    assert "Traceback" not in err
    assert latest_checkpoint(folder) is not None and not is_locked(folder)  # the job saved and ended
    summary = yaml.safe_load((tmp_path / "b" / "benchmark.json").read_text())  # JSON is YAML
    assert [job["outcome"] for job in summary["jobs"]] == ["interrupted"]
    assert_clean(folder)


def test_a_second_sigint_stops_at_once_and_leaves_valid_checkpoints(tmp_path: Path) -> None:
    folder = tmp_path / "logs" / "cpesfa_sac" / "ReliableLine-v0_1"
    proc = start("train", "--env", LINE, *TINY, "--save-freq", "20", cwd=tmp_path)
    interrupt_after_rows(proc, folder, 3, signal.SIGINT)
    time.sleep(0.01)
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert latest_checkpoint(folder) is not None
    assert_clean(folder)


def test_resume_needs_a_checkpoint(tmp_path: Path, reference: Path) -> None:
    result = cpesfa("train", "--resume", reference / "ReliableLine-v0_1", cwd=tmp_path)
    assert result.returncode == 2 and "is finished" in result.stderr
    unfinished = tmp_path / "unfinished"
    shutil.copytree(reference / "ReliableLine-v0_1", unfinished)
    (unfinished / "ReliableLine-v0.zip").unlink()
    result = cpesfa("train", "--resume", unfinished, cwd=tmp_path)
    assert result.returncode == 2 and "no checkpoint to resume from" in result.stderr
    result = cpesfa("train", "--resume", tmp_path, cwd=tmp_path)
    assert result.returncode == 2 and "is not a run folder" in result.stderr
    result = cpesfa("train", "--resume", tmp_path, "--seed", "3", "--steps-per-task", "5", cwd=tmp_path)
    assert result.returncode == 2 and "drop --steps-per-task, --seed" in result.stderr


def test_resume_continues_at_the_step_and_task_of_the_checkpoint(tmp_path: Path) -> None:
    from sb3_cpesfa.experiment.run import TrainOptions, prepare_resume, resume_options, run, run_experiment

    options = TrainOptions(
        algo="cpesfa_sac",
        env="reacher",
        tasks="1-2",
        steps_per_task=100,
        eval_freq=50,
        eval_episodes=1,
        seed=0,
        log_folder=tmp_path,
        hyperparams=["policy_kwargs:{net_arch:[16],repr_dim:4,encoder_arch:[8]}", "learning_starts:50"],
        save_freq=150,
        keep_checkpoints=5,
        num_threads=1,
    )
    first = run_experiment(options, progress=False)
    with np.load(first.run_folder / "evaluations.npz") as data:
        full = {k: data[k].tolist() for k in ("timesteps", "tasks")}
    assert full == {"timesteps": [50, 100, 150, 200], "tasks": [0, 0, 1, 1]}
    for name in ("cpesfa-Reacher-v0.zip", "task_2_cpesfa-Reacher-v0.zip"):
        (first.run_folder / name).unlink()  # as if it had stopped at the checkpoint of step 150

    exp = prepare_resume(resume_options(first.run_folder), first.run_folder)
    assert exp.resume_from is not None and exp.resume_from.steps == 150
    assert exp.model.task_schedule == {
        "tasks": [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]],
        "steps_per_task": 100,
        "start": 0,
    }
    assert exp.model.replay_buffer.size() == 150
    result = run(exp, progress=False)
    assert result.timesteps == 50 and result.run_folder == first.run_folder
    assert (result.run_folder / "task_2_cpesfa-Reacher-v0.zip").is_file()
    with np.load(result.run_folder / "evaluations.npz") as data:
        assert data["timesteps"].tolist() == [50, 100, 150, 200] and data["tasks"].tolist() == [0, 0, 1, 1]
        np.testing.assert_array_equal(data["task_weights"][-1], [0, 1, 0, 0])
    assert result.tasks[1].mean is not None


# 6. Hardening (issue 14): bad values, corrupt checkpoints, outputs, full disk, final evaluation,
#    divergence in the SAC family, the lock, leftovers, compact buffers.

SLOW_END = "reliability_envs:SlowEndLine-v0"
GATED = "reliability_envs:GatedLine-v0"
CORRIDOR = "reliability_envs:ReliableCorridor-v0"
FOLDER = Path("logs") / "cpesfa_sac" / "ReliableLine-v0_1"


def error_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.startswith("Error:")]


def assert_one_error(result: subprocess.CompletedProcess[str], status: int, *texts: str) -> str:
    assert result.returncode == status, result.stderr
    assert "Traceback" not in result.stderr, result.stderr
    errors = error_lines(result.stderr)
    assert len(errors) == 1, result.stderr
    for text in texts:
        assert text in errors[0], errors[0]
    return errors[0]


@pytest.fixture(scope="module")
def checkpointed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """
    A finished TINY run with checkpoints at steps 400, 500 and 600: the pruning a finished run does
    (down to its last checkpoint) is turned off, so that the tests can take the final model away and
    resume it as an interrupted run with several checkpoints.
    """
    cwd = tmp_path_factory.mktemp("checkpointed")
    args = ["train", "--env", LINE, *TINY, "--save-freq", "100", "--keep-checkpoints", "3", "--no-progress"]
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr("sb3_cpesfa.experiment.training.prune_checkpoints", lambda folder, keep: None)
        patch.chdir(cwd)
        result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    return cwd / FOLDER


def copy_run(folder: Path, tmp_path: Path) -> Path:
    target = tmp_path / FOLDER
    shutil.copytree(folder, target)
    return target


@pytest.mark.parametrize(
    ("algo", "env", "item", "key"),
    [
        ("cpesfa-sac", LINE, "batch_size:0", "batch_size"),
        ("cpesfa-sac", LINE, "gamma:abc", "gamma"),
        ("cpesfa-sac", LINE, "gamma:1.5", "gamma"),
        ("cpesfa-sac", LINE, "policy_kwargs:{net_arch:[-4]}", "policy_kwargs.net_arch"),
        ("cpesfa-sac", LINE, "policy_kwargs:{n_critics:0}", "policy_kwargs.n_critics"),
        ("cpesfa-sac", LINE, "target_update_interval:0", "target_update_interval"),
        ("cpesfa-sac", LINE, "batch_size:1.5", "batch_size"),
        ("sac", LINE, "gradient_steps:0", "gradient_steps"),
        ("cpesfa-discrete", CORRIDOR, "tau:abc", "tau"),
        ("sfdqn", CORRIDOR, "exploration_final_eps:5", "exploration_final_eps"),
    ],
)
def test_bad_hyperparameter_values_are_one_error_and_write_nothing(
    algo: str, env: str, item: str, key: str, tmp_path: Path
) -> None:
    args = [
        "train",
        "--algo",
        algo,
        "--env",
        env,
        "--w",
        "1,0",
        "--no-progress",
        "-f",
        str(tmp_path / "logs"),
    ]
    result = CliRunner().invoke(app, [*args, "-params", item])
    assert result.exit_code == 2, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    assert result.stderr.startswith(f"Error: Bad value for hyperparameter {key}:"), result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "logs").exists()


def test_bad_values_in_a_config_file_are_one_error(tmp_path: Path) -> None:
    conf = tmp_path / "conf.yml"
    conf.write_text("ReliableLine-v0:\n  learning_starts: -1\n")
    result = CliRunner().invoke(
        app, ["train", "--env", LINE, "--w", "1,0", "-conf", str(conf), "-f", str(tmp_path)]
    )
    assert result.exit_code == 2 and "Bad value for hyperparameter learning_starts" in result.stderr
    assert not (tmp_path / "cpesfa_sac").exists()


def test_checkpoint_buffers_hold_the_filled_part_in_float32(checkpointed: Path) -> None:
    buffer_path = checkpointed / "rl_model_replay_buffer_600_steps.pkl"
    assert buffer_path.stat().st_size < 1_000_000  # 600 transitions (was 132 MB: the whole buffer)
    # The final model is the last task's model (nothing trained between them): one file, two names.
    assert os.path.samefile(checkpointed / "ReliableLine-v0.zip", checkpointed / "task_1_ReliableLine-v0.zip")
    with open(buffer_path, "rb") as handle:
        buffer = pickle.load(handle)
    assert buffer.buffer_size == 600  # the default buffer_size: the run's 600 steps, not 10**6
    assert buffer.observations.dtype == np.float32 and buffer.observations.shape == (600, 1, 1)
    # The step that ends learn is not stored (SB3 stops the rollout before): 599 transitions.
    assert (
        buffer.pos == 599 and np.all(buffer.observations[599] == 0) and np.any(buffer.observations[598] != 0)
    )


def test_resume_skips_corrupt_and_incomplete_checkpoints(checkpointed: Path, tmp_path: Path) -> None:
    folder = copy_run(checkpointed, tmp_path)
    (folder / "ReliableLine-v0.zip").unlink()
    model_600 = folder / "rl_model_600_steps.zip"
    model_600.write_bytes(model_600.read_bytes()[:1000])  # truncated by a crash of the disk
    (folder / "rl_model_replay_buffer_500_steps.pkl").unlink()
    result = cpesfa("train", "--resume", folder, "--no-progress", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "Skipped the checkpoint at step 600: rl_model_600_steps.zip cannot be loaded" in result.stderr
    assert "Skipped the checkpoint at step 500: its replay buffer" in result.stderr
    assert f"Resuming {folder} at step 400" in result.stderr and "200 steps in" in result.stdout
    assert (folder / "rl_model_600_steps.zip.unusable").is_file()  # kept, out of the way
    assert (folder / "ReliableLine-v0.zip").is_file()
    assert_clean(folder)


def test_resume_without_a_usable_checkpoint_is_one_error(checkpointed: Path, tmp_path: Path) -> None:
    folder = copy_run(checkpointed, tmp_path)
    (folder / "ReliableLine-v0.zip").unlink()
    for checkpoint in list_checkpoints(folder):
        assert checkpoint.buffer_path is not None
        checkpoint.buffer_path.write_bytes(b"\x80\x05garbage")
    result = cpesfa("train", "--resume", folder, "--no-progress", cwd=tmp_path)
    assert_one_error(result, 2, "has no usable checkpoint", "step 600:", "step 400:")
    assert [c.steps for c in list_checkpoints(folder)] == [400, 500, 600]  # nothing renamed or lost


def test_resume_of_a_run_whose_config_changed_names_the_keys(checkpointed: Path, tmp_path: Path) -> None:
    folder = copy_run(checkpointed, tmp_path)
    (folder / "ReliableLine-v0.zip").unlink()
    config_file = folder / "ReliableLine-v0" / "config.yml"
    config = yaml.safe_load(config_file.read_text())
    config["learning_starts"] = config["learning_starts"] + 7
    config_file.write_text(yaml.safe_dump(config, sort_keys=False))
    result = cpesfa("train", "--resume", folder, "--no-progress", cwd=tmp_path)
    was = config["learning_starts"]
    assert_one_error(
        result, 2, "changed since it started", f"learning_starts: {was} in the run, {was - 7} now"
    )
    assert [c.steps for c in list_checkpoints(folder)] == [400, 500, 600]  # nothing renamed or lost


def test_resume_gives_a_run_its_own_values_back_with_params(checkpointed: Path, tmp_path: Path) -> None:
    """A run whose config.yml leaves out a key the config now sets (made before a default changed)
    is refused with the -params that give its value back; with them it resumes, and its args.yml
    records them. -params that change what the run trained with are still refused."""
    from sb3_cpesfa.experiment.algos import get_algo

    folder = copy_run(checkpointed, tmp_path)
    (folder / "ReliableLine-v0.zip").unlink()
    config_file = folder / "ReliableLine-v0" / "config.yml"
    config = yaml.safe_load(config_file.read_text())
    assert config.pop("learning_starts") == 50  # the run trained with the constructor's default
    config_file.write_text(yaml.safe_dump(config, sort_keys=False))
    default = get_algo("cpesfa_sac").constructor_defaults()["learning_starts"]
    result = cpesfa("train", "--resume", folder, "--no-progress", cwd=tmp_path)
    assert_one_error(result, 2, f"learning_starts: (unset: {default}) in the run, 50 now",
                     f"give its values back: -params learning_starts:{default}")  # fmt: skip
    result = cpesfa(
        "train", "--resume", folder, "-params", "learning_starts:60", "--no-progress", cwd=tmp_path
    )
    assert_one_error(result, 2, f"learning_starts: (unset: {default}) in the run, 60 now")
    result = cpesfa(
        "train", "--resume", folder, "-params", f"learning_starts:{default}", "--no-progress", cwd=tmp_path
    )
    assert result.returncode == 0, result.stderr
    assert f"Resuming {folder} at step 600" in result.stderr
    args = yaml.safe_load((folder / "ReliableLine-v0" / "args.yml").read_text())
    assert args["hyperparams"][-1] == f"learning_starts:{default}"
    assert "learning_starts:50" not in args["hyperparams"]  # replaced, not repeated
    assert (folder / "ReliableLine-v0.zip").is_file()


def test_resume_of_a_run_stopped_after_its_last_step_finishes_it(checkpointed: Path, tmp_path: Path) -> None:
    folder = copy_run(checkpointed, tmp_path)  # as an earlier version left it: checkpoint 600, no final model
    (folder / "ReliableLine-v0.zip").unlink()
    (folder / "task_1_ReliableLine-v0.zip").unlink()
    result = cpesfa("train", "--resume", folder, "--no-progress", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "0 steps in" in result.stdout
    assert (folder / "ReliableLine-v0.zip").is_file() and (folder / "task_1_ReliableLine-v0.zip").is_file()
    result = cpesfa("train", "--resume", folder, cwd=tmp_path)
    assert_one_error(result, 2, "is finished")


def test_a_signal_while_the_run_is_set_up_stops_it_and_keeps_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A Ctrl-C after the run folder exists and before the first step (here: while the training envs
    are wrapped) is the first signal, not a second one: the run stops, its new folder is removed (an
    empty ``--run-folder`` given by the user is kept, empty), exit 130."""
    training = importlib.import_module("sb3_cpesfa.experiment.training")
    original = training._monitor

    def interrupted(exp: object, folder: Path) -> object:
        signal.raise_signal(signal.SIGINT)
        return original(exp, folder)  # type: ignore[arg-type]

    monkeypatch.setattr(training, "_monitor", interrupted)
    given = tmp_path / "given"
    given.mkdir()
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # as at a terminal
    try:
        new = CliRunner().invoke(app, ["train", "--env", LINE, *TINY, "-f", os.fspath(tmp_path / "logs")])
        into_given = CliRunner().invoke(
            app, ["train", "--env", LINE, *TINY, "--run-folder", os.fspath(given)]
        )
    finally:
        signal.signal(signal.SIGINT, previous)
    for result in (new, into_given):
        assert result.exit_code == 130, result.output
        assert "Stopped: stopped by SIGINT before training started: nothing was kept." in result.stderr
        assert "second Ctrl-C" not in result.stderr
    assert list((tmp_path / "logs" / "cpesfa_sac").iterdir()) == []
    assert given.is_dir() and list(given.iterdir()) == []


def test_an_env_that_breaks_the_contract_in_training_is_one_error_and_keeps_nothing(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    env = "reliability_envs:ShortPhiLine-v0"
    result = CliRunner().invoke(app, ["train", "--env", env, *TINY, "-f", os.fspath(logs)])
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    assert "Error: info['phi'] must have shape (2,), got (1,). (at step 30)" in result.stderr
    assert list((logs / "cpesfa_sac").iterdir()) == []


def test_ctrl_c_in_the_final_evaluation_writes_the_final_model(tmp_path: Path) -> None:
    folder = tmp_path / "logs" / "cpesfa_sac" / "SlowEndLine-v0_1"
    proc = start("train", "--env", SLOW_END, *TINY, cwd=tmp_path)
    interrupt_after_rows(proc, folder, 30, signal.SIGINT)  # row 30 ends step 600: the final evaluation runs
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Interrupted after the last step: the run is complete" in err and "Resume with" not in err
    assert (folder / "SlowEndLine-v0.zip").is_file()
    with np.load(folder / "evaluations.npz") as data:
        assert data["timesteps"].tolist() == [200, 400, 600]
    result = cpesfa("train", "--resume", folder, cwd=tmp_path)
    assert_one_error(result, 2, "is finished")  # and so `cpesfa benchmark` skips it


@pytest.mark.parametrize(
    ("algo", "env"),
    [("cpesfa-sac", LINE), ("cpesfa-discrete", CORRIDOR), ("sac", LINE), ("sac-relabel", LINE)],
)
def test_a_diverging_learning_rate_stops_the_sac_family_with_one_message(
    algo: str, env: str, tmp_path: Path
) -> None:
    args = [
        "--algo", algo, "--env", env, "--w", "1,0", "--steps-per-task", "400", "--eval-freq", "0",
        "--eval-episodes", "1", "--seed", "0", "--no-progress", "--save-freq", "100",
        "-params", "policy_kwargs:{net_arch:[16]}", "learning_starts:150", "batch_size:16",
        "learning_rate:1e6",
    ]  # fmt: skip
    result = cpesfa("train", *args, cwd=tmp_path)
    line = assert_one_error(result, 1, "training diverged: Non-finite", "at step 15")
    assert "loss" in line or "gradient" in line or "parameters" in line
    assert "Last good checkpoint:" in result.stderr and "rl_model_100_steps.zip" in result.stderr
    folder = next((tmp_path / "logs" / algo.replace("-", "_")).iterdir())
    assert [c.steps for c in list_checkpoints(folder)] == [100]
    assert not list(folder.glob("*-v0.zip"))  # no final model
    model = get_algo(algo).algo_class.load(folder / "rl_model_100_steps.zip", device="cpu")
    assert all(bool(p.isfinite().all()) for p in model.policy.parameters())  # the last good one, intact


def _wait_for(path: Path, proc: subprocess.Popen[str]) -> None:
    deadline = time.monotonic() + 60
    while not path.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(proc.communicate())
        time.sleep(0.02)


def test_a_second_writer_is_refused_naming_the_holder(tmp_path: Path) -> None:
    folder = tmp_path / "run"
    gate = tmp_path / "gate"  # the holder's env steps wait while it exists: it holds the lock until then
    gate.touch()
    held = {GATE_VARIABLE: str(gate)}
    proc = start("train", "--env", GATED, *TINY, "--run-folder", folder, cwd=tmp_path, extra_env=held)
    try:
        _wait_for(folder / "cpesfa.lock", proc)
        second = cpesfa("train", "--env", LINE, *TINY, "--run-folder", folder, cwd=tmp_path)
        assert_one_error(second, 2, "is in use by process", str(proc.pid))
        resumed = cpesfa("train", "--resume", folder, cwd=tmp_path)
        assert_one_error(resumed, 2, "is in use by process", str(proc.pid))
        assert proc.poll() is None  # the holder was alive all along
    finally:
        gate.unlink()
        _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert not (folder / "cpesfa.lock").exists()  # released at the end


def test_after_kill_9_resume_takes_over_the_lock_and_cleans_up(tmp_path: Path) -> None:
    folder = tmp_path / FOLDER
    proc = start("train", "--env", LINE, *TINY, "--save-freq", "200", cwd=tmp_path)
    interrupt_after_rows(proc, folder, 16, signal.SIGKILL)  # step >= 320: checkpoint 200, rows after it
    proc.communicate(timeout=60)
    assert latest_checkpoint(folder) is not None and latest_checkpoint(folder).steps == 200  # type: ignore[union-attr]
    (folder / ".rl_model_400_steps.zip.k9x2.tmp").write_bytes(b"half a save")  # as kill -9 during a save
    result = cpesfa("train", "--resume", folder, "--no-progress", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert f"Took over the stale lock of process {proc.pid}" in result.stderr
    assert "Deleted 1 temporary file(s)" in result.stderr and "Dropped the rows" in result.stderr
    assert_clean(folder)
    rows = (folder / "0.monitor.csv").read_text().splitlines()[2:]  # after the JSON and the CSV header
    assert sum(int(row.split(",")[1]) for row in rows) <= 600  # no rows of episodes the resume went back on


def _train_in_process(tmp_path: Path, fail_after: int) -> tuple[Result, Path]:
    """The CLI in this process, with the disk full after ``fail_after`` atomic writes."""
    calls = {"n": 0}
    real = atomic_write

    def full_disk(path: str | os.PathLike[str], write: object, **kwargs: bool) -> None:
        calls["n"] += 1
        if calls["n"] > fail_after:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), os.fspath(path))
        real(path, write, **kwargs)  # type: ignore[arg-type]

    mp = pytest.MonkeyPatch()
    for module in (
        "sb3_cpesfa.experiment.checkpoints",
        "sb3_cpesfa.experiment.folders",
        "sb3_cpesfa.common.io",
    ):
        mp.setattr(f"{module}.atomic_write", full_disk)
    try:
        sys.path.insert(0, str(TESTS))
        args = ["train", "--env", LINE, *TINY, "--save-freq", "100", "-f", str(tmp_path / "logs")]
        return CliRunner().invoke(app, args), tmp_path / FOLDER
    finally:
        mp.undo()
        sys.path.remove(str(TESTS))


def test_a_full_disk_during_training_is_one_error_and_keeps_the_checkpoints(tmp_path: Path) -> None:
    result, folder = _train_in_process(tmp_path, fail_after=6)  # 4 config files, then a checkpoint
    assert result.exit_code == 1, result.output
    errors = error_lines(result.stderr)
    assert len(errors) == 1 and "No space left on device" in errors[0], result.stderr
    # the 7th write: the evaluation at step 200 (the checkpoint of that step comes after it)
    assert errors[0].startswith(
        f"Error: could not save the evaluations at step 200 to {folder}/evaluations.npz: "
        "No space left on device. Training stopped there; free some space"
    ), errors[0]
    assert "resume with: cpesfa train --resume" in errors[0]
    assert [c.steps for c in list_checkpoints(folder)] == [100]
    assert not (folder / LOCK_FILE).exists()  # released, whatever stopped the run
    assert_clean(folder)


def test_a_full_disk_at_the_start_leaves_no_run_folder(tmp_path: Path) -> None:
    result, folder = _train_in_process(tmp_path, fail_after=1)
    assert result.exit_code == 2, result.output
    assert "Error: Cannot write the run folder" in result.stderr
    assert not folder.exists()


def test_a_full_tmpfs_is_one_error(tmp_path: Path) -> None:
    """A real full disk: a 256 kB tmpfs in a private mount namespace (skipped where one cannot mount)."""

    if shutil.which("unshare") is None:
        pytest.skip("no unshare")
    disk, out = tmp_path / "disk", tmp_path / "out"
    disk.mkdir()
    train = shlex.join([CLI, "train", "--env", LINE, *TINY, "--save-freq", "100", "-f", str(disk / "logs")])
    script = (
        f"mount -t tmpfs -o size=256k tmpfs {disk} || exit 99; "
        f"{train} > {tmp_path}/stdout 2> {tmp_path}/stderr; echo $? > {tmp_path}/status; "
        f"cp -r {disk}/logs {out}"
    )
    done = subprocess.run(
        ["unshare", "-rm", "sh", "-c", script], env=_env(), capture_output=True, timeout=120
    )
    if done.returncode == 99 or not (tmp_path / "status").exists():
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr!r}")
    stderr = (tmp_path / "stderr").read_text()
    assert (tmp_path / "status").read_text().strip() == "1", stderr
    assert "Traceback" not in stderr and len(error_lines(stderr)) == 1
    assert "No space left on device" in error_lines(stderr)[0]
    folder = out / "cpesfa_sac" / "ReliableLine-v0_1"
    assert_clean(folder)


def test_unwritable_outputs_are_one_error(checkpointed: Path, tmp_path: Path) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    runner = CliRunner()
    for args in (
        ["eval", str(checkpointed / "ReliableLine-v0.zip"), "--n-episodes=1", f"--video={blocker}/a.gif"],
        ["plot", str(checkpointed), "-o", str(blocker / "plot.png")],
        ["report", str(checkpointed), "-o", str(blocker / "report")],
    ):
        sys.path.insert(0, str(TESTS))
        try:
            result = runner.invoke(app, args)
        finally:
            sys.path.remove(str(TESTS))
        assert result.exit_code == 2, (args, result.output)
        assert result.exception is None or isinstance(result.exception, SystemExit)
        assert result.stderr.startswith("Error: Cannot write") and "is a file, not a folder" in result.stderr


def test_a_write_error_of_plot_is_one_error(
    checkpointed: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def full(*args: object, **kwargs: object) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(tmp_path / "plot.png"))

    monkeypatch.setattr("sb3_cpesfa.experiment.figures.atomic_write", full)
    result = CliRunner().invoke(app, ["plot", str(checkpointed), "-o", str(tmp_path / "plot.png")])
    assert result.exit_code == 2 and result.stderr.startswith("Error: ") and "No space left" in result.stderr


def test_the_finite_guard_stops_an_optimizer_step_before_it_spoils_the_parameters() -> None:
    model = SAC("MlpPolicy", "Pendulum-v1", buffer_size=100, policy_kwargs={"net_arch": [8]})
    before = [p.detach().clone() for p in model.actor.parameters()]
    with FiniteGuard(model):
        for p in model.actor.parameters():
            p.grad = th.full_like(p, float("nan"))
        with pytest.raises(NonFiniteError, match="Non-finite gradient of actor at step 0"):
            model.actor.optimizer.step()
    for old, new in zip(before, model.actor.parameters(), strict=True):
        assert th.equal(old, new)  # the step did not happen
    model.actor.optimizer.step()  # unhooked after the with block


def test_a_stale_lock_file_is_taken_over_with_a_note(tmp_path: Path) -> None:
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    )
    (tmp_path / LOCK_FILE).write_text(f'{{"pid": {dead.stdout.strip()}, "host": "here"}}\n')
    assert not is_locked(tmp_path)
    with RunLock(tmp_path) as lock:
        assert (
            lock.note is not None and f"stale lock of process {dead.stdout.strip()} on host here" in lock.note
        )
        assert is_locked(tmp_path)
        with pytest.raises(ConfigError, match=f"in use by process {os.getpid()}"):
            RunLock(tmp_path).acquire()
    assert not (tmp_path / LOCK_FILE).exists()


def test_a_signal_during_an_atomic_write_waits_until_the_file_is_complete(tmp_path: Path) -> None:
    def write(tmp: Path) -> None:
        os.kill(os.getpid(), signal.SIGINT)  # a second Ctrl-C in the middle of a save
        time.sleep(0.01)
        tmp.write_text("whole")

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # whatever earlier tests set
    try:
        with pytest.raises(KeyboardInterrupt):
            atomic_write(tmp_path / "model.zip", write)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert (tmp_path / "model.zip").read_text() == "whole" and len(list(tmp_path.iterdir())) == 1


def test_resume_of_a_checkpoint_with_float64_observations(checkpointed: Path, tmp_path: Path) -> None:
    """Runs checkpointed before the envs moved to float32 observations resume (dtypes differ only)."""
    folder = copy_run(checkpointed, tmp_path)
    (folder / "ReliableLine-v0.zip").unlink()
    for checkpoint in list_checkpoints(folder)[:-1]:
        checkpoint.model_path.unlink()
    path = folder / "rl_model_600_steps.zip"
    model = get_algo("cpesfa_sac").algo_class.load(path)
    space = model.observation_space
    with warnings.catch_warnings():  # the infinite bounds cast to float64
        warnings.simplefilter("ignore", RuntimeWarning)
        model.observation_space = gym.spaces.Box(space.low, space.high, space.shape, np.float64)
    model.save(path)
    result = cpesfa("train", "--resume", folder, "--no-progress", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert f"Resuming {folder} at step 600" in result.stderr
    assert (folder / "ReliableLine-v0.zip").is_file()


def test_resume_of_a_run_given_its_run_folder(tmp_path: Path) -> None:
    """A run made with --run-folder (as `cpesfa benchmark` makes them) resumes in that folder."""
    folder = tmp_path / "run"
    result = cpesfa("train", "--env", LINE, *TINY, "--save-freq", "100", "--run-folder", folder, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    (folder / "ReliableLine-v0.zip").unlink()  # as an interrupted run leaves it
    result = cpesfa("train", "--resume", folder, "--no-progress", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert f"Resuming {folder} at step 600" in result.stderr
    assert (folder / "ReliableLine-v0.zip").is_file()
    assert_clean(folder)
