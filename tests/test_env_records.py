"""Env records: one record per env is the one source of what the package knows of it; an env of your
own is added with one record (the recipe of docs/tasks.md) and trains through the ``cpesfa`` CLI."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from gymnasium.envs.registration import registry

from sb3_cpesfa import EnvRecord, register_env
from sb3_cpesfa.env_records import ENV_RECORDS, EnvRecordError, get_env_record
from sb3_cpesfa.envs import ENV_FAMILIES
from sb3_cpesfa.experiment import ConfigError, get_algo, resolve_config, resolve_env
from sb3_cpesfa.experiment.algos import CPESFA_SAC_SIZES
from sb3_cpesfa.experiment.config import run_settings
from sb3_cpesfa.experiment.env_specs import ENV_ALIASES, list_envs, upper_bound
from sb3_cpesfa.tasks import OBJECT_TASKS, REACHER_TASKS, TASK_TABLES, task_table

ROOT = Path(__file__).resolve().parents[1]
CLI = str(Path(sys.executable).parent / "cpesfa")
PACKAGE_ENVS = {
    "cpesfa/Reacher-v0": ("reacher", "reacher", 50, 5000),
    "cpesfa/ReacherDiscrete-v0": ("reacher-discrete", "reacher", 50, 5000),
    "cpesfa/GridWorld-v0": ("grid-world", "objects", 200, 30000),
    "cpesfa/PointMaze-v0": ("point-maze", "objects", 800, 20000),
    "cpesfa/PointMazeDiscrete-v0": ("point-maze-discrete", "objects", 800, 20000),
}


def recipe() -> str:
    """The module of docs/tasks.md's recipe for adding an env, as written there."""
    text = (ROOT / "docs" / "tasks.md").read_text(encoding="utf-8")
    match = re.search(r"<!-- env-recipe -->\n```python\n(.*?)```\n<!-- /env-recipe -->", text, re.S)
    assert match is not None, "docs/tasks.md lost its env recipe"
    return match.group(1)


# --- the package's own records --------------------------------------------------------------------


def test_the_package_envs_are_records_and_every_table_is_a_view_of_them() -> None:
    assert set(ENV_RECORDS) == set(PACKAGE_ENVS)
    for env_id, (alias, family, steps, steps_per_task) in PACKAGE_ENVS.items():
        record = ENV_RECORDS[env_id]
        assert (record.alias, record.task_family, record.max_episode_steps) == (alias, family, steps)
        assert gym.spec(env_id).max_episode_steps == steps
        assert ENV_FAMILIES[env_id] == family and ENV_ALIASES[alias] == env_id
        assert run_settings(env_id)["steps_per_task"] == steps_per_task == record.steps_per_task
        assert resolve_env(alias).family == family and get_env_record(alias) is record
    assert dict(TASK_TABLES) == {"reacher": REACHER_TASKS, "objects": OBJECT_TASKS}
    np.testing.assert_array_equal(task_table("objects"), np.array(OBJECT_TASKS))


