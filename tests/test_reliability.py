"""Reliability of ``cpesfa train``: atomic saves, checkpoints, non-finite stops, SIGINT/SIGTERM, resume,
determinism. Runs the installed console script in subprocesses, with real signals."""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from sb3_cpesfa.common.io import atomic_write
from sb3_cpesfa.experiment.checkpoints import latest_checkpoint, list_checkpoints
from sb3_cpesfa.experiment.interrupt import StopSignals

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


def start(*args: str | os.PathLike[str], cwd: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [CLI, *map(os.fspath, args)],
        cwd=cwd,
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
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


def test_save_freq_keeps_the_last_k_checkpoints(tmp_path: Path) -> None:
    result = cpesfa(
        "train", "--env", LINE, *TINY, "--save-freq", "100", "--keep-checkpoints", "3", cwd=tmp_path
    )
    assert result.returncode == 0, result.stderr
    folder = tmp_path / "logs" / "cpesfa_sac" / "ReliableLine-v0_1"
    assert [c.steps for c in list_checkpoints(folder)] == [400, 500, 600]
    assert sorted(p.name for p in folder.glob("rl_model_replay_buffer_*")) == [
        f"rl_model_replay_buffer_{n}_steps.pkl" for n in (400, 500, 600)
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
    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    with StopSignals() as signals:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.01)  # Python runs handlers between bytecodes of the main thread
        assert signals.signum == signal.SIGTERM and signals.requested
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.01)
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before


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
    assert result.returncode == 2 and "no checkpoint to resume from" in result.stderr
    result = cpesfa("train", "--resume", tmp_path, cwd=tmp_path)
    assert result.returncode == 2 and "is not a run folder" in result.stderr
    result = cpesfa("train", "--resume", tmp_path, "--seed", "3", "--steps-per-task", "5", cwd=tmp_path)
    assert result.returncode == 2 and "drop --steps-per-task, --seed" in result.stderr


def test_resume_continues_at_the_step_and_task_of_the_checkpoint(tmp_path: Path) -> None:
    from sb3_cpesfa.experiment.run import TrainOptions, prepare_resume, resume_options, run, train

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
    first = train(options, progress=False)
    with np.load(first.run_folder / "evaluations.npz") as data:
        full = {k: data[k].tolist() for k in ("timesteps", "tasks")}
    assert full == {"timesteps": [50, 100, 150, 200], "tasks": [0, 0, 1, 1]}
    for name in ("cpesfa-Reacher-v0.zip", "task_2_cpesfa-Reacher-v0.zip"):
        (first.run_folder / name).unlink()  # as if it had stopped at the checkpoint of step 150

    exp = prepare_resume(resume_options(first.run_folder), first.run_folder)
    assert exp.resume_from is not None and exp.resume_from.steps == 150
    assert exp.model.task_schedule == {  # type: ignore[attr-defined]
        "tasks": [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]],
        "steps_per_task": 100,
        "start": 0,
    }
    assert exp.model.replay_buffer.size() == 150  # type: ignore[attr-defined]
    result = run(exp, progress=False)
    assert result.timesteps == 50 and result.run_folder == first.run_folder
    assert (result.run_folder / "task_2_cpesfa-Reacher-v0.zip").is_file()
    with np.load(result.run_folder / "evaluations.npz") as data:
        assert data["timesteps"].tolist() == [50, 100, 150, 200] and data["tasks"].tolist() == [0, 0, 1, 1]
        np.testing.assert_array_equal(data["task_weights"][-1], [0, 1, 0, 0])
    assert result.tasks[1].mean is not None
