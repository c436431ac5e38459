"""OPR encoder: exact per-layer MLPs, mean pooling over neurons, the representation split."""

from __future__ import annotations

import pytest
import torch as th
from torch import nn

from sb3_cpesfa.common.encoders import OPREncoder, linear_layers, split_dims
from sb3_cpesfa.common.ensemble import MLPEnsemble


def actor_like() -> list[nn.Linear]:
    th.manual_seed(0)
    return [nn.Linear(6, 16), nn.Linear(16, 16), nn.Linear(16, 2), nn.Linear(16, 2)]


def reference_encoding(encoder: OPREncoder, layers: list[nn.Linear]) -> th.Tensor:
    """Each layer's rows through that layer's own MLP (weights taken from the ensemble), then the mean."""
    parts = []
    views = encoder.mlps.layers()
    for i, layer in enumerate(layers):
        x = th.cat([layer.weight, layer.bias[:, None]], dim=1)
        for k, (weight, bias) in enumerate(views):
            x = x @ (weight[i, : x.shape[1]] if k == 0 else weight[i]) + bias[i]
            if k < len(views) - 1:
                x = th.relu(x)
        parts.append(x.mean(dim=0)[: encoder.layer_dims[i]])
    return th.cat(parts)


def test_encoding_equals_separate_per_layer_mlps() -> None:
    layers = actor_like()
    encoder = OPREncoder([(m.out_features, m.in_features) for m in layers], 18, [32, 32])
    assert encoder.layer_dims == [5, 5, 4, 4]
    chi = encoder(layers)
    assert chi.shape == (18,)
    th.testing.assert_close(chi, reference_encoding(encoder, layers), rtol=0, atol=1e-6)


def test_encoding_is_invariant_to_the_order_of_a_layers_neurons() -> None:
    layers = actor_like()
    encoder = OPREncoder([(m.out_features, m.in_features) for m in layers], 8, [16])
    before = encoder(layers)
    with th.no_grad():
        perm = th.randperm(layers[2].out_features)
        layers[2].weight.copy_(layers[2].weight[perm])
        layers[2].bias.copy_(layers[2].bias[perm])
    th.testing.assert_close(encoder(layers), before)


def test_padding_weights_get_no_gradient_and_the_actor_is_detached_by_default() -> None:
    layers = actor_like()
    encoder = OPREncoder([(m.out_features, m.in_features) for m in layers], 8, [16])
    encoder(layers).sum().backward()
    first_weight = encoder.mlps.layers()[0][0]
    grad = encoder.mlps.flat_params.grad
    assert grad is not None and grad.abs().sum() > 0
    first_grad = grad[: first_weight.numel()].view_as(first_weight)
    assert first_grad[0, 7:].abs().max() == 0  # layer 0 has 6 inputs + bias; the rest is padding
    assert all(m.weight.grad is None for m in layers)
    encoder(layers, detach=False).sum().backward()
    assert all(m.weight.grad is not None and m.weight.grad.abs().sum() > 0 for m in layers)


def test_split_dims_and_errors() -> None:
    assert split_dims(16, 4) == [4, 4, 4, 4]
    assert split_dims(10, 4) == [3, 3, 2, 2]
    with pytest.raises(ValueError, match="cannot give each of 4"):
        split_dims(3, 4)
    with pytest.raises(ValueError, match="in_features"):
        MLPEnsemble(2, 4, 1, [8], in_features=[5, 1])


def test_linear_layers_of_sb3s_sac_actor() -> None:
    import gymnasium as gym

    from sb3_cpesfa import CPeSFASAC

    model = CPeSFASAC("MlpPolicy", gym.make("cpesfa/Reacher-v0"))
    shapes = [(m.out_features, m.in_features) for m in linear_layers(model.actor)]
    assert shapes == [(64, 6), (64, 64), (2, 64), (2, 64)]  # latent_pi (Table 2: [64, 64]), mu, log_std
    assert model.critic.encoder is not None and model.critic.encoder.repr_dim == 16
