"""The second-order algorithms' steps inside their update (not only the solver's): PCPO's L2 projection and
KL model, TRPO's step on a Fisher subsample (fisher_fraction < 1), each against a dense computation, and
a bitwise resume of all four."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import torch
from _fixed_batches import box_batch

from cmdp.algorithms import algorithm_class
from cmdp.config import TrainConfig, build
from cmdp.surrogates import (
    build_surrogates,
    constraint_value,
    dense_fisher,
    get_flat,
    trainable,
)

torch.set_num_threads(1)
# CG to machine precision on these 68 parameters; a small damping, so H is far from a multiple of I
EXACT_CG = {"cg_iters": 300, "critic_iters": 1, "cg_damping": 1e-3}


def make(algo: str, cost_limit: float, seed: int = 0, **settings):
    batch, agent = box_batch(n=256, seed=21, ep_cost=7.0)
    cls = algorithm_class(algo)
    run = TrainConfig(algo=algo, task="TinyCMDP-v0", seed=seed, total_steps=2560, steps_per_epoch=256,
                      cost_limit=cost_limit)
    return cls(copy.deepcopy(agent), build(cls.Config, {**EXACT_CG, **settings}), run), batch


def applied_step(algo, batch) -> tuple[np.ndarray, dict]:
    """(the full step x the update proposed, reconstructed from the parameter change / ls_fraction; metrics)."""
    params = trainable(algo.agent.actor)
    theta = get_flat(params).double().numpy()
    metrics = algo.update(batch)
    assert metrics["ls_accepted"] == 1.0, metrics
    return (get_flat(params).double().numpy() - theta) / metrics["ls_fraction"], metrics


def dense_parts(algo, batch, rows=None):
    constraint = constraint_value(batch.episodes, algo.train.cost_limit, "undiscounted", algo.train.gamma)
    data = build_surrogates(algo.agent.actor, batch, constraint, algo.config.cg_damping)
    H = dense_fisher(algo.agent.actor, batch, algo.config.cg_damping, rows=rows)
    return data.g, data.b, data.c, H


def test_pcpo_l2_projection_is_the_euclidean_projection_of_the_reward_step():
    """PCPO with projection = "l2" applies x = x_r - ((b.x_r + c)_+ / b.b) b, x_r = sqrt(2 delta / g'H^-1 g)
    H^-1 g, the closed-form Euclidean projection onto b.x + c <= 0 (H dense here). The limit is chosen so the
    reward step violates the linearised constraint by 1.5 times its own size. The setting ignored (the KL
    projection, x_r - a H^-1 b / b'H^-1 b) or the metric inverted would move differently (asserted)."""
    probe, batch = make("pcpo", cost_limit=7.0)
    g, b, _, H = dense_parts(probe, batch)
    delta = probe.config.target_kl
    hinv_g = np.linalg.solve(H, g)
    x_r = math.sqrt(2 * delta / (g @ hinv_g)) * hinv_g
    c = 1.5 * abs(b @ x_r) - b @ x_r  # b.x_r + c = 1.5 |b.x_r| > 0
    limit = 7.0 - 10.0 * c  # c = (J_c - d) / T with J_c = 7, T = 10
    expected = x_r - ((b @ x_r + c) / (b @ b)) * b
    kl_step = x_r - ((b @ x_r + c) / (b @ np.linalg.solve(H, b))) * np.linalg.solve(H, b)
    assert np.linalg.norm(expected - kl_step) > 0.1 * np.linalg.norm(expected)  # the metric matters here
    for projection, want in (("l2", expected), ("kl", kl_step)):
        algo, _ = make("pcpo", cost_limit=limit, projection=projection)
        x, metrics = applied_step(algo, batch)
        assert metrics["case"] == "projected" and metrics["c"] == pytest.approx(c, rel=1e-5)
        np.testing.assert_allclose(x, want, rtol=0, atol=2e-4 * np.linalg.norm(want))


@pytest.mark.parametrize("limit_shift", [-0.4, 0.0, 3.0])
def test_pcpo_predicted_kl_is_the_projected_steps_quadratic_form(limit_shift):
    """PCPO's logged kl_pred (1/2 x'Hx of its step) against the closed form in the logged span scalars
    q = g'H^-1 g, r = g'H^-1 b, s = b'H^-1 b and c: with a = sqrt(2 delta / q) r + c, a projected step has
    1/2 x'Hx = delta - (a / s) sqrt(2 delta / q) r + a^2 / (2 s), and an unprojected one (a <= 0) delta. This
    replaces a check that accepted every non-infeasible case without looking at the number."""
    algo, batch = make("pcpo", cost_limit=7.0 + limit_shift * 10)
    metrics = algo.update(batch)
    delta, q, r, s, c = (algo.config.target_kl, *(metrics[k] for k in ("q", "r", "s", "c")))
    a = math.sqrt(2 * delta / q) * r + c
    expected = delta if a <= 0 else delta - (a / s) * math.sqrt(2 * delta / q) * r + a * a / (2 * s)
    assert metrics["case"] == ("no-projection" if a <= 0 else "projected")
    assert metrics["kl_pred"] == pytest.approx(expected, rel=1e-5)


def test_fisher_fraction_estimates_the_fisher_on_the_drawn_rows_and_g_on_all():
    """TRPO with fisher_fraction = 0.5 steps along sqrt(2 delta / g'H_S^-1 g) H_S^-1 g with H_S the damped
    Fisher of the rows S the run's generator draws first (torch.randperm(n)[: n/2], seed = the run's) and g
    from the whole batch. The Fisher taken on all rows, g taken on the subsample only, or rows drawn from
    another generator would each move differently (the full-batch step is asserted to differ)."""
    algo, batch = make("trpo", cost_limit=7.0, fisher_fraction=0.5, seed=3)
    rows = torch.randperm(len(batch), generator=torch.Generator().manual_seed(3))[: len(batch) // 2]
    g, _, _, H_rows = dense_parts(algo, batch, rows=rows)
    _, _, _, H_all = dense_parts(algo, batch)

    def natural(H):
        v = np.linalg.solve(H, g)
        return math.sqrt(2 * algo.config.target_kl / (g @ v)) * v

    expected, full = natural(H_rows), natural(H_all)
    assert np.linalg.norm(expected - full) > 0.05 * np.linalg.norm(full)
    x, _ = applied_step(algo, batch)
    np.testing.assert_allclose(x, expected, rtol=0, atol=2e-4 * np.linalg.norm(expected))


@pytest.mark.parametrize("name", ["trpo", "trpo_lag", "cpo", "pcpo"])
def test_resume_is_bitwise(name):
    """A fresh instance loaded from state_dict (deep-copied, as a checkpoint gives) takes bit-identical
    steps: every metric but the timings and every parameter equal exactly, over two updates. The Fisher
    subsample (fisher_fraction 0.5) makes a generator left out of the state, or restored after the critics
    drew from it, visible; the critic optimiser's and the multiplier's states likewise."""
    algo, batch = make(name, cost_limit=5.0, fisher_fraction=0.5, cg_iters=10, critic_iters=2)
    algo.update(batch)
    state, agent_state = copy.deepcopy(algo.state_dict()), copy.deepcopy(algo.agent.state_dict())
    twin, _ = make(name, cost_limit=5.0, fisher_fraction=0.5, cg_iters=10, critic_iters=2, seed=99)
    twin.agent.load_state_dict(agent_state)
    twin.load_state_dict(state)
    for _ in range(2):
        a, b = algo.update(batch), twin.update(batch)
        assert a.keys() == b.keys()
        for key in a:
            if not (key.startswith("time_") or key == "solve_time"):
                same_nan = isinstance(a[key], float) and math.isnan(a[key]) and math.isnan(b[key])
                assert a[key] == b[key] or same_nan, (key, a[key], b[key])
    for p, q in zip(algo.agent.parameters(), twin.agent.parameters(), strict=True):
        assert torch.equal(p, q)
