"""The speed shortcuts train as the plain path: the mode switch exactly, the fused Adam up to rounding."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import pytest
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import BasePolicy
from torch import nn
from toy_envs import Corridor, LineEnv

from sb3_cpesfa import CPeSFASAC
from sb3_cpesfa.common.speed import fast_optimizer_kwargs, set_train_mode, squashed_gaussian_action
from sb3_cpesfa.cpesfa_discrete import CPeSFADiscreteSAC
from sb3_cpesfa.pesfa import PeSFA
from sb3_cpesfa.sfdqn import SFDQN

#: Gradient steps of the comparisons (each model trains after 50 random steps).
STEPS = 200


def cpesfa_sac(**policy_kwargs: Any) -> BaseAlgorithm:
    kwargs = {"net_arch": [32, 32], "repr_dim": 4, "encoder_arch": [8], **policy_kwargs}
    return CPeSFASAC("MlpPolicy", LineEnv(), policy_kwargs=kwargs, learning_starts=50, batch_size=32, seed=0)


def cpesfa_discrete(**policy_kwargs: Any) -> BaseAlgorithm:
    kwargs = {"net_arch": [32, 32], "repr_dim": 4, "encoder_arch": [8], **policy_kwargs}
    return CPeSFADiscreteSAC(
        "MlpPolicy", Corridor(), policy_kwargs=kwargs, learning_starts=50, batch_size=32, seed=0
    )


def value_based(algo: type[BaseAlgorithm], **policy_kwargs: Any) -> BaseAlgorithm:
    kwargs = {"net_arch": [32, 32], **policy_kwargs}
    return algo(
        "MlpPolicy", Corridor(), policy_kwargs=kwargs, learning_starts=50, batch_size=32, train_freq=1, seed=0
    )


def sfdqn(**policy_kwargs: Any) -> BaseAlgorithm:
    return value_based(SFDQN, **policy_kwargs)


def pesfa(**policy_kwargs: Any) -> BaseAlgorithm:
    return value_based(PeSFA, **policy_kwargs)


BUILDERS: list[Callable[..., BaseAlgorithm]] = [cpesfa_sac, cpesfa_discrete, sfdqn, pesfa]


def sb3_switch(policy: BasePolicy) -> Callable[[BasePolicy, bool], None]:
    """SB3's own ``set_training_mode`` of the policy: that of its first SB3 class."""
    for cls in type(policy).__mro__:
        if cls.__module__.startswith("stable_baselines3.") and "set_training_mode" in vars(cls):
            return vars(cls)["set_training_mode"]  # type: ignore[no-any-return]
    raise AssertionError(f"{type(policy).__name__} has no SB3 set_training_mode")


def trained(
    builder: Callable[..., BaseAlgorithm], sb3_mode_switch: bool, **policy_kwargs: Any
) -> list[th.Tensor]:
    """The policy's parameters after ``50 + STEPS`` env steps (one gradient step each after 50)."""
    model = builder(**policy_kwargs)
    if sb3_mode_switch:  # the plain path: SB3's own recursive switch
        policy = model.policy
        switch = sb3_switch(policy)
        policy.set_training_mode = lambda mode: switch(policy, mode)  # type: ignore[method-assign]
    model.learn(50 + STEPS)
    return [p.detach().clone() for p in model.policy.parameters()]


@pytest.mark.parametrize("builder", BUILDERS, ids=lambda b: b.__name__)
def test_the_mode_shortcut_trains_bit_for_bit_as_sb3s_switch(builder: Callable[..., BaseAlgorithm]) -> None:
    plain = {"optimizer_kwargs": {"foreach": False}}  # PyTorch's per-tensor loop on both sides
    fast = trained(builder, sb3_mode_switch=False, **plain)
    reference = trained(builder, sb3_mode_switch=True, **plain)
    assert len(fast) == len(reference)
    assert all(th.equal(a, b) for a, b in zip(fast, reference, strict=True))


