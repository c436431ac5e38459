"""``cpesfa``: train, evaluate, plot, benchmark, report and list, rl-zoo style. Parses, calls
:mod:`sb3_cpesfa.experiment`, prints. Bad input gives one ``Error: ...`` line on stderr and exit status 2
(the library's messages name its parameters, `keep_checkpoints`; they are printed as the options,
``--keep-checkpoints``); ``train`` exits with 1 when training stopped at a runtime failure (non-finite
numbers, a file that could not be written, the run folder deleted or replaced), 130 after SIGINT and
143 after SIGTERM (docs/reliability.md; :mod:`sb3_cpesfa.experiment.errors`); ``benchmark``
exits with 1 when a run failed."""

from __future__ import annotations

import itertools
import json
import os
import re
import shlex
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.table import Table
from typer.core import TyperCommand, TyperGroup, TyperOption

from .options import (
    BY_ENV,
    ConfFileOption,
    EnvOption,
    EvalEpisodesOption,
    HyperparamsOption,
    LogFolderOption,
    NumThreadsOption,
    StepsPerTaskOption,
    TasksOption,
    WOption,
)

if TYPE_CHECKING:
    # The context type of click's Command.parse_args (Typer vendors click; typer.Context subclasses it).
    from typer._click import Context as ClickContext
    from typer._click import HelpFormatter
    from typer._click import Parameter as ClickParameter

    from sb3_cpesfa.experiment.benchmark import BenchmarkPlan, JobResult
    from sb3_cpesfa.experiment.errors import RunFolderLost, WriteFailed
    from sb3_cpesfa.experiment.options import TrainOptions
    from sb3_cpesfa.experiment.prepared import Experiment
    from sb3_cpesfa.experiment.results import RunResult

#: Width of tables and messages written to a file or a pipe (rich's own default there is 80 columns, which
#: wraps the eval and report tables); ``COLUMNS`` still wins.
_PIPE_WIDTH = 160


def _console(stderr: bool = False) -> Console:
    """
    :param stderr: Write to stderr.
    :return: A console for the terminal's width, or :data:`_PIPE_WIDTH` columns when not writing to one.
    """
    console = Console(stderr=stderr)
    if not console.is_terminal and "COLUMNS" not in os.environ:
        console.width = _PIPE_WIDTH
    return console


#: Options that take several values, as rl-zoo3's ``-params a:1 b:2`` (argparse ``nargs="+"``).
_MULTI_VALUE_OPTIONS = ("-params", "--hyperparams")


#: The words a user may give a flag as its value (``--eval-gpi true``), which a flag does not take.
_BOOLEAN_WORDS = frozenset({"true", "false", "yes", "no", "on", "off", "1", "0"})


def _show_flags_as_flags(params: list[ClickParameter]) -> list[ClickParameter]:
    """
    :param params: A command's parameters.
    :return: The same, each flag (``--eval-gpi``, ``--help``) with an empty metavar, so that the help
        shows it without a value type (Typer's help would label it ``<bool>``, as if it took a value).
    """
    for param in params:
        if getattr(param, "is_flag", False) and param.metavar is None:
            param.metavar = ""
    return params


def _run_setting_default(name: str) -> str:
    """
    :param name: A run setting (``steps_per_task``, ``eval_freq``, ``eval_episodes``, ``n_envs``).
    :return: Its default in words: each env record's value, and the value of the other envs.
    """
    from sb3_cpesfa.experiment.config import RUN_DEFAULTS, run_setting_defaults

    by_env = run_setting_defaults(name)
    if not by_env:
        return str(RUN_DEFAULTS[name])
    envs = ", ".join(f"{env} {value}" for env, value in by_env.items())
    return f"the env's run setting: {envs}; other envs {RUN_DEFAULTS[name]}"


def _fill_run_setting_defaults(params: list[ClickParameter]) -> None:
    """Put each run setting's defaults (:func:`_run_setting_default`) where an option's ``show_default``
    holds :data:`~sb3_cpesfa_cli.options.BY_ENV`: when the help is shown, as they are read from the env
    records, which imports the package."""
    for param in params:
        if not isinstance(param, TyperOption) or param.name is None:
            continue
        if isinstance(param.show_default, str) and BY_ENV in param.show_default:
            param.show_default = param.show_default.replace(BY_ENV, _run_setting_default(param.name))


def _flag_value_error(params: list[ClickParameter], args: Sequence[str]) -> str | None:
    """
    :param params: A command's parameters.
    :param args: Its command line.
    :return: What to give instead where a flag is followed by a value (``--eval-gpi true``), else ``None``.
    """
    flags = {
        opt: param
        for param in params
        if getattr(param, "is_flag", False)
        for opt in (*param.opts, *param.secondary_opts)
    }
    for flag, value in itertools.pairwise(args):
        if flag in flags and value.lower() in _BOOLEAN_WORDS:
            param = flags[flag]
            what = f"{flag} is a flag and takes no value"
            if not param.secondary_opts:
                return f"{what}: give {flag} alone."
            on, off = param.opts[-1], param.secondary_opts[-1]
            if off == "--no-" + on.removeprefix("--"):
                return f"{what}: give {on} to turn it on, {off} to turn it off."
            return f"{what}: give {on} or {off}."
    return None


