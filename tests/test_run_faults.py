"""Faults while ``cpesfa train`` runs: a run folder deleted or replaced, a save that fails (no
permission, a full disk), an env whose reward is not φᵀw; and what a run records and says about its
model files (``config.yml``'s hyperparameters, a damaged zip).

The faults are made in this process, through the CLI's entry point: the tests run as root, for whom a
``chmod`` does not stop a write, so a save that is not permitted is a patch that raises
``PermissionError`` from it (and from removing the lock file, as in a read-only folder); a deleted or
replaced folder is a real ``rmtree`` (and a file put in its place) at a known step.
"""

from __future__ import annotations

import errno
import os
import shutil
import sys
import warnings
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import yaml
from gymnasium import spaces
from sb3_cpesfa_cli.main import app
from typer.testing import CliRunner, Result

from sb3_cpesfa import PhiReplayBuffer
from sb3_cpesfa.common.buffers import EnvContractError, EnvContractWarning
from sb3_cpesfa.common.callbacks import TaskScheduleCallback
from sb3_cpesfa.experiment.algos import get_algo
from sb3_cpesfa.experiment.locks import LOCK_FILE, is_locked, read_holder

TESTS = Path(__file__).parent
LINE = "reliability_envs:ReliableLine-v0"
#: 600 steps of one task, evaluations every 200 steps (as tests/test_reliability.py's).
TINY = [
    "--algo", "cpesfa_sac", "--w", "1,0", "--steps-per-task", "600", "--eval-freq", "200",
    "--eval-episodes", "2", "--seed", "0", "--no-progress", "--num-threads", "1",
    "-params", "policy_kwargs:{net_arch:[16],repr_dim:4}", "learning_starts:50", "batch_size:32",
]  # fmt: skip
FOLDER = Path("cpesfa_sac") / "ReliableLine-v0_1"


@pytest.fixture(autouse=True)
def _test_envs() -> Iterator[None]:
    """The tests' env modules importable (``--env reliability_envs:...``)."""
    sys.path.insert(0, str(TESTS))
    try:
        yield
    finally:
        sys.path.remove(str(TESTS))


def train(*args: str | os.PathLike[str]) -> Result:
    return CliRunner().invoke(app, ["train", *map(os.fspath, args)], env={"COLUMNS": "200"})


def error_lines(result: Result) -> list[str]:
    return [line for line in result.stderr.splitlines() if line.startswith("Error:")]


def one_error(result: Result, status: int) -> str:
    assert result.exit_code == status, result.output
    assert "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    (line,) = error_lines(result)
    return line


def at_step(
    monkeypatch: pytest.MonkeyPatch, method: str, step: int, act: Callable[[TaskScheduleCallback], None]
) -> None:
    """Do ``act`` once, in the schedule callback's ``method``, at env step ``step``."""
    real = getattr(TaskScheduleCallback, method)
    done: list[bool] = []

    def patched(self: TaskScheduleCallback, *args: object) -> object:
        if self.num_timesteps == step and not done:
            done.append(True)
            act(self)
        return real(self, *args)

    monkeypatch.setattr(TaskScheduleCallback, method, patched)


# A run folder deleted or replaced while training.


def _delete(folder: Path) -> None:
    shutil.rmtree(folder)


def _replace_by_a_file(folder: Path) -> None:
    shutil.rmtree(folder)
    folder.write_text("not a run folder\n")


