"""Cost of one gradient step: SB3 SAC, CPeSFASAC and its ``sf_sac`` ablation (no χπ), side by side.

The models of ``throughput.py`` (identical sizes on cpesfa/Reacher-v0), each filled with
``learning_starts`` plus 400 env steps, then ``model.train(--block)`` on each in turn, ``--blocks``
times (``throughput.interleaved_seconds``): the env is left out, and interleaving the models every
few gradient steps lets a machine whose speed drifts slow them alike. Prints ms per gradient step and the
ratio of each to SAC.

    python benchmarks/gradient_step.py --blocks 400 --block 5
"""

from __future__ import annotations

import argparse

import torch as th
from throughput import interleaved_seconds, make

ALGOS = ("sac", "cpesfa_sac", "sf_sac")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--blocks", type=int, default=400, help="rounds over the models")
    parser.add_argument("--block", type=int, default=5, help="gradient steps of one model per round")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args()
    if args.blocks < 1 or args.block < 1:
        parser.error("--blocks and --block must be positive")
    th.set_num_threads(args.threads)
    models = {algo: make(algo, seed=0, optimizer_kwargs={}) for algo in ALGOS}
    for model in models.values():
        model.learn(600)  # learning_starts=200: fills the buffer and trains 400 steps
    steps = args.blocks * args.block
    elapsed = interleaved_seconds(
        models, lambda model, n: model.train(n, batch_size=model.batch_size), steps, args.block
    )
    print(f"{steps} gradient steps each, interleaved every {args.block}, {args.threads} torch thread(s):")
    for algo in ALGOS:
        ms, ratio = elapsed[algo] / steps * 1e3, elapsed[algo] / elapsed["sac"]
        print(f"  {algo:11s} {ms:6.3f} ms/step  {ratio:.3f} x SAC")


if __name__ == "__main__":
    main()
