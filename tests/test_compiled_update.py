"""compile_update: the compiled step computes the eager update up to float rounding; where it does not
apply.

Compiling takes tens of seconds, so one model of each kind is compiled once (module fixtures) and the
CLI test compiles one more.
"""

from __future__ import annotations

import io
import logging
import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import torch as th
from sb3_cpesfa_cli.main import app
from toy_envs import Corridor, LineEnv
from typer.testing import CliRunner

from sb3_cpesfa import SFDQN, CPeSFADiscreteSAC, CPeSFASAC
from sb3_cpesfa.common.buffers import PhiReplayBufferSamples
from sb3_cpesfa.common.gradient_step import GUARD_FILTER, CompileUpdateError, GradientStep, adam_step
from sb3_cpesfa.common.onednn import MIN_WIDTH, ONEDNN_AVAILABLE

SMALL = {"net_arch": {"pi": [16, 16], "qf": [32, 32]}, "repr_dim": 4, "encoder_arch": [8]}
SMALL_DISCRETE = {"net_arch": [32], "repr_dim": 4, "encoder_arch": [8]}
#: Compiled code sums in other orders and fuses elementwise operations: after ``STEPS`` updates the
#: parameters agree to about 1e-6 of the largest (measured); the bound leaves room for other CPUs.
STEPS, TOLERANCE = 10, 1e-4


def build(
    compile_update: bool, seed: int = 0, policy_kwargs: dict[str, Any] | None = None, **kwargs: Any
) -> CPeSFASAC:
    """A CPeSFA-SAC on the line env (networks: ``SMALL`` by default), its buffer filled by
    ``learning_starts`` random steps."""
    model = CPeSFASAC(
        "MlpPolicy", LineEnv(), policy_kwargs=SMALL if policy_kwargs is None else policy_kwargs,
        learning_starts=64, batch_size=32, seed=seed, compile_update=compile_update, **kwargs,
    )  # fmt: skip
    model.learn(64)  # no gradient step yet
    return model


def parameters(model: CPeSFASAC) -> th.Tensor:
    tensors = [*model.actor.parameters(), *model.critic.parameters(), model.log_ent_coef]
    return th.cat([t.detach().flatten() for t in tensors])


def relative_difference(a: th.Tensor, b: th.Tensor) -> float:
    return float((a - b).abs().max() / a.abs().max())


def steps_side_by_side(eager: CPeSFASAC, other: CPeSFASAC, steps: int) -> list[tuple[Any, Any]]:
    """``steps`` gradient steps of both on the same samples and random draws; their returns."""
    returns = []
    for _ in range(steps):
        data = eager.replay_buffer.sample(eager.batch_size)
        assert isinstance(data, PhiReplayBufferSamples)
        rng = th.get_rng_state()
        first = eager._train_step(data)
        th.set_rng_state(rng)
        returns.append((first, other._train_step(data)))
    return returns


def run_uncompiled(model: Any, monkeypatch: pytest.MonkeyPatch) -> GradientStep:
    """Run ``model``'s compiled path with its step function uncompiled in place of the program."""
    program = model._step
    monkeypatch.setattr(program, "_program", lambda key: program.function)  # not compiled
    return program


def rate_tensors(program: GradientStep) -> list[th.Tensor]:
    return [rate for _, rates in program._rates[1] for rate in rates]


@pytest.fixture(scope="module")
def pair() -> Iterator[tuple[CPeSFASAC, CPeSFASAC]]:
    """An eager and a compiled model from the same start, after ``STEPS`` side-by-side updates."""
    eager, compiled = build(False), build(True)
    assert th.equal(parameters(eager), parameters(compiled))
    returns = steps_side_by_side(eager, compiled, STEPS)
    compiled.side_by_side_returns = returns  # type: ignore[attr-defined]
    yield eager, compiled


