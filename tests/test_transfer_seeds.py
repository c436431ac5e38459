"""``benchmarks/transfer_seeds.py``: the summary over seeds of committed ``cpesfa transfer`` runs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "transfer_seeds.py"
SWITCHING = ROOT / "docs" / "results" / "transfer" / "switching"
DISCRETE = ROOT / "docs" / "results" / "transfer" / "reacher_discrete"


def _run(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(SCRIPT), *map(str, args)], capture_output=True, text=True, cwd=ROOT, check=False
    )


def test_the_summary_of_committed_runs_is_the_committed_summary(tmp_path: Path) -> None:
    out = tmp_path / "summary.json"
    result = _run(DISCRETE, "cpesfa_discrete", "--json", out)
    assert result.returncode == 0, result.stderr
    made = json.loads(out.read_text(encoding="utf-8"))
    committed = json.loads((DISCRETE / "summary.json").read_text(encoding="utf-8"))
    assert made["cpesfa_discrete"] == committed["cpesfa_discrete"]
    assert "cpesfa_discrete" in result.stdout and "switching_zero_shot" in result.stdout


def test_runs_that_evaluated_other_weights_are_not_put_in_one_summary(tmp_path: Path) -> None:
    out = tmp_path / "summary.json"
    result = _run(SWITCHING, "cpesfa_sac_nine", "cpesfa_sac_four", "--json", out)
    assert result.returncode != 0 and not out.exists()
    assert "did not evaluate the same weights" in result.stderr and "Traceback" not in result.stderr


def _split_seeds(tmp_path: Path, parts: dict[str, list[int]]) -> Path:
    """Copies seeds of the committed ``cpesfa_discrete`` runs into run folders of ``tmp_path``, as ``parts``
    says."""
    for part, seeds in parts.items():
        for seed in seeds:
            target = tmp_path / part / f"seed_{seed}"
            target.mkdir(parents=True)
            source = DISCRETE / "cpesfa_discrete" / f"seed_{seed}" / "transfer.json"
            (target / "transfer.json").write_bytes(source.read_bytes())
    return tmp_path


def test_a_pooled_entry_is_the_summary_of_all_its_seeds(tmp_path: Path) -> None:
    folder = _split_seeds(tmp_path / "runs", {"a": [0, 1], "b": [2, 3, 4]})
    out = tmp_path / "summary.json"
    result = _run(folder, "both=a+b", "--json", out)
    assert result.returncode == 0, result.stderr
    pooled = json.loads(out.read_text(encoding="utf-8"))["both"]
    committed = json.loads((DISCRETE / "summary.json").read_text(encoding="utf-8"))
    assert pooled["seeds"] == [0, 1, 2, 3, 4]
    assert pooled["measures"] == committed["cpesfa_discrete"]["measures"]
    kept = _run(folder, "both=a+b:switching_zero_shot", "--json", out)
    assert kept.returncode == 0, kept.stderr
    only = json.loads(out.read_text(encoding="utf-8"))["both"]["measures"]
    assert only == {"switching_zero_shot": committed["cpesfa_discrete"]["measures"]["switching_zero_shot"]}


def test_pooled_run_folders_that_share_a_seed_are_refused(tmp_path: Path) -> None:
    folder = _split_seeds(tmp_path / "runs", {"a": [0, 1], "b": [1, 2]})
    out = tmp_path / "summary.json"
    result = _run(folder, "both=a+b", "--json", out)
    assert result.returncode != 0 and not out.exists()
    assert "share a seed" in result.stderr and "Traceback" not in result.stderr
    malformed = _run(folder, "both=a+", "--json", out)
    assert malformed.returncode != 0 and "LABEL=FOLDER+FOLDER" in malformed.stderr
    unknown = _run(folder, "one=a:gpi_pd_zero_shot", "--json", out)
    assert unknown.returncode != 0 and "gpi_pd_zero_shot" in unknown.stderr and not out.exists()


def _set_share(folder: Path, seeds: list[int], share: float) -> None:
    for seed in seeds:
        path = folder / "runs" / f"seed_{seed}" / "transfer.json"
        record = json.loads(path.read_text(encoding="utf-8"))
        path.write_text(json.dumps({**record, "switching_share": share}), encoding="utf-8")


def test_runs_that_switched_at_other_shares_are_not_put_in_one_summary(tmp_path: Path) -> None:
    folder = _split_seeds(tmp_path, {"runs": [0, 1]})
    _set_share(folder, [1], 0.5)
    result = _run(folder, "runs", "--table")
    assert result.returncode != 0 and "switched at different shares (0.5, 1.0)" in result.stderr
    assert "Traceback" not in result.stderr


def test_a_share_below_one_names_its_measure(tmp_path: Path) -> None:
    folder = _split_seeds(tmp_path, {"runs": [0, 1]})
    _set_share(folder, [0, 1], 0.25)
    out = tmp_path / "summary.json"
    result = _run(folder, "runs", "--table", "--json", out)
    assert result.returncode == 0, result.stderr
    assert "| GPI and policy switching at share 0.25 |" in result.stdout
    assert json.loads(out.read_text(encoding="utf-8"))["runs"]["switching_share"] == 0.25