@pytest.mark.parametrize(
    ("method", "step", "change", "stopped_at", "reason"),
    [
        ("_on_step", 250, _delete, 251, "was deleted or moved"),  # found at the next step
        ("_on_step", 250, _replace_by_a_file, 251, "was replaced by a file"),
        ("_episodes", 400, _delete, 400, "was deleted or moved"),  # found by the evaluations' save
    ],
)
def test_a_run_folder_lost_mid_run_is_one_error_and_nothing_is_created_again(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    method: str,
    step: int,
    change: Callable[[Path], None],
    stopped_at: int,
    reason: str,
) -> None:
    folder = tmp_path / FOLDER
    at_step(monkeypatch, method, step, lambda _: change(folder))
    result = train("--env", LINE, *TINY, "--save-freq", "100", "-f", tmp_path)
    line = one_error(result, 1)
    assert line.startswith(f"Error: the run folder {folder} {reason} at step {stopped_at}: training stopped")
    assert "nothing more was written or created again" in line and "Start a new run" in line
    assert "Run folder:" not in result.stdout  # never a success
    if change is _delete:
        assert not folder.exists()  # not created again by a later save, the lock's release included
    else:
        assert folder.read_text() == "not a run folder\n"


def test_a_removed_lock_file_stops_the_run_which_then_resumes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = tmp_path / FOLDER
    at_step(monkeypatch, "_on_step", 350, lambda _: (folder / LOCK_FILE).unlink())
    result = train("--env", LINE, *TINY, "--save-freq", "100", "-f", tmp_path)
    line = one_error(result, 1)
    assert f"the run folder {folder} lost its lock file cpesfa.lock at step 351" in line
    assert f"resume with: cpesfa train --resume {folder}" in line
    monkeypatch.undo()
    resumed = train("--resume", folder, "--no-progress")
    assert resumed.exit_code == 0, resumed.output
    assert "Resuming" in resumed.stderr and "at step 300" in resumed.stderr


# A save that fails.


def test_a_failed_save_is_named_with_its_step_and_not_hidden_by_the_lock(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """As in a folder made read-only at step 200: the checkpoint's save is not permitted, nor is removing
    the lock file. The error names the save and its step; the lock file is left empty (no holder)."""
    from sb3_cpesfa.experiment import checkpoints

    folder = tmp_path / FOLDER
    real_write, real_unlink = checkpoints.atomic_write, os.unlink

    def not_permitted(path: str | os.PathLike[str], write: object, **kwargs: bool) -> None:
        if "_200_steps" in os.fspath(path):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), os.fspath(path))
        real_write(path, write, **kwargs)  # type: ignore[arg-type]

    def unlink(path: str | os.PathLike[str], *args: object, **kwargs: object) -> None:
        if os.path.basename(os.fspath(path)) == LOCK_FILE:
            raise PermissionError(errno.EPERM, os.strerror(errno.EPERM), os.fspath(path))
        real_unlink(path, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(checkpoints, "atomic_write", not_permitted)
    monkeypatch.setattr(os, "unlink", unlink)
    result = train("--env", LINE, *TINY, "--save-freq", "100", "-f", tmp_path)
    line = one_error(result, 1)
    monkeypatch.undo()
    buffer = folder / "rl_model_replay_buffer_200_steps.pkl"  # a checkpoint's buffer is written first
    assert line == (
        f"Error: could not save the replay buffer of the checkpoint at step 200 to {buffer}: Permission "
        f"denied. Training stopped there; make the run folder writable, then resume with: cpesfa train "
        f"--resume {folder}"
    )
    assert f"Last good checkpoint: {folder / 'rl_model_100_steps.zip'}" in result.stderr
    assert f"Note: Could not remove the lock file {folder / LOCK_FILE}" in result.stderr
    assert read_holder(folder) is None and not is_locked(folder)  # empty: it names and locks nothing
    resumed = train("--resume", folder, "--no-progress")
    assert resumed.exit_code == 0, resumed.output
    assert "stale lock" not in resumed.stderr and not (folder / LOCK_FILE).exists()


def test_a_failed_write_of_the_final_model_is_one_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from sb3_cpesfa.experiment import checkpoints

    folder = tmp_path / FOLDER
    final = folder / "ReliableLine-v0.zip"
    real_write = checkpoints.atomic_write

    def full(path: str | os.PathLike[str], write: object, **kwargs: bool) -> None:
        if Path(path) == final:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), os.fspath(path))
        real_write(path, write, **kwargs)  # type: ignore[arg-type]

    def no_hard_links(*args: object, **kwargs: object) -> None:
        raise OSError(errno.EXDEV, os.strerror(errno.EXDEV))

    monkeypatch.setattr(checkpoints, "atomic_write", full)
    monkeypatch.setattr(os, "link", no_hard_links)  # the final model is then written, not linked
    line = one_error(train("--env", LINE, *TINY, "-f", tmp_path), 1)
    assert line.startswith(
        f"Error: could not save the final model at step 600 to {final}: No space left on device."
    )
    assert not final.exists() and not (folder / LOCK_FILE).exists()


