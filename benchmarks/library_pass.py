"""Cost of one gradient step with library training, and of ``clip_psi_targets``.

The models of ``throughput.py`` (identical sizes on cpesfa/Reacher-v0), each filled with 700 env
steps; ``model.train(5)`` on each in turn (``throughput.interleaved_seconds``), so a drifting machine
slows them alike:

* ``library``: CPeSFA-SAC with 8 library policies (as after 8 tasks) and ``library_training``: the
  current actor and the fitted library policy through the encoder and the critic in one batch;
* ``clip on`` / ``clip off``: CPeSFA-SAC without a library, ``clip_psi_targets`` on (the default) and off.

    python benchmarks/library_pass.py --steps 1500
"""

from __future__ import annotations

import argparse

import torch as th
from throughput import interleaved_seconds, make, with_library


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--steps", type=int, default=1500, help="timed gradient steps per model")
    args = parser.parse_args()
    th.set_num_threads(1)
    off = make("cpesfa_sac", 0)
    off.clip_psi_targets = False
    models = {
        "library": with_library(make("cpesfa_sac", 0)),
        "clip on": make("cpesfa_sac", 0),
        "clip off": off,
    }
    for model in models.values():
        model.learn(700)
    elapsed = interleaved_seconds(models, lambda m, n: m.train(n, batch_size=m.batch_size), args.steps, 5)
    for name, seconds in elapsed.items():
        print(f"{name}: {1000 * seconds / args.steps:.2f} ms per gradient step")


if __name__ == "__main__":
    main()
