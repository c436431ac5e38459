"""
Shortcuts for per-step costs of SB3's training loop on small networks (docs/benchmarks.md, "Speed"):
the train/eval mode switch SB3 makes twice per env step (exact), the SAC actor's action at every env
step (exact: the same draws and arithmetic without building a distribution object), and the
optimizer's per-tensor loop (PyTorch's fused implementation: the same formula, float rounding aside).
"""

from __future__ import annotations

import inspect
from typing import Any

import torch as th
from stable_baselines3.common.distributions import SquashedDiagGaussianDistribution
from stable_baselines3.sac.policies import Actor
from torch import nn


def set_train_mode(module: nn.Module, mode: bool) -> None:
    """
    ``module.train(mode)``, without ``nn.Module.__setattr__``'s checks for every submodule.

    SB3 switches the policy to training mode in ``train`` and back to evaluation mode in ``predict``,
    i.e. twice per env step; for the package's policies the recursive ``nn.Module.train`` took about a
    tenth of a CPeSFA-SAC step. When no module of the tree overrides ``train`` (the flags are then all
    that ``train`` changes), the flags are set directly, with the same result; otherwise this is
    ``module.train(mode)``.

    :param module: The root of the modules to switch.
    :param mode: ``True`` for training mode, ``False`` for evaluation mode.
    """
    modules = _mode_modules(module)
    if modules is None:
        module.train(mode)
        return
    for m in modules:
        object.__setattr__(m, "training", mode)  # what nn.Module.train stores, bypassing its checks


def _mode_modules(module: nn.Module) -> list[nn.Module] | None:
    """
    The modules of ``module``'s tree, or ``None`` when one of them overrides ``train``. Cached on the
    root (the policies' module trees are fixed once built) and rebuilt when the root's direct
    children change.
    """
    children = tuple(module._modules.values())
    cached = module.__dict__.get("_sb3_cpesfa_mode_modules")
    if cached is not None and cached[0] == children:
        return cached[1]
    modules: list[nn.Module] | None = list(module.modules())
    if any(type(m).train is not nn.Module.train for m in modules):  # type: ignore[union-attr]
        modules = None
    object.__setattr__(module, "_sb3_cpesfa_mode_modules", (children, modules))
    return modules


def fast_optimizer_kwargs(
    optimizer_class: type[th.optim.Optimizer], optimizer_kwargs: dict[str, Any] | None
) -> dict[str, Any]:
    """
    Optimizer arguments that pick PyTorch's fused implementation (``fused=True``) where the optimizer
    has one and the caller chose none (``fused`` or ``foreach``), else ``foreach=True`` where it has
    that. PyTorch's CPU default is its per-tensor loop, about a quarter of a gradient step here.

    ``foreach`` computes the per-tensor loop's update bit for bit; ``fused`` computes the same formula
    in one pass per tensor, whose float rounding differs (the fused kernel contracts multiply-adds):
    tests/test_speed.py bounds the difference after 200 gradient steps of CPeSFA-SAC.

    :param optimizer_class: The optimizer class.
    :param optimizer_kwargs: The caller's arguments (not modified).
    :return: The arguments to build the optimizer with.
    """
    kwargs = dict(optimizer_kwargs or {})
    if "fused" in kwargs or "foreach" in kwargs:
        return kwargs
    parameters = inspect.signature(optimizer_class).parameters
    if "fused" in parameters:
        kwargs["fused"] = True
    elif "foreach" in parameters:
        kwargs["foreach"] = True
    return kwargs


def squashed_gaussian_action(actor: nn.Module, obs: th.Tensor, deterministic: bool) -> th.Tensor | None:
    """
    SB3's ``actor(obs, deterministic)`` for its SAC actor, computed without building the
    distribution objects: ``tanh(μ)``, or ``tanh(μ + ε·σ)`` with ε drawn as ``Normal.rsample`` draws it
    (``torch.empty(shape).normal_()``), so the actions and the random stream are bit for bit SB3's.

    :param actor: The actor.
    :param obs: Preprocessed observations (what SB3's ``_predict`` gets).
    :param deterministic: The mean action instead of a sample.
    :return: Actions in [-1, 1]; ``None`` when the actor is not SB3's own squashed Gaussian one (a
        subclass with its own ``forward``, gSDE), for which SB3's call is to be used.
    """
    if (
        not isinstance(actor, Actor)
        or type(actor).forward is not Actor.forward
        or actor.use_sde
        or type(actor.action_dist) is not SquashedDiagGaussianDistribution
    ):
        return None
    mean, log_std, _ = actor.get_action_dist_params(obs)
    if deterministic:
        return th.tanh(mean)
    std = th.ones_like(mean) * log_std.exp()  # DiagGaussianDistribution.proba_distribution
    eps = th.empty(mean.shape, dtype=mean.dtype, device=mean.device).normal_()  # Normal.rsample
    return th.tanh(mean + eps * std)