# An env whose reward is not φᵀw.


def test_an_env_whose_reward_is_not_phi_w_is_one_error_before_training(tmp_path: Path) -> None:
    """A wrapper that adds 1 to the reward: refused at the first step (exit 2), nothing kept."""
    result = train("--env", "reliability_envs:OffsetRewardLine-v0", *TINY, "-f", tmp_path)
    line = one_error(result, 2)
    assert line.startswith("Error: The env's reward is not φᵀw (the SF task contract")
    assert "(off by +1; w = [1, 0])" in line and "make the reward float(info['phi'] @ w)" in line
    assert line.endswith("(at step 1)")
    assert list((tmp_path / "cpesfa_sac").iterdir()) == []


def test_a_reward_that_drifts_from_phi_w_later_is_one_warning(tmp_path: Path) -> None:
    result = train("--env", "reliability_envs:DriftingRewardLine-v0", *TINY, "-f", tmp_path)
    assert result.exit_code == 0, result.output
    warned = [line for line in result.stderr.splitlines() if line.startswith("Warning:")]
    assert len(warned) == 1, result.stderr
    assert warned[0].startswith("Warning: at step 300: The env's reward is not φᵀw any more")
    assert "(off by +1; w = [1, 0])" in warned[0] and "Reported once." in warned[0]


def test_a_two_task_run_with_a_switch_raises_no_reward_alarm(tmp_path: Path) -> None:
    """The reward of the switch step is the finished task's; it is not a mismatch."""
    args = [*TINY, "--w", "0,1", "--steps-per-task", "200"]  # tasks [1, 0] then [0, 1]
    with warnings.catch_warnings():
        warnings.simplefilter("error", EnvContractWarning)  # a warning would fail the run
        result = train("--env", LINE, *args, "-f", tmp_path)
    assert result.exit_code == 0, result.output
    assert "Warning:" not in result.stderr and "φᵀw" not in result.output
    with np.load(tmp_path / FOLDER / "evaluations.npz") as data:
        assert data["tasks"].tolist() == [0, 1]


def test_the_buffer_checks_rewards_against_the_task_of_the_step() -> None:
    space = spaces.Box(-1.0, 1.0, (1,), np.float32)
    buffer = PhiReplayBuffer(10, space, space, phi_dim=2, task=[1.0, 0.0])
    obs, phi = np.zeros((1, 1)), {"phi": np.array([0.5, 2.0])}

    def add(reward: float) -> None:
        buffer.add(obs, obs, obs, np.array([reward]), np.zeros(1), [phi])

    add(7.0)  # not checked: nothing says the envs are on the buffer's task
    buffer.check_rewards = True
    add(0.5)
    buffer.set_task([0.0, 1.0])  # a switch between the env's step and add: the reward is [1, 0]'s
    with warnings.catch_warnings():
        warnings.simplefilter("error", EnvContractWarning)
        add(0.5)
        add(2.0)
    with pytest.warns(EnvContractWarning, match=r"env 0 returned 0\.5 where φᵀw = 2 \(off by -1\.5"):
        add(0.5)  # [1, 0]'s again, a step after the switch
    with warnings.catch_warnings():
        warnings.simplefilter("error", EnvContractWarning)
        add(0.5)  # once
    fresh = PhiReplayBuffer(10, space, space, phi_dim=2, task=[1.0, 0.0])
    fresh.check_rewards = True
    with pytest.raises(EnvContractError, match=r"not φᵀw .*off by \+6\.5"):
        fresh.add(obs, obs, obs, np.array([7.0]), np.zeros(1), [phi])
    assert fresh.pos == 0  # nothing of that step stored


