"""What ``torch.compile`` makes of a SAC update at Table 2 sizes when the update is one tensor program.

A probe for the cost model (docs/benchmarks.md), not the package's code: SAC's gradient step
(two Q heads [256, 256], actor [64, 64], batch 128, the sizes of ``cpesfa/Reacher-v0``; entropy
coefficient, critic and actor updates with PyTorch's functional Adam, polyak averaging) written once
over plain tensors, then timed four ways on the same data, interleaved every ``--block`` updates, one
thread:

* ``functional``: gradients by ``torch.func.grad_and_value``, the whole update eager;
* ``functional, compiled``: the same function under ``torch.compile(fullgraph=True)``, so the
  gradients, Adam and polyak are in one inductor program;
* ``autograd``: gradients by ``torch.autograd.grad`` at run time, as SB3's SAC computes them;
* ``autograd, compiled losses``: the loss functions under ``torch.compile``, gradients by autograd
  (AOTAutograd's training path: how compiling the package's modules works).

Before timing it checks that the compiled program computes the eager one's update: from the same
start and noise, the largest parameter difference after 1, 10 and ``--check`` updates, relative to
the largest parameter (compiled code sums in other orders, so float rounding differs; inductor's
random numbers are not used, the noise is drawn outside).

    python benchmarks/compiled_update.py --updates 600 --block 50
"""

from __future__ import annotations

import argparse
import itertools
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import torch as th
from torch.func import grad_and_value
from torch.nn import functional as F
from torch.optim.adam import adam

import sb3_cpesfa  # noqa: F401  (registers the environments)

Tensors = list[th.Tensor]
BATCH, CRITIC, ACTOR, GAMMA, TAU, LR = 128, [256, 256], [64, 64], 0.95, 0.005, 1e-3


def mlp_params(sizes: Sequence[int], generator: th.Generator) -> Tensors:
    """Weights and biases of an MLP, initialised as ``nn.Linear``."""
    params: Tensors = []
    for fan_in, fan_out in itertools.pairwise(sizes):
        bound = 1.0 / math.sqrt(fan_in)
        params += [th.empty(fan_out, fan_in).uniform_(-bound, bound, generator=generator)]
        params += [th.empty(fan_out).uniform_(-bound, bound, generator=generator)]
    return params


def mlp(params: Sequence[th.Tensor], x: th.Tensor) -> th.Tensor:
    """ReLU MLP over ``(weight, bias)`` pairs."""
    last = len(params) // 2 - 1
    for k in range(last + 1):
        x = F.linear(x, params[2 * k], params[2 * k + 1])
        x = th.relu(x) if k < last else x
    return x


