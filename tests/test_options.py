"""``TrainOptions`` is the one definition of the train options: the CLI's ``train`` and ``benchmark``
options, ``args.yml``, resuming and the benchmark's jobs all agree with its fields."""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml
from sb3_cpesfa_cli import main as cli

from sb3_cpesfa.experiment.benchmark import SHARED_OPTIONS, BenchmarkOptions, plan_benchmark
from sb3_cpesfa.experiment.errors import ConfigError
from sb3_cpesfa.experiment.job import TrainJob
from sb3_cpesfa.experiment.options import (
    NOT_RECORDED,
    RECORD_KEYS,
    RESUME_OPTIONS,
    TrainOptions,
    check_device,
    option_names,
    plain_options,
    record_options,
)
from sb3_cpesfa.experiment.run import prepare, resolved_options, resume_options, run_experiment

ENV = "cpesfa-Reacher-v0"
#: ``train``'s parameters that are not train options: the context, and how this process runs it.
CLI_ONLY = ("ctx", "resume", "progress")


def _default(dataclass_field: dataclasses.Field[Any]) -> Any:
    if dataclass_field.default_factory is not dataclasses.MISSING:
        return dataclass_field.default_factory()
    return None if dataclass_field.default is dataclasses.MISSING else dataclass_field.default


def _cli_defaults(command: Callable[..., Any], skip: tuple[str, ...]) -> dict[str, Any]:
    """A command's parameters and defaults; a repeatable option's ``None`` is an empty default."""
    params = inspect.signature(command).parameters.values()
    return {
        p.name: None if p.default is inspect.Parameter.empty else p.default
        for p in params
        if p.name not in skip
    }


def _same(cli_default: Any, field_default: Any) -> bool:
    if cli_default is None and field_default in ((), []):
        return True
    return bool(cli_default == field_default)


def test_train_has_one_option_per_field_in_order_with_its_default() -> None:
    fields = [f for f in dataclasses.fields(TrainOptions) if f.name != "command"]
    cli_defaults = _cli_defaults(cli.train, CLI_ONLY)
    assert list(cli_defaults) == [f.name for f in fields]
    for f in fields:
        assert _same(cli_defaults[f.name], _default(f)), (f.name, cli_defaults[f.name], _default(f))


def test_benchmark_has_one_option_per_field_with_its_default() -> None:
    fields = {f.name: f for f in dataclasses.fields(BenchmarkOptions)}
    cli_defaults = _cli_defaults(cli.benchmark, ("ctx", "dry_run"))  # dry_run: an action, not an input
    assert set(cli_defaults) == set(fields)
    for name, f in fields.items():
        if name != "algos":  # a comma-separated string on the command line
            assert _same(cli_defaults[name], _default(f)), name
    train_fields = {f.name: f for f in dataclasses.fields(TrainOptions)}
    assert set(SHARED_OPTIONS) == set(fields) - {"algos", "seeds", "jobs", "ray_address"}
    for name in SHARED_OPTIONS:
        if fields[name].default is not dataclasses.MISSING:  # env is required
            assert _default(fields[name]) == _default(train_fields[name]), name


def test_the_resume_options_are_train_options() -> None:
    assert set(RESUME_OPTIONS) <= set(option_names())
    assert set(NOT_RECORDED) <= set(option_names()) and set(RECORD_KEYS) <= set(option_names())


def test_args_yml_records_every_option_and_resume_reads_them_back(tmp_path: Path) -> None:
    """Every field but NOT_RECORDED is in args.yml, with the resolved value; a resume gets them back."""
    options = TrainOptions(
        algo="sac-relabel",  # the registry name is recorded: sac_relabel
        env="reacher",
        w=["1,0,0,0", "0,1,0,0"],
        n_timesteps=40,  # recorded as steps_per_task
        seed=3,
        log_folder=tmp_path / "logs",
        run_folder=tmp_path / "run",
        eval_freq=10,
        eval_episodes=1,
        hyperparams=["buffer_size:100", "learning_starts:10", "batch_size:8", "policy_kwargs:{net_arch:[8]}"],
        device="cpu",
        save_freq=20,
        keep_checkpoints=3,
        n_envs=1,
        verbose=0,
        num_threads=1,
        command=["cpesfa", "train", "and so on"],
    )
    exp = prepare(options)
    resolved = resolved_options(exp)
    assert resolved.algo == "sac_relabel" and resolved.steps_per_task == 20 and resolved.n_timesteps is None
    result = run_experiment(options, progress=False)
    args = yaml.safe_load((result.run_folder / ENV / "args.yml").read_text())
    record = record_options(resolved)
    assert {key: args[key] for key in record} == record
    assert {RECORD_KEYS.get(n, n) for n in option_names() if n not in NOT_RECORDED} == set(record)
    assert args["env"] == "cpesfa/Reacher-v0" and args["tasks"] == [None, None] and args["n_timesteps"] == 40
    back = resume_options(result.run_folder, ["cpesfa", "train", "--resume"], {"device": "cpu"})
    assert plain_options(back) == {**plain_options(resolved), "command": ["cpesfa", "train", "--resume"]}
    with pytest.raises(ValueError, match=r"takes seed from its args\.yml"):
        resume_options(result.run_folder, changes={"seed": 1})


