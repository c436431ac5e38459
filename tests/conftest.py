"""Shared pytest setup."""

import os
from collections.abc import Iterator

import pytest

# Headless test machines have no display: render MuJoCo scenes off-screen through EGL.
os.environ.setdefault("MUJOCO_GL", "egl")

import torch

# The tests' networks are tiny: one thread is faster than two and leaves the other core to a parallel job.
torch.set_num_threads(1)


@pytest.fixture
def scratch_records() -> Iterator[list[str]]:
    """Env records and Gymnasium ids that a test adds are gone after it, and so are the modules it
    names in the list this yields (the modules that registered them)."""
    import sys

    from gymnasium.envs.registration import registry

    from sb3_cpesfa import env_records

    records = dict(env_records._RECORDS)
    ids = set(registry)
    modules: list[str] = []
    yield modules
    env_records._RECORDS.clear()
    env_records._RECORDS.update(records)
    for env_id in set(registry) - ids:
        del registry[env_id]
    for name in modules:
        sys.modules.pop(name, None)
