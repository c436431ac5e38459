"""Packaging: every subpackage is installed, the package registers its envs and ships py.typed."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_pyproject_lists_every_subpackage() -> None:
    tomllib = pytest.importorskip("tomllib")
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    listed = set(config["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "sb3_cpesfa").rglob("__init__.py")}
    found |= {"sb3_cpesfa_cli"} if (ROOT / "cli" / "__init__.py").exists() else set()
    assert found <= listed, f"add to [tool.setuptools] packages: {sorted(found - listed)}"
    assert (ROOT / "sb3_cpesfa" / "py.typed").exists()


def test_import_registers_the_environments() -> None:
    import sb3_cpesfa  # noqa: F401

    ids = ("cpesfa/Reacher-v0", "cpesfa/ReacherDiscrete-v0", "cpesfa/GridWorld-v0", "cpesfa/PointMaze-v0")
    assert all(env_id in gym.registry for env_id in ids)


def test_public_names() -> None:
    from sb3_cpesfa import SFDQN, CPeSFADiscreteSAC, CPeSFASAC, PeSFA, TaskScheduleCallback

    assert all(callable(c) for c in (SFDQN, CPeSFADiscreteSAC, CPeSFASAC, PeSFA, TaskScheduleCallback))
