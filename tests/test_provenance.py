"""The provenance block of result files: the commit, the command, the CPU and the versions."""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from sb3_cpesfa.experiment import provenance as prov

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))


def test_a_block_records_the_command_the_commit_the_cpu_and_the_versions() -> None:
    made = prov.provenance(["cpesfa", "report", "logs dir", "-o", "out"])
    assert tuple(made) == prov.KEYS and made["recorded"] == prov.AT_MEASUREMENT
    assert made["command"] == "cpesfa report 'logs dir' -o out"
    assert shlex.split(made["command"])[2] == "logs dir"
    assert made["torch_threads"] >= 1 and made["cpu"]
    assert set(prov.VERSIONED) <= set(made["versions"]) and made["versions"]["python"]
    assert made["versions"]["torch"] and made["versions"]["stable-baselines3"]
    json.dumps(made)  # JSON-ready


def test_the_commit_is_the_checkouts(tmp_path: Path) -> None:
    if not (ROOT / ".git").exists():
        pytest.skip("not run from a git checkout")
    head = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True
    ).stdout.strip()
    assert prov.git_commit(ROOT) == head and isinstance(prov.git_dirty(ROOT), bool)
    assert prov.git_commit(tmp_path) is None and prov.git_dirty(tmp_path) is None


def test_a_tracked_change_makes_the_tree_dirty(tmp_path: Path) -> None:
    def git(*args: str) -> None:
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "docs").mkdir()
    (tmp_path / "sb3_cpesfa").mkdir()
    for name in ("sb3_cpesfa/f.py", "docs/result.json", "README.md"):
        (tmp_path / name).write_text("a")
    git("add", "sb3_cpesfa/f.py", "docs/result.json", "README.md")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "f")
    assert prov.git_dirty(tmp_path) is False and len(prov.git_commit(tmp_path) or "") == 40
    (tmp_path / "new.txt").write_text("untracked files do not count")
    (tmp_path / "docs" / "result.json").write_text("a result written under docs/ does not either")
    (tmp_path / "README.md").write_text("nor the README")
    assert prov.git_dirty(tmp_path) is False
    (tmp_path / "sb3_cpesfa" / "f.py").write_text("b")
    assert prov.git_dirty(tmp_path) is True


def test_the_cpu_model_is_read_from_cpuinfo(tmp_path: Path) -> None:
    info = tmp_path / "cpuinfo"
    info.write_text(
        "processor\t: 0\nvendor_id\t: X\nmodel name\t: Some CPU 9000 @ 3.0GHz\n\nprocessor\t: 1\n"
    )
    assert prov.cpu_model(info) == "Some CPU 9000 @ 3.0GHz"


def test_without_cpuinfo_the_platform_names_the_cpu(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(prov.platform, "processor", lambda: "arm")
    assert prov.cpu_model(tmp_path / "missing") == "arm"
    monkeypatch.setattr(prov.platform, "processor", lambda: "")
    assert prov.cpu_model(tmp_path / "missing") is None


def test_an_optional_peer_is_listed_only_when_installed(monkeypatch: pytest.MonkeyPatch) -> None:
    def version(name: str) -> str:
        if name in ("jax", "minigrid"):
            raise prov.PackageNotFoundError(name)
        return "1.0"

    monkeypatch.setattr(prov, "version", version)
    found = prov.versions()
    assert "jax" not in found and found["morl-baselines"] == "1.0"
    assert "minigrid" in found and found["minigrid"] is None


def test_a_benchmark_script_records_its_command_from_the_repository_root() -> None:
    from outputs import script_provenance

    made = script_provenance(["/somewhere/benchmarks/stability.py", "logs", "-o", "out.json"])
    assert made["command"] == "python benchmarks/stability.py logs -o out.json"


def test_a_derived_block_gives_the_measurements_code_and_every_command() -> None:
    made = {"recorded": "at measurement", "commit": "c", "dirty": False, "command": "cpesfa report x",
            "cpu": "here", "torch_threads": 2, "versions": {"torch": "2"}}  # fmt: skip
    one = {**made, "commit": "a", "command": "cpesfa benchmark 1", "torch_threads": 1}
    two = {**one, "commit": "b", "command": "cpesfa benchmark 2", "dirty": True}
    assert prov.derived(made, []) == made
    same = prov.derived(made, [one, {**one, "command": "cpesfa benchmark 3"}])
    assert same["commit"] == "a" and same["torch_threads"] == 1 and same["dirty"] is False
    assert same["command"] == "cpesfa benchmark 1\ncpesfa benchmark 3\ncpesfa report x"
    apart = prov.derived(made, [one, two])
    assert apart["commit"] == ["a", "b"] and apart["dirty"] is True and apart["versions"] == {"torch": "2"}
    assert prov.derived(made, [{**one, "dirty": None}])["dirty"] is None
