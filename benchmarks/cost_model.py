"""Cost model of an env step on benchmarks/throughput.py's setup, measured by taking parts away.

Every variant is the same model as ``benchmarks/throughput.py`` builds (the shipped sizes and
settings, one gradient step per env step, one thread) with one thing changed; all are timed in one
run, ``--steps`` env steps each in turns of ``--block`` with the order reversed every other turn,
after 500 untimed steps.
The difference between two rows is what that part costs per env step:

* ``sac`` / ``sac, fused Adam``: SB3's SAC, with PyTorch's default Adam (a per-tensor loop on the
  CPU) and with ``Adam(fused=True)``;
* ``cpesfa_sac``: as shipped; ``…, per-tensor Adam``: with ``optimizer_kwargs={"foreach": False}``;
  ``…, SB3's mode switch``: the policy's ``set_training_mode`` replaced by SB3's recursive one;
* ``…, 8 library policies``: with 8 actors in its policy library (as after 8 tasks), so that
  ``library_training`` (on by default) fits one of them per gradient step;
* ``sf_sac``: CPeSFASAC without the policy representation (``repr_dim=0``: no encoder, no χ);
* ``sbx_sac``: SBX's SAC (JAX, one XLA thread), when ``sbx-rl`` is installed.

The gradient step alone (the env left out) is measured by ``benchmarks/gradient_step.py``.

    python benchmarks/cost_model.py --steps 1000

Prints a markdown table (what docs/benchmarks.md, "Where the time goes", summarises).
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from typing import Any

import torch as th
from stable_baselines3.sac.policies import SACPolicy
from throughput import (
    SBX,
    interleaved_seconds,
    make,
    parse_variant_timing,
    use_one_xla_thread,
    variant_timing_parser,
    with_library,
)


def sb3_mode_switch(model: Any) -> Any:
    """The model with its policy's mode switch replaced by SB3's own (``SACPolicy.set_training_mode``)."""
    policy = model.policy
    policy.set_training_mode = lambda mode: SACPolicy.set_training_mode(policy, mode)
    return model


VARIANTS: dict[str, Callable[[], Any]] = {
    "sac": lambda: make("sac", 0),
    "sac, fused Adam": lambda: make("sac", 0, {"fused": True}),
    "cpesfa_sac": lambda: make("cpesfa_sac", 0),
    "cpesfa_sac, per-tensor Adam": lambda: make("cpesfa_sac", 0, {"foreach": False}),
    "cpesfa_sac, SB3's mode switch": lambda: sb3_mode_switch(make("cpesfa_sac", 0)),
    "cpesfa_sac, 8 library policies": lambda: with_library(make("cpesfa_sac", 0)),
    "sf_sac": lambda: make("sf_sac", 0),
}


def main() -> None:
    args = parse_variant_timing(variant_timing_parser(__doc__))
    th.set_num_threads(1)
    variants = dict(VARIANTS)
    if importlib.util.find_spec("sbx") is not None:
        use_one_xla_thread()
        variants["sbx_sac"] = lambda: make(SBX, 0)
    models = {name: build() for name, build in variants.items()}
    for model in models.values():
        model.learn(500)
    learn = interleaved_seconds(
        models, lambda m, n: m.learn(n, reset_num_timesteps=False), args.steps, args.block
    )
    ms = {name: seconds / args.steps * 1e3 for name, seconds in learn.items()}
    print("| variant | ms per env step | steps/s | vs `cpesfa_sac` |")
    print("|---|---|---|---|")
    for name, value in ms.items():
        print(f"| {name} | {value:.2f} | {1e3 / value:.1f} | {value - ms['cpesfa_sac']:+.2f} ms |")
    ratio = ms["sac"] / ms["cpesfa_sac"]
    print(
        f"\n{args.steps} env steps per variant after 500 untimed, blocks of {args.block}, 1 thread, "
        f"torch {th.__version__}; cpesfa_sac / sac steps/s: {ratio:.3f}."
    )


if __name__ == "__main__":
    main()
