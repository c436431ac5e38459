"""``cpesfa transfer``: train on some tasks (or take a finished run), then measure the transfer to weights
never trained, zero-shot and after a few further steps; the work is
:mod:`sb3_cpesfa.experiment.transfer`'s, this module parses and prints."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from .options import (
    ConfFileOption,
    EnvOption,
    EvalEpisodesOption,
    HyperparamsOption,
    NumThreadsOption,
    StepsPerTaskOption,
    TasksOption,
)

if TYPE_CHECKING:
    from rich.console import Console

    from sb3_cpesfa.experiment.transfer import EvalWeights, TrainedModel, TransferResult

#: The table's heading of each measure (:data:`~sb3_cpesfa.experiment.transfer.MEASURES` has them in full).
COLUMNS = {
    "zero_shot": "zero-shot GPI",
    "switching_zero_shot": "zero-shot switching",
    "actor_zero_shot": "zero-shot actor",
    "jumpstart": "jumpstart",
    "auc": "AUC",
    "final": "final",
    "gpi_pd_zero_shot": "GPI-PD zero-shot",
    "gpi_pd_jumpstart": "GPI-PD jumpstart",
    "gpi_pd_auc": "GPI-PD AUC",
    "gpi_pd_final": "GPI-PD final",
}
#: The options that choose what is trained: a transfer from a finished run (``--from``) takes them from it.
TRAINING_OPTIONS = ("algo", "env", "tasks", "steps_per_task", "conf_file", "hyperparams")


def _refuse_training_options(ctx: typer.Context) -> None:
    """:raises ConfigError: for a training option given on the command line with ``--from``."""
    from sb3_cpesfa.experiment.errors import ConfigError

    given = [
        name
        for name in TRAINING_OPTIONS
        if (source := ctx.get_parameter_source(name)) is not None and source.name == "COMMANDLINE"
    ]
    if given:
        names = ", ".join(f"`{name}`" for name in given)
        raise ConfigError(
            f"`from_run` transfers from a trained run, which fixes what was trained: drop {names}."
        )


def _train(ctx: typer.Context, output: Path, command: list[str], progress: bool) -> TrainedModel:
    """Train the transfer's run in ``<output>/run`` (a checkpoint with the replay buffer at the end of
    each task, the last one kept); :return: its final model."""
    from sb3_cpesfa.experiment.build import prepare
    from sb3_cpesfa.experiment.options import TrainOptions
    from sb3_cpesfa.experiment.transfer import trained_model
    from sb3_cpesfa.experiment.transfer_report import RUN_FOLDER

    from .main import _run_training, _user_errors

    names = ("algo", "env", "tasks", "steps_per_task", "seed", "eval_episodes", "conf_file", "device")
    given = {name: ctx.params[name] for name in names if ctx.params[name] is not None}
    with _user_errors():
        experiment = prepare(
            TrainOptions(
                **given,
                hyperparams=ctx.params["hyperparams"] or [],
                num_threads=ctx.params["num_threads"],
                run_folder=output / RUN_FOLDER,
                keep_checkpoints=1,
                command=command,
            )
        )
    # A checkpoint (with the replay buffer) at each task end: the few-shot phase goes on from the last.
    experiment.options.save_freq = experiment.steps_per_task
    for note in experiment.notes:
        typer.echo(f"Note: {note}", err=True)
    result = _run_training(experiment, progress)
    if result.signal is not None and result.interrupted:
        typer.echo(f"Interrupted while training: {result.run_folder} is not complete.", err=True)
        raise typer.Exit(result.exit_status)
    typer.echo(f"Trained in {result.wall_time_s:.1f} s: {result.run_folder}", err=True)
    with _user_errors():
        return trained_model(result.run_folder)


def _print_result(result: TransferResult, console: Console) -> None:
    """The table of scores per weight, then the mean [CI] and the worst weight of each measure."""
    from rich.table import Table

    from sb3_cpesfa.experiment.scores import CONFIDENCE
    from sb3_cpesfa.experiment.transfer_report import summaries
    from sb3_cpesfa.tasks import format_task

    from .main import _fmt

    measures = result.measures()
    trained = result.trained
    args = trained.run_args
    table = Table(
        title=f"{trained.algo.name} on {trained.env.env_id}: trained on {len(args.task_weights)} tasks x "
        f"{args.steps_per_task} steps, scores on {len(result.rows)} weights"
    )
    columns = dict(COLUMNS)
    share = result.switching_share
    if share is not None and share < 1:
        columns["switching_zero_shot"] = f"zero-shot share {share:g}"
    for column in ("w", "from", "upper bound", *(columns[m] for m in measures)):
        table.add_column(column, justify="left" if column in ("w", "from") else "right")
    for row in result.rows:
        scores = row.scores()
        cells = [_fmt(scores.get(m), ".3f") for m in measures]
        table.add_row(format_task(row.w), row.source, _fmt(row.upper_bound), *cells)
    stats = summaries(result)
    mean_cells = []
    for m in measures:
        stat = stats[m].stat
        ci = "" if stat.ci is None else f" [{stat.ci[0]:.3f}, {stat.ci[1]:.3f}]"
        mean_cells.append("—" if stat.mean is None else f"{stat.mean:.3f}{ci}")
    table.add_section()
    table.add_row("mean [CI]", "", "", *mean_cells)
    table.add_row("worst", "", "", *(_fmt(stats[m].worst, ".3f") for m in measures))
    console.print(table)
    console.print(
        f"Score: mean return / the env's upper bound of w; mean [{CONFIDENCE:.0%} bootstrap CI] over the "
        "weights. Zero-shot: before any training on w; jumpstart, AUC, final: the first evaluation after "
        "the switch to w, the mean of the evaluations and the last one, while it trains on w.",
        highlight=False,
    )


def transfer(
    ctx: typer.Context,
    algo: Annotated[
        str,
        typer.Option(
            "--algo", help="An algorithm that acts by GPI: cpesfa_sac, cpesfa_discrete, sf_sac_gpi, sfdqn."
        ),
    ] = "cpesfa_sac",
    env: EnvOption = "reacher",
    tasks: TasksOption = None,
    steps_per_task: StepsPerTaskOption = None,
    from_run: Annotated[
        Path | None,
        typer.Option(
            "--from",
            help="Transfer from this finished run folder (or a model zip of one) instead of training.",
            metavar="RUN_DIR",
        ),
    ] = None,
    w: Annotated[
        list[str] | None,
        typer.Option(
            "--w", help="A weight to evaluate on, e.g. 0.5,0.5,0,0; repeat it for several.", metavar="W"
        ),
    ] = None,
    random_w: Annotated[
        int,
        typer.Option(
            "--random-w", help="Also evaluate on K weights drawn from the env's weight space.", metavar="K"
        ),
    ] = 0,
    w_seed: Annotated[
        int | None,
        typer.Option("--w-seed", help="Seed of the --random-w draws.", show_default="random, recorded"),
    ] = None,
    few_shot_steps: Annotated[
        int,
        typer.Option("--few-shot-steps", help="Then train N steps on each weight (0: zero-shot only)."),
    ] = 0,
    few_shot_eval_freq: Annotated[
        int | None,
        typer.Option("--few-shot-eval-freq", help="Evaluate every N few-shot steps.", show_default="a tenth"),
    ] = None,
    gpi_pd: Annotated[
        bool,
        typer.Option(
            "--gpi-pd",
            help="Train GPI-PD on the same tasks and steps and measure it beside, zero-shot and few-shot "
            "(needs the morl extra).",
        ),
    ] = False,
    switching: Annotated[
        bool,
        typer.Option(
            "--switching",
            help="Also act zero-shot by policy switching over the library (the action of the policy "
            "whose value of its own action is highest).",
        ),
    ] = False,
    switching_share: Annotated[
        float | None,
        typer.Option(
            "--switching-share",
            metavar="S",
            help="Act zero-shot between GPI and policy switching instead of --switching: each policy's "
            "action valued as S x its own policy's value + (1 - S) x the best policy's value "
            "(1: policy switching).",
        ),
    ] = None,
    seed: Annotated[
        int | None,
        typer.Option(
            "--seed", help="Seed of training and evaluation.", show_default="random; the run's with --from"
        ),
    ] = None,
    eval_episodes: EvalEpisodesOption = None,
    output: Annotated[
        Path, typer.Option("-o", "--output", help="New folder of transfer.json, transfer.png and the run.")
    ] = Path("transfer"),
    conf_file: ConfFileOption = None,
    hyperparams: HyperparamsOption = None,
    device: Annotated[
        str | None, typer.Option("--device", help="PyTorch device.", show_default="auto")
    ] = None,
    num_threads: NumThreadsOption = 1,
    progress: Annotated[bool, typer.Option("--progress/--no-progress", help="Live progress display.")] = True,
) -> None:
    """Transfer to weights never trained: zero-shot by GPI, then (--few-shot-steps) jumpstart, AUC, final.

    Trains on --tasks (or takes --from RUN_DIR), then evaluates on --w, --random-w K or, with neither,
    the env's table tasks not trained; writes transfer.json and transfer.png into --output.
    """
    import numpy as np

    from sb3_cpesfa.experiment.gpi_pd import check_gpi_pd_env, require_morl_baselines
    from sb3_cpesfa.experiment.transfer import (
        check_few_shot_steps,
        check_switching,
        check_transfer_algo,
        default_eval_episodes,
        evaluation_weights,
        few_shot_eval_freq_or_none,
        trained_model,
        trained_tasks,
    )
    from sb3_cpesfa.experiment.transfer_report import check_transfer_output

    from .main import _user_errors

    command = ["cpesfa", ctx.info_name or "transfer", *ctx.meta.get("cpesfa.argv", [])]
    with _user_errors():
        folder = check_transfer_output(output)
        trained = None
        if from_run is not None:
            _refuse_training_options(ctx)
            trained = trained_model(from_run)
            env_spec, trained_w = trained.env, np.array(trained.run_args.task_weights)
            check_switching(trained.acting, trained.algo.name, _switching(switching, switching_share))
        else:
            check_switching(check_transfer_algo(algo), algo, _switching(switching, switching_share))
            env_spec, trained_w = trained_tasks(env, tasks)
        weights = evaluation_weights(env_spec, trained_w, w, random_w, w_seed)
        few_shot_eval_freq_or_none(check_few_shot_steps(few_shot_steps), few_shot_eval_freq)
        episodes = eval_episodes if eval_episodes is not None else default_eval_episodes(env_spec.env_id)
        if gpi_pd:
            require_morl_baselines()
            check_gpi_pd_env(env_spec)
    if trained is None:
        trained = _train(ctx, folder, command, progress)
    _measure_and_write(ctx, trained, weights, episodes, folder, command)


def _switching(switching: bool, share: float | None) -> bool | float:
    """
    What ``measure_transfer``'s ``switching`` is for ``--switching`` and ``--switching-share``.

    :raises ConfigError: for a share of 0 (GPI, which the transfer measures anyway).
    """
    from sb3_cpesfa.experiment.errors import ConfigError

    if share == 0:
        raise ConfigError(
            "`--switching-share 0` is GPI, which transfer measures anyway: give a share above 0."
        )
    return switching if share is None else share


def _measure_and_write(
    ctx: typer.Context,
    trained: TrainedModel,
    weights: EvalWeights,
    episodes: int,
    folder: Path,
    command: list[str],
) -> None:
    """Measure the transfer, write its files and print its table."""
    import torch as th

    from sb3_cpesfa.common.safety import NonFiniteError
    from sb3_cpesfa.experiment.errors import EXIT_DIVERGED
    from sb3_cpesfa.experiment.transfer import measure_transfer
    from sb3_cpesfa.experiment.transfer_report import write_transfer

    from .main import _console, _user_errors

    err_console = _console(stderr=True)
    params = ctx.params
    if params["num_threads"] is not None:
        th.set_num_threads(params["num_threads"])
    seed = params["seed"] if params["seed"] is not None else (trained.run_args.seed or 0)
    try:
        with _user_errors():
            result = measure_transfer(
                trained,
                weights,
                episodes,
                seed,
                params["few_shot_steps"],
                params["few_shot_eval_freq"],
                params["gpi_pd"],
                params["device"] or "auto",
                report=lambda line: err_console.print(line, highlight=False),
                switching=_switching(params["switching"], params["switching_share"]),
            )
            files = write_transfer(result, folder, command)
    except NonFiniteError as err:
        typer.echo(f"Error: few-shot training diverged: {err}. Nothing was written.", err=True)
        raise typer.Exit(EXIT_DIVERGED) from None
    console = _console()
    _print_result(result, console)
    for path in files:
        console.print(f"Wrote: {path}", highlight=False, soft_wrap=True)