def test_point_maze_is_declared_without_importing_it() -> None:
    code = (
        "import sys, sb3_cpesfa; from sb3_cpesfa.envs import ENV_RECORDS; "
        "assert 'cpesfa/PointMaze-v0' in ENV_RECORDS; "
        "assert not [m for m in sys.modules if m.startswith(('gymnasium_robotics', 'sb3_cpesfa.envs.point'))]"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr


@pytest.mark.parametrize("env_id", ["cpesfa/Reacher-v0", "cpesfa/GridWorld-v0"])
def test_a_records_upper_bound_is_its_envs(env_id: str) -> None:
    bound = ENV_RECORDS[env_id].bound_function()
    assert bound is not None
    env = gym.make(env_id)
    for w in task_table(ENV_RECORDS[env_id].task_family or "")[[0, 4, 8]]:
        assert bound(w) == pytest.approx(env.unwrapped.upper_bound(w))  # type: ignore[attr-defined]
    env.close()


# --- register_env ---------------------------------------------------------------------------------


def _line(**changes: object) -> EnvRecord:
    fields: dict[str, object] = {
        "env_id": "RecordLine-v0",
        "entry_point": "toy_envs:LineEnv",
        "max_episode_steps": 20,
        "tasks": [[1, 0], [0, 1]],
        "alias": "record-line",
        "steps_per_task": 40,
        "hyperparams": {"cpesfa_sac": {"gamma": 0.5}},
    }
    return EnvRecord(**{**fields, **changes})  # type: ignore[arg-type]


def test_a_registered_record_is_known_everywhere(scratch_records: list[str]) -> None:
    record = register_env(_line())
    assert register_env(_line()) == record  # the same record again: no change, no error
    assert ENV_RECORDS["RecordLine-v0"] == record and record.task_family == "RecordLine-v0"
    assert record.tasks == ((1.0, 0.0), (0.0, 1.0))
    assert gym.spec("RecordLine-v0").max_episode_steps == 20
    assert ENV_ALIASES["record-line"] == "RecordLine-v0" and TASK_TABLES["RecordLine-v0"] == record.tasks
    assert resolve_env("record-line").family == "RecordLine-v0"
    config = resolve_config(get_algo("cpesfa_sac"), "RecordLine-v0")
    assert config.from_record and not config.defaults_only and config.source is None
    assert config.hyperparams["gamma"] == 0.5 and config.run_setting("steps_per_task") == 40
    assert config.run_setting("eval_episodes") == 5  # left out of the record: the run default
    sac = resolve_config(get_algo("sac"), "RecordLine-v0")
    # sac's defaults: CPeSFASAC's network sizes, SB3's own learning rate and batch size
    assert sac.defaults_only and "learning_rate" not in sac.hyperparams
    assert sac.hyperparams["policy_kwargs"] == CPESFA_SAC_SIZES["policy_kwargs"]
    assert "RecordLine-v0" in [row.env_id for row in list_envs()]


def test_a_record_without_an_upper_bound_method_uses_its_function(scratch_records: list[str]) -> None:
    register_env(_line(upper_bound=lambda w: 20.0 * float(np.max(w))))
    env = gym.make("RecordLine-v0")
    assert upper_bound(env, np.array([1.0, 0.0])) == 20.0
    env.close()


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"env_id": " "}, "env_id must be a Gymnasium id"),
        ({"entry_point": "toy_envs.LineEnv"}, "entry_point of RecordLine-v0 must be 'module:name'"),
        ({"tasks": [[1, 0], [0]]}, "must be rows of numbers"),
        ({"tasks": [[1, np.nan]]}, "non-finite"),
        ({"tasks": None, "task_family": "lines"}, "gives no tasks"),
        ({"alias": "my line"}, "alias of RecordLine-v0 must be a short name"),
        ({"steps_per_task": 0}, "steps_per_task of RecordLine-v0 must be an integer >= 1"),
        ({"max_episode_steps": 2.5}, "max_episode_steps of RecordLine-v0 must be an integer"),
    ],
)
def test_a_bad_record_is_one_value_error(changes: dict[str, object], message: str) -> None:
    with pytest.raises(EnvRecordError, match=re.escape(message)):
        _line(**changes)


def test_register_env_refuses_conflicts(scratch_records: list[str]) -> None:
    with pytest.raises(TypeError, match="takes an EnvRecord"):
        register_env("RecordLine-v0")  # type: ignore[arg-type]
    register_env(_line())
    with pytest.raises(ValueError, match="already registered with another record"):
        register_env(_line(max_episode_steps=30))
    with pytest.raises(ValueError, match="alias 'record-line' of Other-v0 is taken"):
        register_env(_line(env_id="Other-v0"))
    with pytest.raises(ValueError, match="task family 'objects' of Other-v0 has another table"):
        register_env(_line(env_id="Other-v0", alias=None, task_family="objects"))
    with pytest.raises(ValueError, match="already registered with Gymnasium"):
        register_env(_line(env_id="CartPole-v1", alias=None))
    with pytest.raises(ValueError, match=r"No env record for 'nowhere'; the registered envs: reacher \("):
        get_env_record("nowhere")
    assert "Other-v0" not in ENV_RECORDS and "Other-v0" not in registry


