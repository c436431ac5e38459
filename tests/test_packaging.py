"""Packaging: every subpackage is installed, the package registers its envs, ships py.typed and its
hyperparameter files (a wheel installed elsewhere trains with them)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import gymnasium as gym
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]


def test_pyproject_lists_every_subpackage() -> None:
    tomllib = pytest.importorskip("tomllib")
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    listed = set(config["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "sb3_cpesfa").rglob("__init__.py")}
    found |= {"sb3_cpesfa_cli"} if (ROOT / "cli" / "__init__.py").exists() else set()
    assert found <= listed, f"add to [tool.setuptools] packages: {sorted(found - listed)}"
    assert (ROOT / "sb3_cpesfa" / "py.typed").exists()


def test_license_is_an_spdx_expression_and_the_configs_are_package_data() -> None:
    """setuptools deprecates ``license = {text = ...}`` (unsupported from February 2027)."""
    tomllib = pytest.importorskip("tomllib")
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert config["project"]["license"] == "MIT"
    assert "zoo_configs/*.yml" in config["tool"]["setuptools"]["package-data"]["sb3_cpesfa"]
    # the checkout's top-level zoo_configs/ is the package's folder, not a copy that could drift
    assert (ROOT / "zoo_configs").resolve() == (ROOT / "sb3_cpesfa" / "zoo_configs").resolve()


def test_import_registers_the_environments() -> None:
    import sb3_cpesfa  # noqa: F401

    ids = (
        "cpesfa/Reacher-v0",
        "cpesfa/ReacherDiscrete-v0",
        "cpesfa/GridWorld-v0",
        "cpesfa/PointMaze-v0",
        "cpesfa/PointMazeDiscrete-v0",
    )
    assert all(env_id in gym.registry for env_id in ids)


def test_public_names() -> None:
    from sb3_cpesfa import SFDQN, CPeSFADiscreteSAC, CPeSFASAC, PeSFA, TaskScheduleCallback

    assert all(callable(c) for c in (SFDQN, CPeSFADiscreteSAC, CPeSFASAC, PeSFA, TaskScheduleCallback))


def _copy_source(dest: Path) -> Path:
    """The checkout without build outputs, so that building a wheel leaves the checkout as it was."""
    ignore = shutil.ignore_patterns(
        ".venv*", ".git", "build", "dist", "*.egg-info", "__pycache__", "logs", ".*cache"
    )
    shutil.copytree(ROOT, dest, symlinks=True, ignore=ignore)
    return dest


def test_installed_wheel_trains_with_the_packaged_hyperparameters(tmp_path: Path) -> None:
    """
    A non-editable install (a wheel, installed into a folder of its own) reads the hyperparameter files
    from the package: the run's config.yml has the zoo config's gamma 0.95 (the algorithm's default is
    0.99) and the run settings' eval_episodes. The interpreter runs without site processing (``-S``), so
    the editable install of the checkout cannot be found, from a folder outside the checkout.
    """
    source = _copy_source(tmp_path / "src")
    wheels = tmp_path / "wheels"
    build = [
        sys.executable,
        "-m",
        "pip",
        "wheel",
        "--no-deps",
        "--no-build-isolation",
        "-q",
        "-w",
        str(wheels),
    ]
    subprocess.run([*build, str(source)], check=True, capture_output=True, text=True, timeout=300)
    (wheel,) = wheels.glob("sb3_cpesfa-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
    assert {"sb3_cpesfa/zoo_configs/cpesfa_sac.yml", "sb3_cpesfa/env_records.py"} <= names
    target = tmp_path / "site"
    install = [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)]
    subprocess.run(install, check=True, capture_output=True, text=True, timeout=300)
    site_packages = [p for p in sys.path if p.endswith("site-packages")]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(target), *site_packages])}
    work = tmp_path / "work"
    work.mkdir()
    code = (
        "import sys, sb3_cpesfa; assert sb3_cpesfa.__file__.startswith(sys.argv[1]), sb3_cpesfa.__file__; "
        "sys.argv = ['cpesfa', *sys.argv[2:]]; from sb3_cpesfa_cli.main import main; main()"
    )
    train = ["train", "--env", "reacher", "--tasks", "1", "--steps-per-task", "100", "--eval-freq", "0"]
    train += ["--seed", "0", "--no-progress", "-f", "logs"]
    result = subprocess.run(
        [sys.executable, "-S", "-c", code, str(target), *train],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    assert "using the algorithm's defaults" not in result.stderr
    config = yaml.safe_load(
        (work / "logs/cpesfa_sac/cpesfa-Reacher-v0_1/cpesfa-Reacher-v0/config.yml").read_text()
    )
    assert config["gamma"] == 0.95
    assert config["eval_episodes"] == 5 and config["steps_per_task"] == 100
