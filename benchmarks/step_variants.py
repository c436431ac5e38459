"""Ways to a faster gradient step: another GEMM (process-wide, or onednn_products=True), torch.compile.

The models of ``throughput.py`` (identical sizes on cpesfa/Reacher-v0, one thread), each filled with
``learning_starts`` plus 400 env steps, then ``model.train(--block)`` on each variant in turn,
``--blocks`` times (``throughput.interleaved_seconds``; the env is left out, as in
``gradient_step.py``). The variants:

* ``sac`` and ``cpesfa_sac``: as shipped (float32 products through PyTorch's default, MKL's sgemm);
* ``… + oneDNN GEMM``: the same with ``torch.backends.mkldnn.matmul.fp32_precision = "bf16"`` set
  for the variant's turns only. It sends float32 products to oneDNN and allows it to compute them in
  bfloat16; whether it does depends on the CPU (``ONEDNN_VERBOSE=1`` names the kernel:
  ``brg_matmul:avx512_core`` with float32 tensors is its float32 kernel). The script prints whether
  this CPU has AMX and how far one product is from float64 with each GEMM, which tells the two apart;
* ``cpesfa_sac + onednn_products``: the package's option, the critic's products of both sides at least
  128 through oneDNN's float32 kernel (``torch.ops.mkldnn._linear_pointwise``) and every other
  product as shipped; unlike the process-wide setting above it never allows bfloat16;
* ``cpesfa_sac with 8 library policies`` and ``… + onednn_products``: the same two with a library of 8
  actors (``throughput.with_library``), as from the ninth task of a schedule on, library training on;
* ``cpesfa_sac + compiled modules``: ``torch.compile`` (default mode) of the critic's, the target
  critic's and the actor's ``action_log_prob`` forward passes;
* ``cpesfa_sac + compiled step``: ``torch.compile`` of the whole ``_train_step`` (graph breaks at
  the optimizers' steps, ``.item()`` and the backward passes).

Compilation happens in the warm-up (untimed; its seconds are printed). Before the timing, one
128x256 by 256x256 product, the size of the critic's hidden layer, is timed alone with each GEMM, and
with JAX's (jitted, one XLA thread) when JAX is installed (the ``sbx`` extra); ``--products-only``
stops there.

    python benchmarks/step_variants.py --blocks 300 --block 5
"""

from __future__ import annotations

import argparse
import importlib.util
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import torch as th
from throughput import ONEDNN as ONEDNN_PRODUCTS
from throughput import interleaved_seconds, make, use_one_xla_thread, with_library

#: The setting that routes float32 products to oneDNN.
ONEDNN = "bf16"
#: PyTorch's default: float32 products through MKL.
DEFAULT = "ieee"


@contextmanager
def gemm(precision: str) -> Iterator[None]:
    """``torch.backends.mkldnn.matmul.fp32_precision`` (not in torch's type stubs) set to ``precision``
    inside, PyTorch's default after."""
    th.backends.mkldnn.matmul.fp32_precision = precision  # type: ignore[attr-defined]
    try:
        yield
    finally:
        th.backends.mkldnn.matmul.fp32_precision = DEFAULT  # type: ignore[attr-defined]


def product_time(precision: str, n: int = 400) -> tuple[float, float]:
    """
    One product of the critic's hidden-layer size, timed alone.

    :param precision: ``torch.backends.mkldnn.matmul.fp32_precision`` while it runs.
    :param n: Repetitions.
    :return: Microseconds per product and its largest error relative to float64 (of the largest
        entry).
    """
    generator = th.Generator().manual_seed(0)
    x = th.randn(128, 256, generator=generator)
    w = th.randn(256, 256, generator=generator) / 16
    exact = x.double() @ w.double()
    with gemm(precision):
        error = ((x @ w).double() - exact).abs().max().item() / exact.abs().max().item()
        for _ in range(20):
            x @ w
        start = time.perf_counter()
        for _ in range(n):
            x @ w
        return (time.perf_counter() - start) / n * 1e6, error


def jax_product_time(n: int = 1000) -> float | None:
    """
    The same product jitted in JAX on one XLA thread (SBX's GEMM), or ``None`` without JAX.

    :param n: Repetitions.
    :return: Microseconds per product.
    """
    if importlib.util.find_spec("jax") is None:
        return None
    use_one_xla_thread()
    import jax
    import numpy as np

    generator = np.random.default_rng(0)
    x = jax.numpy.asarray(generator.standard_normal((128, 256), dtype=np.float32))
    w = jax.numpy.asarray(generator.standard_normal((256, 256), dtype=np.float32) / 16)
    product = jax.jit(lambda a, b: a @ b)
    product(x, w).block_until_ready()  # compiles
    start = time.perf_counter()
    for _ in range(n):
        y = product(x, w)
    y.block_until_ready()
    return (time.perf_counter() - start) / n * 1e6


