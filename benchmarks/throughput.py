"""Throughput: SB3 SAC, CPeSFASAC and (when ``sbx-rl`` is installed) SBX's SAC on cpesfa/Reacher-v0.

All use the same sizes and settings, those ``cpesfa train --env reacher`` trains CPeSFA-SAC with
(actor [64, 64], critic [256, 256], lr 3e-4, batch 256, gamma 0.95; ``--paper``: the paper's Table 2,
lr 1e-3 and batch 128), one training env, one gradient step per env step, the same thread count
(``--threads``: torch's threads, and JAX's when SBX runs: XLA's CPU thread pool is cut to one thread
when it is 1). Each
repeat builds the models (seed = the repeat's index), warms them up (learning_starts plus a few
hundred training steps, untimed; for SBX also its JIT compilation), then times ``--steps`` env steps of
``learn`` for each, taking turns every ``--block`` steps with the order reversed every other turn: a
machine whose speed drifts over seconds then slows all alike. Prints each repeat's steps/s and
ratios, the median steps/s of each algorithm and the median of the repeats' ratios to SB3 SAC.

Every algorithm runs at its package's defaults: CPeSFASAC with the fused Adam it builds by default
and the gradient step its ``compile_update="auto"`` chooses for the main job (a ``learn`` of
:data:`MAIN_JOB_STEPS` steps: compiled on the CPU where inductor's C++ compiler is there), SB3 SAC
with PyTorch's default Adam (its per-tensor loop on the CPU). ``cpesfa_sac_eager`` is CPeSFASAC with
``compile_update=False``, the eager step, timed in the same turns. ``--fused-adam`` gives SB3 SAC
the fused Adam too, which measures what is left once that is equal. ``--onednn`` adds CPeSFASAC with
``onednn_products=True`` and the eager step (the critic's wide products through oneDNN; another
rounding), in the same turns, as ``cpesfa_sac_onednn``; ``--compile`` CPeSFASAC with
``compile_update=True`` and ``onednn_products=False`` (the compiled step with PyTorch's products;
compiled in the warm-up, untimed) as ``cpesfa_sac_compiled``; both flags also add
``compile_update=True`` with ``onednn_products=True``, ``cpesfa_sac_compiled_onednn``.

    python benchmarks/throughput.py --steps 2000 --repeats 5 --json docs/results/throughput.json

``--library N`` measures a later task of a multi-task job instead: before timing, every CPeSFASAC
model takes N snapshots into its policy library (:func:`with_library`, in the warm-up), so that its
gradient steps also fit one library policy (``library_training``, ``library_batch=1``, the defaults),
in one gradient step of every ``library_train_freq`` (CPeSFASAC's default; ``--library-train-freq N``:
of every N); SB3 SAC and SBX are as before.

``--device cuda`` runs SB3 SAC and CPeSFASAC (and the ``--onednn``/``--compile`` variants) on CUDA;
SBX is then left out (JAX picks its own device). Every timed block ends with a CUDA synchronisation,
so no queued GPU work is left out of a block's time.

    python benchmarks/throughput.py --device cuda --steps 2000 --repeats 3 --compile --json cuda.json

``--json`` writes the measurement for ``cpesfa report --throughput`` (its figure and table).
"""

from __future__ import annotations

import argparse
import importlib.util
import inspect
import json
import os
import platform
import shlex
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import torch as th
from outputs import add_force_argument, refuse_existing, script_provenance
from stable_baselines3 import SAC

import sb3_cpesfa  # noqa: F401  (registers the environments)
from sb3_cpesfa import CPeSFASAC
from sb3_cpesfa.common.gradient_step import resolve_compile
from sb3_cpesfa.experiment.errors import ConfigError
from sb3_cpesfa.experiment.options import check_device

