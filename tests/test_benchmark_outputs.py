"""The benchmark scripts refuse to write over an existing output file unless given ``--force``."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.mark.parametrize(
    ("script", "args"),
    [
        ("throughput.py", ["--steps", "10", "--json"]),
        ("goal_episodes.py", ["no-such-run", "--json"]),
        ("stability.py", ["no-such-run", "-o"]),
    ],
)
def test_an_existing_output_file_is_refused_before_any_work(
    script: str, args: list[str], tmp_path: Path
) -> None:
    existing = tmp_path / "result.json"
    existing.write_text('{"measured": "earlier"}')
    done = subprocess.run(
        [sys.executable, str(BENCHMARKS / script), *args, str(existing)],
        capture_output=True,
        text=True,
        cwd=BENCHMARKS,
        timeout=120,
    )
    assert done.returncode == 2, done.stderr
    assert f"{existing} exists; choose another file name, or give --force to replace it" in done.stderr
    assert "Traceback" not in done.stderr
    assert existing.read_text() == '{"measured": "earlier"}'
