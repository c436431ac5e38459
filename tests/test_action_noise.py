"""rl-zoo3's noise_type/noise_std config keys: SB3 action noise for ``cpesfa train``."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from gymnasium import spaces
from sb3_cpesfa_cli.main import app
from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise
from typer.testing import CliRunner

from sb3_cpesfa import NStepPhiReplayBuffer
from sb3_cpesfa.experiment import TrainOptions, prepare
from sb3_cpesfa.experiment.action_noise import build_action_noise
from sb3_cpesfa.experiment.algos import EnvFacts, get_algo
from sb3_cpesfa.experiment.config import model_kwargs, resolve_config
from sb3_cpesfa.experiment.errors import ConfigError

REACHER = "cpesfa/Reacher-v0"
TINY = ["policy_kwargs:{net_arch:[16],repr_dim:4,encoder_arch:[8]}", "buffer_size:1000", "learning_starts:10"]
BOX = spaces.Box(-1.0, 1.0, (2,))


def _kwargs(*params: str, action_space: spaces.Space = BOX, algo: str = "cpesfa_sac") -> dict[str, object]:
    spec = get_algo(algo)
    config = resolve_config(spec, REACHER, overrides=list(params))
    return model_kwargs(spec, config, EnvFacts(4, spaces.Box(-1.0, 1.0, (6,)), action_space))


@pytest.mark.parametrize(
    ("noise_type", "cls"),
    [("ornstein-uhlenbeck", OrnsteinUhlenbeckActionNoise), ("normal", NormalActionNoise)],
)
def test_noise_keys_become_sb3_action_noise(noise_type: str, cls: type) -> None:
    kwargs = _kwargs(f"noise_type:{noise_type}", "noise_std:0.3")
    noise = kwargs["action_noise"]
    assert type(noise) is cls
    assert np.array_equal(noise._mu, np.zeros(2)) and np.array_equal(noise._sigma, np.full(2, 0.3))
    assert "noise_type" not in kwargs and "noise_std" not in kwargs
    assert "action_noise" not in _kwargs()  # off unless asked for


@pytest.mark.parametrize(
    ("params", "message"),
    [
        (["noise_type:normal"], "noise_type in the merged config needs noise_std"),
        (["noise_std:0.2"], "noise_std in the merged config needs noise_type"),
        (["noise_type:pink", "noise_std:0.2"], "must be one of normal, ornstein-uhlenbeck; got 'pink'"),
        (["noise_type:normal", "noise_std:-1"], "noise_std in the merged config must be a positive number"),
        (["noise_type:normal", "noise_std:abc"], "must be a positive number, got 'abc'"),
        (["noise_type:normal", "noise_std:.nan"], "must be a positive number"),
        (["action_noise:abc"], "action_noise in `hyperparams` is an object, not a config value"),
    ],
)
def test_bad_noise_settings_are_config_errors(params: list[str], message: str) -> None:
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        _kwargs(*params)


def test_noise_needs_continuous_actions() -> None:
    with pytest.raises(ConfigError, match=r"continuous actions; this env's actions are Discrete\(9\)"):
        build_action_noise("normal", 0.1, spaces.Discrete(9))
    with pytest.raises(ConfigError, match="Unknown hyperparameter 'noise_type'"):
        resolve_config(get_algo("sfdqn"), "cpesfa/ReacherDiscrete-v0", overrides=["noise_type:normal"])


def test_noise_changes_the_collected_actions(tmp_path: Path) -> None:
    """The noise reaches SB3's collection: the same seed collects other actions with it than without."""

    def collected(*params: str) -> np.ndarray:
        options = TrainOptions(tasks="1", seed=0, log_folder=tmp_path, hyperparams=[*TINY, *params])
        exp = prepare(options)
        try:
            exp.model.learn(30)
            return exp.model.replay_buffer.actions[:30].copy()
        finally:
            exp.train_env.close()
            exp.eval_env.close()

    plain, again = collected(), collected()
    noisy = collected("noise_type:ornstein-uhlenbeck", "noise_std:0.5")
    assert np.array_equal(plain, again)
    assert not np.allclose(plain, noisy)
    assert np.all(np.abs(noisy) <= 1.0)  # SB3 clips the noisy action to the bounds


def test_train_records_the_noise_and_rejects_bad_values(tmp_path: Path) -> None:
    runner = CliRunner()
    args = ["train", "--env", "reacher", "--tasks", "1", "--steps-per-task", "40", "--eval-freq", "0",
            "--seed", "0", "--no-progress", "-f", os.fspath(tmp_path), "-params", *TINY]  # fmt: skip
    result = runner.invoke(app, [*args, "noise_type:normal", "noise_std:0.2"])
    assert result.exit_code == 0, result.output
    folder = tmp_path / "cpesfa_sac" / "cpesfa-Reacher-v0_1"
    config = yaml.safe_load((folder / "cpesfa-Reacher-v0" / "config.yml").read_text())
    assert config["noise_type"] == "normal" and config["noise_std"] == 0.2
    bad = runner.invoke(app, [*args, "noise_type:normal"])
    assert bad.exit_code == 2 and "Traceback" not in bad.output
    assert "noise_type in the merged config needs noise_std" in bad.stderr
    assert sorted(p.name for p in (tmp_path / "cpesfa_sac").iterdir()) == ["cpesfa-Reacher-v0_1"]


@pytest.mark.parametrize("algo", ["cpesfa_sac", "sf_sac", "sf_sac_gpi", "sac", "sac_relabel"])
def test_point_maze_ships_correlated_noise_and_ten_step_targets(algo: str, tmp_path: Path) -> None:
    """Every continuous algorithm's Point Maze entry: OU noise and 10-step targets (docs/benchmarks.md)."""
    exp = prepare(TrainOptions(algo=algo, env="point-maze", tasks="1", log_folder=tmp_path))
    try:
        model = exp.model
        assert isinstance(model.action_noise, OrnsteinUhlenbeckActionNoise)
        assert np.array_equal(model.action_noise._sigma, np.full(2, 0.5))
        assert model.n_steps == 10 and model.replay_buffer.n_steps == 10
        if algo != "sac":
            assert isinstance(model.replay_buffer, NStepPhiReplayBuffer)
    finally:
        exp.train_env.close()
        exp.eval_env.close()
