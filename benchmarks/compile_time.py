"""How long CPeSFA-SAC's compiled gradient step takes to build, with PyTorch's compile cache cold and warm.

Each measurement is a fresh Python process (``--child``) that builds CPeSFA-SAC for
``cpesfa/Reacher-v0`` with the package's shipped settings and ``compile_update=True``, and times

* ``first``: the ``learn`` of ``learning_starts`` + 10 env steps, whose first gradient step builds the
  program without library policies (the first task of a job), and
* ``library``: after one policy joins the library, a ``learn`` of 10 env steps, whose first step builds
  the program that fits a library policy (every later task).

The first process runs with an empty ``TORCHINDUCTOR_CACHE_DIR`` (a new temporary folder: a cold
cache, as on a new machine or after the code changed); the second with the same folder, which the
first filled (a warm cache: a second run of the same code and shapes). Ten gradient steps take well
under a second; the rest is building the program.

    python benchmarks/compile_time.py --json docs/results/speed/compile_time.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from typing import Any

from outputs import add_force_argument, refuse_existing, write_result


def child() -> None:
    """Time the two programs' builds in this process; print them as one JSON line."""
    import gymnasium as gym
    import torch as th
    from throughput import with_library

    from sb3_cpesfa import CPeSFASAC, shipped_hyperparameters

    th.set_num_threads(1)
    kwargs: dict[str, Any] = shipped_hyperparameters("cpesfa_sac", "cpesfa/Reacher-v0")
    kwargs.pop("policy", None)
    model = CPeSFASAC("MlpPolicy", gym.make("cpesfa/Reacher-v0"), compile_update=True, seed=0, **kwargs)
    start = time.perf_counter()
    model.learn(model.learning_starts + 10)
    first = time.perf_counter() - start
    with_library(model, 1)
    start = time.perf_counter()
    model.learn(10, reset_num_timesteps=False)
    library = time.perf_counter() - start
    print(json.dumps({"first": first, "library": library}))


def measure(cache: str) -> dict[str, float]:
    """One child process with ``cache`` as inductor's cache folder; :return: its seconds."""
    env = {**os.environ, "TORCHINDUCTOR_CACHE_DIR": cache}
    done = subprocess.run(
        [sys.executable, __file__, "--child"], capture_output=True, text=True, env=env, check=False
    )
    if done.returncode != 0:
        raise SystemExit(f"the measuring process failed:\n{done.stderr[-2000:]}")
    return dict(json.loads(done.stdout.strip().splitlines()[-1]))


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--json", help="also write the measurement to this JSON file")
    add_force_argument(parser)
    args = parser.parse_args()
    if args.child:
        child()
        return
    refuse_existing(parser, args.force, args.json)
    with tempfile.TemporaryDirectory() as cache:
        cold = measure(cache)
        warm = measure(cache)
    for name, seconds in (("cold cache", cold), ("warm cache", warm)):
        print(
            f"{name}: first program {seconds['first']:.1f} s, library program {seconds['library']:.1f} s",
            flush=True,
        )
    write_result(args.json, {"cold": cold, "warm": warm, "threads": 1})


if __name__ == "__main__":
    main()