SIZES = {"net_arch": {"pi": [64, 64], "qf": [256, 256]}}
COMMON: dict[str, Any] = {"learning_rate": 3e-4, "batch_size": 256, "gamma": 0.95, "learning_starts": 300}
#: The paper's Table 2 settings (``--paper``).
PAPER: dict[str, Any] = {"learning_rate": 1e-3, "batch_size": 128}
#: The env steps of the main job (``cpesfa train --env reacher --tasks 1-9``), for which the default
#: ``cpesfa_sac`` row chooses its gradient step as ``compile_update="auto"`` would.
MAIN_JOB_STEPS = 9 * 5000
#: CPeSFASAC's library options of the run (``--library-train-freq``).
LIBRARY_OPTIONS: dict[str, Any] = {}
#: CPeSFASAC with ``compile_update=False``, the eager step.
EAGER = "cpesfa_sac_eager"
#: SBX's SAC, measured when ``sbx-rl`` is installed (``pip install -e ".[sbx]"``).
SBX = "sbx_sac"
#: CPeSFASAC with ``policy_kwargs=dict(onednn_products=True)`` (``--onednn``).
ONEDNN = "cpesfa_sac_onednn"
#: CPeSFASAC with ``compile_update=True`` (``--compile``).
COMPILED = "cpesfa_sac_compiled"
#: CPeSFASAC with both (``--compile --onednn``).
COMPILED_ONEDNN = "cpesfa_sac_compiled_onednn"
#: XLA's flags for one CPU thread (its CPU backend otherwise uses every core).
ONE_XLA_THREAD = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"


def use_one_xla_thread() -> None:
    """Add :data:`ONE_XLA_THREAD` to ``XLA_FLAGS``; call it before JAX starts its CPU backend."""
    flags = os.environ.get("XLA_FLAGS", "")
    if ONE_XLA_THREAD not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {ONE_XLA_THREAD}".strip()


def make(algo: str, seed: int, optimizer_kwargs: dict[str, Any] | None = None, device: str = "cpu") -> Any:
    """
    Build a model with the identical sizes.

    :param algo: ``sac``, ``cpesfa_sac`` (CPeSFASAC as the main job runs it), ``cpesfa_sac_eager``
        (``compile_update=False``), ``sf_sac`` (eager, without a policy representation),
        ``cpesfa_sac_onednn`` (eager, ``onednn_products=True``), ``cpesfa_sac_compiled``
        (``compile_update=True``, ``onednn_products=False``), ``cpesfa_sac_compiled_onednn`` (both
        ``True``) or ``sbx_sac``.
    :param seed: The seed.
    :param optimizer_kwargs: The torch optimizer's arguments (default: each package's own).
    :param device: The PyTorch device of the SB3 and CPeSFASAC models (SBX: JAX's own choice).
    :return: The model.
    """
    env = gym.make("cpesfa/Reacher-v0")
    policy_kwargs: dict[str, Any] = dict(SIZES)
    if optimizer_kwargs is not None:
        policy_kwargs["optimizer_kwargs"] = optimizer_kwargs
    if algo == SBX:
        from sbx import SAC as SBXSAC

        return SBXSAC("MlpPolicy", env, policy_kwargs=SIZES, seed=seed, **COMMON)
    if algo == "sac":
        return SAC("MlpPolicy", env, policy_kwargs=policy_kwargs, seed=seed, device=device, **COMMON)
    if algo == "sf_sac":  # the ablation without a policy representation
        policy_kwargs["repr_dim"] = 0
    if algo in (ONEDNN, COMPILED_ONEDNN, COMPILED):
        policy_kwargs["onednn_products"] = algo != COMPILED
    model = CPeSFASAC(
        "MlpPolicy", env, policy_kwargs=policy_kwargs, seed=seed, device=device, **COMMON, **LIBRARY_OPTIONS
    )
    # What compile_update="auto" chooses for the main job (each timed block is a short learn of its own).
    main_job = resolve_compile("auto", model.device, MAIN_JOB_STEPS, model._compile_refusal)
    model.compile_update = {"cpesfa_sac": main_job, COMPILED: True, COMPILED_ONEDNN: True}.get(algo, False)
    return model


