"""``compile_update="auto"``: the default of CPeSFA-SAC and CPeSFA-Discrete decides at each ``learn``
whether its gradient steps run compiled, and ``onednn_products=None`` routes only the compiled
step's products through oneDNN."""

from __future__ import annotations

import io
from unittest import mock

import pytest
import torch as th
from toy_envs import Corridor, LineEnv

from sb3_cpesfa import SFDQN, CPeSFADiscreteSAC, CPeSFASAC
from sb3_cpesfa.common import gradient_step
from sb3_cpesfa.common.encoders import linear_layers
from sb3_cpesfa.common.gradient_step import AUTO_COMPILE_STEPS, compiler_missing, resolve_compile
from sb3_cpesfa.common.onednn import routed

SMALL = {"net_arch": {"pi": [16, 16], "qf": [32, 32]}, "repr_dim": 4, "encoder_arch": [8]}
CPU, CUDA = th.device("cpu"), th.device("cuda")


def allowed() -> None:
    return None


def test_true_and_false_are_taken_as_they_are() -> None:
    assert resolve_compile(True, CUDA, 0, lambda: "refused") is True
    assert resolve_compile(False, CPU, 10**9, allowed) is False


@pytest.mark.parametrize(
    ("device", "steps", "refusal", "compiler", "expected"),
    [
        (CPU, AUTO_COMPILE_STEPS, None, None, True),
        (CPU, AUTO_COMPILE_STEPS - 1, None, None, False),
        (CUDA, AUTO_COMPILE_STEPS, None, None, False),
        (CPU, AUTO_COMPILE_STEPS, "gSDE", None, False),
        (CPU, AUTO_COMPILE_STEPS, None, "no C++ compiler", False),
    ],
)
def test_auto_compiles_a_long_cpu_learn_that_nothing_rules_out(
    monkeypatch: pytest.MonkeyPatch,
    device: th.device,
    steps: int,
    refusal: str | None,
    compiler: str | None,
    expected: bool,
) -> None:
    monkeypatch.setattr(gradient_step, "compiler_missing", lambda: compiler)
    assert resolve_compile("auto", device, steps, lambda: refusal) is expected


def test_a_missing_compiler_is_named(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CXX", "/nonexistent/g++")
    reason = compiler_missing()
    assert reason is not None and "/nonexistent/g++ not found" in reason


def test_auto_is_the_default_and_a_short_learn_stays_eager() -> None:
    model = CPeSFASAC("MlpPolicy", LineEnv(), policy_kwargs=SMALL, learning_starts=50, batch_size=16, seed=0)
    assert model.compile_update == "auto" and model.compiled_step is False
    model.learn(120)
    assert model.compiled_step is False
    assert model._step._programs == {}  # no program was built
    assert CPeSFADiscreteSAC("MlpPolicy", Corridor()).compile_update == "auto"
    assert SFDQN("MlpPolicy", Corridor()).compile_update is False  # one program per head: opt-in


def test_auto_chooses_the_compiled_step_for_a_long_learn(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(gradient_step, "compiler_missing", lambda: None)
    model = CPeSFASAC("MlpPolicy", LineEnv(), policy_kwargs=SMALL, learning_starts=100, seed=0)
    model._setup_learn(100 + AUTO_COMPILE_STEPS)
    assert model.compiled_step is True
    model._setup_learn(100 + AUTO_COMPILE_STEPS - 1)
    assert model.compiled_step is False
    monkeypatch.setattr(gradient_step, "compiler_missing", lambda: "no C++ compiler for inductor")
    model._setup_learn(100 + 10 * AUTO_COMPILE_STEPS)
    assert model.compiled_step is False


def test_the_planned_steps_follow_train_freq_and_gradient_steps() -> None:
    model = CPeSFASAC(
        "MlpPolicy", LineEnv(), policy_kwargs=SMALL, learning_starts=100, train_freq=4, gradient_steps=2
    )
    assert model._planned_gradient_steps(1100) == 500  # 1000 env steps, 2 gradient steps per 4


def test_options_that_rule_the_program_out_make_auto_eager(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(gradient_step, "compiler_missing", lambda: None)
    model = CPeSFASAC("MlpPolicy", LineEnv(), policy_kwargs=SMALL, actor_chi_grad=True, learning_starts=0)
    model._setup_learn(10 * AUTO_COMPILE_STEPS)
    assert model.compiled_step is False  # and no error: only compile_update=True refuses


def test_auto_is_saved_as_auto_and_chosen_again_after_loading(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(gradient_step, "compiler_missing", lambda: None)
    model = CPeSFASAC("MlpPolicy", LineEnv(), policy_kwargs=SMALL, learning_starts=0, seed=0)
    model._setup_learn(AUTO_COMPILE_STEPS)
    assert model.compiled_step is True
    buffer = io.BytesIO()
    model.save(buffer)
    buffer.seek(0)
    loaded = CPeSFASAC.load(buffer)
    assert loaded.compile_update == "auto"
    assert loaded.compiled_step is False  # nothing chosen before its own learn


def test_setting_compile_update_on_a_model_takes_effect() -> None:
    model = CPeSFASAC("MlpPolicy", LineEnv(), policy_kwargs=SMALL)
    model.compile_update = True
    assert model.compiled_step is True
    model.compile_update = False
    assert model.compiled_step is False


def test_onednn_none_routes_only_compiled_products() -> None:
    assert routed(True) is True and routed(False) is False
    assert routed(None) is False  # eager: PyTorch's own product
    with mock.patch.object(th.compiler, "is_compiling", return_value=True):
        assert routed(None) is True
        assert routed(False) is False


def test_the_eager_default_computes_plain_linear_products() -> None:
    """The default policy's critic (``onednn_products=None``) is bit for bit the one with ``False``."""
    kwargs = {**SMALL, "net_arch": {"pi": [16], "qf": [128, 128]}}
    default = CPeSFASAC("MlpPolicy", LineEnv(), policy_kwargs=kwargs, seed=3)
    plain = CPeSFASAC("MlpPolicy", LineEnv(), policy_kwargs={**kwargs, "onednn_products": False}, seed=3)
    assert default.policy.critic.onednn_products is None
    obs = th.randn(8, 1)
    actions = th.rand(8, 1) * 2 - 1
    with th.no_grad():
        a = default.critic(obs, actions, default.critic.represent(linear_layers(default.actor)))
        b = plain.critic(obs, actions, plain.critic.represent(linear_layers(plain.actor)))
    assert th.equal(a, b)
