"""What a GPI query and a stored policy cost: one χ-conditioned critic against one critic per policy.

``cpesfa_sac`` values every library policy with its one critic fed each policy's χ; ``sf_sac_gpi``
keeps a frozen copy of its critic per stored policy and runs each. Both models are built as
``cpesfa train`` builds them (the package's config for ``--env``), with ``--policies`` actors in the
library (:func:`throughput.with_library`; the weights are untrained, which does not change the
arithmetic). Timed, in one run with alternating blocks (``throughput.interleaved_seconds``), one thread:

* ``gpi_predict`` of one observation (what acting by GPI costs per env step);
* ``gpi_predict`` of a batch of ``--batch`` observations (e.g. an evaluation over many states).

Memory: the bytes the library holds (the stored parameter arrays) and the model's parameters.

    python benchmarks/gpi_query_time.py --env reacher --policies 1,4,9 --steps 2000

Prints a markdown table (docs/results/library.md) and writes ``--json``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from outputs import add_force_argument, refuse_existing, script_provenance
from throughput import interleaved_seconds, parse_variant_timing, variant_timing_parser, with_library

from sb3_cpesfa.experiment.build import prepare
from sb3_cpesfa.experiment.options import TrainOptions

ALGOS = ("cpesfa_sac", "sf_sac_gpi")


def build(algo: str, env: str, policies: int) -> Any:
    """The shipped model of ``algo`` on ``env`` with ``policies`` actors in its library."""
    exp = prepare(TrainOptions(algo=algo, env=env, seed=0))
    exp.eval_env.close()
    exp.train_env.close()
    return with_library(exp.model, policies)


def library_bytes(model: Any) -> int:
    """The bytes of every parameter array the library stores (actors, and critics where kept)."""
    total = 0
    for entry in model.policy_library:
        for part in (entry.actor, entry.critic or {}):
            total += sum(int(array.nbytes) for array in part.values())
    return total


def model_bytes(model: Any) -> int:
    """The bytes of the model's own parameters (actor, critic, target, encoder)."""
    return sum(p.numel() * p.element_size() for p in model.policy.parameters())


def main() -> None:
    parser = variant_timing_parser(__doc__)
    parser.add_argument("--env", default="reacher")
    parser.add_argument("--policies", default="1,4,9", help="library sizes, comma-separated")
    parser.add_argument("--batch", type=int, default=256, help="observations of the batched query")
    parser.add_argument("--json", type=Path, default=None)
    add_force_argument(parser)
    args = parse_variant_timing(parser)
    refuse_existing(parser, args.force, args.json)
    sizes = [int(n) for n in args.policies.split(",")]
    th.set_num_threads(1)
    models = {(algo, n): build(algo, args.env, n) for algo in ALGOS for n in sizes}
    rng = np.random.default_rng(0)
    space = next(iter(models.values())).observation_space
    batch = rng.uniform(-1.0, 1.0, (args.batch, *space.shape)).astype(space.dtype)
    one = batch[0]
    for model in models.values():  # warm up
        model.gpi_predict(batch)
        model.gpi_predict(one)
    named = {f"{algo} {n}": model for (algo, n), model in models.items()}

    def single(model: Any, count: int) -> None:
        for _ in range(count):
            model.gpi_predict(one)

    def batched(model: Any, count: int) -> None:
        for _ in range(count):
            model.gpi_predict(batch)

    per_one = interleaved_seconds(named, single, args.steps, args.block)
    n_batched = max(1, args.steps // 10)
    per_batch = interleaved_seconds(named, batched, n_batched, max(1, args.block // 10))
    rows = []
    print(f"| algorithm | library policies | ms per query (1 obs) | ms per query ({args.batch} obs) | "
          "library bytes | model parameter bytes |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for (algo, n), model in models.items():
        name = f"{algo} {n}"
        row = {
            "algo": algo,
            "policies": n,
            "ms_one": per_one[name] / args.steps * 1e3,
            "ms_batch": per_batch[name] / n_batched * 1e3,
            "library_bytes": library_bytes(model),
            "model_bytes": model_bytes(model),
        }
        rows.append(row)
        print(f"| {algo} | {n} | {row['ms_one']:.3f} | {row['ms_batch']:.2f} | "
              f"{row['library_bytes']:,} | {row['model_bytes']:,} |")  # fmt: skip
    note = (
        f"{args.steps} single and {n_batched} batched queries per model, blocks of {args.block} "
        f"(batched: {max(1, args.block // 10)}), 1 thread, torch {th.__version__}, env {args.env}."
    )
    print(f"\n{note}")
    if args.json is not None:
        args.json.write_text(
            json.dumps(
                {"provenance": script_provenance(), "note": note, "batch": args.batch, "rows": rows}, indent=1
            )
            + "\n"
        )


if __name__ == "__main__":
    main()
