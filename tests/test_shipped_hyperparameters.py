"""``sb3_cpesfa.shipped_hyperparameters``: the packaged hyperparameters of an algorithm on an env, as
constructor keyword arguments that build the model ``cpesfa train`` builds."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import gymnasium as gym
import pytest
from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise

import sb3_cpesfa
from sb3_cpesfa import SFDQN, CPeSFASAC, shipped_hyperparameters
from sb3_cpesfa.experiment import ConfigError
from sb3_cpesfa.experiment.algos import ALGOS
from sb3_cpesfa.experiment.config import RUN_DEFAULTS, ZOO_ONLY_KEYS, default_config_dir, read_config_file

ROOT = Path(__file__).resolve().parents[1]
#: Keys of the files that become something else among the keyword arguments.
CONVERTED = {"noise_type", "noise_std", "train_freq"}


def _entry(algo: str, env_id: str) -> dict[str, Any]:
    return read_config_file(default_config_dir() / f"{algo}.yml")[env_id]


def _shipped_pairs() -> list[tuple[str, str]]:
    return [
        (algo, env_id) for algo in ALGOS for env_id in read_config_file(default_config_dir() / f"{algo}.yml")
    ]


def test_the_package_exports_it() -> None:
    assert sb3_cpesfa.shipped_hyperparameters is shipped_hyperparameters
    assert "shipped_hyperparameters" in sb3_cpesfa.__all__


@pytest.mark.parametrize(("algo", "env_id"), _shipped_pairs())
def test_the_kwargs_are_the_files_values_without_rl_zoo_keys(algo: str, env_id: str) -> None:
    kwargs = shipped_hyperparameters(algo, env_id)
    entry = _entry(algo, env_id)
    assert not (ZOO_ONLY_KEYS | set(RUN_DEFAULTS) | {"noise_type", "noise_std"}) & set(kwargs)
    assert kwargs["policy"] == entry["policy"] == "MlpPolicy"
    for key, value in entry.items():
        if key not in ZOO_ONLY_KEYS | CONVERTED | {"policy_kwargs"}:
            assert kwargs[key] == value, key
    for key, value in entry.get("policy_kwargs", {}).items():
        assert kwargs["policy_kwargs"][key] == value, key
    assert ("action_noise" in kwargs) == ("noise_type" in entry)


def test_the_kwargs_build_a_model_with_the_files_values() -> None:
    entry = _entry("cpesfa_sac", "cpesfa/Reacher-v0")
    env = gym.make("cpesfa/Reacher-v0")
    model = CPeSFASAC(env=env, **shipped_hyperparameters("cpesfa_sac", "reacher"))  # an alias works too
    for key in ("gamma", "learning_rate", "batch_size", "target_entropy"):
        assert getattr(model, key) == entry[key], key
    for key, value in entry["policy_kwargs"].items():
        assert model.policy_kwargs[key] == value, key
    assert model.policy.repr_dim == 16
    env.close()
    entry = _entry("sfdqn", "cpesfa/GridWorld-v0")
    env = gym.make("cpesfa/GridWorld-v0")
    model = SFDQN(env=env, **shipped_hyperparameters("sfdqn", "cpesfa/GridWorld-v0"))
    for key in ("gamma", "batch_size", "learning_starts", "target_update_interval", "exploration_fraction"):
        assert getattr(model, key) == entry[key], key
    assert model.train_freq.frequency == entry["train_freq"]
    env.close()


def test_noise_is_an_object_and_fixed_values_are_the_algorithms() -> None:
    noise = shipped_hyperparameters("sac_relabel", "point-maze")["action_noise"]
    assert isinstance(noise, OrnsteinUhlenbeckActionNoise)
    assert noise._sigma.tolist() == [0.5, 0.5]
    assert shipped_hyperparameters("sf_sac", "cpesfa/Reacher-v0")["policy_kwargs"]["repr_dim"] == 0


@pytest.mark.parametrize(
    ("algo", "env_id", "message"),
    [
        (
            "cpesfa_sak",
            "cpesfa/Reacher-v0",
            r"Unknown algorithm 'cpesfa_sak'\. Did you mean 'cpesfa_sac'.*Available: ",
        ),
        (
            "cpesfa_sac",
            "reachr",
            r"the env 'reachr': it has no env record\. The envs: reacher \(cpesfa/Reacher-v0\)",
        ),
        (
            "cpesfa_sac",
            "CartPole-v1",
            r"'CartPole-v1': it has no env record.*point-maze \(cpesfa/PointMaze-v0\)",
        ),
        ("sfdqn", "cpesfa/Reacher-v0", r"sfdqn does not support the Box action space.*cpesfa_sac"),
    ],
)
def test_bad_names_are_one_value_error_naming_the_valid_ones(algo: str, env_id: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message) as info:
        shipped_hyperparameters(algo, env_id)
    assert isinstance(info.value, ValueError)


def test_the_readme_example_builds_the_model_of_the_file() -> None:
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(encoding="utf-8"), re.S)
    snippet = next(block for block in blocks if "shipped_hyperparameters(" in block)
    namespace: dict[str, Any] = {}
    exec(snippet, namespace)  # the repository's own README
    assert (namespace["kwargs"]["learning_rate"], namespace["kwargs"]["policy_kwargs"]["repr_dim"]) == (
        3e-4,
        16,
    )
    model = namespace["model"]
    assert isinstance(model, CPeSFASAC) and model.learning_rate == 3e-4 and model.gamma == 0.95
    model.env.close()


def test_an_env_record_gives_its_own_or_the_algorithms_defaults(scratch_records: list[str]) -> None:
    from sb3_cpesfa import EnvRecord, register_env
    from sb3_cpesfa.experiment.algos import TABLE_2_SAC

    register_env(
        EnvRecord(
            env_id="ShippedLine-v0",
            entry_point="toy_envs:LineEnv",
            tasks=[[1, 0], [0, 1]],
            hyperparams={"cpesfa_sac": {"gamma": 0.5, "policy_kwargs": {"repr_dim": 4}}},
        )
    )
    assert shipped_hyperparameters("cpesfa_sac", "ShippedLine-v0") == {
        "policy": "MlpPolicy",
        "gamma": 0.5,
        "policy_kwargs": {"repr_dim": 4},
    }
    assert shipped_hyperparameters("sac", "ShippedLine-v0") == {"policy": "MlpPolicy", **TABLE_2_SAC}