# config.yml: every hyperparameter of the run.


def _recorded(folder: Path, env_name: str) -> dict[str, object]:
    return dict(yaml.safe_load((folder / env_name / "config.yml").read_text()))


def _default(algo: str, key: str) -> object:
    """What a run of ``algo`` trains with for ``key`` when no config sets it."""
    spec = get_algo(algo)
    return spec.defaults.get(key, spec.constructor_defaults()[key])


#: Constructor arguments that no test config here sets.
UNSET = (
    "learning_rate",
    "gamma",
    "tau",
    "buffer_size",
    "train_freq",
    "gradient_steps",
    "ent_coef",
    "n_steps",
)


def test_config_yml_of_an_own_env_records_every_hyperparameter(tmp_path: Path) -> None:
    """An env no hyperparameter file names trains with the algorithm's defaults: config.yml states them."""
    result = train("--env", LINE, *TINY, "-f", tmp_path)
    assert result.exit_code == 0, result.output
    config = _recorded(tmp_path / FOLDER, "ReliableLine-v0")
    for key in UNSET:
        assert config[key] == _default("cpesfa_sac", key), key
    assert config["learning_starts"] == 50 and config["batch_size"] == 32  # -params
    assert config["steps_per_task"] == 600  # and the run settings, as before
    assert not {"seed", "device", "verbose", "tensorboard_log"} & set(config)  # args.yml records those
    model = get_algo("cpesfa_sac").algo_class.load(tmp_path / FOLDER / "ReliableLine-v0.zip", device="cpu")
    assert (model.gamma, model.tau, model.learning_rate) == (
        config["gamma"],
        config["tau"],
        config["learning_rate"],
    )


def test_config_yml_of_an_mo_gymnasium_env_records_every_hyperparameter(tmp_path: Path) -> None:
    pytest.importorskip("mo_gymnasium")
    env = "mo-mountaincarcontinuous-v0"
    result = train(
        "--env", env, "--w", "1,0", "--steps-per-task", "40", "--eval-freq", "0", "--eval-episodes", "1",
        "--seed", "0", "--no-progress", "-params", "policy_kwargs:{net_arch:[8],repr_dim:3,encoder_arch:[4]}",
        "learning_starts:20", "batch_size:8", "-f", tmp_path,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    config = _recorded(tmp_path / "cpesfa_sac" / f"{env}_1", env)
    for key in (*UNSET, "target_entropy"):
        assert config[key] == _default("cpesfa_sac", key), key
    assert config["learning_starts"] == 20 and config["policy_kwargs"]["repr_dim"] == 3


# A damaged model zip.


def test_a_zip_with_bytes_overwritten_inside_is_one_clean_error(tmp_path: Path) -> None:
    result = train("--env", LINE, *TINY, "--steps-per-task", "100", "--eval-freq", "0", "-f", tmp_path)
    assert result.exit_code == 0, result.output
    model = tmp_path / FOLDER / "ReliableLine-v0.zip"
    damaged = tmp_path / FOLDER / "damaged.zip"  # in its run folder, which tells the env
    data = bytearray(model.read_bytes())
    with zipfile.ZipFile(model) as archive:
        entry = archive.getinfo("policy.pth")
    middle = entry.header_offset + 30 + len(entry.filename) + entry.compress_size // 2  # inside policy.pth
    data[middle : middle + 64] = bytes(64)
    damaged.write_bytes(bytes(data))
    evaluated = CliRunner().invoke(app, ["eval", str(damaged), "--n-episodes", "1"])
    line = one_error(evaluated, 2)
    assert line.startswith(f"Error: {damaged} is damaged (")
    assert line.count("Error") == 1 and "wasn't a zip-file" not in line
    assert "Use an undamaged copy of it, or another model of its run" in line
