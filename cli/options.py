"""The options that ``cpesfa train`` and ``cpesfa benchmark`` share, declared once as ``Annotated``
types: a command's parameter ``env: EnvOption = "reacher"`` is its ``--env`` option with that default.

Each is a field of :class:`~sb3_cpesfa.experiment.options.TrainOptions`, the one definition of a
run's options, whose defaults the commands' are (a test checks that they agree); ``benchmark`` hands
them to each of its runs. The options whose default or meaning differs between the
two commands (``--eval-freq``, ``--eval-gpi``) are declared by each command. The help of a run setting
whose default comes from the env's record (``--steps-per-task``, ...) shows it for each env
(:data:`BY_ENV`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

#: Where an option's ``show_default`` gives a run setting's defaults: the help shows the value of each
#: env record there, and that of the other envs.
BY_ENV = "{run setting by env}"

#: ``--env``.
EnvOption = Annotated[
    str,
    typer.Option(
        "--env",
        help="Env alias or Gymnasium/MO-Gymnasium id; module:EnvId imports module first (an env of your "
        "own that it registers).",
    ),
]
#: ``--tasks``.
TasksOption = Annotated[
    str | None,
    typer.Option("--tasks", help="Task ids of the env's table, e.g. 1-9 or 2,4-6.", show_default="all"),
]
#: ``--w``, repeatable.
WOption = Annotated[
    list[str] | None,
    typer.Option(
        "--w",
        help="A literal task instead of --tasks, e.g. 1,0,0,0; repeat it for a task sequence.",
        metavar="W",
    ),
]
#: ``--steps-per-task``.
StepsPerTaskOption = Annotated[
    int | None,
    typer.Option("--steps-per-task", help="Env steps per task.", show_default=BY_ENV),
]
#: ``-f/--log-folder``.
LogFolderOption = Annotated[Path, typer.Option("-f", "--log-folder", help="Root of the run folders.")]
#: ``--eval-episodes``.
EvalEpisodesOption = Annotated[
    int | None,
    typer.Option("--eval-episodes", help="Episodes per evaluation.", show_default=BY_ENV),
]
#: ``-conf/--conf-file``.
ConfFileOption = Annotated[
    Path | None,
    typer.Option("-conf", "--conf-file", help="Config YAML instead of the package's zoo_configs/<algo>.yml."),
]
#: ``-params/--hyperparams``, repeatable (and, as rl-zoo3's, with several values after one flag).
HyperparamsOption = Annotated[
    list[str] | None,
    typer.Option(
        "-params",
        "--hyperparams",
        help="Hyperparameters over the config's: key:value ... with YAML values, e.g. learning_rate:1e-3 "
        "batch_size:64 (the run settings' keys too, e.g. eval_freq:500).",
        metavar="KEY:VALUE",
    ),
]
#: ``--num-threads``.
NumThreadsOption = Annotated[
    int,
    typer.Option(
        "--num-threads",
        help="PyTorch CPU threads of each run. The networks are small: one thread is fastest on a small "
        "machine.",
    ),
]
