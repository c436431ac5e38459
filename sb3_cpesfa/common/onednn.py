"""
Float32 matrix products of the wide layers through oneDNN instead of PyTorch's default CPU GEMM
(the policies' ``onednn_products``; docs/benchmarks.md, "Speed").

On CPUs where PyTorch's default float32 GEMM is slow for the critics' sizes (on an AMD EPYC with
AVX-512 a 128x256 by 256x256 product takes about 200 µs with it and about 110 µs with oneDNN), the
hidden-to-hidden layers of the ψ heads are computed with oneDNN's float32 kernel, forward and
backward. The arithmetic is float32 throughout, but in another summation order: the results differ
from :func:`torch.nn.functional.linear` by float rounding. The option's default, ``None``, routes the
products of a compiled gradient step (``compile_update``), which differs from the eager step by float
rounding anyway, and leaves the eager step's products to PyTorch; ``True`` routes the eager ones too.

Only products where both sides of the weight have at least :data:`MIN_WIDTH` entries go through
oneDNN (each call costs about 15 µs more, more than the smaller products take), on CPU float32
tensors only: on a GPU, or in another dtype, :func:`linear` is :func:`torch.nn.functional.linear`.

Inside a ``torch.compile`` program (CPeSFASAC's ``compile_update``) the product is the operator
``sb3_cpesfa::onednn_linear`` (the same kernel, which inductor calls as it is), differentiated by the
same backward.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch as th
from torch import nn
from torch.nn import functional as F

from sb3_cpesfa.common.utils import check_flag

#: Whether this PyTorch build has oneDNN and its dense linear operator.
ONEDNN_AVAILABLE: bool = th.backends.mkldnn.is_available() and hasattr(th.ops.mkldnn, "_linear_pointwise")
#: The smallest weight side (inputs and outputs) whose products go through oneDNN.
MIN_WIDTH = 128


def check_onednn_products(value: object) -> bool | None:
    """
    Validate the ``onednn_products`` option.

    :param value: The option's value.
    :return: The value.
    :raises ValueError: When it is not ``True``, ``False`` or ``None``, or ``True`` and this PyTorch
        build has no oneDNN.
    """
    if value is None:
        return None
    value = check_flag("onednn_products", value)
    if value and not ONEDNN_AVAILABLE:
        raise ValueError(
            "onednn_products=True needs a PyTorch build with oneDNN "
            "(torch.backends.mkldnn.is_available() is False here); leave it False."
        )
    return value


def _onednn_product(x: th.Tensor, weight: th.Tensor, bias: th.Tensor | None) -> th.Tensor:
    return th.ops.mkldnn._linear_pointwise(x, weight, bias, "none", [], "")


# The product as an operator of its own for torch.compile (the compile_update program): inductor
# calls it as it is, where it would otherwise lower oneDNN's linear to its weight-prepacking kernels,
# which need constant weights. Its gradient is _OneDNNLinear's backward: the operator has none itself.
_LIBRARY = th.library.Library("sb3_cpesfa", "DEF")
_LIBRARY.define("onednn_linear(Tensor x, Tensor weight, Tensor? bias) -> Tensor")
_LIBRARY.impl("onednn_linear", _onednn_product, "CPU")


@th.library.register_fake("sb3_cpesfa::onednn_linear")
def _onednn_product_shape(x: th.Tensor, weight: th.Tensor, bias: th.Tensor | None) -> th.Tensor:
    return x.new_empty(x.shape[0], weight.shape[0])


def _product(x: th.Tensor, weight: th.Tensor, bias: th.Tensor | None) -> th.Tensor:
    """``x @ weight.T + bias`` with oneDNN's float32 kernel (``x`` 2-D); inside ``torch.compile``
    through the operator ``sb3_cpesfa::onednn_linear`` (the same kernel)."""
    if th.compiler.is_compiling():
        return th.ops.sb3_cpesfa.onednn_linear(x, weight, bias)
    return _onednn_product(x, weight, bias)


class _OneDNNLinear(th.autograd.Function):
    """``F.linear`` on a 2-D input, forward and backward products through oneDNN. Written with
    ``setup_context``, so that ``torch.func`` transforms (the ``compile_update`` program) can apply it."""

    @staticmethod
    def forward(x: th.Tensor, weight: th.Tensor, bias: th.Tensor | None) -> th.Tensor:
        return _product(x, weight, bias)

    @staticmethod
    def setup_context(
        ctx: Any, inputs: tuple[th.Tensor, th.Tensor, th.Tensor | None], output: th.Tensor
    ) -> None:
        x, weight, bias = inputs
        ctx.save_for_backward(x, weight)
        ctx.has_bias = bias is not None

    @staticmethod
    def backward(ctx: Any, grad: th.Tensor) -> tuple[th.Tensor | None, th.Tensor | None, th.Tensor | None]:
        x, weight = ctx.saved_tensors
        # Traced by torch.compile inside torch.func's transforms, needs_input_grad is False for the
        # transform's own inputs (the parameters): every gradient is computed there, and the compiled
        # program keeps the ones it uses.
        every = th.compiler.is_compiling()
        grad_x = grad_weight = grad_bias = None
        if every or ctx.needs_input_grad[0]:
            grad_x = _product(grad, weight.t(), None)  # grad @ weight
        if every or ctx.needs_input_grad[1]:
            grad_weight = _product(grad.t(), x.t(), None)  # grad.T @ x
        if ctx.has_bias and (every or ctx.needs_input_grad[2]):
            grad_bias = grad.sum(0)
        return grad_x, grad_weight, grad_bias


def routed(onednn: bool | None) -> bool:
    """
    Whether an ``onednn_products`` setting routes the products computed now: ``True`` always, ``None``
    inside a ``torch.compile`` program (the compiled gradient step), ``False`` never.
    """
    return onednn is True or (onednn is None and th.compiler.is_compiling())


def linear(x: th.Tensor, weight: th.Tensor, bias: th.Tensor | None, onednn: bool | None) -> th.Tensor:
    """
    :func:`torch.nn.functional.linear`, with the product through oneDNN when ``onednn`` is set and the
    product qualifies (CPU float32 tensors, both weight sides at least :data:`MIN_WIDTH`).

    :param x: Inputs, shape (..., in_features).
    :param weight: Weights, shape (out_features, in_features).
    :param bias: Biases, shape (out_features,), or ``None``.
    :param onednn: Whether qualifying products go through oneDNN (``None``: in a compiled program).
    :return: ``x @ weight.T + bias``, shape (..., out_features).
    """
    if not (
        routed(onednn)
        and ONEDNN_AVAILABLE
        and min(weight.shape) >= MIN_WIDTH
        and x.device.type == "cpu"
        and x.dtype == weight.dtype == th.float32
    ):
        return F.linear(x, weight, bias)
    flat = x.reshape(-1, x.shape[-1])
    if th.is_grad_enabled() and th.compiler.is_compiling() and not flat.requires_grad:
        # Traced inside torch.func's transforms, the transform's inputs (the parameters) read
        # requires_grad False, and an autograd.Function is differentiated only through an input
        # computed in the program that needs a gradient: without one, PyTorch's own linear.
        return F.linear(x, weight, bias)
    tracked = flat.requires_grad or weight.requires_grad or (bias is not None and bias.requires_grad)
    if th.is_grad_enabled() and tracked:
        out = _OneDNNLinear.apply(flat, weight, bias)
    else:
        out = _product(flat, weight, bias)
    return out.view(*x.shape[:-1], weight.shape[0])


def mlp(layers: nn.Module | Iterable[nn.Module], x: th.Tensor, onednn: bool | None) -> th.Tensor:
    """
    Run ``layers`` on ``x`` one after the other; with ``onednn``, each plain ``nn.Linear`` through
    :func:`linear` (its module call, hooks and subclasses' ``forward`` are then skipped). Without it,
    every module is called as ``nn.Sequential`` would.

    :param layers: An ``nn.Sequential`` (its children are run), or the modules, first first.
    :param x: The input.
    :param onednn: Whether qualifying products go through oneDNN (``None``: in a compiled program).
    :return: The last module's output.
    """
    route = routed(onednn)
    for layer in layers.children() if isinstance(layers, nn.Module) else layers:
        x = linear(x, layer.weight, layer.bias, True) if route and type(layer) is nn.Linear else layer(x)
    return x