def variant_timing_parser(description: str | None) -> argparse.ArgumentParser:
    """
    The command line of a script that times variants of one model in alternating blocks:
    ``--steps`` (timed env steps per variant) and ``--block`` (env steps of one variant per turn);
    parse it with :func:`parse_variant_timing`.

    :param description: The script's docstring.
    :return: The parser, for more arguments.
    """
    parser = argparse.ArgumentParser(
        description=description, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--steps", type=int, default=1000, help="timed env steps per variant")
    parser.add_argument("--block", type=int, default=250, help="env steps of one variant before switching")
    return parser


def parse_variant_timing(parser: argparse.ArgumentParser) -> argparse.Namespace:
    """:return: The arguments of a :func:`variant_timing_parser` parser (an error for a bad size)."""
    args = parser.parse_args()
    if args.steps < 1 or args.block < 1:
        parser.error("--steps and --block must be positive")
    return args


def interleaved_seconds(
    models: dict[str, Any], run: Callable[[Any, int], object], total: int, block: int
) -> dict[str, float]:
    """
    Time ``run(model, n)`` for ``total`` units (env steps, gradient steps) of every model, taken in
    turns of ``block`` units with the order reversed every other turn: a machine whose speed drifts
    over seconds then slows all models alike.

    :return: Seconds per model.
    """
    elapsed = dict.fromkeys(models, 0.0)
    names = list(models)
    for k, done in enumerate(range(0, total, block)):
        n = min(block, total - done)
        for name in names if k % 2 == 0 else names[::-1]:
            start = time.perf_counter()
            run(models[name], n)
            elapsed[name] += time.perf_counter() - start
    return elapsed


def with_library(model: Any, size: int = 8) -> Any:
    """The model with ``size`` actors in its library (snapshots 1 step apart, under distinct tasks)."""
    for k in range(size):
        model.num_timesteps += 1  # one snapshot per step and task
        model.set_task([1.0 if i == k % model.phi_dim else 0.0 for i in range(model.phi_dim)])
        model.snapshot_policy()
    model.set_task([1.0] + [0.0] * (model.phi_dim - 1))
    return model


def steps_per_second(
    algos: list[str],
    steps: int,
    block: int,
    seed: int,
    sac_optimizer_kwargs: dict[str, Any] | None,
    library: int = 0,
    device: str = "cpu",
) -> dict[str, float]:
    """
    One repeat: the models warmed up untimed, then ``steps`` env steps (each with one gradient step)
    of each, timed in alternating blocks.

    :param algos: The algorithms.
    :param steps: Timed env steps per model.
    :param block: Env steps per turn.
    :param seed: The models' seed.
    :param sac_optimizer_kwargs: SB3 SAC's optimizer arguments (default: PyTorch's Adam defaults).
    :param library: Policies in each CPeSFASAC model's library (:func:`with_library`, then 100 more
        steps, in which a compiled model compiles its program of a library step; 0: none).
    :param device: The models' PyTorch device.
    :return: Steps/s per algorithm.
    """
    models = {
        algo: make(algo, seed, sac_optimizer_kwargs if algo == "sac" else None, device) for algo in algos
    }
    for model in models.values():
        model.learn(500)
        if library and isinstance(model, CPeSFASAC):
            with_library(model, library).learn(100, reset_num_timesteps=False)
    on_cuda = resolve_device(device).type == "cuda"

    def run(model: Any, n: int) -> None:
        model.learn(n, reset_num_timesteps=False)
        if on_cuda:
            th.cuda.synchronize()

    elapsed = interleaved_seconds(models, run, steps, block)
    return {algo: steps / seconds for algo, seconds in elapsed.items()}


def default_compiles(device: str) -> bool:
    """Whether the ``cpesfa_sac`` row (the main job's default) runs the compiled step on ``device``."""
    model = make("cpesfa_sac", 0, None, device)
    return bool(model.compile_update)


def resolve_device(device: str) -> th.device:
    """``device`` as SB3 resolves it (``auto``: CUDA when there is one)."""
    return th.device(("cuda" if th.cuda.is_available() else "cpu") if device == "auto" else device)


def device_name(device: str) -> str:
    """``device`` as recorded: for CUDA with the GPU's name, e.g. ``cuda (NVIDIA H100 80GB HBM3)``."""
    resolved = resolve_device(device)
    return f"{resolved} ({th.cuda.get_device_name(resolved)})" if resolved.type == "cuda" else str(resolved)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--steps", type=int, default=2000, help="timed env steps per run")
    parser.add_argument("--repeats", type=int, default=5, help="repeats (each: every algorithm, new models)")
    parser.add_argument("--block", type=int, default=250, help="env steps of one algorithm before switching")
    parser.add_argument("--threads", type=int, default=1, help="torch (and JAX) threads for all")
    parser.add_argument("--fused-adam", action="store_true", help="give SB3 SAC Adam(fused=True) too")
    parser.add_argument("--paper", action="store_true", help="the paper's lr 1e-3 and batch 128 for all")
    parser.add_argument("--no-sbx", action="store_true", help="leave SBX out even when it is installed")
    parser.add_argument("--onednn", action="store_true", help="also CPeSFASAC with onednn_products=True")
    parser.add_argument("--compile", action="store_true", help="also CPeSFASAC with compile_update=True")
    parser.add_argument(
        "--library", type=int, default=0, help="policies in CPeSFASAC's library while timed (a later task)"
    )
    parser.add_argument(
        "--library-train-freq",
        type=int,
        default=None,
        help="CPeSFASAC's library_train_freq (with --library; default: CPeSFASAC's)",
    )
    parser.add_argument("--device", default="cpu", help="PyTorch device of SB3 SAC and CPeSFASAC (e.g. cuda)")
    parser.add_argument("--json", help="also write the measurement to this JSON file (for cpesfa report)")
    add_force_argument(parser)
    args = parser.parse_args()
    try:
        check_device(args.device)
    except ConfigError as err:
        parser.error(str(err))
    refuse_existing(parser, args.force, args.json)
    if args.steps < 1 or args.repeats < 1 or args.block < 1 or args.threads < 1:
        parser.error("--steps, --repeats, --block and --threads must be positive")
    if args.library_train_freq is None:
        args.library_train_freq = inspect.signature(CPeSFASAC).parameters["library_train_freq"].default
    if args.library_train_freq < 1:
        parser.error("--library-train-freq must be positive")
    LIBRARY_OPTIONS["library_train_freq"] = args.library_train_freq
    if not 0 <= args.library <= 16:
        parser.error("--library must be between 0 and 16 (CPeSFASAC's library_size)")
    th.set_num_threads(args.threads)
    if args.paper:
        COMMON.update(PAPER)
    algos = ["sac", "cpesfa_sac", EAGER]
    algos += [*([ONEDNN] if args.onednn else []), *([COMPILED] if args.compile else [])]
    if args.onednn and args.compile:
        algos.append(COMPILED_ONEDNN)
    sbx_here = resolve_device(args.device).type == "cpu" and importlib.util.find_spec("sbx") is not None
    if not args.no_sbx and sbx_here:
        if args.threads == 1:
            use_one_xla_thread()
        algos.append(SBX)
    sac_kwargs = {"fused": True} if args.fused_adam else None
    results: dict[str, list[float]] = {algo: [] for algo in algos}
    ratios: dict[str, list[float]] = {algo: [] for algo in algos if algo != "sac"}
    for repeat in range(args.repeats):
        run = steps_per_second(algos, args.steps, args.block, repeat, sac_kwargs, args.library, args.device)
        for algo in algos:
            results[algo].append(run[algo])
        for algo in ratios:
            ratios[algo].append(run[algo] / run["sac"])
        shown = "  ".join(f"{algo} {run[algo]:6.1f}" for algo in algos)
        shown_ratios = "  ".join(f"{algo}/sac {values[-1]:.3f}" for algo, values in ratios.items())
        print(f"run {repeat + 1}/{args.repeats}  {shown} steps/s  {shown_ratios}", flush=True)
    median = {algo: statistics.median(values) for algo, values in results.items()}
    median_ratios = {algo: statistics.median(values) for algo, values in ratios.items()}
    adam = "Adam(fused=True)" if args.fused_adam else "Adam (torch default)"
    library = f", CPeSFASAC with {args.library} library policies" if args.library else ""
    step = "compiled" if default_compiles(args.device) else "eager"
    print(
        f"\nmedian over {args.repeats} runs of {args.steps} steps in blocks of {args.block}, "
        f"{args.threads} thread(s), device {device_name(args.device)}, SB3 SAC with {adam}{library}, "
        f"lr {COMMON['learning_rate']}, batch {COMMON['batch_size']}; cpesfa_sac's default step: {step}:"
    )
    for algo in algos:
        ratio = f"  ratio to SB3 SAC {median_ratios[algo]:.3f}" if algo in median_ratios else ""
        print(f"  {algo:18s} {median[algo]:7.1f} steps/s{ratio}")
    if args.json:
        record = {
            "provenance": script_provenance(),
            "runs": results,
            "median": median,
            "ratio": median_ratios["cpesfa_sac"],
            "ratios": ratios["cpesfa_sac"],
            "ratios_to_sac": median_ratios,
            "ratio_ranges": {algo: [min(values), max(values)] for algo, values in ratios.items()},
            "block": args.block,
            "threads": args.threads,
            "steps": args.steps,
            "repeats": args.repeats,
            "fused_adam": args.fused_adam,
            "settings": dict(COMMON),
            "default_step": "compiled" if default_compiles(args.device) else "eager",
            "library": args.library,
            "library_train_freq": args.library_train_freq,
            "device": device_name(args.device),
            "command": shlex.join(["python", "benchmarks/throughput.py", *sys.argv[1:]]),
            "machine": f"{platform.processor() or platform.machine()}, torch {th.__version__}",
        }
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump(record, handle, indent=2)
            handle.write("\n")


if __name__ == "__main__":
    main()
