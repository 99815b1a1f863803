"""The hand-written Gauss-Newton Fisher-vector product of Gaussian actors (``GaussNewtonGaussian``) against
double backpropagation of the KL and the dense Hessian, and its fallback where it does not apply."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cmdp.policies import GaussianActor
from cmdp.surrogates import FisherVectorProduct, explicit_fisher


def gaussian_case(hidden: tuple[int, ...], activation: str, dtype: torch.dtype = torch.float64, n: int = 40,
                  seed: int = 0) -> tuple[GaussianActor, torch.Tensor, torch.Tensor]:
    """A Gaussian actor moved off its initial point (a non-trivial log-std too), states, and pi_k's params."""
    torch.manual_seed(seed)
    actor = GaussianActor(5, 3, hidden, activation).to(dtype)
    with torch.no_grad():
        for p in actor.parameters():
            p.add_(0.3 * torch.randn_like(p))
    obs = torch.randn(n, 5, dtype=dtype)
    with torch.no_grad():
        old = actor.dist_params(obs)
    return actor, obs, old


@pytest.mark.parametrize("activation", ["tanh", "relu", "elu"])
@pytest.mark.parametrize("hidden", [(), (7,), (6, 4)])
@pytest.mark.parametrize("damping", [0.0, 0.1])
def test_gauss_newton_product_equals_double_backprop_and_the_dense_hessian(activation, hidden, damping):
    """Catches a wrong layer in the hand-derived tangent or backward pass (a transposed weight, the
    activation's derivative on the wrong side, a missing bias row), the wrong curvature of the log-std (2)
    or of the mean (1 / sigma^2), or a missing 1 / N."""
    actor, obs, old = gaussian_case(hidden, activation)
    fast = FisherVectorProduct(actor, obs, old, damping)
    slow = FisherVectorProduct(actor, obs, old, damping, double_backprop=True)
    assert (fast.method, slow.method) == ("gauss_newton", "double_backprop")
    dense = explicit_fisher(actor, obs, old, damping)
    for seed in range(3):
        v = torch.randn(fast.n, dtype=torch.float64, generator=torch.Generator().manual_seed(seed))
        expected = dense @ v
        scale = expected.abs().max()
        torch.testing.assert_close(fast(v), expected, rtol=0, atol=1e-11 * scale)
        torch.testing.assert_close(fast(v), slow(v), rtol=0, atol=1e-11 * scale)


def test_float32_gauss_newton_product_matches_double_backprop_to_rounding():
    """Catches a fast path that loses precision in the training dtype (float32, Hopper-sized network)."""
    actor, obs, old = gaussian_case((64, 64), "tanh", torch.float32, n=2000)
    fast = FisherVectorProduct(actor, obs, old, 0.1)
    slow = FisherVectorProduct(actor, obs, old, 0.1, double_backprop=True)
    assert fast.method == "gauss_newton"
    v = torch.randn(fast.n)
    expected = slow(v)
    torch.testing.assert_close(fast(v), expected, rtol=0, atol=2e-5 * float(expected.abs().max()))


def test_parameters_away_from_the_old_policy_fall_back_to_double_backprop():
    """Catches the Gauss-Newton form used where it is not the Hessian: with the actor moved away from the
    policy that produced ``old_params`` the KL's gradient no longer vanishes, and only double backprop is
    the Hessian there."""
    actor, obs, old = gaussian_case((7,), "tanh")
    with torch.no_grad():
        actor.net[0].weight.add_(0.2)
    fvp = FisherVectorProduct(actor, obs, old, 0.0)
    assert fvp.method == "double_backprop"
    dense = explicit_fisher(actor, obs, old).numpy()
    v = np.random.default_rng(1).standard_normal(fvp.n)
    np.testing.assert_allclose(fvp.numpy(v), dense @ v, rtol=0, atol=1e-11 * np.abs(dense @ v).max())
    with torch.no_grad():
        actor.log_std.add_(0.1)  # the log-std alone away from pi_k: also refused
        actor.net[0].weight.sub_(0.2)
    assert FisherVectorProduct(actor, obs, old, 0.0).method == "double_backprop"


def test_frozen_log_std_is_left_out_of_the_product():
    """Catches a fast path that writes the log-std block when the log-std is not trained (not in theta)."""
    actor, obs, old = gaussian_case((7,), "relu")
    actor.log_std.requires_grad_(False)
    fast = FisherVectorProduct(actor, obs, old, 0.0)
    slow = FisherVectorProduct(actor, obs, old, 0.0, double_backprop=True)
    assert fast.method == "gauss_newton" and fast.n == slow.n == sum(p.numel() for p in actor.net.parameters())
    v = torch.randn(fast.n, dtype=torch.float64)
    torch.testing.assert_close(fast(v), slow(v), rtol=0, atol=1e-11 * float(slow(v).abs().max()))
