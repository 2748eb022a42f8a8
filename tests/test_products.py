"""The update's large products through oneDNN or torch.mm (`agent.products`): the same values
to float32 rounding, each deterministic, and the learner's choice refused where it cannot run."""

from __future__ import annotations

import pytest
import torch

from flock_mj.agent import products
from flock_mj.agent.config import DDPGConfig
from flock_mj.agent.ddpg import FlockingDDPG
from flock_mj.agent.replay import Batch

needs_onednn = pytest.mark.skipif(not products.USABLE, reason="oneDNN's linear op not usable")


def _operands(seed: int = 0) -> tuple[torch.Tensor, ...]:
    """An update's (64, 300) x (300, 400) shapes: activations with ReLU zeros, weights, a bias."""
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(64, 300, generator=g).relu_()
    w = torch.randn(300, 400, generator=g) / 300**0.5
    bias = torch.randn(400, generator=g)
    d = torch.randn(64, 400, generator=g)
    return x, w, bias, d


def _close(got: torch.Tensor, want: torch.Tensor, terms: int, scale: float) -> None:
    # Two float32 sums of the same `terms` products in other orders: each is within about
    # terms x 2^-24 of the sum of the products' magnitudes (`scale` bounds it) of the exact
    # sum, so the two within twice that of each other.
    assert got.shape == want.shape and got.dtype == want.dtype == torch.float32
    torch.testing.assert_close(got, want, rtol=0, atol=2 * terms * 2**-24 * scale)


@needs_onednn
def test_onednn_products_equal_torch_to_float32_rounding():
    x, w, bias, d = _operands()
    magnitude = (x.abs() @ w.abs()).max().item() + bias.abs().max().item()
    for onednn in (True, False):  # the forward products, as the networks call them
        assert not products.linear(bias, x, w, onednn).isnan().any()
    _close(products.linear(bias, x, w, True), torch.addmm(bias, x, w), 300, magnitude)
    _close(products.linear_relu(bias, x, w, True), torch.addmm(bias, x, w).relu_(), 300,
           magnitude)
    # The backward forms: transposed views, as actor_backward and critic_backward pass them.
    _close(products.mm(d, w.t(), True), torch.mm(d, w.t()), 400,
           (d.abs() @ w.abs().t()).max().item())
    out = torch.empty(300, 400)
    products.mm_into(out, x.t(), d, True)
    _close(out, torch.mm(x.t(), d), 64, (x.abs().t() @ d.abs()).max().item())


@needs_onednn
def test_onednn_products_are_deterministic():
    x, w, bias, d = _operands(1)
    first = products.linear_relu(bias, x, w, True), products.mm(d, w.t(), True)
    for _ in range(3):
        again = products.linear_relu(bias, x, w, True), products.mm(d, w.t(), True)
        assert all(torch.equal(a, b) for a, b in zip(first, again, strict=True))


def test_torch_path_is_torch_mm_to_the_bit():
    # onednn=False is the update as it ran before oneDNN: torch.mm / torch.addmm themselves.
    x, w, bias, d = _operands(2)
    assert torch.equal(products.linear_relu(bias, x, w, False), torch.addmm(bias, x, w).relu_())
    assert torch.equal(products.mm(d, w.t(), False), torch.mm(d, w.t()))
    out = torch.empty(300, 400)
    products.mm_into(out, x.t(), d, False)
    assert torch.equal(out, torch.mm(x.t(), d))


def _batch(seed: int) -> Batch:
    g = torch.Generator().manual_seed(seed)
    return Batch(torch.randn(64, 17, generator=g), torch.rand(64, 2, generator=g) * 2 - 1,
                 torch.randn(64, 1, generator=g), torch.randn(64, 17, generator=g),
                 (torch.rand(64, 1, generator=g) > 0.05).float())


