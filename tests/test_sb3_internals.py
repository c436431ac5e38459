"""docs/sb3_internals.md lists every SB3 internal the package uses, and the SB3 ranges that CI tests."""

from __future__ import annotations

import ast
import re
from collections import defaultdict
from pathlib import Path

import pytest
import stable_baselines3

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "sb3_internals.md"
SB3 = Path(stable_baselines3.__file__).parent


def _sb3_private_names() -> set[str]:
    """Names starting with one ``_`` that SB3's source defines: methods and ``self._x`` attributes."""
    names: set[str] = set()
    for path in SB3.rglob("*.py"):
        if "envs" in path.relative_to(SB3).parts[:2]:  # SB3's toy envs (``_get_obs``) are not SB3's API
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef):
                names.add(node.name)
            elif isinstance(node, ast.Attribute) and getattr(node.value, "id", None) == "self":
                names.add(node.attr)
    return {n for n in names if n.startswith("_") and not n.startswith("__")}


def _package_uses(private: set[str]) -> dict[str, set[str]]:
    """Each private SB3 name the package reads, calls or overrides in a class, with the files."""
    uses: dict[str, set[str]] = defaultdict(set)
    for path in sorted((ROOT / "sb3_cpesfa").rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        where = str(path.relative_to(ROOT))
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef):
                for item in node.body:
                    if isinstance(item, ast.FunctionDef) and item.name in private:
                        uses[item.name].add(where)
            elif isinstance(node, ast.Attribute) and node.attr in private:
                uses[node.attr].add(where)
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("stable_baselines3"):
                for alias in node.names:
                    assert not alias.name.startswith("_"), f"{where}: imports SB3's private {alias.name}"
    return uses


def _rows() -> dict[str, str]:
    """The first table's rows, by each name in their first cell."""
    text = PAGE.read_text(encoding="utf-8")
    table = text.split("## Private and protected names", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in table.splitlines():
        if line.startswith("| `"):
            first = line.split("|")[1]
            for name in re.findall(r"`(\w+)`", first):
                rows[name] = line
    return rows


def test_every_private_sb3_name_the_package_uses_is_listed_with_its_files() -> None:
    uses = _package_uses(_sb3_private_names())
    assert {"_setup_model", "_store_transition", "_update_info_buffer"} <= set(uses)
    rows = _rows()
    missing = sorted(name for name in uses if name not in rows)
    assert not missing, f"add to {PAGE.name}: {missing}"
    unlisted = sorted((name, f) for name, files in uses.items() for f in files if f"`{f}`" not in rows[name])
    assert not unlisted, f"add these files to their rows in {PAGE.name}: {unlisted}"
    stale = sorted(set(rows) - set(uses))
    assert not stale, f"{PAGE.name} lists names the package no longer uses: {stale}"


def _version(text: str) -> tuple[int, ...]:
    return tuple(int(part) for part in re.findall(r"\d+", text)[:3])


@pytest.mark.parametrize("package", ["stable-baselines3", "sb3-contrib", "rl_zoo3[plots]"])
def test_the_page_states_the_narrow_ranges_of_pyproject(package: str) -> None:
    tomllib = pytest.importorskip("tomllib")
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    project = config["project"]
    specs = [
        *project["dependencies"],
        *(d for extra in project["optional-dependencies"].values() for d in extra),
    ]
    (spec,) = [s for s in specs if s.startswith(package + ">")]
    low, high = re.fullmatch(re.escape(package) + r">=([\d.]+),<([\d.]+)", spec).groups()  # type: ignore[union-attr]
    assert _version(high)[:2] == (_version(low)[0], _version(low)[1] + 1), f"{spec}: one minor release"
    assert f"`{spec}`" in PAGE.read_text(encoding="utf-8")
    if package == "stable-baselines3":
        assert _version(low) <= _version(stable_baselines3.__version__) < _version(high)
        major, minor, *_ = _version(stable_baselines3.__version__)
        assert f"stable-baselines3 {major}.{minor}." in PAGE.read_text(encoding="utf-8")  # the one checked