def test_the_compiled_step_computes_the_eager_update_up_to_rounding(
    pair: tuple[CPeSFASAC, CPeSFASAC],
) -> None:
    eager, compiled = pair
    assert compiled._step._programs  # the program did run
    assert relative_difference(parameters(eager), parameters(compiled)) < TOLERANCE
    for first, second in compiled.side_by_side_returns:  # type: ignore[attr-defined]
        assert first == pytest.approx(second, rel=TOLERANCE, abs=TOLERANCE)
    for a, b in zip(eager.critic_target.parameters(), compiled.critic_target.parameters(), strict=True):
        assert relative_difference(a.detach(), b.detach()) < TOLERANCE  # polyak runs on both
    # the optimizers' state is Adam's own: an eager step continues from it
    for optimizer in (compiled.actor.optimizer, compiled.critic.optimizer, compiled.ent_coef_optimizer):
        assert all(float(state["step"]) == STEPS for state in optimizer.state.values())


def test_the_program_itself_computes_the_eager_update(monkeypatch: pytest.MonkeyPatch) -> None:
    """Run uncompiled, the program differs from the eager step only by Adam's foreach-vs-fused rounding."""
    eager, functional = build(False), build(True)
    run_uncompiled(functional, monkeypatch)
    steps_side_by_side(eager, functional, STEPS)
    assert relative_difference(parameters(eager), parameters(functional)) < 1e-6


def test_the_program_follows_a_new_learning_rate(monkeypatch: pytest.MonkeyPatch) -> None:
    """The program keeps its learning-rate tensors while the rates stay, and takes new ones when they
    change (as a schedule changes them)."""
    eager, functional = build(False), build(True)
    program = run_uncompiled(functional, monkeypatch)
    steps_side_by_side(eager, functional, 2)
    kept = rate_tensors(program)
    steps_side_by_side(eager, functional, 1)
    assert all(a is b for a, b in zip(rate_tensors(program), kept, strict=True))
    for model in (eager, functional):
        for optimizer in (model.actor.optimizer, model.critic.optimizer, model.ent_coef_optimizer):
            optimizer.param_groups[0]["lr"] = 0.5 * optimizer.param_groups[0]["lr"]
    steps_side_by_side(eager, functional, STEPS)
    assert [float(rate) for rate in rate_tensors(program)] == pytest.approx([1.5e-4] * 3)  # 3e-4, halved
    assert relative_difference(parameters(eager), parameters(functional)) < 1e-6


@pytest.mark.skipif(not ONEDNN_AVAILABLE, reason="this PyTorch build has no oneDNN")
def test_with_onednn_products_the_program_computes_their_eager_update() -> None:
    """The ψ heads' hidden products through oneDNN inside the program, as in the eager step."""
    wide = {**SMALL, "net_arch": {"pi": [16, 16], "qf": [MIN_WIDTH, MIN_WIDTH]}, "onednn_products": True}
    eager, compiled = build(False, policy_kwargs=wide), build(True, policy_kwargs=wide)
    steps_side_by_side(eager, compiled, 1)  # eager in both: Adam creates its state
    with th.profiler.profile() as profile:
        steps_side_by_side(eager, compiled, STEPS)
    assert compiled._step._programs
    # the eager step calls oneDNN directly, the program through this operator
    assert any(event.name == "sb3_cpesfa::onednn_linear" for event in profile.events())
    assert relative_difference(parameters(eager), parameters(compiled)) < TOLERANCE


def test_the_programs_adam_steps_as_the_eager_adam() -> None:
    """Adam's first steps compiled (capturable) against the eager fused Adam: the bias corrections
    ``1 - β**t`` computed in float32 made each update differ by 1e-5 of its size (measured; then a
    fresh model's run parted from the eager one by 7e-3 after 100 updates), in float64 by 7e-7."""
    gen = th.Generator().manual_seed(0)
    eager_param, program_param = th.zeros(64, 64), th.zeros(64, 64)  # exact differences of updates
    grads = [th.randn(64, 64, generator=gen) * 1e-2 for _ in range(5)]
    eager = th.optim.Adam([eager_param], lr=1e-3, fused=True)
    optimizer = th.optim.Adam([program_param], lr=1e-3, fused=True)
    for param, adam in ((eager_param, eager), (program_param, optimizer)):
        param.grad = grads[0]
        adam.step()  # Adam creates its state, as the eager first step of a model does

    def step(lr: th.Tensor, grad: th.Tensor) -> None:
        adam_step(optimizer, 0, lr, [program_param], [grad])

    program = th.compile(step, fullgraph=True)
    for grad in grads[1:]:
        eager_before, program_before = eager_param.clone(), program_param.clone()
        eager_param.grad = grad
        eager.step()
        with th.no_grad():
            program(th.tensor(1e-3), grad)
        update = eager_param - eager_before
        assert relative_difference(update, program_param - program_before) < 3e-6
    assert float(optimizer.state[program_param]["step"]) == len(grads)