@needs_onednn
def test_learner_gradients_agree_across_the_two_paths():
    batch = _batch(3)
    grads = {}
    for onednn in (True, False):
        agent = FlockingDDPG(DDPGConfig(), seed=8, onednn=onednn)
        agent.gradients(batch)
        grads[onednn] = agent.actor_grad.clone(), agent.critic_grad.clone()
    for got, want in zip(grads[True], grads[False], strict=True):
        assert want.abs().max() > 1e-6
        # Each gradient sums 64 rows of products that carry the forward passes' rounding
        # (300- and 400-term sums, some 300 x 2^-24 ~ 2e-5 of their terms' magnitudes) along:
        # the tolerances of test_agent's gradients against autograd, which differ the same way.
        torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-5 * want.abs().max().item())


def test_learner_refuses_onednn_where_it_cannot_run(monkeypatch):
    monkeypatch.setattr(products, "USABLE", False)
    with pytest.raises(ValueError, match=r"onednn=True.*allowed here: onednn=False"):
        FlockingDDPG(DDPGConfig(), onednn=True)
    assert not FlockingDDPG(DDPGConfig(), onednn=False).onednn


def test_absent_op_raises_a_clear_error():
    # Where oneDNN cannot run, TorchScript compiles this stand-in into the update instead.
    x, w, bias, _ = _operands()
    for op in (products.unusable_op, torch.jit.script(products.unusable_op)):
        with pytest.raises((RuntimeError, torch.jit.Error), match="not usable"):
            op(x, w.t(), bias, "none")


@pytest.mark.parametrize("value", ["yes", "2", ""])
def test_environment_switch_refuses_other_values(monkeypatch, value):
    monkeypatch.setenv(products.ENV_VAR, value)
    with pytest.raises(ValueError, match=f"{products.ENV_VAR}={value!r}; allowed: 0"):
        products.requested()


def test_environment_switch_reads_zero_and_one(monkeypatch):
    monkeypatch.setenv(products.ENV_VAR, "0")
    assert products.requested() is False
    monkeypatch.setenv(products.ENV_VAR, "1")
    assert products.requested() is True
    monkeypatch.delenv(products.ENV_VAR)
    assert products.requested() is False  # torch.mm unless asked (agent.products says why)
    assert FlockingDDPG(DDPGConfig()).products == "torch.mm"


@pytest.mark.parametrize("saved", [False, True] if products.USABLE else [False])
def test_a_state_resumes_only_on_its_own_product_path(saved):
    # A resumed run on the other path would leave its bits without a word: refused.
    state = FlockingDDPG(DDPGConfig(), seed=2, onednn=saved).state_dict()
    assert state["large_products"] == ("oneDNN" if saved else "torch.mm")
    same = FlockingDDPG(DDPGConfig(), seed=9, onednn=saved)
    same.load_state_dict(state)
    assert torch.equal(same.actor, state["actor"])
    if products.USABLE:
        with pytest.raises(ValueError, match=f"products by {state['large_products']}; this "
                                             f"learner runs .*onednn={saved}"):
            FlockingDDPG(DDPGConfig(), onednn=not saved).load_state_dict(state)
    del state["large_products"]  # a state from before the product paths: torch.mm's
    if saved:
        with pytest.raises(ValueError, match=r"products by torch\.mm"):
            same.load_state_dict(state)
    else:
        same.load_state_dict(state)


@pytest.mark.parametrize("onednn", [False, True] if products.USABLE else [False])
def test_non_finite_inputs_stay_non_finite(onednn):
    # Training's divergence checks rely on NaN reaching the outputs (oneDNN's fused ReLU,
    # not used, turns NaN into 0).
    x, w, bias, d = _operands(4)
    x[5, 7], d[9, 3] = float("nan"), float("nan")
    for out in (products.linear_relu(bias, x, w, onednn), products.linear(bias, x, w, onednn)):
        assert out[5].isnan().all()
        assert not out[:5].isnan().any() and not out[6:].isnan().any()
    assert products.mm(d, w.t(), onednn)[9].isnan().all()