def q_values(critic: Sequence[th.Tensor], obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
    """Both Q heads, shape (batch, 2); each head is 6 tensors of ``critic``."""
    x = th.cat([obs, actions], dim=-1)
    return th.cat([mlp(critic[:6], x), mlp(critic[6:], x)], dim=-1)


def squashed_gaussian(
    actor: Sequence[th.Tensor], obs: th.Tensor, noise: th.Tensor
) -> tuple[th.Tensor, th.Tensor]:
    """``tanh(mu + sigma * noise)`` and its log-probability (SB3's squashed diagonal Gaussian)."""
    mean, log_std = mlp(actor, obs).chunk(2, dim=-1)
    log_std = log_std.clamp(-20, 2)
    gaussian = mean + noise * log_std.exp()
    actions = th.tanh(gaussian)
    log_prob = (-0.5 * noise**2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
    return actions, log_prob - th.log(1 - actions**2 + 1e-6).sum(-1)


class Update:
    """The networks, optimizer states and data of one timed variant."""

    def __init__(self, obs_dim: int, action_dim: int, seed: int) -> None:
        generator = th.Generator().manual_seed(seed)
        self.critic = [p for _ in range(2) for p in mlp_params([obs_dim + action_dim, *CRITIC, 1], generator)]
        self.actor = mlp_params([obs_dim, *ACTOR, 2 * action_dim], generator)
        self.target = [p.clone() for p in self.critic]
        self.log_alpha = [th.zeros(1)]
        self.target_entropy = -float(action_dim)
        self.states = {
            name: ([th.zeros_like(p) for p in ps], [th.zeros_like(p) for p in ps], [th.zeros(()) for _ in ps])
            for name, ps in (("critic", self.critic), ("actor", self.actor), ("alpha", self.log_alpha))
        }

    def arguments(self) -> tuple[Any, ...]:
        """The state the update reads and writes in place."""
        return self.critic, self.actor, self.target, self.log_alpha, self.states


def adam_step(params: Tensors, grads: Sequence[th.Tensor], state: tuple[Tensors, Tensors, Tensors]) -> None:
    """
    PyTorch's functional Adam (``foreach``). Compiled, it runs as ``capturable`` (bias corrections from
    the step tensors, so the program needs no ``.item()``), which eager PyTorch allows on a GPU only.
    """
    exp_avgs, exp_avg_sqs, steps = state
    capturable = th.compiler.is_compiling()
    adam(
        params, list(grads), exp_avgs, exp_avg_sqs, [], steps, foreach=True, capturable=capturable,
        amsgrad=False, beta1=0.9, beta2=0.999, lr=LR, weight_decay=0.0, eps=1e-8, maximize=False,
    )  # fmt: skip


def functional_update(
    critic: Tensors, actor: Tensors, target: Tensors, log_alpha: Tensors, states: dict[str, Any],
    obs: th.Tensor, actions: th.Tensor, rewards: th.Tensor, next_obs: th.Tensor, dones: th.Tensor,
    noise: th.Tensor, target_entropy: float,
) -> th.Tensor:  # fmt: skip
    """One SAC gradient step, gradients by ``torch.func``; returns the critic loss."""
    both, log_prob = squashed_gaussian(actor, th.cat([obs, next_obs]), noise)
    alpha = log_alpha[0].exp()
    alpha_grad = -(log_prob[:BATCH] + target_entropy).mean().reshape(1)
    adam_step(log_alpha, [alpha_grad], states["alpha"])
    next_q = q_values(target, next_obs, both[BATCH:]).min(-1).values - alpha * log_prob[BATCH:]
    y = rewards + GAMMA * (1 - dones) * next_q

    def critic_loss(params: Tensors) -> th.Tensor:
        return 0.5 * ((q_values(params, obs, actions) - y[:, None]) ** 2).mean(0).sum()

    critic_grads, loss = grad_and_value(critic_loss)(critic)
    adam_step(critic, critic_grads, states["critic"])

    def actor_loss(params: Tensors) -> th.Tensor:
        new_actions, new_log_prob = squashed_gaussian(params, obs, noise[:BATCH])
        return (alpha * new_log_prob - q_values(critic, obs, new_actions).min(-1).values).mean()

    actor_grads, _ = grad_and_value(actor_loss)(actor)
    adam_step(actor, actor_grads, states["actor"])
    th._foreach_lerp_(target, critic, TAU)
    return loss


def _critic_loss(
    critic: Tensors, target: Tensors, obs: th.Tensor, actions: th.Tensor, rewards: th.Tensor,
    next_obs: th.Tensor, dones: th.Tensor, next_actions: th.Tensor, next_log_prob: th.Tensor,
    alpha: th.Tensor,
) -> th.Tensor:  # fmt: skip
    with th.no_grad():
        y = rewards + GAMMA * (1 - dones) * (
            q_values(target, next_obs, next_actions).min(-1).values - alpha * next_log_prob
        )
    return 0.5 * ((q_values(critic, obs, actions) - y[:, None]) ** 2).mean(0).sum()


def _actor_loss(
    critic: Tensors, obs: th.Tensor, actions: th.Tensor, log_prob: th.Tensor, alpha: th.Tensor
) -> th.Tensor:
    return (alpha * log_prob - q_values([p.detach() for p in critic], obs, actions).min(-1).values).mean()


def autograd_update(losses: tuple[Callable[..., Any], ...]) -> Callable[..., th.Tensor]:
    """The same step with gradients by autograd at run time, from these (squash, critic, actor) losses."""
    squash, critic_loss, actor_loss = losses

    def update(
        critic: Tensors, actor: Tensors, target: Tensors, log_alpha: Tensors, states: dict[str, Any],
        obs: th.Tensor, actions: th.Tensor, rewards: th.Tensor, next_obs: th.Tensor, dones: th.Tensor,
        noise: th.Tensor, target_entropy: float,
    ) -> th.Tensor:  # fmt: skip
        with th.enable_grad():
            for p in (*critic, *actor):
                p.requires_grad_(True)
            both, log_prob = squash(actor, th.cat([obs, next_obs]), noise)
            alpha = log_alpha[0].exp()
            with th.no_grad():
                adam_step(
                    log_alpha, [-(log_prob[:BATCH] + target_entropy).mean().reshape(1)], states["alpha"]
                )
            args = (obs, actions, rewards, next_obs, dones, both[BATCH:].detach(), log_prob[BATCH:].detach())
            loss = critic_loss(critic, target, *args, alpha)
            critic_grads = th.autograd.grad(loss, critic)
            with th.no_grad():
                adam_step(critic, critic_grads, states["critic"])
            actor_grads = th.autograd.grad(
                actor_loss(critic, obs, both[:BATCH], log_prob[:BATCH], alpha), actor
            )
            with th.no_grad():
                adam_step(actor, actor_grads, states["actor"])
                th._foreach_lerp_(target, critic, TAU)
            for p in (*critic, *actor):
                p.requires_grad_(False)
        return loss.detach()

    return update


def main() -> None:
    from throughput import interleaved_seconds  # the scripts' shared timing, beside this one

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--updates", type=int, default=600, help="timed updates per variant")
    parser.add_argument("--block", type=int, default=50, help="updates of one variant per turn")
    parser.add_argument("--check", type=int, default=200, help="updates of the eager/compiled comparison")
    args = parser.parse_args()
    if min(args.updates, args.block, args.check) < 1:
        parser.error("--updates, --block and --check must be positive")
    th.set_num_threads(1)
    env = gym.make("cpesfa/Reacher-v0")
    obs_dim, action_dim = env.observation_space.shape[0], env.action_space.shape[0]  # type: ignore[index]
    generator = th.Generator().manual_seed(1)
    data = (
        th.randn(BATCH, obs_dim, generator=generator),
        th.rand(BATCH, action_dim, generator=generator) * 2 - 1,
        th.randn(BATCH, generator=generator),
        th.randn(BATCH, obs_dim, generator=generator),
        (th.rand(BATCH, generator=generator) < 0.02).float(),
    )
    compiled_losses = tuple(
        th.compile(f, dynamic=False) for f in (squashed_gaussian, _critic_loss, _actor_loss)
    )
    variants: dict[str, Callable[..., th.Tensor]] = {
        "functional": functional_update,
        "functional, compiled": th.compile(functional_update, fullgraph=True, dynamic=False),
        "autograd": autograd_update((squashed_gaussian, _critic_loss, _actor_loss)),
        "autograd, compiled losses": autograd_update(compiled_losses),
    }
    updates = {name: Update(obs_dim, action_dim, seed=0) for name in variants}

    def run(name: str, n: int, noise_seed: int = 2) -> None:
        noise_generator = th.Generator().manual_seed(noise_seed)
        with th.no_grad():
            for _ in range(n):
                noise = th.randn(2 * BATCH, action_dim, generator=noise_generator)
                variants[name](*updates[name].arguments(), *data, noise, updates[name].target_entropy)

    start = time.perf_counter()
    for name in variants:
        run(name, 3)  # compiles
    print(f"warm-up (compilation included): {time.perf_counter() - start:.0f} s")
    for n in sorted({1, 10, args.check}):
        check = {name: Update(obs_dim, action_dim, seed=0) for name in ("functional", "functional, compiled")}
        for name, update in check.items():
            updates[name], saved = update, updates[name]
            run(name, n)
            updates[name] = saved
        eager, compiled = (th.cat([p.flatten() for p in check[k].critic + check[k].actor]) for k in check)
        difference = float((eager - compiled).abs().max() / eager.abs().max())
        print(
            f"after {n} updates, compiled against eager: largest parameter difference "
            f"{difference:.1e} of the largest parameter"
        )
    seconds = interleaved_seconds({name: name for name in variants}, run, args.updates, args.block)
    print(f"{args.updates} updates each, blocks of {args.block}, 1 thread, torch {th.__version__}:")
    base = seconds["autograd"]
    for name, value in seconds.items():
        print(
            f"  {name:28s} {1e3 * value / args.updates:6.2f} ms per update ({value / base:.3f} of autograd's)"
        )


if __name__ == "__main__":
    main()