def test_a_record_of_an_env_without_the_sf_contract_is_a_config_error(
    scratch_records: list[str], tmp_path: Path
) -> None:
    from sb3_cpesfa.experiment import TrainOptions, prepare

    register_env(EnvRecord("NotSF-v0", "gymnasium.envs.classic_control.cartpole:CartPoleEnv"))
    with pytest.raises(ConfigError, match="'NotSF-v0' is not a successor-feature task env"):
        prepare(TrainOptions(env="NotSF-v0", w=["1"], log_folder=tmp_path))
    with pytest.raises(ConfigError, match="'NotSF-v0' is not a successor-feature task env"):
        list_envs()


def test_hyperparameters_for_an_unknown_algorithm_are_an_error(
    scratch_records: list[str], tmp_path: Path
) -> None:
    from sb3_cpesfa.experiment import TrainOptions, prepare, shipped_hyperparameters

    register_env(_line(hyperparams={"cpesfa_sacc": {"gamma": 0.5}}))
    message = "'cpesfa_sacc', which is not a registered algorithm; the algorithms: cpesfa_sac, "
    with pytest.raises(ConfigError, match=message):
        prepare(TrainOptions(env="record-line", tasks="1", log_folder=tmp_path))
    with pytest.raises(ConfigError, match=message):
        shipped_hyperparameters("cpesfa_sac", "record-line")


# --- the recipe, through the CLI -------------------------------------------------------------------


def _cpesfa(cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "COLUMNS": "200", "MPLBACKEND": "Agg"}
    return subprocess.run([CLI, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def test_the_docs_recipe_adds_an_env_that_cpesfa_lists_trains_and_evaluates(tmp_path: Path) -> None:
    (tmp_path / "mytasks.py").write_text(recipe(), encoding="utf-8")
    listed = _cpesfa(tmp_path, "list", "--gym-packages", "mytasks")
    assert listed.returncode == 0, listed.stderr
    row = next(line for line in listed.stdout.splitlines() if "TwoTargetLine-v0" in line)
    assert "two-target-line" in row and "Box(1,)" in row and "two-targets" in row
    assert "'two-targets'" in listed.stdout and "[1, -1]" in listed.stdout  # its task table
    assert "cpesfa/Reacher-v0" in listed.stdout  # the package's envs too
    train = ["train", "--env", "mytasks:two-target-line", "--tasks", "1-2", "--steps-per-task", "40",
             "--eval-freq", "20", "--eval-episodes", "1", "--seed", "0", "--no-progress",
             "-params", "learning_starts:10", "batch_size:8", "policy_kwargs:{encoder_arch:[8]}"]  # fmt: skip
    trained = _cpesfa(tmp_path, *train)
    assert trained.returncode == 0, trained.stderr
    assert "using the algorithm's defaults" not in trained.stderr  # the record's hyperparameters
    folder = tmp_path / "logs" / "cpesfa_sac" / "TwoTargetLine-v0_1"
    config = yaml.safe_load((folder / "TwoTargetLine-v0" / "config.yml").read_text())
    assert config["gamma"] == 0.9 and config["policy_kwargs"]["repr_dim"] == 8
    assert config["policy_kwargs"]["encoder_arch"] == [8]  # -params merged over the record's
    assert config["eval_episodes"] == 1 and config["steps_per_task"] == 40
    with np.load(folder / "evaluations.npz") as data:
        assert data["timesteps"].tolist() == [20, 40, 60, 80]
        np.testing.assert_array_equal(data["task_weights"][-1], [0.0, 1.0])  # task 2 of the record
    evaluated = _cpesfa(tmp_path, "eval", str(folder), "--n-episodes", "1", "--json")
    assert evaluated.returncode == 0, evaluated.stderr
    tasks = json.loads(evaluated.stdout)["tasks"]
    assert [task["task_id"] for task in tasks] == [1, 2]
    assert [task["upper_bound"] for task in tasks] == [20.0, 20.0]  # the record's line_upper_bound


def test_a_bad_record_in_a_module_is_one_error_line(tmp_path: Path) -> None:
    (tmp_path / "badtasks.py").write_text(
        recipe().replace('alias="two-target-line"', 'alias="two target line"'), encoding="utf-8"
    )
    result = _cpesfa(tmp_path, "list", "--gym-packages", "badtasks")
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert result.stderr.strip().splitlines() == [
        "Error: Importing 'badtasks' failed: alias of TwoTargetLine-v0 must be a short name without "
        "spaces, ':' or '/', got 'two target line'."
    ]
