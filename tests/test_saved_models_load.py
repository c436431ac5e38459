"""Zips saved by the package's previous release load: the same task, library and actions.

``tests/data/saved_models/`` holds one small model of each public algorithm, saved by the release
before the algorithms were laid out as they are now, with the actions each gave (deterministic
``predict``) on four fixed observations (``expected.json``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from toy_envs import Corridor, LineEnv

from sb3_cpesfa import SFDQN, SFGPISAC, CPeSFADiscreteSAC, CPeSFASAC, PeSFA, SACRelabel

SAVED = Path(__file__).parent / "data" / "saved_models"
EXPECTED: dict[str, dict[str, Any]] = json.loads((SAVED / "expected.json").read_text())
CLASSES = {
    "cpesfa_sac": (CPeSFASAC, LineEnv),
    "sf_sac": (CPeSFASAC, LineEnv),
    "sf_sac_gpi": (SFGPISAC, LineEnv),
    "cpesfa_discrete": (CPeSFADiscreteSAC, Corridor),
    "sfdqn": (SFDQN, Corridor),
    "pesfa": (PeSFA, Corridor),
    "sac_relabel": (SACRelabel, LineEnv),
}


@pytest.mark.parametrize("name", list(CLASSES))
def test_a_zip_of_the_previous_release_loads_and_acts_as_saved(name: str) -> None:
    cls, env_class = CLASSES[name]
    expected = EXPECTED[name]
    model = cls.load(SAVED / f"{name}.zip", env=env_class())
    np.testing.assert_allclose(model.task, expected["task"])
    assert model.num_timesteps == expected["num_timesteps"]
    assert len(getattr(model, "policy_library", ())) == expected["library"]
    obs = np.asarray(expected["observations"], dtype=np.float32)
    actions, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(actions, expected["actions"], rtol=1e-5, atol=1e-6)
    if expected["library"]:
        model.gpi_predict(obs)  # the loaded library is valued and acted over
    model.learn(10, reset_num_timesteps=False)  # and training goes on from it
    assert model.num_timesteps >= expected["num_timesteps"] + 10  # (DQN rolls out whole train_freq)