class Variant:
    """
    A model and how its gradient steps run.

    :param model: The model (warmed up by :meth:`warm_up`).
    :param precision: The float32 GEMM setting for its turns.
    :param compile_parts: What of it to compile: ``""``, ``"modules"`` or ``"step"``.
    """

    def __init__(self, model: Any, precision: str = DEFAULT, compile_parts: str = "") -> None:
        self.model = model
        self.precision = precision
        self.compile_parts = compile_parts

    def warm_up(self) -> float:
        """Fill the buffer, train, compile what is compiled; :return: seconds of compilation."""
        self.model.learn(600)  # learning_starts=200: fills the buffer and trains 400 steps
        if self.compile_parts == "modules":
            for critic in (self.model.critic, self.model.critic_target):
                critic.forward = th.compile(critic.forward)
            self.model.actor.action_log_prob = th.compile(self.model.actor.action_log_prob)
        elif self.compile_parts == "step":
            self.model._train_step = th.compile(self.model._train_step)
        start = time.perf_counter()
        self.train(20)  # the first calls compile (and recompile for the shapes seen)
        return time.perf_counter() - start if self.compile_parts else 0.0

    def train(self, n: int) -> None:
        """``n`` gradient steps under this variant's GEMM setting."""
        with gemm(self.precision):
            self.model.train(n, batch_size=self.model.batch_size)


VARIANTS: dict[str, Callable[[], Variant]] = {
    "sac": lambda: Variant(make("sac", 0, optimizer_kwargs={})),
    "sac + oneDNN GEMM": lambda: Variant(make("sac", 0, optimizer_kwargs={}), ONEDNN),
    "cpesfa_sac": lambda: Variant(make("cpesfa_sac", 0)),
    "cpesfa_sac + oneDNN GEMM": lambda: Variant(make("cpesfa_sac", 0), ONEDNN),
    "cpesfa_sac + onednn_products": lambda: Variant(make(ONEDNN_PRODUCTS, 0)),
    "cpesfa_sac with 8 library policies": lambda: Variant(with_library(make("cpesfa_sac", 0))),
    "cpesfa_sac with 8 library policies + onednn_products": lambda: Variant(
        with_library(make(ONEDNN_PRODUCTS, 0))
    ),
    "cpesfa_sac + compiled modules": lambda: Variant(make("cpesfa_sac", 0), compile_parts="modules"),
    "cpesfa_sac + compiled step": lambda: Variant(make("cpesfa_sac", 0), compile_parts="step"),
}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--blocks", type=int, default=300, help="rounds over the variants")
    parser.add_argument("--block", type=int, default=5, help="gradient steps of one variant per round")
    parser.add_argument(
        "--variants", default=",".join(VARIANTS), help="comma-separated variants to time (default: all)"
    )
    parser.add_argument("--products-only", action="store_true", help="time the products alone, no steps")
    args = parser.parse_args()
    if args.blocks < 1 or args.block < 1:
        parser.error("--blocks and --block must be positive")
    names = [name.strip() for name in args.variants.split(",")]
    unknown = [name for name in names if name not in VARIANTS]
    if unknown:
        parser.error(f"unknown variant(s) {unknown}; choose from {list(VARIANTS)}")
    th.set_num_threads(1)
    amx = th.cpu._is_amx_tile_supported()
    print(f"torch {th.__version__}, 1 thread, CPU with AMX: {amx}")
    for name, precision in (("MKL (default)", DEFAULT), ("oneDNN", ONEDNN)):
        micros, error = product_time(precision)
        print(f"one 128x256 @ 256x256 product, {name}: {micros:.1f} us, relative error {error:.1e}")
    jax_micros = jax_product_time()
    if jax_micros is not None:
        print(f"one 128x256 @ 256x256 product, JAX (jit, one XLA thread): {jax_micros:.1f} us")
    if args.products_only:
        return
    variants = {name: VARIANTS[name]() for name in names}
    for name, variant in variants.items():
        seconds = variant.warm_up()
        if seconds:
            print(f"{name}: first 20 gradient steps (compiling) {seconds:.1f} s")
    steps = args.blocks * args.block
    elapsed = interleaved_seconds(variants, lambda variant, n: variant.train(n), steps, args.block)
    print(f"\n{steps} gradient steps each, interleaved every {args.block}:\n")
    print("| variant | ms per gradient step | vs the same algorithm as shipped |")
    print("|---|---|---|")
    for name, seconds in elapsed.items():
        base = elapsed.get(name.split(" + ")[0])
        ratio = "—" if base is None else f"{seconds / base:.3f}x"
        print(f"| {name} | {seconds / steps * 1e3:.2f} | {ratio} |")


if __name__ == "__main__":
    main()
