"""g and b are the gradients of the surrogates (finite differences), the surrogates and KL match numpy at a
moved policy, and the flat-parameter helpers round-trip."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cmdp.surrogates import (
    build_surrogates,
    constraint_value,
    flat_grad,
    get_flat,
    kl_to_old,
    set_flat,
    surrogate_values,
    trainable,
)
from tests.surrogates.conftest import surrogate_at

BATCHES = ["tiny_batch64", "hopper_batch64"]




def data_for(agent, batch):
    constraint = constraint_value(batch.episodes, cost_limit=1.0, cost_form="undiscounted", gamma=0.99)
    return build_surrogates(agent.actor, batch, constraint, damping=0.1)


@pytest.mark.parametrize("name", BATCHES)
def test_g_and_b_match_central_differences(name, request):
    agent, batch = request.getfixturevalue(name)
    data = data_for(agent, batch)
    theta = get_flat(trainable(agent.actor))
    gen = np.random.default_rng(3)
    eps = 1e-5
    directions = [gen.standard_normal(theta.numel()) for _ in range(3)]
    directions += [np.eye(theta.numel())[i] for i in gen.choice(theta.numel(), 3, replace=False)]
    for adv, grad in ((batch.adv, data.g), (batch.adv_c, data.b)):
        for u in directions:
            step = torch.as_tensor(eps * u)
            up = surrogate_at(agent, batch, adv, theta + step)
            fd = (up - surrogate_at(agent, batch, adv, theta - step)) / (2 * eps)
            assert grad @ u == pytest.approx(fd, rel=1e-6, abs=1e-9 * np.linalg.norm(grad))
    assert np.linalg.norm(data.g) > 1e-3 and np.linalg.norm(data.b) > 1e-4  # not a vacuous comparison


def test_g_uses_the_given_advantage(tiny_batch64):
    agent, batch = tiny_batch64
    constraint = constraint_value(batch.episodes, 1.0, "undiscounted", 0.99)
    mixed = build_surrogates(agent.actor, batch, constraint, 0.1, adv=batch.adv - 2.0 * batch.adv_c)
    plain = data_for(agent, batch)
    np.testing.assert_allclose(mixed.g, plain.g - 2.0 * plain.b, atol=1e-12)


def numpy_log_density(params: np.ndarray, act: np.ndarray, gaussian: bool) -> np.ndarray:
    """log pi(a|s) per sample from the stored distribution parameters, in numpy (logits or mean|log-std)."""
    if not gaussian:
        logp = params - np.log(np.exp(params).sum(axis=1, keepdims=True))
        return logp[np.arange(len(act)), act]
    mean, log_std = np.split(params, 2, axis=1)
    return (-0.5 * ((act - mean) / np.exp(log_std)) ** 2 - log_std - 0.5 * np.log(2 * np.pi)).sum(axis=1)


def numpy_kl(old: np.ndarray, new: np.ndarray, gaussian: bool) -> float:
    """Mean over samples of KL(pi_k || pi), summed over action dimensions (closed forms)."""
    if not gaussian:
        p = np.exp(old) / np.exp(old).sum(axis=1, keepdims=True)
        q = np.exp(new) / np.exp(new).sum(axis=1, keepdims=True)
        return float((p * np.log(p / q)).sum(axis=1).mean())
    (m1, l1), (m2, l2) = np.split(old, 2, axis=1), np.split(new, 2, axis=1)
    kl = l2 - l1 + (np.exp(2 * l1) + (m1 - m2) ** 2) / (2 * np.exp(2 * l2)) - 0.5
    return float(kl.sum(axis=1).mean())


@pytest.mark.parametrize("name", BATCHES)
def test_surrogates_and_kl_match_numpy_after_a_step(name, request):
    """At a moved policy the surrogates mean(r A) - mean(A), mean(r A_c) - mean(A_c) and the mean KL(pi_k ||
    pi) equal a numpy computation from the stored and the new distribution parameters (log-densities and KL
    written out in closed form). An inverted ratio (pi_k / pi), the KL's direction swapped, a KL averaged over
    action dimensions instead of summed (Hopper), or a missing - mean(A) would fail. At pi_k itself all three
    are 0 (which alone any formula of the form f(pi) - f(pi_k) satisfies)."""
    agent, batch = request.getfixturevalue(name)
    at_k = surrogate_values(agent.actor, batch)
    assert (at_k.reward, at_k.cost, at_k.kl) == (pytest.approx(0.0, abs=1e-12),) * 3
    assert float(kl_to_old(agent.actor, batch.obs, batch.old_params)) == pytest.approx(0.0, abs=1e-12)
    params = trainable(agent.actor)
    theta = get_flat(params)
    gen = torch.Generator().manual_seed(5)
    set_flat(params, theta + 0.3 * torch.randn(theta.shape, generator=gen, dtype=theta.dtype))
    try:
        values = surrogate_values(agent.actor, batch)
        with torch.no_grad():
            new = agent.actor.dist_params(batch.obs).numpy()
    finally:
        set_flat(params, theta)
    old, act = batch.old_params.numpy(), batch.act.numpy()
    gaussian = act.ndim == 2
    ratio = np.exp(numpy_log_density(new, act, gaussian) - numpy_log_density(old, act, gaussian))
    adv, adv_c = batch.adv.numpy(), batch.adv_c.numpy()
    assert values.reward == pytest.approx(np.mean(ratio * adv) - np.mean(adv), rel=1e-9)
    assert values.cost == pytest.approx(np.mean(ratio * adv_c) - np.mean(adv_c), rel=1e-9)
    assert values.kl == pytest.approx(numpy_kl(old, new, gaussian), rel=1e-9)
    assert values.kl > 1e-3 and abs(values.reward) > 1e-4  # a real move, not a vacuous comparison


def test_kl_after_a_step_is_positive_and_quadratic(tiny_batch64):
    agent, batch = tiny_batch64
    params = trainable(agent.actor)
    theta = get_flat(params)
    u = torch.as_tensor(np.random.default_rng(4).standard_normal(theta.numel()))
    kls = []
    for t in (1e-2, 2e-2):
        set_flat(params, theta + t * u)
        kls.append(surrogate_values(agent.actor, batch).kl)
    set_flat(params, theta)
    assert kls[0] > 0
    assert kls[1] / kls[0] == pytest.approx(4.0, rel=0.05)  # KL ~ 1/2 t^2 u'Fu near pi_k


def test_flat_helpers_round_trip_and_check_shapes(tiny_batch64):
    agent, batch = tiny_batch64
    params = trainable(agent.actor)
    theta = get_flat(params)
    assert theta.numel() == sum(p.numel() for p in params)
    set_flat(params, theta + 1.0)
    assert torch.equal(get_flat(params), theta + 1.0)
    set_flat(params, theta)
    assert torch.equal(get_flat(params), theta)
    with pytest.raises(ValueError, match="shape"):
        set_flat(params, theta[:-1])
    # a parameter the output does not depend on gets a zero gradient
    out = params[0].sum()
    grad = flat_grad(out, params)
    assert grad[: params[0].numel()].eq(1).all() and grad[params[0].numel():].eq(0).all()