def test_train_is_the_deprecated_name_of_run_experiment(tmp_path: Path) -> None:
    """``train``, from the package or its ``run`` module, warns and then runs as ``run_experiment``."""
    import importlib

    import sb3_cpesfa.experiment as experiment

    run_module = importlib.import_module("sb3_cpesfa.experiment.run")  # (the package's `run` is a function)
    assert experiment.train is run_module.train and experiment.run_experiment is run_experiment
    options = TrainOptions(tasks="1", keep_checkpoints=0, log_folder=tmp_path / "logs")
    with pytest.warns(DeprecationWarning, match=r"call sb3_cpesfa\.experiment\.run_experiment") as caught:
        with pytest.raises(ConfigError, match="`keep_checkpoints` must be an integer >= 1"):
            experiment.train(options, progress=False)
    assert [w.filename for w in caught if "run_experiment" in str(w.message)] == [__file__]
    with pytest.raises(ConfigError, match="`keep_checkpoints` must be an integer >= 1"):
        run_experiment(options, progress=False)
    assert not (tmp_path / "logs").exists()


def test_a_train_job_travels_as_json_with_every_field() -> None:
    options = TrainOptions(
        algo="sac",
        env="point-maze",
        tasks="1-2",
        w=["1,0"],
        steps_per_task=7,
        n_timesteps=14,
        seed=5,
        log_folder=Path("l"),
        run_folder=Path("r"),
        eval_freq=1,
        eval_episodes=2,
        eval_gpi=True,
        conf_file=Path("c.yml"),
        hyperparams=["gamma:0.5"],
        tensorboard_log="tb",
        device="cpu",
        save_freq=3,
        keep_checkpoints=4,
        n_envs=1,
        verbose=1,
        num_threads=2,
    )
    assert {n for n in option_names() if getattr(options, n) == _default(_field(n))} == {"command"}
    for job in (TrainJob(options), TrainJob(options, resume=Path("run"))):
        back = TrainJob.from_json(job.to_json())
        assert back.resume == job.resume
        assert plain_options(back.options) == {**plain_options(options), "command": []}


def _field(name: str) -> dataclasses.Field[Any]:
    return next(f for f in dataclasses.fields(TrainOptions) if f.name == name)


def test_benchmark_jobs_are_train_options(tmp_path: Path) -> None:
    plan = plan_benchmark(
        BenchmarkOptions(
            env="reacher",
            algos=["sac"],
            seeds=2,
            tasks="1-2",
            steps_per_task=60,
            eval_episodes=1,
            log_folder=tmp_path,
            hyperparams=["buffer_size:100"],
            num_threads=1,
        )
    )
    for seed, job in enumerate(plan.jobs):
        options = job.train.options
        assert job.train.resume is None
        assert (options.algo, options.seed, options.run_folder) == ("sac", seed, job.run_folder)
        assert (options.steps_per_task, options.eval_freq, options.eval_episodes) == (60, 6, 1)
        assert (options.save_freq, options.keep_checkpoints) == (60, 1)  # a checkpoint at every task end
        assert list(options.hyperparams) == ["buffer_size:100"] and options.tasks == "1-2"


def test_a_device_that_is_not_there_is_an_error_before_anything_is_built(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """``cuda`` on a machine without CUDA is refused (SB3 would run on the CPU while args.yml says cuda),
    by train and eval alike; ``auto`` and ``cpu`` always pass; a missing CUDA index is named."""
    import torch as th

    from sb3_cpesfa.experiment.evaluate import evaluate_model

    check_device("auto")
    check_device("cpu")
    with pytest.raises(ConfigError, match=r"Bad `device` 'gpu0'"):
        check_device("gpu0")
    monkeypatch.setattr(th.cuda, "is_available", lambda: False)
    with pytest.raises(
        ConfigError, match=r"`device` 'cuda': CUDA is not available here.*Give 'cpu' or 'auto'"
    ):
        check_device("cuda")
    logs = tmp_path / "logs"
    with pytest.raises(ConfigError, match="CUDA is not available"):
        prepare(TrainOptions(env="reacher", tasks="1", steps_per_task=10, log_folder=logs, device="cuda:0"))
    assert not logs.exists()
    as_param = TrainOptions(
        env="reacher", tasks="1", steps_per_task=10, log_folder=logs, hyperparams=["device:cuda"]
    )
    with pytest.raises(ConfigError, match="hyperparameter device 'cuda': CUDA is not available"):
        prepare(as_param)  # else the run trains on the CPU while its config.yml says cuda
    assert not logs.exists()
    with pytest.raises(ConfigError, match="CUDA is not available"):
        evaluate_model(tmp_path / "missing.zip", env="reacher", device="cuda")
    monkeypatch.setattr(th.cuda, "is_available", lambda: True)
    monkeypatch.setattr(th.cuda, "device_count", lambda: 1)
    check_device("cuda:0")
    with pytest.raises(ConfigError, match=r"has 1 CUDA device\(s\) \(cuda:0 to cuda:0\)"):
        check_device("cuda:2")


def test_hyperparams_given_as_one_string_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"a list of key:value strings, got one string 'gamma:0\.9'"):
        prepare(TrainOptions(env="reacher", hyperparams="gamma:0.9", log_folder=tmp_path))  # type: ignore[arg-type]