class ZooGroup(TyperGroup):
    """The app's group: a usage error (unknown option, missing value, ...) is one ``Error: ...`` line on
    stderr and exit status 2, like every other bad input, instead of click's usage text; flags are shown
    as flags."""

    def get_params(self, ctx: ClickContext) -> list[ClickParameter]:
        return _show_flags_as_flags(super().get_params(ctx))

    def main(  # type: ignore[override]
        self,
        args: Sequence[str] | None = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        **kwargs: Any,
    ) -> Any:
        from typer._click.exceptions import ClickException, NoArgsIsHelpError

        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **kwargs)
        try:
            code = super().main(args, prog_name, complete_var, standalone_mode=False, **kwargs)
        except NoArgsIsHelpError as err:
            err.show()  # the help text, as asked for
            sys.exit(err.exit_code)
        except ClickException as err:
            typer.echo(f"Error: {err.format_message()}", err=True)
            sys.exit(err.exit_code)
        except typer.Abort:
            typer.echo("Aborted.", err=True)
            sys.exit(1)
        sys.exit(code if isinstance(code, int) else 0)


app = typer.Typer(
    name="cpesfa",
    cls=ZooGroup,
    help="Successor-feature RL with CPeSFA-SAC and its baselines: train on task schedules, evaluate, plot.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
)


def _versions() -> str:
    """:return: This package's version and those of the libraries a bug report needs, one line."""
    from importlib.metadata import PackageNotFoundError, version

    from sb3_cpesfa.experiment.provenance import VERSIONED

    found = []
    for name in VERSIONED:
        try:
            found.append(f"{name} {version(name)}")
        except PackageNotFoundError:
            found.append(f"{name} (not installed)")
    return ", ".join(found)


def _print_version(value: bool) -> None:
    if value:
        print(_versions())
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version",
            help="Print the versions of sb3-cpesfa and its libraries, then exit.",
            is_eager=True,
            callback=_print_version,
        ),
    ] = False,
) -> None:
    """Successor-feature RL with CPeSFA-SAC and its baselines: train on task schedules, evaluate, plot."""


def _expand_multi_value(args: Sequence[str]) -> list[str]:
    """Rewrite ``-params a:1 b:2`` as ``-params a:1 -params b:2`` (click options take one value each)."""
    out: list[str] = []
    option: str | None = None  # the multi-value option being read, while no value has followed it
    collecting = False
    for arg in args:
        if arg in _MULTI_VALUE_OPTIONS:
            option, collecting = arg, True
        elif collecting and not arg.startswith("-"):
            out += [_MULTI_VALUE_OPTIONS[-1], arg]
            option = None
        else:
            if option is not None:
                out.append(option)  # no value: let click report the missing argument
            option, collecting = None, False
            out.append(arg)
    if option is not None:
        out.append(option)
    return out


class CpesfaCommand(TyperCommand):
    """A command of the app: its help shows flags as flags and the run settings' defaults per env, a
    value given to a flag (``--eval-gpi true``) is an error that says how to give it, and its command
    line is kept (``ctx.meta["cpesfa.argv"]``) for the files that record it."""

    def get_params(self, ctx: ClickContext) -> list[ClickParameter]:
        return _show_flags_as_flags(super().get_params(ctx))

    def format_help(self, ctx: ClickContext, formatter: HelpFormatter) -> None:
        _fill_run_setting_defaults(self.get_params(ctx))
        super().format_help(ctx, formatter)

    def parse_args(self, ctx: ClickContext, args: list[str]) -> list[str]:
        from typer._click.exceptions import UsageError

        given = list(args)  # (click's parser consumes the list)
        ctx.meta.setdefault("cpesfa.argv", list(given))
        try:
            return super().parse_args(ctx, args)
        except UsageError as err:
            better = _flag_value_error(self.get_params(ctx), given)
            if better is None:
                raise
            raise UsageError(better, ctx) from err


class ZooCommand(CpesfaCommand):
    """A command that accepts rl-zoo3's multi-value ``-params`` and records its own command line."""

    def parse_args(self, ctx: ClickContext, args: list[str]) -> list[str]:
        ctx.meta["cpesfa.argv"] = list(args)
        return super().parse_args(ctx, _expand_multi_value(args))


#: How the CLI's messages spell the options that are not ``--name-with-dashes`` (rl-zoo3's forms).
_FLAG_SPELLING = {"output": "-o", "conf_file": "-conf", "hyperparams": "-params", "from_run": "--from"}
#: A parameter name in a library message (:mod:`sb3_cpesfa.experiment.errors`).
_PARAMETER = re.compile(r"`(\w+)`")


@cache
def _flags() -> dict[str, str]:
    """The option of each parameter of the app's commands, by parameter name."""
    group = typer.main.get_command(app)
    commands = getattr(group, "commands", {}).values()
    names = {param.name for command in commands for param in command.params if param.name}
    return {name: _FLAG_SPELLING.get(name, "--" + name.replace("_", "-")) for name in names}


def cli_message(message: str) -> str:
    """
    :param message: A message of the library, naming parameters in backquotes (`keep_checkpoints`).
    :return: The message with each name of a parameter of the CLI as its option (``--keep-checkpoints``).
    """
    return _PARAMETER.sub(lambda match: _flags().get(match[1], match[0]), message)


