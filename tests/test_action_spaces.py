"""Every algorithm of the package refuses an env of the other kind of action space, or a continuous one
without finite bounds, with one clear error, wherever SB3 takes an env (constructor, set_env, load)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from toy_envs import Corridor, LineEnv

from sb3_cpesfa import PeSFA, SACRelabel
from sb3_cpesfa.cpesfa_discrete import CPeSFADiscreteSAC
from sb3_cpesfa.cpesfa_sac import CPeSFASAC
from sb3_cpesfa.sfdqn import SFDQN
from sb3_cpesfa.sfgpi_sac import SFGPISAC

CONTINUOUS = [CPeSFASAC, SFGPISAC, SACRelabel]
DISCRETE = [CPeSFADiscreteSAC, SFDQN, PeSFA]
SMALL = {"learning_starts": 10, "buffer_size": 200, "policy_kwargs": {"net_arch": [8]}}


def unbounded_line() -> LineEnv:
    env = LineEnv()
    env.action_space = spaces.Box(-np.inf, np.inf, shape=(1,), dtype=np.float32)
    return env


@pytest.mark.parametrize("algo", CONTINUOUS)
def test_a_continuous_algorithm_refuses_discrete_actions_and_names_the_discrete_ones(
    algo: type[BaseAlgorithm],
) -> None:
    with pytest.raises(
        TypeError,
        match=rf"{algo.__name__} acts in Box action spaces, but the env's is Discrete\(2\): "
        "for Discrete actions use CPeSFADiscreteSAC",
    ):
        algo("MlpPolicy", Corridor(), **SMALL)


@pytest.mark.parametrize("algo", DISCRETE)
def test_a_discrete_algorithm_refuses_continuous_actions_and_names_the_continuous_ones(
    algo: type[BaseAlgorithm],
) -> None:
    with pytest.raises(
        TypeError, match=rf"{algo.__name__} acts in Discrete action spaces, .*: for Box actions use CPeSFASAC"
    ):
        algo("MlpPolicy", LineEnv(), **SMALL)


@pytest.mark.parametrize("algo", CONTINUOUS)
def test_infinite_action_bounds_are_a_value_error(algo: type[BaseAlgorithm]) -> None:
    with pytest.raises(ValueError, match="needs finite action bounds"):
        algo("MlpPolicy", unbounded_line(), **SMALL)


@pytest.mark.parametrize("algo", [*CONTINUOUS, *DISCRETE])
def test_dict_observations_are_a_type_error_saying_how_to_flatten_them(algo: type[BaseAlgorithm]) -> None:
    env = LineEnv() if algo in CONTINUOUS else Corridor()
    env.observation_space = spaces.Dict({"x": env.observation_space})
    with pytest.raises(
        TypeError, match=r"takes array observations .*gymnasium\.wrappers\.FlattenObservation"
    ):
        algo("MlpPolicy", env, **SMALL)


def test_set_env_and_load_check_the_action_space_too(tmp_path: Path) -> None:
    model = CPeSFASAC("MlpPolicy", LineEnv(), **SMALL)
    with pytest.raises(TypeError, match="acts in Box action spaces"):
        model.set_env(Corridor())
    model.save(tmp_path / "model.zip")
    with pytest.raises(TypeError, match="acts in Box action spaces"):
        CPeSFASAC.load(tmp_path / "model.zip", env=Corridor())
    assert CPeSFASAC.load(tmp_path / "model.zip", env=LineEnv()).action_space == model.action_space
