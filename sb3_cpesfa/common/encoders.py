"""Policy representations: encoders that turn a policy into a vector χπ (paper §4.4)."""

from __future__ import annotations

import torch as th
from torch import nn

from sb3_cpesfa.common.ensemble import MLPEnsemble


def linear_layers(module: nn.Module) -> list[nn.Linear]:
    """
    The linear layers of a network, in registration order (for SB3's SAC actor: the hidden layers of
    ``latent_pi``, then ``mu``, then ``log_std``).

    :param module: The network.
    :return: Its ``nn.Linear`` submodules.
    """
    return [m for m in module.modules() if isinstance(m, nn.Linear)]


def split_dims(total: int, n_parts: int) -> list[int]:
    """
    Split ``total`` into ``n_parts`` near-equal positive sizes (the first parts get the remainder).

    :param total: The total size.
    :param n_parts: The number of parts.
    :return: The sizes.
    :raises ValueError: if ``total < n_parts``.
    """
    if total < n_parts:
        raise ValueError(
            f"A representation of size {total} cannot give each of {n_parts} actor layers a part."
        )
    base, extra = divmod(total, n_parts)
    return [base + (1 if i < extra else 0) for i in range(n_parts)]


class OPREncoder(nn.Module):
    """
    Origin Policy Representation (OPR; Tang et al. 2022, as used by CPeSFA, paper §4.4): for each
    linear layer of the actor, every output neuron's row ``[weights, bias]`` goes through that layer's
    own MLP; the outputs are mean-pooled over the layer's neurons; the layer embeddings are
    concatenated into χπ.

    The per-layer MLPs run as one :class:`~sb3_cpesfa.common.ensemble.MLPEnsemble`: rows are
    zero-padded to a common width and count, padded inputs meet weights that never learn, and padded
    rows and outputs are left out. This computes exactly the separate MLPs.

    :param layer_shapes: ``(out_features, in_features)`` of each encoded actor layer, in order.
    :param repr_dim: Size of χπ, split near-equally across the layers (see :func:`split_dims`).
    :param net_arch: Hidden sizes of each layer's MLP (paper: [32, 32]).
    :param activation_fn: Activation of the MLPs.
    """

    row_mean: th.Tensor
    out_index: th.Tensor
    row_index: th.Tensor

    def __init__(
        self,
        layer_shapes: list[tuple[int, int]],
        repr_dim: int,
        net_arch: list[int],
        activation_fn: type[nn.Module] = nn.ReLU,
    ) -> None:
        super().__init__()
        if not layer_shapes:
            raise ValueError("OPREncoder needs at least one actor layer to encode.")
        self.layer_shapes = [(int(out_f), int(in_f)) for out_f, in_f in layer_shapes]
        self.repr_dim = repr_dim
        self.layer_dims = split_dims(repr_dim, len(layer_shapes))
        self._width = max(in_f for _, in_f in self.layer_shapes) + 1
        self._rows = max(out_f for out_f, _ in self.layer_shapes)
        self.mlps = MLPEnsemble(
            len(self.layer_shapes),
            self._width,
            max(self.layer_dims),
            net_arch,
            activation_fn,
            in_features=[in_f + 1 for _, in_f in self.layer_shapes],
        )
        row_mean = th.zeros(len(self.layer_shapes), 1, self._rows)
        for i, (out_f, _) in enumerate(self.layer_shapes):
            row_mean[i, 0, :out_f] = 1.0 / out_f
        self.register_buffer("row_mean", row_mean)  # (n_layers, 1, rows): weights of each layer's mean
        # Positions of each layer's own outputs in the flattened (n_layers, max_dim) result: an integer
        # index, so that selecting them costs no nonzero() per encoding (a boolean mask would).
        width = max(self.layer_dims)
        self._equal_dims = min(self.layer_dims) == width
        out_index = th.cat([i * width + th.arange(dim) for i, dim in enumerate(self.layer_dims)])
        self.register_buffer("out_index", out_index)
        self.register_buffer("row_index", self._row_index())

    def _row_index(self) -> th.Tensor:
        """
        Where each entry of the padded rows comes from in the actor's parameters laid end to end
        (``[W_1, b_1, W_2, b_2, ..., 0]``; padding reads the final zero), so that building the rows
        is one gather instead of a concatenation and a pad per layer.
        """
        index = th.full((len(self.layer_shapes), self._rows, self._width), -1, dtype=th.long)
        offset = 0
        for i, (out_f, in_f) in enumerate(self.layer_shapes):
            index[i, :out_f, :in_f] = offset + th.arange(out_f * in_f).view(out_f, in_f)
            offset += out_f * in_f
            index[i, :out_f, in_f] = offset + th.arange(out_f)
            offset += out_f
        index[index < 0] = offset  # the zero appended after the parameters
        return index.flatten()

    def actor_rows(self, layers: list[nn.Linear]) -> th.Tensor:
        """
        The encoder's input: every neuron's row ``[weights, bias]`` of every layer, zero-padded.

        :param layers: The actor's linear layers, matching ``layer_shapes``.
        :return: The rows, shape (n_layers, max_out_features, max_in_features + 1); gradients flow
            into the layers' parameters (detach them to stop that).
        """
        return self.rows_from_parameters([t for layer in layers for t in (layer.weight, layer.bias)])

    def rows_from_parameters(self, tensors: list[th.Tensor]) -> th.Tensor:
        """
        The encoder's input from an actor's parameters given as tensors, ``[W_1, b_1, W_2, b_2, ...]``
        in the order of ``layer_shapes`` (a stored snapshot of an actor encodes as the live one).

        :param tensors: Each layer's weight and bias.
        :return: The rows, shape (n_layers, max_out_features, max_in_features + 1).
        """
        flat = th.cat([*(t.reshape(-1) for t in tensors), self.row_mean.new_zeros(1)])
        return flat.index_select(0, self.row_index).view(len(self.layer_shapes), self._rows, self._width)

    def encode(self, rows: th.Tensor) -> th.Tensor:
        """
        χπ from the rows of :meth:`actor_rows` (an encoder and its target can share one set of rows).

        :param rows: The actor's rows, shape (n_layers, max_out_features, max_in_features + 1).
        :return: χπ, shape (repr_dim,).
        """
        pooled = th.bmm(self.row_mean, self.mlps(rows))  # (n_layers, 1, max_dim): mean over real rows
        if self._equal_dims:  # no padded outputs to leave out
            return pooled.view(-1)
        return pooled.view(-1).index_select(0, self.out_index)  # (repr_dim,), layer by layer

    def encode_many(self, rows: th.Tensor) -> th.Tensor:
        """
        χ of several policies at once (one batched pass of the per-layer MLPs over all their rows).

        :param rows: The policies' rows, shape (n_policies, n_layers, max_out_features, max_in_features + 1).
        :return: χ of each policy, shape (n_policies, repr_dim); row ``i`` equals ``encode(rows[i])``
            up to float rounding.
        """
        n_policies, n_layers = rows.shape[:2]
        stacked = rows.transpose(0, 1).reshape(n_layers, n_policies * self._rows, self._width)
        out = self.mlps(stacked).view(n_layers, n_policies, self._rows, -1)
        pooled = th.einsum("lr,lpro->plo", self.row_mean[:, 0], out)  # mean over each layer's real rows
        flat = pooled.reshape(n_policies, -1)
        return flat if self._equal_dims else flat.index_select(1, self.out_index)

    def forward(self, layers: list[nn.Linear], detach: bool = True) -> th.Tensor:
        """
        Encode a policy given its linear layers.

        :param layers: The actor's linear layers, matching ``layer_shapes``.
        :param detach: Stop gradients into the actor's parameters (they still reach the encoder).
        :return: χπ, shape (repr_dim,).
        """
        rows = self.actor_rows(layers)
        return self.encode(rows.detach() if detach else rows)
