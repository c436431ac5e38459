"""The layering of the package: the library does not depend on the CLI, its messages name parameters
(which the CLI prints as options), and the report reads runs without the training layer."""

from __future__ import annotations

import ast
import dataclasses
import re
import subprocess
import sys
from pathlib import Path

import pytest
from sb3_cpesfa_cli.main import app, cli_message
from typer.main import get_command

from sb3_cpesfa.experiment.job import TrainJob
from sb3_cpesfa.experiment.options import TrainOptions

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = sorted((ROOT / "sb3_cpesfa").rglob("*.py"))
#: A parameter name in a library message.
PARAMETER = re.compile(r"(?<!`)`(\w+)`(?!`)")
#: Backquoted names in library messages that are code, not parameters (the CLI prints them as they are).
CODE_NAMES = {"mo", "phi_dim", "set_task"}


def _imports(path: Path) -> set[str]:
    """The modules a file imports when it runs (at the top or in a function; not for type checking)."""
    found: set[str] = set()
    todo: list[ast.AST] = [ast.parse(path.read_text(encoding="utf-8"))]
    while todo:
        node = todo.pop()
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            todo += node.orelse
            continue
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            found.add(node.module)
        todo += ast.iter_child_nodes(node)
    return found


def test_the_library_imports_nothing_of_the_cli() -> None:
    users = [
        str(path.relative_to(ROOT))
        for path in LIBRARY
        if any(name.split(".")[0] == "sb3_cpesfa_cli" for name in _imports(path))
        or "sb3_cpesfa_cli" in path.read_text(encoding="utf-8")
    ]
    assert not users


def _experiment_modules_reached(module: str) -> set[str]:
    """The modules of ``sb3_cpesfa.experiment`` that a module imports, directly or through others."""
    seen: set[str] = set()
    todo = [module]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        path = ROOT / (name.replace(".", "/") + ".py")
        todo += [m for m in _imports(path) if m.startswith("sb3_cpesfa.experiment.")]
    return seen - {module}


#: The modules of one training run, each with those of them it may import (directly or through others):
#: the prepared experiment, the result types and the input checks import none of the others; building
#: the model, a new run's folder, training the schedule and resuming import those; ``run``, the entry
#: point, imports them all, and none of them imports it.
RUN_MODULES: dict[str, set[str]] = {
    "prepared": set(),
    "results": set(),
    "input_checks": set(),
    "build": {"input_checks", "prepared"},
    "new_run": {"input_checks", "prepared"},
    "training": {"prepared", "results"},
    "resume": {"build", "input_checks", "prepared"},
    "run": {"build", "input_checks", "new_run", "prepared", "results", "resume", "training"},
}


def test_the_report_reads_runs_without_the_training_layer() -> None:
    """report -> run_scores -> run_data, figures: no path to run (and so to every algorithm's class)."""
    names = (*RUN_MODULES, "benchmark", "job", "algos", "evaluate")
    training = {f"sb3_cpesfa.experiment.{m}" for m in names}
    for module in ("report", "figures", "run_scores", "run_data"):
        assert not _experiment_modules_reached(f"sb3_cpesfa.experiment.{module}") & training, module
    reached = _experiment_modules_reached("sb3_cpesfa.experiment.benchmark")
    assert {"sb3_cpesfa.experiment.build", "sb3_cpesfa.experiment.run"} <= reached


@pytest.mark.parametrize("module", list(RUN_MODULES))
def test_the_modules_of_a_run_import_in_one_direction(module: str) -> None:
    reached = {
        name.rsplit(".", 1)[1] for name in _experiment_modules_reached(f"sb3_cpesfa.experiment.{module}")
    }
    assert reached & set(RUN_MODULES) <= RUN_MODULES[module], sorted(reached & set(RUN_MODULES))
    assert not reached & {"benchmark", "job", "evaluate", "report", "figures"}


def _config_error_messages() -> list[tuple[str, str]]:
    """Every string literal in a ``ConfigError(...)`` call of the library, with where it is."""
    found = []
    for path in LIBRARY:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "ConfigError" and node.args:
                for part in ast.walk(node.args[0]):
                    if isinstance(part, ast.Constant) and isinstance(part.value, str):
                        found.append((f"{path.relative_to(ROOT)}:{node.lineno}", part.value))
    return found


def test_library_messages_name_parameters_of_the_cli_commands() -> None:
    group = get_command(app)
    params = {p.name for command in getattr(group, "commands", {}).values() for p in command.params}
    messages = _config_error_messages()
    assert len(messages) > 50
    named = {(where, name) for where, text in messages for name in PARAMETER.findall(text)}
    assert len(named) > 30
    unknown = sorted((where, name) for where, name in named if name not in params | CODE_NAMES)
    assert not unknown, "backquoted names that no cpesfa command has as option: " + str(unknown)
    options = {
        opt for command in getattr(group, "commands", {}).values() for p in command.params for opt in p.opts
    }
    spelled = re.compile(
        "|".join(rf"(?<![\w-]){re.escape(opt)}(?![\w-])" for opt in options if opt.startswith("-"))
    )
    flags = [(where, text) for where, text in messages if spelled.search(text)]
    assert not flags, "library messages that name CLI options instead of parameters: " + str(flags)


@pytest.mark.parametrize(
    ("message", "printed"),
    [
        (
            "`keep_checkpoints` must be an integer >= 1, got 0.",
            "--keep-checkpoints must be an integer >= 1, got 0.",
        ),
        ("Give either `tasks` or `w`, not both.", "Give either --tasks or --w, not both."),
        ("`output` x is a file; give a folder.", "-o x is a file; give a folder."),
        ("give a config with `conf_file`; in `hyperparams`", "give a config with -conf; in -params"),
        ("`not_an_option` and `cpesfa list`", "`not_an_option` and `cpesfa list`"),
    ],
)
def test_the_cli_prints_parameters_as_its_options(message: str, printed: str) -> None:
    assert cli_message(message) == printed


def test_a_job_runs_through_the_library_entry_point(tmp_path: Path) -> None:
    """``python -m sb3_cpesfa.experiment.job``: a run without the CLI; bad input exits with 2."""
    options = TrainOptions(
        algo="sac",
        tasks="1",
        steps_per_task=20,
        eval_freq=0,
        eval_episodes=1,
        seed=0,
        log_folder=tmp_path / "logs",
        hyperparams=["learning_starts:10", "batch_size:8", "policy_kwargs:{net_arch:[8]}"],
    )
    job = TrainJob(options)
    code = (
        "import sys; from sb3_cpesfa.experiment.job import main; status = main(sys.argv[1:]); "
        "assert not [m for m in sys.modules if m.startswith('sb3_cpesfa_cli')]; sys.exit(status)"
    )
    done = subprocess.run(
        [sys.executable, "-c", code, job.to_json()], capture_output=True, text=True, timeout=300, check=False
    )
    assert done.returncode == 0, done.stderr
    folder = tmp_path / "logs" / "sac" / "cpesfa-Reacher-v0_1"
    assert f"Run folder: {folder}" in done.stdout
    assert (folder / "cpesfa-Reacher-v0.zip").is_file()
    command = (folder / "cpesfa-Reacher-v0" / "command.txt").read_text()
    assert command.startswith("python -m sb3_cpesfa.experiment.job ")
    bad = TrainJob(dataclasses.replace(options, keep_checkpoints=0)).command(sys.executable)
    failed = subprocess.run(bad, capture_output=True, text=True, timeout=300, check=False)
    assert failed.returncode == 2
    assert "Error: `keep_checkpoints` must be an integer >= 1, got 0." in failed.stderr
