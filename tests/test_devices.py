"""No CPU-only assumption: every tensor the package makes while training and acting is on the model's device.

The suite runs without a GPU, so a CUDA model is stood in for: the model lives on the CPU, and every
tensor that the package's own code creates at run time without naming a device is created on PyTorch's
``meta`` device instead of the default (:class:`UnnamedOnMeta`). A tensor that would land on the CPU
beside a CUDA model lands on ``meta`` beside a CPU model here, and the first operation that mixes it
with the model's tensors raises, as it would on CUDA ("not on the expected device"). Tensors made while
a module is constructed are left alone: SB3 moves the policy to its device after building it, and the
package moves every module it builds later.

What this cannot see: a ``.numpy()`` on a model tensor (a CPU tensor here) — the source is checked for
those instead (:func:`test_every_numpy_call_of_the_package_is_on_a_cpu_copy`); and CUDA's own
behaviour (kernels, streams, memory), which only a GPU run measures.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np
import pytest
import torch as th
from sb3_cpesfa_cli.main import app
from torch import nn
from torch.overrides import TorchFunctionMode
from torch.utils._device import _device_constructors
from toy_envs import Corridor, LineEnv
from typer.testing import CliRunner

import sb3_cpesfa
from sb3_cpesfa import SFDQN, SFGPISAC, CPeSFADiscreteSAC, CPeSFASAC, PeSFA, SACRelabel, apply_task
from sb3_cpesfa.common.gradient_step import GradientStep
from sb3_cpesfa.experiment.evaluate import gpi_value_estimate, value_estimate

PACKAGE = Path(sb3_cpesfa.__file__).parent
SOURCES = [PACKAGE, PACKAGE.parent / "sb3_cpesfa_cli"]
TASKS = ([1.0, 0.0], [0.0, 1.0], [0.5, 0.5])
SMALL = {"net_arch": {"pi": [16, 16], "qf": [32, 32]}, "repr_dim": 4, "encoder_arch": [8]}
SMALL_DISCRETE = {"net_arch": [32], "repr_dim": 4, "encoder_arch": [8]}


def _in_package(frame: FrameType) -> bool:
    return Path(frame.f_code.co_filename).is_relative_to(PACKAGE)


def _constructing_a_module(frame: FrameType | None) -> bool:
    """Whether the call comes (at any depth) from an ``nn.Module``'s ``__init__``."""
    while frame is not None:
        if frame.f_code.co_name == "__init__" and isinstance(frame.f_locals.get("self"), nn.Module):
            return True
        frame = frame.f_back
    return False


class UnnamedOnMeta(TorchFunctionMode):
    """
    Create every tensor that the package's code makes without a ``device`` on ``meta`` (see the
    module docstring); :attr:`seen` counts them by ``file:line``.
    """

    def __init__(self) -> None:
        super().__init__()
        self.seen: dict[str, int] = {}
        self._constructors = _device_constructors()

    def __torch_function__(
        self, func: Callable[..., Any], types: Any, args: tuple[Any, ...] = (), kwargs: dict | None = None
    ) -> Any:
        kwargs = dict(kwargs or {})
        if func in self._constructors and kwargs.get("device") is None:
            caller = sys._getframe(1)
            if _in_package(caller) and not _constructing_a_module(caller):
                where = f"{Path(caller.f_code.co_filename).relative_to(PACKAGE)}:{caller.f_lineno}"
                self.seen[where] = self.seen.get(where, 0) + 1
                kwargs["device"] = "meta"
        return func(*args, **kwargs)


@pytest.fixture
def unnamed_on_meta() -> Iterator[UnnamedOnMeta]:
    with UnnamedOnMeta() as mode:
        yield mode


def test_the_stand_in_catches_a_tensor_made_without_the_models_device(unnamed_on_meta: UnnamedOnMeta) -> None:
    """The stand-in itself: a tensor made in the package without a device fails beside a model's
    tensor, as a CPU tensor fails beside a CUDA one; one made in the model's device does not."""
    from sb3_cpesfa.common import sf_losses

    weights = th.ones(3)  # made here, outside the package: the default device
    namespace: dict[str, Any] = {"th": th}
    code = compile("def unnamed(x):\n    return x + th.zeros(3)\n", sf_losses.__file__, "exec")
    exec(code, namespace)  # a function whose code is the package's
    with pytest.raises(RuntimeError, match="device"):
        namespace["unnamed"](weights)
    assert list(unnamed_on_meta.seen) == [f"{Path(sf_losses.__file__).relative_to(PACKAGE)}:2"]
    code = compile("def named(x):\n    return x + th.zeros(3, device=x.device)\n", sf_losses.__file__, "exec")
    exec(code, namespace)
    assert th.equal(namespace["named"](weights), weights)


