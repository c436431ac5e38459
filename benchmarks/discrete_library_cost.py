"""What ``library_training`` costs CPeSFA-Discrete per env step, at the shipped settings of an env.

Three models of ``cpesfa_discrete`` as ``cpesfa train`` builds them (the package's config for the
env), timed in one run with alternating blocks (``benchmarks/throughput.py``'s
``interleaved_seconds``), one thread, after ``learning_starts`` + 500 untimed steps each:

* an empty policy library (the first task of a schedule);
* 8 library policies (as after 8 tasks), ``library_training=False`` (the discrete default);
* 8 library policies, ``library_training=True`` (one of them fitted per gradient step).

``--compile`` adds the first and the last with ``compile_update=True`` (each gradient step one
``torch.compile`` program; compiled in the untimed warm-up), timed in the same turns.

    python benchmarks/discrete_library_cost.py --env grid-world --steps 1000
    python benchmarks/discrete_library_cost.py --env grid-world --steps 2000 --compile
    python benchmarks/discrete_library_cost.py --env reacher-discrete --steps 2000 --compile --json out.json

Prints a markdown table (docs/results/library.md, Grid World).
"""

from __future__ import annotations

from typing import Any

import torch as th
from outputs import add_force_argument, refuse_existing, write_result
from throughput import interleaved_seconds, parse_variant_timing, variant_timing_parser, with_library

from sb3_cpesfa.experiment.build import prepare
from sb3_cpesfa.experiment.options import TrainOptions


def build(env: str, library_training: bool, policies: int, compile_update: bool = False) -> Any:
    """The shipped ``cpesfa_discrete`` model of ``env`` with ``policies`` actors in its library."""
    hyperparams = [f"library_training:{library_training}", f"compile_update:{compile_update}"]
    exp = prepare(TrainOptions(algo="cpesfa_discrete", env=env, seed=0, hyperparams=hyperparams))
    exp.eval_env.close()
    model = exp.model
    model.set_env(exp.train_env)
    return with_library(model, policies) if policies else model


def main() -> None:
    parser = variant_timing_parser(__doc__)
    parser.add_argument("--env", default="grid-world", help="env alias or id (a Discrete-action SF env)")
    parser.add_argument("--compile", action="store_true", help="also the first and last with compile_update")
    parser.add_argument("--json", help="also write the measurement to this JSON file")
    add_force_argument(parser)
    args = parse_variant_timing(parser)
    refuse_existing(parser, args.force, args.json)
    th.set_num_threads(1)
    models = {
        "empty library": build(args.env, True, 0),
        "8 policies, library_training=False": build(args.env, False, 8),
        "8 policies, library_training=True": build(args.env, True, 8),
    }
    if args.compile:
        models["empty library, compile_update"] = build(args.env, True, 0, compile_update=True)
        models["8 policies, library_training=True, compile_update"] = build(args.env, True, 8, True)
    for model in models.values():
        model.learn(model.learning_starts + 500, reset_num_timesteps=False)
    seconds = interleaved_seconds(
        models, lambda m, n: m.learn(n, reset_num_timesteps=False), args.steps, args.block
    )
    ms = {name: value / args.steps * 1e3 for name, value in seconds.items()}
    base = ms["8 policies, library_training=False"]
    print("| variant | ms per env step | steps/s | vs library_training=False |")
    print("|---|---|---|---|")
    for name, value in ms.items():
        print(f"| {name} | {value:.2f} | {1e3 / value:.1f} | {value / base:.2f}x |")
    print(
        f"\n{args.env}: {args.steps} env steps per variant in blocks of {args.block}, 1 thread, "
        f"torch {th.__version__}."
    )
    write_result(
        args.json, {"env": args.env, "steps": args.steps, "block": args.block, "ms_per_env_step": ms}
    )


if __name__ == "__main__":
    main()
