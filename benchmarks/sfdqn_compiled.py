"""SF-DQN with and without ``compile_update``, at the shipped settings of a discrete env.

Four models of ``sfdqn`` as ``cpesfa train`` builds them (the package's config for the env), timed in
one run with alternating blocks (``benchmarks/throughput.py``'s ``interleaved_seconds``), one thread,
after ``learning_starts`` + 500 untimed steps each (which also compile the programs):

* one ψ head (a schedule's first task), eager and compiled;
* nine heads (as in a schedule's ninth task: eight more tasks switched to first; the GPI target
  reads all nine), eager and compiled.

    python benchmarks/sfdqn_compiled.py --env grid-world --steps 2000

Prints a markdown table of env steps/s.
"""

from __future__ import annotations

from typing import Any

import torch as th
from outputs import add_force_argument, refuse_existing, write_result
from throughput import interleaved_seconds, parse_variant_timing, variant_timing_parser

from sb3_cpesfa.experiment.build import prepare
from sb3_cpesfa.experiment.options import TrainOptions


def build(env: str, compile_update: bool, heads: int) -> Any:
    """The shipped ``sfdqn`` model of ``env`` with ``heads`` ψ heads (one per distinct task)."""
    exp = prepare(
        TrainOptions(algo="sfdqn", env=env, seed=0, hyperparams=[f"compile_update:{compile_update}"])
    )
    exp.eval_env.close()
    model: Any = exp.model
    model.set_env(exp.train_env)
    d = model.phi_dim
    for k in range(1, heads):  # distinct tasks: a head each
        model.set_task([float(1 + k // d) if i == k % d else 0.0 for i in range(d)])
    assert model.n_heads == heads
    return model


def main() -> None:
    parser = variant_timing_parser(__doc__)
    parser.add_argument("--env", default="grid-world", help="env alias or id (a Discrete-action SF env)")
    parser.add_argument("--json", help="also write the measurement to this JSON file")
    add_force_argument(parser)
    args = parse_variant_timing(parser)
    refuse_existing(parser, args.force, args.json)
    th.set_num_threads(1)
    models = {
        f"{heads} head{'s' if heads > 1 else ''}{', compile_update' if compiled else ''}": build(
            args.env, compiled, heads
        )
        for heads in (1, 9)
        for compiled in (False, True)
    }
    for model in models.values():
        model.learn(model.learning_starts + 500, reset_num_timesteps=False)
    seconds = interleaved_seconds(
        models, lambda m, n: m.learn(n, reset_num_timesteps=False), args.steps, args.block
    )
    ms = {name: value / args.steps * 1e3 for name, value in seconds.items()}
    print("| variant | ms per env step | steps/s |")
    print("|---|---|---|")
    for name, value in ms.items():
        print(f"| {name} | {value:.2f} | {1e3 / value:.1f} |")
    print(
        f"\n{args.env}: {args.steps} env steps per variant in blocks of {args.block}, 1 thread, "
        f"torch {th.__version__}."
    )
    write_result(
        args.json, {"env": args.env, "steps": args.steps, "block": args.block, "ms_per_env_step": ms}
    )


if __name__ == "__main__":
    main()
