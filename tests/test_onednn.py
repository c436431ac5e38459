"""The oneDNN products (onednn_products): F.linear's values and gradients up to rounding, and the same
training."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from test_speed import BUILDERS, trained
from torch.nn import functional as F
from toy_envs import LineEnv

from sb3_cpesfa.common import onednn
from sb3_cpesfa.common.onednn import MIN_WIDTH, ONEDNN_AVAILABLE, check_onednn_products, linear
from sb3_cpesfa.sfgpi_sac import SFGPISAC

needs_onednn = pytest.mark.skipif(not ONEDNN_AVAILABLE, reason="this PyTorch build has no oneDNN")
#: Hidden layers wide enough for their middle product to go through oneDNN (at 128 inputs the two
#: GEMMs happen to round alike here; at 256 they do not).
WIDE = {"net_arch": [2 * MIN_WIDTH, 2 * MIN_WIDTH]}


def sfgpi_sac(**policy_kwargs: Any) -> BaseAlgorithm:
    kwargs = {"learning_starts": 50, "batch_size": 32, "seed": 0}
    return SFGPISAC("MlpPolicy", LineEnv(), policy_kwargs=policy_kwargs, **kwargs)


#: Every algorithm whose networks take the option.
ALL_BUILDERS = [*BUILDERS, sfgpi_sac]


@pytest.fixture
def products(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[tuple[int, ...]]]:
    """The shapes of the products computed by oneDNN while the test runs (forward and backward)."""
    shapes: list[tuple[int, ...]] = []
    product = onednn._product

    def counted(x: th.Tensor, weight: th.Tensor, bias: th.Tensor | None) -> th.Tensor:
        shapes.append((*x.shape, weight.shape[0]))
        return product(x, weight, bias)

    monkeypatch.setattr(onednn, "_product", counted)
    yield shapes


def close(a: th.Tensor, b: th.Tensor) -> bool:
    """Equal up to float32 rounding of sums over a few hundred terms."""
    a, b = a.detach(), b.detach()
    return bool(th.allclose(a, b, rtol=1e-5, atol=1e-5 * float(b.abs().max())))


@needs_onednn
@pytest.mark.parametrize("leading", [(32,), (3, 32)], ids=["2-D", "3-D"])
@pytest.mark.parametrize("with_bias", [True, False], ids=["bias", "no bias"])
def test_linear_gives_f_linears_values_and_gradients(
    leading: tuple[int, ...], with_bias: bool, products: list[tuple[int, ...]]
) -> None:
    gen = th.Generator().manual_seed(0)
    x = th.randn(*leading, 160, generator=gen, requires_grad=True)
    weight = th.randn(MIN_WIDTH, 160, generator=gen, requires_grad=True)
    bias = th.randn(MIN_WIDTH, generator=gen, requires_grad=True) if with_bias else None
    upstream = th.randn(*leading, MIN_WIDTH, generator=gen)
    inputs = [t for t in (x, weight, bias) if t is not None]

    ours = linear(x, weight, bias, onednn=True)
    grads = th.autograd.grad(ours, inputs, upstream)
    assert len(products) == 3  # forward, input gradient, weight gradient
    reference = F.linear(x, weight, bias)
    reference_grads = th.autograd.grad(reference, inputs, upstream)
    assert ours.shape == reference.shape
    assert close(ours, reference)
    assert all(close(a, b) for a, b in zip(grads, reference_grads, strict=True))


@needs_onednn
def test_linear_takes_an_expanded_gradient(products: list[tuple[int, ...]]) -> None:
    x, weight = th.randn(16, MIN_WIDTH, requires_grad=True), th.randn(MIN_WIDTH, MIN_WIDTH)
    (grad,) = th.autograd.grad(linear(x, weight, None, onednn=True).sum(), [x])  # upstream has stride 0
    assert close(grad, weight.sum(0).expand(16, -1))
    assert len(products) == 2  # forward, input gradient (the weight needs none)


@needs_onednn
def test_linear_without_gradient_is_one_product(products: list[tuple[int, ...]]) -> None:
    x, weight = th.randn(8, MIN_WIDTH), th.randn(MIN_WIDTH, MIN_WIDTH, requires_grad=True)
    with th.no_grad():
        out = linear(x, weight, None, onednn=True)
    assert not out.requires_grad
    assert products == [(8, MIN_WIDTH, MIN_WIDTH)]


@needs_onednn
def test_linear_inside_compiled_torch_func_gives_f_linears_gradients() -> None:
    """As the compile_update program uses it: ``torch.func.grad`` compiled, with an input layer (its
    input needs no gradient), a hidden layer and one whose weight needs none."""
    gen = th.Generator().manual_seed(0)
    params = {
        "first": th.randn(2 * MIN_WIDTH, MIN_WIDTH, generator=gen) / MIN_WIDTH**0.5,
        "hidden": th.randn(2 * MIN_WIDTH, 2 * MIN_WIDTH, generator=gen) / (2 * MIN_WIDTH) ** 0.5,
        "bias": th.randn(2 * MIN_WIDTH, generator=gen),
    }
    x, last = th.randn(32, MIN_WIDTH, generator=gen), th.randn(MIN_WIDTH, 2 * MIN_WIDTH, generator=gen)

    def loss(params: dict[str, th.Tensor], onednn: bool) -> th.Tensor:
        h = th.relu(linear(x, params["first"], None, onednn))
        h = th.relu(linear(h, params["hidden"], params["bias"], onednn))
        return linear(h, last, None, onednn).square().mean()

    reference = th.func.grad(loss)(params, False)
    program = th.compile(th.func.grad(loss), fullgraph=True)
    with th.profiler.profile() as profile:
        grads = program(params, True)
    assert any(event.name == "sb3_cpesfa::onednn_linear" for event in profile.events())
    for name, grad in reference.items():
        assert float(grad.abs().max()) > 0
        assert close(grads[name], grad), name


@pytest.mark.parametrize(
    ("x", "weight"),
    [
        (th.randn(8, MIN_WIDTH), th.randn(MIN_WIDTH - 1, MIN_WIDTH)),  # too narrow
        (th.randn(8, 5), th.randn(MIN_WIDTH, 5)),  # too few inputs
        (th.randn(8, MIN_WIDTH, dtype=th.float64), th.randn(MIN_WIDTH, MIN_WIDTH, dtype=th.float64)),
    ],
    ids=["narrow", "few inputs", "float64"],
)
def test_other_products_are_f_linear_bit_for_bit(
    x: th.Tensor, weight: th.Tensor, products: list[tuple[int, ...]]
) -> None:
    assert th.equal(linear(x, weight, None, onednn=True), F.linear(x, weight))
    assert products == []


def test_off_is_f_linear_bit_for_bit(products: list[tuple[int, ...]]) -> None:
    x, weight = th.randn(8, MIN_WIDTH), th.randn(MIN_WIDTH, MIN_WIDTH)
    assert th.equal(linear(x, weight, None, onednn=False), F.linear(x, weight))
    assert products == []


def test_the_option_is_checked(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ValueError, match="onednn_products must be True or False"):
        check_onednn_products("yes")
    monkeypatch.setattr(onednn, "ONEDNN_AVAILABLE", False)
    with pytest.raises(ValueError, match="needs a PyTorch build with oneDNN"):
        check_onednn_products(True)
    assert check_onednn_products(False) is False


@needs_onednn
@pytest.mark.parametrize("builder", ALL_BUILDERS, ids=lambda b: b.__name__)
def test_the_option_trains_as_the_default_up_to_rounding(
    builder: Callable[..., BaseAlgorithm], products: list[tuple[int, ...]]
) -> None:
    default = trained(builder, sb3_mode_switch=False, **WIDE)
    assert products == []
    fast = trained(builder, sb3_mode_switch=False, onednn_products=True, **WIDE)
    assert products, "no product went through oneDNN"
    # The same float32 products in another summation order. After 200 gradient steps, in which the
    # data the policies collect also follows their parameters, they agree to 1e-3 of their scale
    # (measured on an AMD EPYC: 8e-7 to 4e-5 of it).
    scale = max(float(p.abs().max()) for p in default)
    worst = max(float((a - b).abs().max()) for a, b in zip(fast, default, strict=True))
    assert worst <= 1e-3 * scale, (worst, scale)


@needs_onednn
@pytest.mark.parametrize("builder", ALL_BUILDERS, ids=lambda b: b.__name__)
def test_the_option_is_saved_with_the_model(builder: Callable[..., BaseAlgorithm], tmp_path: Any) -> None:
    model = builder(onednn_products=True, **WIDE)
    model.learn(60)
    model.save(tmp_path / "model.zip")
    loaded = type(model).load(tmp_path / "model.zip", env=model.get_env())
    networks = [m for m in loaded.policy.modules() if hasattr(m, "onednn_products")]
    assert networks and all(m.onednn_products for m in networks)
    obs = model.get_env().reset()
    actions = [m.predict(obs, deterministic=True)[0] for m in (model, loaded)]
    assert np.array_equal(*actions)
