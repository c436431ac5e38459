"""Every algorithm of the package refuses a hyperparameter out of its range (a ``batch_size`` of 0, a
``gamma`` above 1, a layer of width 0) with a ``ValueError`` naming it, when the model is built — not
a NaN loss or SB3's assertion later — and a value of the wrong kind (``batch_size="32"``) with a
``TypeError``, and still loads its own saved models."""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from stable_baselines3.common.base_class import BaseAlgorithm
from toy_envs import Corridor, LineEnv

from sb3_cpesfa import PeSFA, SACRelabel
from sb3_cpesfa.common.value_ranges import OFF_POLICY_CHECKS, range_violation
from sb3_cpesfa.cpesfa_discrete import CPeSFADiscreteSAC
from sb3_cpesfa.cpesfa_sac import CPeSFASAC
from sb3_cpesfa.sfdqn import SFDQN
from sb3_cpesfa.sfgpi_sac import SFGPISAC

ALGOS: list[type[BaseAlgorithm]] = [CPeSFASAC, SFGPISAC, SACRelabel, CPeSFADiscreteSAC, SFDQN, PeSFA]
SMALL: dict[str, Any] = {"learning_starts": 10, "buffer_size": 200, "policy_kwargs": {"net_arch": [8]}}


def env_for(algo: type[BaseAlgorithm]) -> LineEnv | Corridor:
    return Corridor() if algo in (CPeSFADiscreteSAC, SFDQN, PeSFA) else LineEnv()


@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize(
    ("change", "error", "message"),
    [
        ({"batch_size": 0}, ValueError, "batch_size must be >= 1, got 0."),
        ({"gamma": 1.5}, ValueError, r"gamma must be in \[0, 1\], got 1.5."),
        ({"train_freq": 0}, ValueError, "train_freq must be >= 1"),
        ({"policy_kwargs": {"net_arch": [0]}}, ValueError, "policy_kwargs.net_arch must be a list of layer"),
        ({"batch_size": "32"}, TypeError, "batch_size must be an integer, got '32'."),
        ({"buffer_size": 500.5}, TypeError, "buffer_size must be an integer, got 500.5."),
        ({"learning_starts": True}, TypeError, "learning_starts must be an integer, got True."),
        ({"gamma": "0.9"}, TypeError, "gamma must be a number, got '0.9'."),
        ({"learning_rate": "0.001"}, TypeError, "learning_rate must be a number or a schedule"),
        ({"policy_kwargs": {"net_arch": [32.0]}}, TypeError, "policy_kwargs.net_arch must be a list of int"),
        ({"policy_kwargs": {"net_arch": "64,64"}}, TypeError, "policy_kwargs.net_arch must be a list of int"),
    ],
)  # fmt: skip
def test_a_bad_value_is_an_error_naming_it(
    algo: type[BaseAlgorithm], change: dict[str, Any], error: type[Exception], message: str
) -> None:
    """Out of range: ``ValueError``; of the wrong kind: ``TypeError``."""
    with pytest.raises(error, match=rf"^{algo.__name__}: {message}"):
        algo("MlpPolicy", env_for(algo), **{**SMALL, **change})


@pytest.mark.parametrize("algo", ALGOS)
def test_a_policy_kwargs_key_the_policy_does_not_take_is_a_type_error(algo: type[BaseAlgorithm]) -> None:
    with pytest.raises(
        TypeError, match=rf"^{algo.__name__}: policy_kwargs has 'net_arc', .*Did you mean 'net_arch'\?"
    ):
        algo("MlpPolicy", env_for(algo), **{**SMALL, "policy_kwargs": {"net_arc": [8]}})


@pytest.mark.parametrize("algo", ALGOS)
def test_an_unknown_keyword_names_the_algorithm_and_the_closest_keyword(algo: type[BaseAlgorithm]) -> None:
    message = rf"^{algo.__name__} got an unexpected keyword argument 'lerning_rate'\. Did you mean 'learn"
    with pytest.raises(TypeError, match=message):
        algo("MlpPolicy", env_for(algo), **SMALL, lerning_rate=1e-3)


