"""Where a gradient step's matrix products go: ``torch.profiler`` over gradient steps, by shape.

A model of ``throughput.py`` (identical sizes on cpesfa/Reacher-v0, one thread), filled with
``learning_starts`` plus 400 env steps (with ``--library``, that many actors in its library, library
training on) and 50 more gradient steps, then ``--steps`` gradient steps
under the profiler (the env left out). Prints one row per product operator and input shapes: calls
per gradient step, microseconds per call and milliseconds per gradient step (the operator's own
time), then the products' and all operators' totals. The profiler adds its own cost to every
operator, so the totals are above the step's unprofiled time (``gradient_step.py``); the shares
between the rows are what this measures.

    python benchmarks/product_profile.py --algo cpesfa_sac --steps 200
    python benchmarks/product_profile.py --algo cpesfa_sac_onednn --steps 200
    python benchmarks/product_profile.py --algo cpesfa_sac --steps 200 --library 8
"""

from __future__ import annotations

import argparse

import torch as th
from throughput import ONEDNN, make, with_library
from torch.profiler import ProfilerActivity, profile

#: The operators that compute matrix products.
PRODUCTS = (
    *("aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm", "aten::addmv"),
    "mkldnn::_linear_pointwise",  # the onednn_products option's
)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--algo", default="cpesfa_sac", choices=["sac", "cpesfa_sac", "sf_sac", ONEDNN])
    parser.add_argument("--steps", type=int, default=200, help="profiled gradient steps")
    parser.add_argument("--rows", type=int, default=12, help="product rows to print (the largest)")
    parser.add_argument("--library", type=int, default=0, help="library policies (CPeSFA-SAC; 0: none)")
    args = parser.parse_args()
    if args.steps < 1 or args.rows < 1 or args.library < 0:
        parser.error("--steps and --rows must be positive, --library at least 0")
    if args.library and args.algo == "sac":
        parser.error("--library needs a CPeSFA-SAC model (--algo cpesfa_sac, sf_sac or cpesfa_sac_onednn)")
    th.set_num_threads(1)
    model = make(args.algo, seed=0)
    if args.library:
        with_library(model, args.library)
    model.learn(600)  # learning_starts=200: fills the buffer and trains 400 steps
    model.train(50, batch_size=model.batch_size)
    with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
        model.train(args.steps, batch_size=model.batch_size)
    events = prof.key_averages(group_by_input_shape=True)
    products = sorted((e for e in events if e.key in PRODUCTS), key=lambda e: -e.self_cpu_time_total)
    per_step = 1e3 * args.steps  # microseconds in total -> milliseconds per gradient step

    library = f", {args.library} library policies" if args.library else ""
    setting = f"{args.steps} gradient steps under torch.profiler, torch {th.__version__}, 1 thread"
    print(f"{args.algo}{library}, {setting}")
    print()
    print("| operator | input shapes | calls per step | µs per call | ms per step |")
    print("|---|---|---|---|---|")
    for event in products[: args.rows]:
        shapes = ", ".join(str(s) for s in event.input_shapes if s)
        print(
            f"| `{event.key}` | {shapes} | {event.count / args.steps:.0f} | "
            f"{event.self_cpu_time_total / event.count:.0f} | {event.self_cpu_time_total / per_step:.2f} |"
        )
    total = sum(e.self_cpu_time_total for e in events) / per_step
    in_products = sum(e.self_cpu_time_total for e in products) / per_step
    calls = sum(e.count for e in events) / args.steps
    print(
        f"\nproducts: {in_products:.2f} ms per step ({in_products / total:.0%}) of {total:.2f} ms in "
        f"{calls:.0f} profiled operator calls per step"
    )


if __name__ == "__main__":
    main()