def test_every_model_compiles_a_program_of_its_own() -> None:
    """torch.compile limits recompilations per code object (8 by default, 1 here): a program shared by
    all models would refuse the second model's."""
    with th._dynamo.config.patch(recompile_limit=1):
        for seed in (1, 2):
            model = build(True, seed=seed)
            for _ in range(3):  # eager (Adam's state), then the program
                data = model.replay_buffer.sample(model.batch_size)
                model._train_step(data)
            assert model._step._programs


def grow_library(models: tuple[CPeSFASAC, ...], batch: int) -> None:
    """Three library policies of three tasks (an update apart, so that their actors differ), then a
    fourth task, fitting ``batch`` library policies in every gradient step."""
    for k, task in enumerate(([1.0, 0.0], [0.0, 1.0], [0.5, -0.5])):
        for model in models:
            model.set_task(task)
        steps_side_by_side(*models, 1)
        for model in models:
            assert model.snapshot_policy(), k
            model.library_batch = batch
            model.library_train_freq = 1
    for model in models:
        model.set_task([1.0, 1.0])
    assert all(model.library_training and len(model.library) for model in models)


def test_the_program_itself_fits_library_policies_as_the_eager_step(monkeypatch: pytest.MonkeyPatch) -> None:
    """Two of three library policies per step (drawn at random, as the eager step draws them)."""
    eager, functional = build(False), build(True)
    run_uncompiled(functional, monkeypatch)
    grow_library((eager, functional), batch=2)
    steps_side_by_side(eager, functional, STEPS)
    assert relative_difference(parameters(eager), parameters(functional)) < 1e-6


def test_the_compiled_step_fits_library_policies(pair: tuple[CPeSFASAC, CPeSFASAC]) -> None:
    eager, compiled = pair
    grow_library(pair, batch=2)
    calls: list[int] = []
    original = GradientStep._program

    def counted(self: GradientStep, n_library: int) -> Any:
        calls.append(n_library)
        return original(self, n_library)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(GradientStep, "_program", counted)
        steps_side_by_side(eager, compiled, STEPS)
    assert calls == [2] * STEPS  # every step the program of two library policies
    assert relative_difference(parameters(eager), parameters(compiled)) < TOLERANCE


def build_discrete(compile_update: bool) -> CPeSFADiscreteSAC:
    """A CPeSFA-Discrete on the corridor, its buffer filled by ``learning_starts`` random steps."""
    model = CPeSFADiscreteSAC(
        "MlpPolicy", Corridor(), policy_kwargs=SMALL_DISCRETE, learning_starts=64, batch_size=32, seed=0,
        compile_update=compile_update,
    )  # fmt: skip
    model.learn(64)
    return model


def test_the_discrete_program_itself_computes_the_eager_update(monkeypatch: pytest.MonkeyPatch) -> None:
    """CPeSFA-Discrete's program run uncompiled, without and then with library policies."""
    eager, functional = build_discrete(False), build_discrete(True)
    run_uncompiled(functional, monkeypatch)
    steps_side_by_side(eager, functional, STEPS)
    assert relative_difference(parameters(eager), parameters(functional)) < 1e-6
    grow_library((eager, functional), batch=2)
    steps_side_by_side(eager, functional, STEPS)
    assert relative_difference(parameters(eager), parameters(functional)) < 1e-6


def test_the_compiled_discrete_step_computes_the_eager_update() -> None:
    eager, compiled = build_discrete(False), build_discrete(True)
    compiled.compile_update = False  # the library grows eagerly: one program to compile below
    grow_library((eager, compiled), batch=2)
    compiled.compile_update = True
    steps_side_by_side(eager, compiled, STEPS)
    assert compiled._step._programs
    assert list(compiled._step._programs) == [2]
    assert relative_difference(parameters(eager), parameters(compiled)) < TOLERANCE