def test_a_critic_count_of_the_wrong_kind_is_a_type_error() -> None:
    message = r"^CPeSFASAC: policy_kwargs\.n_critics must be an integer, got '2'\."
    with pytest.raises(TypeError, match=message):
        CPeSFASAC("MlpPolicy", LineEnv(), **{**SMALL, "policy_kwargs": {"n_critics": "2"}})


def test_numpy_numbers_are_numbers() -> None:
    model = CPeSFASAC(
        "MlpPolicy", LineEnv(), **{**SMALL, "batch_size": np.int64(16), "gamma": np.float32(0.9)}
    )
    assert model.batch_size == 16


@pytest.mark.parametrize("algo", ALGOS)
def test_a_saved_model_loads_through_the_check(algo: type[BaseAlgorithm], tmp_path: Path) -> None:
    model = algo("MlpPolicy", env_for(algo), **SMALL)
    model.save(tmp_path / "model")
    loaded = algo.load(tmp_path / "model", env=env_for(algo))  # its TrainFreq, resolved target entropy, ...
    assert loaded.get_parameters().keys() == model.get_parameters().keys()


def test_the_callers_policy_kwargs_are_not_changed() -> None:
    """SB3's SAC writes ``use_sde`` into the ``policy_kwargs`` it is given; the package's algorithms
    pass a copy, so that one dict builds models of any of them."""
    policy_kwargs = {"net_arch": [8]}
    for algo in ALGOS:
        algo("MlpPolicy", env_for(algo), **{**SMALL, "policy_kwargs": policy_kwargs})
    assert policy_kwargs == {"net_arch": [8]}


def test_the_ranges_let_the_edges_through() -> None:
    assert range_violation("gamma", 1.0) is None and range_violation("gamma", 0.0) is None
    assert range_violation("gradient_steps", -1) is None and range_violation("gradient_steps", 0) is not None
    assert (
        range_violation("ent_coef", "auto_0.1") is None and range_violation("ent_coef", "auto_0") is not None
    )
    assert range_violation("learning_rate", lambda progress: 1e-3) is None  # a schedule: not a number
    assert range_violation("policy_kwargs.net_arch", {"pi": [64], "qf": [1]}) is None
    assert range_violation("not_a_key", -5) is None
    assert set(OFF_POLICY_CHECKS) >= {
        "batch_size",
        "buffer_size",
        "gamma",
        "tau",
        "learning_rate",
        "train_freq",
    }


@pytest.mark.parametrize("algo", [CPeSFASAC, CPeSFADiscreteSAC])
def test_an_option_that_is_only_truthy_is_refused_built_or_loaded(
    algo: type[BaseAlgorithm], tmp_path: Path
) -> None:
    with pytest.raises(ValueError, match=r"actor_chi_grad must be True or False, got 'no'\."):
        algo("MlpPolicy", env_for(algo), **SMALL, actor_chi_grad="no")
    algo("MlpPolicy", env_for(algo), **SMALL).save(tmp_path / "model")
    with pytest.raises(ValueError, match=r"actor_chi_grad must be True or False, got 0\.0\."):
        algo.load(tmp_path / "model", actor_chi_grad=0.0)


@pytest.mark.parametrize("algo", ALGOS)
def test_every_algorithm_declares_what_its_hyperparameters_must_be(algo: type[BaseAlgorithm]) -> None:
    checks = algo.hyperparameter_checks  # type: ignore[attr-defined]
    assert {"batch_size", "gamma", "learning_rate"} <= set(checks)
    structure = {"self", "policy", "env", "task", "kwargs", "replay_buffer_class", "replay_buffer_kwargs"}
    taken = set(inspect.signature(algo.__init__).parameters) - structure
    unchecked = {name for name in taken if not name.startswith("_")} - set(checks)
    assert not unchecked, f"{algo.__name__} takes hyperparameters its table does not check: {unchecked}"