def train_through_tasks(model: Any, steps: int = 60) -> None:
    """``steps`` env steps under each of :data:`TASKS`, taking a library snapshot after each."""
    for w in TASKS:
        apply_task(model, w)
        model.learn(steps, reset_num_timesteps=False)
        if callable(getattr(model, "snapshot_policy", None)):
            model.snapshot_policy()


def act_and_value(model: Any, env: Any) -> None:
    """What evaluation does: act (by GPI where the model can), and the models' value estimates."""
    obs = env.reset(seed=0)[0]
    action, _ = model.predict(obs, deterministic=True)
    action, _ = model.predict(obs, deterministic=False)
    value_estimate(model, obs, action, np.array(TASKS[-1]))
    if getattr(model, "keeps_library", False):
        action, _ = model.gpi_predict(obs, deterministic=True)
        gpi_value_estimate(model, obs, action, np.array(TASKS[-1]))


#: Each algorithm (and the options that take other code paths): its class, env and arguments.
MODELS: dict[str, tuple[type[Any], Callable[[], Any], dict[str, Any]]] = {
    "cpesfa_sac": (CPeSFASAC, LineEnv, {"policy_kwargs": SMALL}),
    "cpesfa_sac_3_step_scalar": (
        CPeSFASAC,
        LineEnv,
        {"policy_kwargs": SMALL, "n_steps": 3, "sf_loss": "scalar"},
    ),
    "sf_sac": (CPeSFASAC, LineEnv, {"policy_kwargs": {**SMALL, "repr_dim": 0}}),
    "sf_sac_gpi": (SFGPISAC, LineEnv, {"policy_kwargs": {"net_arch": [16], "repr_dim": 0}}),
    "sac_relabel": (SACRelabel, LineEnv, {"policy_kwargs": {"net_arch": [16]}}),
    "cpesfa_discrete": (CPeSFADiscreteSAC, Corridor, {"policy_kwargs": SMALL_DISCRETE}),
    "sfdqn": (SFDQN, Corridor, {"policy_kwargs": {"net_arch": [32]}}),
    "pesfa": (PeSFA, Corridor, {}),
}


#: The algorithms with ``compile_update``: class, env and arguments.
PROGRAM_CASES = [
    (CPeSFASAC, LineEnv, {"policy_kwargs": SMALL}),
    (CPeSFASAC, LineEnv, {"policy_kwargs": SMALL, "ent_coef": 0.1}),
    (CPeSFADiscreteSAC, Corridor, {"policy_kwargs": SMALL_DISCRETE}),
    (SFDQN, Corridor, {"policy_kwargs": {"net_arch": [32]}}),
]
PROGRAM_IDS = ["cpesfa_sac", "cpesfa_sac_fixed_alpha", "cpesfa_discrete", "sfdqn"]

#: The tests marked with it run where PyTorch sees a CUDA device (on a GPU machine: ``pytest
#: tests/test_devices.py``), and are skipped elsewhere.
ON_CUDA = pytest.mark.skipif(not th.cuda.is_available(), reason="no CUDA device: run on a GPU machine")
DEVICES = ["cpu", pytest.param("cuda", marks=ON_CUDA)]


def model_tensors(model: Any) -> list[th.Tensor]:
    """Every parameter and buffer of the model's policy, and the entropy coefficient where there is one."""
    tensors = [*model.policy.parameters(), *model.policy.buffers()]
    return [
        *tensors,
        *([model.log_ent_coef] if isinstance(getattr(model, "log_ent_coef", None), th.Tensor) else []),
    ]


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("name", list(MODELS))
def test_training_and_acting_make_no_tensor_off_the_models_device(
    name: str, device: str, unnamed_on_meta: UnnamedOnMeta, tmp_path: Path
) -> None:
    """On ``cuda``, also a real run there: the model stays on the GPU, and a model trained on a GPU
    loads on the CPU."""
    cls, make_env, kwargs = MODELS[name]
    env = make_env()
    model = cls("MlpPolicy", env, learning_starts=32, batch_size=16, seed=0, device=device, **kwargs)
    train_through_tasks(model)
    act_and_value(model, env)
    assert {t.device.type for t in model_tensors(model)} == {th.device(device).type}
    model.save(tmp_path / "model.zip")
    loaded = cls.load(tmp_path / "model.zip", env=env, device="cpu")
    assert {t.device.type for t in model_tensors(loaded)} == {"cpu"}
    loaded.learn(40, reset_num_timesteps=False)  # training goes on after a load
    act_and_value(loaded, env)
    assert not unnamed_on_meta.seen, unnamed_on_meta.seen  # only ever reached when nothing raised