@pytest.mark.parametrize("builder", BUILDERS, ids=lambda b: b.__name__)
def test_the_default_optimizers_train_as_the_per_tensor_loop_up_to_rounding(
    builder: Callable[..., BaseAlgorithm],
) -> None:
    model = builder()
    assert model.policy.optimizer_kwargs == {"fused": True}  # the package's default
    default = trained(builder, sb3_mode_switch=False)
    foreach = trained(builder, sb3_mode_switch=False, optimizer_kwargs={"foreach": True})
    loop = trained(builder, sb3_mode_switch=False, optimizer_kwargs={"foreach": False})
    # foreach: the same arithmetic as the loop, bit for bit.
    assert all(th.equal(a, b) for a, b in zip(foreach, loop, strict=True))
    # fused: the same formula, rounded differently (multiply-adds contracted in one kernel). After
    # 200 steps, in which the data the policies collect also follows their parameters, they agree to
    # 1e-4 of their scale (measured: 3e-7 to 1e-5 of it, from CPeSFA-SAC to PeSFA).
    scale = max(float(p.abs().max()) for p in loop)
    worst = max(float((a - b).abs().max()) for a, b in zip(default, loop, strict=True))
    assert worst <= 1e-4 * scale, (worst, scale)


def test_fast_optimizer_kwargs_respects_the_callers_choice() -> None:
    assert fast_optimizer_kwargs(th.optim.Adam, None) == {"fused": True}
    assert fast_optimizer_kwargs(th.optim.Adam, {"foreach": False}) == {"foreach": False}
    assert fast_optimizer_kwargs(th.optim.Adam, {"fused": False, "eps": 1e-5}) == {
        "fused": False,
        "eps": 1e-5,
    }
    assert fast_optimizer_kwargs(th.optim.RMSprop, {}) == {"foreach": True}  # no fused RMSprop
    assert fast_optimizer_kwargs(th.optim.LBFGS, {"lr": 1.0}) == {"lr": 1.0}  # neither
    given = {"eps": 1e-5}
    fast_optimizer_kwargs(th.optim.Adam, given)
    assert given == {"eps": 1e-5}  # not modified


class Overrides(nn.Module):
    """A module whose ``train`` does more than set flags: keeps its dropout in eval mode."""

    def __init__(self) -> None:
        super().__init__()
        self.dropout = nn.Dropout(0.5)

    def train(self, mode: bool = True) -> Overrides:
        super().train(mode)
        self.dropout.eval()
        return self


def flags(module: nn.Module) -> list[bool]:
    return [m.training for m in module.modules()]


@pytest.mark.parametrize("mode", [True, False])
def test_set_train_mode_sets_the_flags_that_train_sets(mode: bool) -> None:
    plain = nn.Sequential(nn.Linear(2, 3), nn.Dropout(0.1), nn.Sequential(nn.BatchNorm1d(3), nn.ReLU()))
    for module in (plain, nn.Sequential(nn.Linear(2, 2), Overrides())):
        module.train(not mode)
        module.train(mode)
        expected = flags(module)
        module.train(not mode)
        set_train_mode(module, mode)
        assert flags(module) == expected
    # A tree that gains a module is walked again.
    plain.append(nn.Dropout(0.2))
    set_train_mode(plain, not mode)
    assert flags(plain) == [not mode] * len(flags(plain))


@pytest.mark.parametrize("builder", BUILDERS, ids=lambda b: b.__name__)
def test_policies_switch_what_sb3_switches(builder: Callable[..., BaseAlgorithm]) -> None:
    policy: BasePolicy = builder().policy
    switch = sb3_switch(policy)
    for mode in (True, False, True):
        switch(policy, not mode)
        switch(policy, mode)
        expected = flags(policy)
        switch(policy, not mode)
        policy.set_training_mode(mode)
        assert flags(policy) == expected


@pytest.mark.parametrize("deterministic", [False, True])
def test_the_acting_shortcut_gives_sb3s_actions_and_draws(deterministic: bool) -> None:
    from stable_baselines3.sac.policies import SACPolicy

    model = CPeSFASAC("MlpPolicy", gym.make("cpesfa/Reacher-v0"), seed=0)
    obs = th.as_tensor(model.observation_space.sample()[None].repeat(64, axis=0))
    th.manual_seed(1)
    sb3 = SACPolicy._predict(model.policy, obs, deterministic)
    after_sb3 = th.rand(3)
    th.manual_seed(1)
    ours = model.policy._predict(obs, deterministic)
    after_ours = th.rand(3)
    assert th.equal(sb3, ours) and th.equal(after_sb3, after_ours)  # the same stream afterwards too
    assert squashed_gaussian_action(model.actor, obs, deterministic) is not None


def test_the_acting_shortcut_leaves_gsde_to_sb3() -> None:
    model = CPeSFASAC("MlpPolicy", gym.make("cpesfa/Reacher-v0"), use_sde=True, seed=0)
    obs = th.zeros(2, *model.observation_space.shape)
    assert squashed_gaussian_action(model.actor, obs, False) is None
    assert model.policy._predict(obs, False).shape == (2, *model.action_space.shape)
