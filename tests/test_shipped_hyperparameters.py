"""``sb3_cpesfa.shipped_hyperparameters``: the packaged hyperparameters of an algorithm on an env, as
constructor keyword arguments that build the model ``cpesfa train`` builds."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import gymnasium as gym
import pytest
from stable_baselines3 import SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise

import sb3_cpesfa
from sb3_cpesfa import CPeSFASAC, shipped_hyperparameters
from sb3_cpesfa.experiment import ConfigError
from sb3_cpesfa.experiment.action_noise import NOISE_KEYS, NOISE_TYPES, build_action_noise
from sb3_cpesfa.experiment.algos import ALGOS
from sb3_cpesfa.experiment.config import RUN_DEFAULTS, ZOO_ONLY_KEYS, default_config_dir, read_config_file
from sb3_cpesfa.zoo import ZOO_ALGOS

ROOT = Path(__file__).resolve().parents[1]
#: Keys of the files that become something else among the keyword arguments.
CONVERTED = {"noise_type", "noise_std", "train_freq"}

REACHER, POINT_MAZE = "cpesfa/Reacher-v0", "cpesfa/PointMaze-v0"
REACHER_DISCRETE, GRID_WORLD = "cpesfa/ReacherDiscrete-v0", "cpesfa/GridWorld-v0"
POINT_MAZE_DISCRETE = "cpesfa/PointMazeDiscrete-v0"
TABLE_2_NETS = {"net_arch": {"pi": [64, 64], "qf": [256, 256]}}
REACHER_SAC = {"gamma": 0.95, "learning_rate": 3e-4, "batch_size": 256, "target_entropy": 0}
POINT_MAZE_SAC = {
    "gamma": 0.99,
    "learning_rate": 1e-3,
    "batch_size": 128,
    "noise_type": "ornstein-uhlenbeck",
    "noise_std": 0.5,
    "n_steps": 10,
}
DQN_SETTINGS = {
    "learning_rate": 1e-3,
    "batch_size": 128,
    "train_freq": 1,
    "learning_starts": 500,
    "target_update_interval": 500,
    "exploration_fraction": 0.03,
    "exploration_final_eps": 0.05,
}
PESFA_NETS = {"net_arch": [256, 256], "repr_dim": 32, "encoder_arch": [64, 64], "decoder_arch": [128, 128]}
#: The settings each algorithm trains with on each env its file names: the values its entry states and
#: those of the constructor's (and its policy's) defaults that it relies on. A line removed where its
#: value is not the default, or a default changed that an entry relies on, fails here; so does a value a
#: file sets that is not listed here.
SHIPPED: dict[tuple[str, str], dict[str, Any]] = {
    ("cpesfa_sac", REACHER): {
        **REACHER_SAC,
        "policy_kwargs": {**TABLE_2_NETS, "repr_dim": 16, "encoder_arch": [32, 32]},
    },
    ("cpesfa_sac", POINT_MAZE): {
        **POINT_MAZE_SAC,
        "policy_kwargs": {**TABLE_2_NETS, "repr_dim": 32, "encoder_arch": [32, 32]},
    },
    **{
        (algo, env_id): {**values, "policy_kwargs": {**TABLE_2_NETS, "repr_dim": 0}}
        for algo in ("sf_sac", "sf_sac_gpi")
        for env_id, values in ((REACHER, REACHER_SAC), (POINT_MAZE, POINT_MAZE_SAC))
    },
    **{
        (algo, REACHER): {**REACHER_SAC, "policy_kwargs": {**TABLE_2_NETS, "n_critics": 3}}
        for algo in ("sac", "sac_relabel")
    },
    **{
        (algo, POINT_MAZE): {**POINT_MAZE_SAC, "policy_kwargs": TABLE_2_NETS}
        for algo in ("sac", "sac_relabel")
    },
    ("cpesfa_discrete", REACHER_DISCRETE): {
        "gamma": 0.95,
        "learning_rate": 1e-3,
        "batch_size": 128,
        "target_entropy_ratio": 0.98,
        "policy_kwargs": {**TABLE_2_NETS, "repr_dim": 16, "encoder_arch": [32, 32]},
    },
    ("cpesfa_discrete", GRID_WORLD): {
        "gamma": 0.9,
        "learning_rate": 1e-3,
        "batch_size": 128,
        "target_entropy_ratio": 0.7,
        "policy_kwargs": {**TABLE_2_NETS, "repr_dim": 48, "encoder_arch": [32, 32]},
    },
    ("cpesfa_discrete", POINT_MAZE_DISCRETE): {
        "gamma": 0.99,
        "learning_rate": 1e-3,
        "batch_size": 128,
        "target_entropy_ratio": 0.7,
        "policy_kwargs": {**TABLE_2_NETS, "repr_dim": 32, "encoder_arch": [32, 32]},
    },
    **{
        ("sf_discrete", env_id): {**values, "policy_kwargs": {**TABLE_2_NETS, "repr_dim": 0}}
        for env_id, values in (
            (
                POINT_MAZE_DISCRETE,
                {"gamma": 0.99, "learning_rate": 1e-3, "batch_size": 128, "target_entropy_ratio": 0.7},
            ),
            (
                REACHER_DISCRETE,
                {"gamma": 0.95, "learning_rate": 1e-3, "batch_size": 128, "target_entropy_ratio": 0.98},
            ),
            (
                GRID_WORLD,
                {"gamma": 0.9, "learning_rate": 1e-3, "batch_size": 128, "target_entropy_ratio": 0.7},
            ),
        )
    },
    ("sfdqn", REACHER_DISCRETE): {"gamma": 0.95, **DQN_SETTINGS, "policy_kwargs": {"net_arch": [256, 256]}},
    ("sfdqn", GRID_WORLD): {"gamma": 0.9, **DQN_SETTINGS, "policy_kwargs": {"net_arch": [256, 256]}},
    ("pesfa", REACHER_DISCRETE): {"gamma": 0.95, **DQN_SETTINGS, "policy_kwargs": PESFA_NETS},
    ("pesfa", GRID_WORLD): {"gamma": 0.9, **DQN_SETTINGS, "policy_kwargs": PESFA_NETS},
    ("sfdqn", POINT_MAZE_DISCRETE): {
        "gamma": 0.99,
        **DQN_SETTINGS,
        "policy_kwargs": {"net_arch": [256, 256]},
    },
    ("pesfa", POINT_MAZE_DISCRETE): {
        "gamma": 0.99,
        **DQN_SETTINGS,
        "policy_kwargs": {**PESFA_NETS, "repr_dim": 24},
    },
}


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


def _build(algo: str, env_id: str, route: str) -> BaseAlgorithm:
    """
    The model of an algorithm on an env as ``cpesfa train`` builds it (``route`` "cpesfa train": the
    kwargs of :func:`shipped_hyperparameters`) or as ``python -m sb3_cpesfa.zoo train`` does ("rl_zoo3":
    the file's entry passed to the class as rl_zoo3 passes it, without the algorithm's config-level
    defaults and fixed values: its own keys taken out, ``noise_type``/``noise_std`` made the noise).
    """
    env = gym.make(env_id)
    if route == "cpesfa train":
        return ALGOS[algo].algo_class(env=env, **shipped_hyperparameters(algo, env_id))
    entry = _entry(algo, env_id)
    kwargs = {key: value for key, value in entry.items() if key not in ZOO_ONLY_KEYS | NOISE_KEYS}
    if "noise_type" in entry:
        kwargs["action_noise"] = build_action_noise(entry["noise_type"], entry["noise_std"], env.action_space)
    return ZOO_ALGOS.get(algo, SAC)(env=env, **kwargs)  # rl_zoo3's own sac is SB3's


def _trained_with(model: BaseAlgorithm, key: str) -> Any:
    """The value of a config key in a built model (``policy_kwargs.<key>`` from its policy)."""
    if key.startswith("policy_kwargs."):
        return model.policy._get_constructor_parameters()[key.removeprefix("policy_kwargs.")]
    if key == "noise_type":
        return next(name for name, cls in NOISE_TYPES.items() if type(model.action_noise) is cls)
    if key == "noise_std":
        (sigma,) = set(model.action_noise._sigma.tolist())  # type: ignore[union-attr]
        return sigma
    if key == "train_freq":
        return model.train_freq.frequency  # type: ignore[attr-defined]
    return getattr(model, key)


def _flat(entry: dict[str, Any]) -> dict[str, Any]:
    flat = {
        key: value for key, value in entry.items() if key not in ZOO_ONLY_KEYS | {"policy", "policy_kwargs"}
    }
    flat.update({f"policy_kwargs.{key}": value for key, value in entry.get("policy_kwargs", {}).items()})
    return flat


def test_the_files_name_the_pairs_of_the_shipped_settings_and_only_their_values() -> None:
    assert set(_shipped_pairs()) == set(SHIPPED)
    for pair in SHIPPED:
        assert set(_flat(_entry(*pair))) <= set(_flat(SHIPPED[pair])), pair


@pytest.mark.parametrize("route", ["cpesfa train", "rl_zoo3"])
@pytest.mark.parametrize(("algo", "env_id"), list(SHIPPED))
def test_the_models_train_with_the_shipped_settings(algo: str, env_id: str, route: str) -> None:
    model = _build(algo, env_id, route)
    try:
        for key, value in _flat(SHIPPED[algo, env_id]).items():
            assert _trained_with(model, key) == value, key
    finally:
        model.env.close()  # type: ignore[union-attr]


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
    assert (namespace["kwargs"]["gamma"], namespace["kwargs"]["target_entropy"]) == (0.95, 0)
    model = namespace["model"]
    assert isinstance(model, CPeSFASAC) and model.learning_rate == 3e-4 and model.gamma == 0.95
    assert model.policy.repr_dim == 16 and model.target_entropy == 0
    model.env.close()


def test_an_env_record_gives_its_own_or_the_algorithms_defaults(scratch_records: list[str]) -> None:
    from sb3_cpesfa import EnvRecord, register_env
    from sb3_cpesfa.experiment.algos import CPESFA_SAC_SIZES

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
    assert shipped_hyperparameters("sac", "ShippedLine-v0") == {"policy": "MlpPolicy", **CPESFA_SAC_SIZES}
