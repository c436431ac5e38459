"""``benchmarks/gpi_diagnosis.py``: each stored policy alone and the critic at GPI's candidates, on a
tiny trained run; its numbers agree with ``cpesfa eval`` where they measure the same thing."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from benchmark_scripts import benchmark_script
from sb3_cpesfa_cli.main import app
from typer.testing import CliRunner

from sb3_cpesfa.experiment.evaluate import evaluate_model

TINY = [
    "--env", "reacher", "--tasks", "1-3", "--steps-per-task", "100", "--eval-episodes", "1", "--seed", "0",
    "--no-progress", "-params", "policy_kwargs:{net_arch:[16],repr_dim:4,encoder_arch:[8]}",
    "learning_starts:50", "batch_size:32",
]  # fmt: skip
UNSEEN = [0.25, 0.25, 0.25, 0.25]


def _script() -> Any:
    return benchmark_script("gpi_diagnosis")


@pytest.fixture(scope="module")
def model_zip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("diagnosis") / "logs"
    result = CliRunner().invoke(app, ["train", *TINY, "-f", os.fspath(folder)], env={"COLUMNS": "240"})
    assert result.exit_code == 0, result.output
    return next(folder.rglob("cpesfa-Reacher-v0.zip"))


def test_each_policy_alone_and_gpi_agree_with_cpesfa_eval(model_zip: Path) -> None:
    script = _script()
    weights = [np.array(UNSEEN), np.array([1.0, 0.0, 0.0, 0.0])]
    found = script.diagnose_model(model_zip, weights, n_episodes=2, seed=3, spread=1.0)
    assert found["algo"] == "cpesfa_sac" and len(found["trained"]) == 3
    for w, row in zip(weights, found["weights"], strict=True):
        text = [",".join(str(x) for x in w)]
        actor = evaluate_model(model_zip, w=text, n_episodes=2, seed=3).tasks[0]
        gpi = evaluate_model(model_zip, w=text, n_episodes=2, seed=3, gpi=True).tasks[0]
        assert row["current_alone"] == pytest.approx(actor.score)
        assert row["gpi"] == pytest.approx(gpi.score) and isinstance(row["gpi_spread"], float)
        assert len(row["alone"]) == len(row["values_s0"]) == 4  # three stored policies and the actor
        assert row["best_alone"] == max(row["alone"]) and row["ranks_best_first"] in (0.0, 1.0)
        assert 0 <= row["gpi_pick"] < 4 and np.isfinite(row["value_error"])
        assert row["best_alone"] >= row["alone"][int(np.nanargmax(row["values_s0"]))]
        assert isinstance(row["own_action"], float)
    assert found["weights"][1]["distance"] == 0.0  # task 1 was trained
    assert found["weights"][0]["distance"] == pytest.approx(np.linalg.norm(np.array(UNSEEN) - [1, 0, 0, 0]))
    assert script.diagnose_model(model_zip, weights[:1], 1, 3)["weights"][0]["gpi_spread"] is None
    summary = script.summary([found, found])
    assert summary["gpi"]["mean"] == pytest.approx(np.mean([row["gpi"] for row in found["weights"]]))
    assert len(summary["best_alone"]["per_weight"]) == 2
    assert script._statistic({"mean": 0.5, "ci": None}) == "0.500"  # one model: no CI to print