@contextmanager
def _user_errors() -> Iterator[None]:
    """
    Turn the library's :class:`ConfigError` into ``Error: ...`` on stderr and exit status 2; so too an
    ``OSError`` (an output that cannot be written, a full disk, a file that cannot be read).
    """
    from sb3_cpesfa.experiment.errors import EXIT_BAD_INPUT, ConfigError

    try:
        yield
    except ConfigError as err:
        typer.echo(f"Error: {cli_message(str(err))}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT) from None
    except OSError as err:
        where = f"{err.filename}: " if err.filename else ""
        typer.echo(
            f"Error: {where}{err.strerror or err}. Check the path, its permissions and free space.", err=True
        )
        raise typer.Exit(EXIT_BAD_INPUT) from None


def _fmt(value: float | None, spec: str = ".2f") -> str:
    return "—" if value is None else format(value, spec)


def _train_options(ctx: typer.Context, command: list[str]) -> TrainOptions:
    """
    The :class:`~sb3_cpesfa.experiment.options.TrainOptions` of ``train``'s parameters (one per field,
    by name; an option not given, ``None`` or an empty list, is the field's default).
    """
    from sb3_cpesfa.experiment.options import TrainOptions, option_names

    given = {name: ctx.params[name] for name in option_names() if name != "command"}
    return TrainOptions(
        **{name: value for name, value in given.items() if value not in (None, [], ())}, command=command
    )


def _check_resume_options(ctx: typer.Context) -> None:
    """Refuse run options given with ``--resume`` (they come from the run folder's ``args.yml``), but
    ``-params``, which may give back what the run trained with (checked against its ``config.yml``)."""
    from sb3_cpesfa.experiment.errors import ConfigError
    from sb3_cpesfa.experiment.options import RESUME_OPTIONS, option_names

    given = [
        name
        for name in option_names()
        if name not in (*RESUME_OPTIONS, "hyperparams")  # -params may give a run's own values back
        and name in ctx.params
        and (source := ctx.get_parameter_source(name))
        and source.name == "COMMANDLINE"
    ]
    if given:
        names = ", ".join(f"`{name}`" for name in given)
        raise ConfigError(f"`resume` takes the run's options from its args.yml: drop {names}.")


def _resume_command(run_folder: Path) -> str:
    """:return: The command line that resumes a run."""
    return shlex.join(["cpesfa", "train", "--resume", str(run_folder)])


def _stop_for_write(err: WriteFailed) -> None:
    """Print a failed write of a run (one ``Error:`` line, then the last good checkpoint)."""
    last = err.last_good if err.last_good is not None else "none"
    if err.last_good is not None and err.last_good.name.startswith("rl_model_"):
        then = "resume with: " + _resume_command(err.run_folder)
    else:
        then = "train again (with --save-freq N a run can resume)"
    typer.echo(f"Error: {err}. Training stopped there; {err.remedy}, then {then}", err=True)
    typer.echo(f"Last good checkpoint: {last}", err=True)


def _stop_for_lost_folder(err: RunFolderLost) -> None:
    """Print that a run's folder was lost while it trained (one ``Error:`` line)."""
    if err.resumable:
        then = (
            f"Fix that (no other process may write it), then resume with: {_resume_command(err.run_folder)}"
        )
    else:
        then = (
            "Start a new run (a run folder that was moved resumes where it is now: "
            "cpesfa train --resume DIR)."
        )
    typer.echo(f"Error: {err}. {then}", err=True)


def _run_training(experiment: Experiment, progress: bool) -> RunResult:
    """:func:`~sb3_cpesfa.experiment.run.run` (:func:`_run_and_report`); after a failure also the notes
    the run made on the way (e.g. about a lock file it could not remove)."""
    shown = len(experiment.notes)
    try:
        return _run_and_report(experiment, progress)
    except BaseException:
        for note in experiment.notes[shown:]:
            typer.echo(f"Note: {note}", err=True)
        raise


def _run_and_report(experiment: Experiment, progress: bool) -> RunResult:
    """:func:`~sb3_cpesfa.experiment.run.run`; its failures as one ``Error:`` line and an exit status."""
    from sb3_cpesfa.experiment.checkpoints import last_good_model
    from sb3_cpesfa.experiment.errors import (
        EXIT_DIVERGED,
        EXIT_INTERRUPTED,
        RunFolderLost,
        StoppedBeforeTraining,
        TrainingDiverged,
        WriteFailed,
    )
    from sb3_cpesfa.experiment.run import run

    try:
        with _user_errors():
            return run(experiment, console=_console(stderr=True), progress=progress)
    except TrainingDiverged as err:
        last = err.last_good if err.last_good is not None else "none (train with --save-freq N)"
        typer.echo(f"Error: training diverged: {err}. Nothing was saved after it.", err=True)
        typer.echo(f"Last good checkpoint: {last}", err=True)
        raise typer.Exit(EXIT_DIVERGED) from None
    except WriteFailed as err:
        _stop_for_write(err)
        raise typer.Exit(EXIT_DIVERGED) from None
    except RunFolderLost as err:
        _stop_for_lost_folder(err)
        raise typer.Exit(EXIT_DIVERGED) from None
    except StoppedBeforeTraining as err:
        typer.echo(f"Stopped: {err}.", err=True)
        raise typer.Exit(err.exit_status) from None
    except KeyboardInterrupt:
        typer.echo("Stopped at once (second Ctrl-C): nothing more is saved.", err=True)
        if experiment.run_folder is not None:
            good = last_good_model(experiment.run_folder)
            typer.echo(f"Last good checkpoint: {good if good is not None else 'none'}", err=True)
        raise typer.Exit(EXIT_INTERRUPTED) from None


@app.command(cls=ZooCommand)
def train(
    ctx: typer.Context,
    algo: Annotated[str, typer.Option("--algo", help="Algorithm (see `cpesfa list`).")] = "cpesfa_sac",
    env: EnvOption = "reacher",
    tasks: TasksOption = None,
    w: WOption = None,
    steps_per_task: StepsPerTaskOption = None,
    n_timesteps: Annotated[
        int | None,
        typer.Option(
            "-n",
            "--n-timesteps",
            help="Env steps of the whole schedule (rl-zoo3's), split evenly over the tasks.",
        ),
    ] = None,
    seed: Annotated[
        int | None,
        typer.Option(
            "--seed", help="Seed.", show_default="the config's seed, else random; saved in args.yml"
        ),
    ] = None,
    log_folder: LogFolderOption = Path("logs"),
    run_folder: Annotated[
        Path | None,
        typer.Option(
            "--run-folder",
            help="Write the run to this new (or empty) folder instead of the next free one.",
            show_default="<log-folder>/<algo>/<EnvName>_<N>",
        ),
    ] = None,
    eval_freq: Annotated[
        int | None,
        typer.Option(
            "--eval-freq", help="Evaluate every N env steps; 0: only at task ends.", show_default=BY_ENV
        ),
    ] = None,
    eval_episodes: EvalEpisodesOption = None,
    eval_gpi: Annotated[
        bool,
        typer.Option(
            "--eval-gpi/--no-eval-gpi",
            help="At every evaluation also act by GPI over the policy library (results_gpi in "
            "evaluations.npz; `cpesfa report` shows them as '<algo> (GPI)'). Training is unchanged.",
        ),
    ] = False,
    conf_file: ConfFileOption = None,
    hyperparams: HyperparamsOption = None,
    tensorboard_log: Annotated[
        str | None, typer.Option("-tb", "--tensorboard-log", help="TensorBoard log folder.")
    ] = None,
    device: Annotated[
        str | None, typer.Option("--device", help="PyTorch device.", show_default="the config's, else auto")
    ] = None,
    save_freq: Annotated[
        int,
        typer.Option(
            "--save-freq",
            help="Save a checkpoint (model, replay buffer, schedule) every N env steps (0 or less: off).",
        ),
    ] = -1,
    keep_checkpoints: Annotated[
        int,
        typer.Option(
            "--keep-checkpoints",
            help="Keep only the latest K checkpoints while training (a finished run keeps its last).",
        ),
    ] = 2,
    resume: Annotated[
        Path | None,
        typer.Option(
            "--resume",
            help="Continue the run in RUN_DIR from its latest checkpoint (its args.yml gives the other "
            "options; only --device, --num-threads, --verbose and --progress apply, and -params "
            "that give back what the run trained with, e.g. a default changed since).",
            metavar="RUN_DIR",
        ),
    ] = None,
    n_envs: Annotated[
        int | None, typer.Option("--n-envs", help="Number of training envs.", show_default=BY_ENV)
    ] = None,
    progress: Annotated[bool, typer.Option("--progress/--no-progress", help="Live progress display.")] = True,
    verbose: Annotated[
        int | None,
        typer.Option(
            "--verbose",
            help="SB3 verbosity: 0 no output, 1 info (SB3's log tables), 2 debug.",
            show_default="the config's, else 0",
        ),
    ] = None,
    num_threads: NumThreadsOption = 1,
) -> None:
    """Train an algorithm on a schedule of tasks; write a run folder logs/<algo>/<EnvName>_<N>/.

    A run setting that is not given as an option (--steps-per-task, --eval-freq, --eval-episodes,
    --n-envs) comes from -params or the config entry where they give it (the same key), else from the
    env's record (the defaults shown; `cpesfa list` lists them by env).
    """
    # The options but --resume and --progress are the fields of TrainOptions, with its defaults
    # (tests/test_options.py checks it): they are read by name from ctx.params.
    from sb3_cpesfa.experiment.build import prepare
    from sb3_cpesfa.experiment.options import RESUME_OPTIONS
    from sb3_cpesfa.experiment.resume import prepare_resume, resume_options
    from sb3_cpesfa.tasks import format_task

    command = ["cpesfa", ctx.info_name or "train", *ctx.meta.get("cpesfa.argv", [])]
    with _user_errors():
        if resume is None:
            experiment = prepare(_train_options(ctx, command))
        else:
            _check_resume_options(ctx)
            changes = {name: ctx.params[name] for name in RESUME_OPTIONS if ctx.params[name] is not None}
            given = ctx.params["hyperparams"] or []
            experiment = prepare_resume(resume_options(resume, command, changes, given), resume)
    console = _console()
    algo = experiment.algo.name
    for note in experiment.notes:
        typer.echo(f"Note: {note}", err=True)
    if experiment.resume_from is not None:
        typer.echo(f"Resuming {resume} at step {experiment.resume_from.steps}.", err=True)
    elif experiment.config.defaults_only:
        typer.echo(f"No {algo} config for {experiment.env.env_id}: using the algorithm's defaults.", err=True)
    shown = len(experiment.notes)
    result = _run_training(experiment, progress)
    for note in experiment.notes[shown:]:
        typer.echo(f"Note: {note}", err=True)
    table = Table(title=f"{algo} on {experiment.env.env_id}: final evaluation of each task")
    for column in ("#", "task", "w", "return (mean ± std)", "upper bound", "score", "wall time"):
        table.add_column(column, justify="left" if column in ("task", "w") else "right")
    for task in result.tasks:
        table.add_row(
            str(task.position + 1),
            "—" if task.task_id is None else str(task.task_id),
            format_task(task.w),
            "—" if task.mean is None else f"{task.mean:.2f} ± {_fmt(task.std)}",
            _fmt(task.upper_bound),
            _fmt(task.score, ".3f"),
            "—" if task.wall_time_s is None else f"{task.wall_time_s:.1f} s",
        )
    console.print(table)
    console.print(
        f"{result.timesteps} steps in {result.wall_time_s:.1f} s ({result.steps_per_second:.1f} steps/s)",
        highlight=False,
    )
    console.print(f"Run folder: {result.run_folder}", highlight=False, soft_wrap=True)
    if result.signal is None:
        return
    if result.interrupted:
        typer.echo(f"Interrupted: checkpoint saved in {result.model_path}.", err=True)
        typer.echo(
            f"Resume with: {shlex.join(['cpesfa', 'train', '--resume', str(result.run_folder)])}", err=True
        )
    else:
        typer.echo(
            f"Interrupted after the last step: the run is complete, final model {result.model_path}.",
            err=True,
        )
    raise typer.Exit(result.exit_status)


@app.command("eval", cls=CpesfaCommand)
def evaluate(
    model: Annotated[
        Path,
        typer.Argument(
            help="A model zip (e.g. logs/<algo>/<EnvName>_<N>/<EnvName>.zip) or a run folder (its final "
            "one).",
            metavar="MODEL",
        ),
    ],
    env: Annotated[
        str | None,
        typer.Option(
            "--env",
            help="Env alias or id; module:EnvId imports module first (an env of your own that it registers).",
            show_default="the run's",
        ),
    ] = None,
    tasks: Annotated[
        str | None, typer.Option("--tasks", help="Task ids, e.g. 1-9.", show_default="the run's")
    ] = None,
    w: Annotated[
        list[str] | None,
        typer.Option(
            "--w", help="A literal task instead of --tasks, e.g. 1,0,0,0; repeat it for several.", metavar="W"
        ),
    ] = None,
    algo: Annotated[
        str | None, typer.Option("--algo", help="Require the model to be from this algorithm.")
    ] = None,
    n_episodes: Annotated[int, typer.Option("--n-episodes", help="Episodes per task.")] = 5,
    deterministic: Annotated[
        bool, typer.Option("--deterministic/--stochastic", help="Deterministic or stochastic policy.")
    ] = True,
    seed: Annotated[int, typer.Option("--seed", help="Seed of each task's first reset.")] = 0,
    json_output: Annotated[bool, typer.Option("--json", help="Print the results as JSON only.")] = False,
    video: Annotated[
        Path | None, typer.Option("--video", help="Write one episode of the first task as .gif or .mp4.")
    ] = None,
    device: Annotated[str, typer.Option("--device", help="PyTorch device.")] = "auto",
    gpi: Annotated[
        bool,
        typer.Option(
            "--gpi/--no-gpi", help="Act by GPI over the model's policy library instead of its actor."
        ),
    ] = False,
    switching: Annotated[
        bool,
        typer.Option(
            "--switching",
            help="With --gpi: act by policy switching over the library (the action of the policy whose "
            "value of its own action is highest) instead of GPI.",
        ),
    ] = False,
    switching_share: Annotated[
        float | None,
        typer.Option(
            "--switching-share",
            metavar="S",
            help="With --gpi: act between GPI and policy switching, each policy's action valued as S x "
            "its own policy's value + (1 - S) x the best policy's value (1: --switching, 0: GPI).",
        ),
    ] = None,
) -> None:
    """
    Evaluate a saved model on each task: return, normalised score, and its value estimate next to
    the measured discounted return.
    """
    from stable_baselines3 import SAC

    from sb3_cpesfa.experiment.algos import get_algo
    from sb3_cpesfa.experiment.evaluate import evaluate_model
    from sb3_cpesfa.tasks import format_task

    with _user_errors():
        result = evaluate_model(
            model,
            env=env,
            tasks=tasks,
            w=w or None,
            algo=algo,
            n_episodes=n_episodes,
            deterministic=deterministic,
            seed=seed,
            video=video,
            device=device,
            gpi=gpi,
            switching=switching if switching_share is None else switching_share,
        )
    if json_output:
        typer.echo(json.dumps(result.to_dict()))
        return
    mode = "deterministic" if deterministic else "stochastic"
    acting = {
        "policy": "",
        "gpi": ", acting by GPI over its policy library",
        "switching": ", acting by policy switching over its policy library",
    }[result.acting]
    if result.switching_share is not None and result.switching_share < 1:
        share = result.switching_share
        acting = f", acting between GPI and policy switching (share {share:g}) over its policy library"
    episodes = f"{result.n_episodes} {mode} episode{'s' if result.n_episodes != 1 else ''}"
    table = Table(title=f"{result.algo} on {result.env_id}: {episodes} per task{acting}")
    columns = ("task", "w", "return (mean ± std)", "score", "disc. return", "Q(s0, a0)", "Q - disc.")
    for column in columns:
        table.add_column(column, justify="left" if column in ("task", "w") else "right")
    for task in result.tasks:
        table.add_row(
            "—" if task.task_id is None else str(task.task_id),
            format_task(task.w),
            f"{task.mean:.2f} ± {task.std:.2f}",
            _fmt(task.score, ".3f"),
            f"{task.discounted_mean:.2f}",
            _fmt(task.value_mean),
            _fmt(task.estimation_error),
        )
    console = _console()
    console.print(table)
    console.print(
        f"Q(s0, a0): {result.value_estimate}; "
        f"disc. return: Σ γ^t r_t with γ = {result.gamma:g} (the model's).",
        highlight=False,
    )
    if issubclass(get_algo(result.algo).algo_class, SAC):
        console.print(
            f"{result.algo}'s Q is SAC's soft value: it includes the discounted entropy bonus of its "
            "stochastic policy (α·H per step), which the episodes above do not collect, so Q - disc. "
            "is above 0 even for an exact critic.",
            highlight=False,
        )
    if result.video is not None:
        console.print(f"Video: {result.video}", highlight=False, soft_wrap=True)


@app.command(cls=ZooCommand)
def benchmark(
    ctx: typer.Context,
    env: EnvOption,
    algos: Annotated[str, typer.Option("--algos", help="Comma-separated algorithms, e.g. cpesfa_sac,sac.")],
    seeds: Annotated[int, typer.Option("--seeds", help="Seeds per algorithm (0 .. N-1).")] = 3,
    tasks: TasksOption = None,
    w: WOption = None,
    steps_per_task: StepsPerTaskOption = None,
    log_folder: LogFolderOption = Path("logs"),
    eval_freq: Annotated[
        int | None,
        typer.Option(
            "--eval-freq",
            help="Evaluate every N env steps.",
            show_default=f"the eval_freq of -params or the config, else a tenth of a task when that divides "
            f"it, else {BY_ENV}",
        ),
    ] = None,
    eval_episodes: EvalEpisodesOption = None,
    eval_gpi: Annotated[
        bool,
        typer.Option(
            "--eval-gpi/--no-eval-gpi",
            help="Evaluate by GPI too, for the algorithms with a policy library (see `cpesfa train`).",
        ),
    ] = False,
    jobs: Annotated[
        int | None, typer.Option("-j", "--jobs", help="Jobs at once on this machine.", show_default="cores")
    ] = None,
    num_threads: NumThreadsOption = 1,
    conf_file: ConfFileOption = None,
    hyperparams: HyperparamsOption = None,
    ray_address: Annotated[
        str | None,
        typer.Option(
            "--ray-address",
            help="Run the jobs on this Ray cluster ('local': start one here); needs sb3-cpesfa\\[ray] and a "
            "log folder every node sees.",
        ),
    ] = None,
    dry_run: Annotated[
        bool,
        typer.Option(
            "--dry-run",
            help="Check the input and show what each run would do (start, resume, skip); run nothing.",
        ),
    ] = False,
) -> None:
    """Train every (algorithm, seed) on one env and schedule, in parallel; finished runs are skipped.

    The run options (--tasks, --steps-per-task, -conf, -params, --num-threads, ...) apply to every run.
    """
    from sb3_cpesfa.experiment.benchmark import BenchmarkOptions, plan_benchmark

    options = BenchmarkOptions(
        env=env,
        algos=[name.strip() for name in algos.split(",") if name.strip()],
        seeds=seeds,
        tasks=tasks,
        w=w or None,
        steps_per_task=steps_per_task,
        eval_freq=eval_freq,
        eval_episodes=eval_episodes,
        eval_gpi=eval_gpi,
        log_folder=log_folder,
        jobs=jobs,
        num_threads=num_threads,
        hyperparams=hyperparams or [],
        conf_file=conf_file,
        ray_address=ray_address,
    )
    command = ["cpesfa", ctx.info_name or "benchmark", *ctx.meta.get("cpesfa.argv", [])]
    err_console = _console(stderr=True)
    with _user_errors():
        plan = plan_benchmark(options, dry_run=dry_run)
    if dry_run:
        _print_plan(plan)
        return
    for old, new in plan.moved:
        err_console.print(
            f"Moved an incomplete run without checkpoint aside: {old} -> {new}", highlight=False
        )
    todo = sum(job.status != "finished" for job in plan.jobs)
    err_console.print(
        f"{plan.env_id}: {len(plan.jobs)} runs ({todo} to run, {len(plan.jobs) - todo} finished before), "
        f"{plan.n_tasks} tasks x {plan.steps_per_task} steps each.",
        highlight=False,
    )
    results = _run_benchmark_jobs(plan, command, err_console)
    _print_benchmark_results(plan, results)


def _run_benchmark_jobs(plan: BenchmarkPlan, command: list[str], err_console: Console) -> list[JobResult]:
    """
    Run a benchmark's jobs under a progress bar, with a line as each run ends. At a Ctrl-C or SIGTERM,
    say how to resume and exit with 130 or 143 (each running job has saved a checkpoint).

    :param plan: The benchmark's plan.
    :param command: Its command line.
    :param err_console: Where the progress goes.
    :return: Each run's result.
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from sb3_cpesfa.experiment.benchmark import run_benchmark
    from sb3_cpesfa.experiment.errors import EXIT_INTERRUPTED, EXIT_TERMINATED
    from sb3_cpesfa.experiment.job_processes import BenchmarkTerminated

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=err_console) as progress:
        bar = progress.add_task("runs", total=len(plan.jobs))

        def report(result: JobResult) -> None:
            if result.outcome == "skipped":  # its wall time is that of the command that trained it
                wall = " (finished before" + (
                    ")" if result.wall_time_s is None else f", trained in {result.wall_time_s:.0f} s)"
                )
            else:
                wall = "" if result.wall_time_s is None else f" in {result.wall_time_s:.0f} s"
            progress.console.print(
                f"{result.algo} seed {result.seed}: {result.outcome}{wall}", highlight=False
            )
            progress.advance(bar)

        try:
            with _user_errors():
                results = run_benchmark(plan, report, command)
        except (KeyboardInterrupt, BenchmarkTerminated) as stop:
            progress.stop()
            what = "Interrupted" if isinstance(stop, KeyboardInterrupt) else "Terminated"
            err_console.print(
                f"{what}: each running job saved a checkpoint and no queued job was started. "
                "Rerun the same command to resume: " + shlex.join(command),
                highlight=False,
            )
            raise typer.Exit(EXIT_INTERRUPTED if what == "Interrupted" else EXIT_TERMINATED) from None
    return results


def _print_benchmark_results(plan: BenchmarkPlan, results: list[JobResult]) -> None:
    """
    Print the table of a benchmark's runs; exit with 1 if a run failed, else with 130 if one was
    interrupted.

    :param plan: The benchmark's plan.
    :param results: Each run's result.
    """
    from sb3_cpesfa.experiment.errors import EXIT_INTERRUPTED

    table = Table(title=f"Benchmark on {plan.env_id}")
    for column in ("algo", "seed", "outcome", "wall time (s)", "run folder / log"):
        table.add_column(column, overflow="fold")
    for result in results:
        where = result.run_folder if result.outcome in ("finished", "skipped") else result.log_file
        wall = _fmt(result.wall_time_s, ".0f")
        table.add_row(result.algo, str(result.seed), result.outcome, wall, str(where))
    _console().print(table)
    failed = [r for r in results if r.outcome == "failed"]
    interrupted = [r for r in results if r.outcome == "interrupted"]
    if failed:
        typer.echo(f"{len(failed)} of {len(results)} runs failed; see their logs above.", err=True)
        raise typer.Exit(1)
    if interrupted:
        typer.echo("Interrupted: rerun the same command to resume.", err=True)
        raise typer.Exit(EXIT_INTERRUPTED)


def _print_plan(plan: BenchmarkPlan) -> None:
    """``cpesfa benchmark --dry-run``: what each run of a plan would do."""
    from sb3_cpesfa.experiment.checkpoints import latest_checkpoint
    from sb3_cpesfa.experiment.locks import describe_holder

    aside = dict(plan.moved)
    table = Table(
        title=f"Benchmark plan on {plan.env_id}: {plan.n_tasks} tasks x {plan.steps_per_task} steps"
    )
    for column in ("algo", "seed", "would", "run folder"):
        table.add_column(column, overflow="fold")
    for job in plan.jobs:
        if job.status == "finished":
            would = "skip (finished)"
        elif job.status == "resume":
            checkpoint = latest_checkpoint(job.run_folder)
            would = f"resume at step {checkpoint.steps}" if checkpoint is not None else "resume"
        elif job.status == "running":
            would = f"running now ({describe_holder(job.run_folder)})"
        elif job.run_folder in aside:
            would = "start anew (its folder: moved aside first)"
        else:
            would = "start"
        table.add_row(job.algo, str(job.seed), would, str(job.run_folder))
    _console().print(table)
    for old, new in plan.moved:
        typer.echo(f"Would move an incomplete run without checkpoint aside: {old} -> {new}")
    typer.echo("Dry run: nothing was run, moved or written.")


@app.command(cls=CpesfaCommand)
def plot(
    runs: Annotated[
        list[Path],
        typer.Argument(help="Run folders, or folders holding them (logs/, logs/<algo>).", metavar="RUNS"),
    ],
    output: Annotated[Path, typer.Option("-o", "--output", help="The PNG to write.")] = Path("plot.png"),
) -> None:
    """Plot per-task evaluation curves and the cumulative average reward (runs of one algorithm averaged)."""
    from sb3_cpesfa.experiment.figures import plot_runs

    with _user_errors():
        path = plot_runs(runs, output)
    _console().print(f"Plot: {path}", highlight=False, soft_wrap=True)


@app.command(cls=CpesfaCommand)
def report(
    ctx: typer.Context,
    runs: Annotated[
        list[Path],
        typer.Argument(help="Run folders, or folders holding them (logs/, logs/<algo>).", metavar="RUNS"),
    ],
    output: Annotated[
        Path, typer.Option("-o", "--output", help="Folder of report.md, summary.json and the figures.")
    ] = Path("report"),
    throughput: Annotated[
        Path | None,
        typer.Option(
            "--throughput",
            help="JSON of the repository's benchmarks/throughput.py: adds a throughput section.",
        ),
    ] = None,
    force: Annotated[
        bool,
        typer.Option(
            "--force", help="Replace the output folder's report even when it holds runs this one lacks."
        ),
    ] = False,
) -> None:
    """Benchmark report of finished runs: end score, jumpstart and cumulative average per algorithm.

    A report already in the output folder is replaced only when the new one reports all of its runs
    (as a benchmark goes on) and keeps its throughput section; otherwise the command refuses (exit 2)
    unless --force is given.
    """
    from rich.markup import escape

    from sb3_cpesfa.experiment.algos import algo_defaults
    from sb3_cpesfa.experiment.report import format_statistic, write_report
    from sb3_cpesfa.experiment.scores import CONFIDENCE

    with _user_errors():
        command = ["cpesfa", ctx.info_name or "report", *ctx.meta.get("cpesfa.argv", [])]
        result = write_report(runs, output, throughput, algo_defaults, force, command)
    for skipped in result.skipped:
        typer.echo(f"Warning: skipped {skipped}", err=True)
    console = _console()
    for group in result.groups:
        table = Table(title=group.title)
        for column in ("algorithm", "runs", "end score", "jumpstart", "cumulative avg"):
            table.add_column(column, justify="left" if column == "algorithm" else "right")
        for algo in group.algos:
            stats = (algo.end_score, algo.jumpstart, algo.cumulative_average)
            table.add_row(algo.algo, str(len(algo.runs)), *(escape(format_statistic(s)) for s in stats))
        console.print(table)
    console.print(
        f"Normalised scores: mean [{CONFIDENCE:.0%} bootstrap CI] over runs; see report.md.", highlight=False
    )
    for path in result.files:
        console.print(f"Wrote: {path}", highlight=False, soft_wrap=True)


def _table(title: str, columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> Table:
    table = Table(title=title)
    for column in columns:
        table.add_column(column)
    for row in rows:
        table.add_row(*("—" if cell is None else str(cell) for cell in row))
    return table


@app.command("list", cls=CpesfaCommand)
def list_all(
    gym_packages: Annotated[
        list[str] | None,
        typer.Option(
            "--gym-packages",
            help="Modules to import first, which register envs of their own (e.g. with register_env); "
            "repeat it for several.",
            metavar="MODULE",
        ),
    ] = None,
) -> None:
    """List the environments, algorithms and task tables."""
    from sb3_cpesfa.experiment.algos import ALGOS
    from sb3_cpesfa.experiment.env_specs import import_env_package, list_envs, mo_gymnasium_available
    from sb3_cpesfa.tasks import TASK_TABLES, format_task

    console = _console()
    with _user_errors():
        for module in gym_packages or []:
            import_env_package(module)
        found = list_envs()
    settings = ("steps_per_task", "eval_freq", "eval_episodes")
    envs = [
        (
            e.env_id,
            e.alias,
            e.action_space,
            e.phi_dim,
            e.family,
            *(e.run_settings.get(key) for key in settings),
        )
        for e in found
    ]
    columns = ("id", "alias", "action space", "phi_dim", "task table", "steps/task", "eval freq", "eval eps.")
    console.print(_table("Environments", columns, envs))
    if mo_gymnasium_available():
        console.print(
            "MO-Gymnasium ids (e.g. mo-reacher-v5) also work, with --w (repeat it for a task sequence; they "
            "have no task table).\n"
        )
    algos = [
        (
            spec.name,
            spec.algo_class.__name__,
            spec.action_space_names(),
            spec.summary,
        )
        for spec in ALGOS.values()
    ]
    console.print(_table("Algorithms", ("name", "class", "action spaces", "what"), algos))
    for family, table in TASK_TABLES.items():
        rows = [(k, format_task(w)) for k, w in enumerate(table, start=1)]
        console.print(_table(f"Task table {family!r}", ("task", "w"), rows))


from .transfer import transfer as _transfer  # noqa: E402  (it imports this module's helpers on use)

app.command("transfer", cls=ZooCommand)(_transfer)


def main() -> None:
    """
    Run the ``cpesfa`` app (the console script). Once the command is done, SIGINT and SIGTERM are
    ignored while the interpreter shuts down
    (:func:`~sb3_cpesfa.experiment.interrupt.ignore_stop_signals`).
    """
    from sb3_cpesfa.experiment.interrupt import ignore_stop_signals

    try:
        app()
    finally:
        ignore_stop_signals()


if __name__ == "__main__":
    main()
