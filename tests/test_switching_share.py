"""``benchmarks/switching_share.py``: GPI, policy switching and the shares between them on a tiny
``cpesfa transfer`` run; shares 0 and 1 reproduce the run's own GPI and switching scores."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from benchmark_scripts import benchmark_script
from sb3_cpesfa_cli.main import app
from typer.testing import CliRunner

TINY = [
    "--env", "reacher", "--tasks", "1-2", "--steps-per-task", "100", "--eval-episodes", "2", "--seed", "0",
    "--no-progress", "-params", "policy_kwargs:{net_arch:[16],repr_dim:4,encoder_arch:[8]}",
    "learning_starts:50", "batch_size:32",
]  # fmt: skip


def _script() -> Any:
    return benchmark_script("switching_share")


@pytest.fixture(scope="module")
def transfer_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("share") / "out"
    result = CliRunner().invoke(
        app,
        ["transfer", *TINY, "--w", "0.25,0.25,0.25,0.25", "--random-w", "1", "--w-seed", "3", "--switching",
         "-o", os.fspath(out)],
        env={"COLUMNS": "240"},
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    return out


def test_shares_zero_and_one_reproduce_gpi_and_switching(transfer_out: Path) -> None:
    script = _script()
    found = script.score_run(transfer_out, [0.0, 0.5, 1.0], random_w=0, w_seed=None)
    assert len(found["weights"]) == 2 and found["seed"] == 0 and found["eval_episodes"] == 2
    assert found["trained_at"] is None or len(found["trained_at"]) == 40
    assert found["reproduced"]["zero_shot"]["same"] and found["reproduced"]["switching_zero_shot"]["same"]
    assert all(isinstance(row["scores"]["0.5"], float) for row in found["weights"])
    result = script.summary([found, found], [0.0, 0.5, 1.0])
    scores = [row["scores"]["0.5"] for row in found["weights"]]
    assert result["0.5"]["mean"] == pytest.approx(np.mean(scores))
    assert result["0.5"]["worst"] == pytest.approx(min(scores)) and result["0.5"]["runs"] == 2


def test_validation_weights_are_none_of_the_runs_own(transfer_out: Path) -> None:
    found = _script().score_run(transfer_out, [0.5], random_w=3, w_seed=1)
    drawn = np.array([row["w"] for row in found["weights"]])
    own = np.array([[0.25] * 4, [1, 0, 0, 0], [0, 1, 0, 0]])
    assert drawn.shape == (3, 4) and "reproduced" not in found
    assert not any(np.allclose(w, other) for w in drawn for other in own)
    again = _script().score_run(transfer_out, [0.5], random_w=3, w_seed=1)
    assert again["weights"] == found["weights"]  # the same seed: the same weights, the same episodes
