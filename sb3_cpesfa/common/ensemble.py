"""Several MLPs of the same shape evaluated in one batched pass (``baddbmm`` over members)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import torch as th
from torch import nn


class MLPEnsemble(nn.Module):
    """
    ``n_members`` independent MLPs ``in_dim -> net_arch -> out_dim``, evaluated together: member ``i``
    maps ``x[i]`` with its own weights. OPR needs one small MLP per actor layer, run three times per
    gradient step: as an ensemble that is a few tensor operations instead of one module call per layer
    and member.

    A member may use only the first ``in_features[i]`` inputs: the caller pads the rest of its input
    with zeros, so that the other first-layer weights have no effect and get a zero gradient (their
    gradient is input x error). Every member is initialised as ``nn.Linear`` with its true fan-in.

    :param n_members: Number of MLPs.
    :param in_dim: Input size (the largest member's when padded).
    :param out_dim: Output size.
    :param net_arch: Hidden layer sizes.
    :param activation_fn: Activation after every hidden layer.
    :param in_features: Inputs each member really uses, the rest being zero (default: all ``in_dim``).
    """

    def __init__(
        self,
        n_members: int,
        in_dim: int,
        out_dim: int,
        net_arch: Sequence[int],
        activation_fn: type[nn.Module] = nn.ReLU,
        in_features: Sequence[int] | None = None,
    ) -> None:
        super().__init__()
        used = [in_dim] * n_members if in_features is None else [int(n) for n in in_features]
        if len(used) != n_members or any(not 0 < n <= in_dim for n in used):
            raise ValueError(
                f"in_features must give each of {n_members} members a size in 1..{in_dim}, got {used}."
            )
        self.n_members = n_members
        self.activation = activation_fn()
        sizes = [in_dim, *net_arch, out_dim]
        # All weights and biases live in one flat parameter; forward() takes views of it. One tensor
        # instead of two per layer keeps the optimizer step and the polyak update cheap.
        self._shapes: list[tuple[tuple[int, int, int], tuple[int, int, int]]] = []
        chunks = []
        for k, (fan_in, fan_out) in enumerate(itertools.pairwise(sizes)):
            weight = th.zeros(n_members, fan_in, fan_out)
            bias = th.zeros(n_members, 1, fan_out)
            for i in range(n_members):
                true_in = used[i] if k == 0 else fan_in
                bound = 1.0 / math.sqrt(true_in)  # nn.Linear's default initialisation
                nn.init.uniform_(weight[i, :true_in], -bound, bound)
                nn.init.uniform_(bias[i], -bound, bound)
            self._shapes.append((tuple(weight.shape), tuple(bias.shape)))  # type: ignore[arg-type]
            chunks += [weight.flatten(), bias.flatten()]
        self._sizes = [len(c) for c in chunks]
        self.flat_params = nn.Parameter(th.cat(chunks))

    def layers(self) -> list[tuple[th.Tensor, th.Tensor]]:
        """
        The (weight, bias) views of each layer: shapes (n_members, fan_in, fan_out), (n_members, 1, fan_out).

        :return: The views, first layer first.
        """
        parts = th.split(self.flat_params, self._sizes)
        return [
            (parts[2 * k].view(w_shape), parts[2 * k + 1].view(b_shape))
            for k, (w_shape, b_shape) in enumerate(self._shapes)
        ]

    def forward(self, x: th.Tensor) -> th.Tensor:
        """
        :param x: Inputs, shape (n_members, batch, in_dim), or (batch, in_dim) shared by all members.
        :return: Outputs, shape (n_members, batch, out_dim).
        """
        if x.dim() == 2:
            x = x.unsqueeze(0).expand(self.n_members, -1, -1)
        layers = self.layers()
        last = len(layers) - 1
        for k, (weight, bias) in enumerate(layers):
            x = th.baddbmm(bias, x, weight)
            if k < last:
                x = self.activation(x)
        return x
