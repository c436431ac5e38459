"""Every JSON result file under docs/ says where it comes from: a ``provenance`` block with the commit of
the code measured, the command, the CPU and the library versions
(:func:`~sb3_cpesfa.experiment.provenance.provenance`). A block written at measurement holds every
field (a report of runs of which some recorded none holds ``None`` among its values); a block recovered
afterwards from the repository's history holds ``None`` where the history does not show a field; and
docs/results/README.md lists every file that lacks a field, with what it lacks.
"""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path
from typing import Any

import pytest

from sb3_cpesfa.experiment.provenance import AT_MEASUREMENT, KEYS, RECOVERED

ROOT = Path(__file__).resolve().parents[1]
#: The fields a reader needs and the list of docs/results/README.md names when they are missing.
REQUIRED = ("commit", "command", "cpu", "versions")
LISTED = ("commit", "cpu", "torch_threads", "versions")
#: Result files of the throughput benchmark and of ``cpesfa transfer`` written before their writers
#: recorded a provenance block: the throughput files record their command, the transfer files their
#: command, commit and versions, at the top level (checked). Once such a file holds a block, the block
#: is checked as every other.
OWN_KEYS = re.compile(r"^docs/(results/transfer/|results/layout_throughput/|results/throughput\.json)")
LIST = re.compile(r"<!-- provenance-list -->\n(.*?)<!-- /provenance-list -->", re.S)


def _result_files() -> list[str]:
    try:
        out = subprocess.run(
            ["git", "ls-files", "docs/*.json"],
            cwd=ROOT,
            check=True,
            capture_output=True,
            text=True,
            timeout=60,
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return sorted(out.split())


def _block(path: str) -> Any:
    return json.loads((ROOT / path).read_text(encoding="utf-8")).get("provenance")


def test_there_are_result_files() -> None:
    assert len(_result_files()) > 10


@pytest.mark.parametrize("path", _result_files())
def test_a_result_file_records_its_provenance(path: str) -> None:
    block = _block(path)
    if block is None and OWN_KEYS.match(path):
        data = json.loads((ROOT / path).read_text(encoding="utf-8"))
        assert data.get("command"), f"{path} records no command"
        if path.endswith("transfer.json"):
            assert data.get("commit") and data.get("versions"), f"{path} records no commit or versions"
        return
    assert isinstance(block, dict), f"{path} has no provenance block"
    assert set(block) == set(KEYS), f"{path}: {sorted(set(block) ^ set(KEYS))}"
    assert block["recorded"] in (AT_MEASUREMENT, RECOVERED)
    assert isinstance(block["command"], str) and block["command"].strip(), f"{path}: no command"
    if block["recorded"] == AT_MEASUREMENT:
        missing = [key for key in REQUIRED if block[key] is None]
        assert not missing, f"{path} was recorded at measurement but lacks {missing}"
    commits = block["commit"] if isinstance(block["commit"], list) else [block["commit"]]
    for commit in commits:
        assert commit is None or re.fullmatch(r"[0-9a-f]{40}", commit), f"{path}: commit {commit!r}"
    versions = block["versions"] if isinstance(block["versions"], list) else [block["versions"]]
    assert all(one is None or isinstance(one, dict) for one in versions), f"{path}: versions"


#: How a recovered block says that the history names the machine's cores but not its CPU model.
NO_CPU_MODEL = "the CPU model was not recorded"


def _missing(block: dict[str, Any]) -> str:
    """The fields of ``LISTED`` a block lacks; a CPU without its model counts as missing."""
    return ", ".join(key for key in LISTED if _unknown(block[key], key)) or "—"


def _unknown(value: Any, key: str) -> bool:
    """Whether a field is missing: ``None``, a list of values with ``None`` among them (a result derived
    from measurements of which one did not record it), or a CPU without its model."""
    if isinstance(value, list):
        return any(_unknown(one, key) for one in value)
    return value is None or (key == "cpu" and NO_CPU_MODEL in str(value))


def provenance_list(files: list[str]) -> str:
    """The table of docs/results/README.md: the recovered files and the files that record their provenance
    at their top level without a CPU, grouped by the fields they miss."""
    groups: dict[str, list[str]] = {}
    for path in files:
        block = _block(path)
        if isinstance(block, dict) and (block["recorded"] == RECOVERED or _missing(block) != "—"):
            groups.setdefault(_missing(block), []).append(path)
        elif block is None and OWN_KEYS.match(path):
            data = json.loads((ROOT / path).read_text(encoding="utf-8"))
            top = {key: data.get(key) for key in LISTED}
            if top["cpu"] is None:
                groups.setdefault(_missing(top), []).append(path)
    lines = ["| missing | files |", "|---|---|"]
    for missing, paths in sorted(groups.items()):
        lines.append(f"| {missing} | {', '.join(f'`{p}`' for p in paths)} |")
    return "\n".join(lines) + "\n"


def test_the_results_page_lists_the_recovered_files_and_what_they_miss() -> None:
    text = (ROOT / "docs" / "results" / "README.md").read_text(encoding="utf-8")
    found = LIST.search(text)
    assert found, "docs/results/README.md has no provenance list"
    assert found.group(1) == provenance_list(_result_files())


def test_the_list_names_a_missing_field() -> None:
    block = {key: "x" for key in KEYS} | {"commit": None, "versions": None}
    assert _missing(block) == "commit, versions"
    assert _missing({key: "x" for key in KEYS}) == "—"
    assert _missing({key: "x" for key in KEYS} | {"cpu": f"2 CPU cores; {NO_CPU_MODEL}"}) == "cpu"
    derived = {key: "x" for key in KEYS} | {"commit": ["a", None], "versions": [{}, None]}
    assert _missing(derived) == "commit, versions"