@pytest.mark.parametrize(("cls", "env", "kwargs"), PROGRAM_CASES, ids=PROGRAM_IDS)
def test_the_compile_update_programs_make_no_tensor_off_the_models_device(
    cls: Any,
    env: Callable[[], Any],
    kwargs: dict[str, Any],
    unnamed_on_meta: UnnamedOnMeta,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The programs' arithmetic, run as plain PyTorch (uncompiled), through tasks and library policies."""
    keys: list[Any] = []

    def uncompiled(self: GradientStep, key: Any) -> Callable[..., Any]:
        keys.append(key)
        return self.function

    monkeypatch.setattr(GradientStep, "_program", uncompiled)
    model = cls("MlpPolicy", env(), learning_starts=32, batch_size=16, seed=0, compile_update=True, **kwargs)
    if not isinstance(model, SFDQN):
        model.library_batch = 2
    train_through_tasks(model)
    assert len(set(keys)) == 3, keys  # three programs ran: three heads, or 0, 1 and 2 library policies
    assert not unnamed_on_meta.seen, unnamed_on_meta.seen


def gradient_steps_side_by_side(eager: Any, other: Any, steps: int) -> None:
    """``steps`` gradient steps of both models on the same samples and the same random draws (on the
    CPU and on CUDA)."""
    cuda = [eager.device.index or 0] if eager.device.type == "cuda" else []
    for _ in range(steps):
        data = eager.replay_buffer.sample(eager.batch_size)
        with th.random.fork_rng(devices=cuda):  # the second model draws what the first drew
            eager._train_step(data)
        other._train_step(data)


def flat_parameters(model: Any) -> th.Tensor:
    return th.cat(
        [t.detach().flatten().double().cpu() for t in model_tensors(model) if t.is_floating_point()]
    )


def compare_compiled_with_eager(
    cls: Any, env: Callable[[], Any], kwargs: dict[str, Any], device: str
) -> float:
    """
    An eager and a ``compile_update`` model from the same start, 10 gradient steps side by side in a
    first task and 10 in a second (fitting the first task's library policy, or training a second ψ
    head for SF-DQN).

    :return: The largest difference of their parameters, relative to the largest parameter.
    """
    models = [
        cls(
            "MlpPolicy",
            env(),
            learning_starts=32,
            batch_size=16,
            seed=0,
            device=device,
            compile_update=flag,
            **kwargs,
        )
        for flag in (False, True)
    ]
    for model in models:
        model.learn(32)  # the buffer filled, no gradient step yet
    for w in TASKS[:2]:
        for model in models:
            apply_task(model, w)
        if isinstance(models[0], SFDQN):
            gradient_steps_side_by_side(*models, 1)  # a new head's first step is eager (Adam's state)
        gradient_steps_side_by_side(*models, 10)
        for model in models:
            if callable(getattr(model, "snapshot_policy", None)):
                assert model.snapshot_policy()
    assert models[1]._step._programs  # the program did run
    eager, compiled = (flat_parameters(model) for model in models)
    return float((eager - compiled).abs().max() / eager.abs().max())


@ON_CUDA
@pytest.mark.parametrize(("cls", "env", "kwargs"), PROGRAM_CASES, ids=PROGRAM_IDS)
def test_compile_update_on_cuda_computes_the_eager_update(
    cls: Any, env: Callable[[], Any], kwargs: dict[str, Any]
) -> None:
    """The compiled programs on a GPU (inductor's Triton kernels): the eager update up to rounding."""
    assert compare_compiled_with_eager(cls, env, kwargs, "cuda") < 1e-4


NUMPY_CALL = re.compile(r"\.numpy\(\)")


def test_every_numpy_call_of_the_package_is_on_a_cpu_copy() -> None:
    """``tensor.numpy()`` raises on a CUDA tensor: the package calls it only as ``.cpu().numpy()``."""
    offending = []
    for source in SOURCES:
        for path in sorted(source.rglob("*.py")):
            for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
                for match in NUMPY_CALL.finditer(line):
                    if not line[: match.start()].endswith(".cpu()"):
                        offending.append(f"{path.name}:{number}: {line.strip()}")
    assert not offending, offending


def test_the_cli_trains_and_evaluates_with_no_tensor_off_the_models_device(
    unnamed_on_meta: UnnamedOnMeta, tmp_path: Path
) -> None:
    """The experiment layer too: the task schedule, evaluations, snapshots, checkpoints, GPI evaluation."""
    nets = "policy_kwargs:{net_arch:[16],repr_dim:4,encoder_arch:[8]}"
    train = [
        "train", "--env", "reacher", "--tasks", "1-2", "--steps-per-task", "100", "--eval-freq", "50",
        "--eval-episodes", "1", "--seed", "0", "--no-progress", "--device", "cpu", "-f", str(tmp_path),
        "-params", nets, "learning_starts:50", "batch_size:16",
    ]  # fmt: skip
    result = CliRunner().invoke(app, train)
    assert result.exit_code == 0, result.output
    folder = tmp_path / "cpesfa_sac" / "cpesfa-Reacher-v0_1"
    result = CliRunner().invoke(app, ["eval", str(folder), "--gpi", "--n-episodes", "1", "--device", "cpu"])
    assert result.exit_code == 0, result.output
    assert not unnamed_on_meta.seen, unnamed_on_meta.seen