def build_sfdqn(compile_update: bool) -> SFDQN:
    """An SF-DQN on the corridor, its buffer filled by ``learning_starts`` random steps; its gradient
    clipped at 0.01, so that the clipping acts in every step."""
    model = SFDQN(
        "MlpPolicy", Corridor(), policy_kwargs={"net_arch": [32, 32]}, learning_starts=64, batch_size=32,
        seed=0, max_grad_norm=0.01, compile_update=compile_update,
    )  # fmt: skip
    model.learn(64)
    return model


def sfdqn_steps(eager: SFDQN, other: SFDQN, tasks: list[list[float]]) -> None:
    """``STEPS`` gradient steps of both on the same samples in each task (a new head each)."""
    for task in tasks:
        for model in (eager, other):
            model.set_task(task)
        for _ in range(STEPS):
            data = eager.replay_buffer.sample(eager.batch_size)
            assert isinstance(data, PhiReplayBufferSamples)
            eager._train_step(data)
            other._train_step(data)


def q_parameters(model: SFDQN) -> th.Tensor:
    return th.cat([p.detach().flatten() for p in model.q_net.parameters()])


def test_the_sfdqn_program_itself_computes_the_eager_update(monkeypatch: pytest.MonkeyPatch) -> None:
    """SF-DQN's program run uncompiled over three tasks (three heads), its gradient clipped."""
    eager, functional = build_sfdqn(False), build_sfdqn(True)
    run_uncompiled(functional, monkeypatch)
    sfdqn_steps(eager, functional, [[-1.0, 1.0], [0.0, 1.0], [1.0, -1.0]])
    assert functional.n_heads == 3
    assert relative_difference(q_parameters(eager), q_parameters(functional)) < 1e-6


def test_the_compiled_sfdqn_step_computes_the_eager_update() -> None:
    eager, compiled = build_sfdqn(False), build_sfdqn(True)
    sfdqn_steps(eager, compiled, [[-1.0, 1.0], [0.0, 1.0]])
    assert compiled._step._programs
    assert list(compiled._step._programs) == [0, 1]  # one program per head
    assert relative_difference(q_parameters(eager), q_parameters(compiled)) < TOLERANCE
    buffer = io.BytesIO()
    compiled.save(buffer)
    buffer.seek(0)
    loaded = SFDQN.load(buffer)
    assert loaded.compile_update is True and loaded._step._programs == {}


def test_what_the_sfdqn_program_cannot_compute_is_refused() -> None:
    with pytest.raises(ValueError, match=r"compile_update cannot be used here: .*an optimizer is SGD"):
        SFDQN("MlpPolicy", Corridor(), compile_update=True, policy_kwargs={"optimizer_class": th.optim.SGD})
    with pytest.raises(ValueError, match=r"compile_update must be True, False or .auto."):
        SFDQN("MlpPolicy", Corridor(), compile_update="on")


