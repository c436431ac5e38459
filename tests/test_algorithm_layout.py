"""The layout of every public algorithm: which classes of the package a reader meets in its MRO."""

from __future__ import annotations

import inspect

import pytest
from stable_baselines3 import DQN, SAC

import sb3_cpesfa
from sb3_cpesfa import SFDQN, SFGPISAC, CPeSFADiscreteSAC, CPeSFASAC, PeSFA, SACRelabel
from sb3_cpesfa.common.sf_model import SFModel
from sb3_cpesfa.common.value_based import SFValueAlgorithm

#: Each public algorithm's MRO: the package's classes, then the SB3 algorithm it is.
LAYOUTS = {
    CPeSFASAC: ([CPeSFASAC, SFModel], SAC),
    CPeSFADiscreteSAC: ([CPeSFADiscreteSAC, CPeSFASAC, SFModel], SAC),
    SFGPISAC: ([SFGPISAC, CPeSFASAC, SFModel], SAC),
    SACRelabel: ([SACRelabel, SFModel], SAC),
    SFDQN: ([SFDQN, SFValueAlgorithm, SFModel], DQN),
    PeSFA: ([PeSFA, SFValueAlgorithm, SFModel], DQN),
}


@pytest.mark.parametrize("algorithm", list(LAYOUTS), ids=lambda cls: cls.__name__)
def test_the_mro_of_every_public_algorithm(algorithm: type) -> None:
    ours, sb3 = LAYOUTS[algorithm]
    package = [cls for cls in algorithm.__mro__ if cls.__module__.startswith("sb3_cpesfa")]
    assert package == ours
    assert len(package) <= 3
    assert algorithm.__mro__[len(ours) :] == sb3.__mro__  # then SB3's algorithm, as it is


def test_every_public_algorithm_is_pinned() -> None:
    public = {
        obj
        for name in sb3_cpesfa.__all__
        if inspect.isclass(obj := getattr(sb3_cpesfa, name)) and issubclass(obj, SFModel)
    }
    assert public == set(LAYOUTS)