def test_compile_update_survives_save_and_load(pair: tuple[CPeSFASAC, CPeSFASAC]) -> None:
    _, compiled = pair
    buffer = io.BytesIO()
    compiled.save(buffer)
    buffer.seek(0)
    loaded = CPeSFASAC.load(buffer)
    assert loaded.compile_update is True
    assert loaded._step._programs == {}  # built again at its first step


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"compile_update": "yes"}, "compile_update must be True, False or .auto."),
        ({"compile_update": True, "use_sde": True}, "gSDE"),
        ({"compile_update": True, "actor_chi_grad": True}, "actor_chi_grad"),
        (
            {"compile_update": True, "policy_kwargs": {"optimizer_class": th.optim.SGD}},
            "an optimizer is SGD",
        ),
        (
            {"compile_update": True, "policy_kwargs": {"optimizer_kwargs": {"amsgrad": True}}},
            "without amsgrad",
        ),
    ],
)
def test_what_the_program_cannot_compute_is_refused(kwargs: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        CPeSFASAC("MlpPolicy", LineEnv(), **kwargs)


def test_what_the_discrete_program_cannot_compute_is_refused() -> None:
    with pytest.raises(ValueError, match="compile_update cannot be used here: actor_chi_grad"):
        CPeSFADiscreteSAC("MlpPolicy", Corridor(), compile_update=True, actor_chi_grad=True)
    with pytest.raises(ValueError, match=r"compile_update must be True, False or .auto."):
        CPeSFADiscreteSAC("MlpPolicy", Corridor(), compile_update=1)


def test_a_pytorch_without_the_guard_filter_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delattr(th.compiler, GUARD_FILTER)
    with pytest.raises(ValueError, match=f"has no torch.compiler.{GUARD_FILTER}.*newer PyTorch"):
        CPeSFASAC("MlpPolicy", LineEnv(), compile_update=True)


def test_the_cli_trains_with_compile_update_and_refuses_a_bad_value(tmp_path: Path) -> None:
    """SF-SAC (no policy representation: the program's other path) through ``cpesfa train``; its
    progress display (plain lines: no terminal here) says when the program compiles."""
    runner = CliRunner()
    common = [
        "train", "--algo", "sf_sac", "--env", "reacher", "--tasks", "1", "--steps-per-task", "120",
        "--eval-episodes", "1", "-f", os.fspath(tmp_path),
    ]  # fmt: skip
    small = "policy_kwargs:{net_arch:{pi:[16,16],qf:[32,32]}}"
    bad = runner.invoke(app, [*common, "-params", "compile_update:maybe"])
    assert bad.exit_code == 2 and "compile_update" in bad.output
    result = runner.invoke(
        app, [*common, "-params", "compile_update:true", "learning_starts:100", "batch_size:16", small]
    )
    assert result.exit_code == 0, result.output
    compiling = "compile_update: compiling CPeSFASAC's gradient step without library policies"
    assert result.stderr.count(compiling) == 1, result.stderr
    assert re.search(r"compile_update: compiled CPeSFASAC's gradient step .* in \d+ s", result.stderr)
    assert not logging.getLogger("sb3_cpesfa").handlers  # the display's handler is gone after training
    (run,) = (tmp_path / "sf_sac").iterdir()
    model = CPeSFASAC.load(run / "cpesfa-Reacher-v0.zip")
    assert model.compile_update is True and model.num_timesteps == 120


def test_the_cli_trains_on_eagerly_after_a_compile_failure_with_one_warning(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    def no_compiler(function: Any, **kwargs: Any) -> Any:
        def fails(*args: Any) -> Any:
            raise th._dynamo.exc.TorchDynamoException("InvalidCxxCompiler: No working C++ compiler found")

        return fails

    monkeypatch.setattr(th, "compile", no_compiler)
    result = CliRunner().invoke(
        app,
        [
            "train", "--algo", "sf_sac", "--env", "reacher", "--tasks", "1", "--steps-per-task", "60",
            "--eval-episodes", "1", "--no-progress", "-f", os.fspath(tmp_path), "-params",
            "compile_update:true", "learning_starts:20", "batch_size:16",
            "policy_kwargs:{net_arch:{pi:[16,16],qf:[32,32]}}",
        ],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "Traceback" not in result.output
    # pytest's log capture takes the line that the CLI's display or logging's last resort prints
    (warning,) = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert "could not build the gradient step" in warning and "goes on with the eager step" in warning
    (run,) = (tmp_path / "sf_sac").iterdir()
    assert CPeSFASAC.load(run / "cpesfa-Reacher-v0.zip").num_timesteps == 60


def test_a_program_that_cannot_be_compiled_warns_once_and_steps_eagerly(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    model, eager = build(True), build(False)
    calls: list[int] = []

    def fails(*args: Any) -> Any:
        calls.append(1)
        raise th._dynamo.exc.TorchDynamoException("InvalidCxxCompiler: No working C++ compiler found")

    monkeypatch.setattr(model._step, "_program", lambda key: fails)
    data = model.replay_buffer.sample(model.batch_size)
    with caplog.at_level(logging.WARNING, logger="sb3_cpesfa"):
        for _ in range(3):  # the first step is eager (Adam creates its state), then compiling fails once
            th.manual_seed(0)
            losses = model._train_step(data)
            th.manual_seed(0)
            assert losses == eager._train_step(data)  # the eager update, step by step
    assert calls == [1]
    (record,) = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert re.search(r"could not build .*No working C\+\+.*goes on with the eager step", record.getMessage())
    assert model._step.failed is not None and "No working C++" in model._step.failed
    assert isinstance(CompileUpdateError("x"), RuntimeError)
