"""``--cost-noise split``: a step chosen on a batch exploits that batch's noise in b, so the true cost change
b . x exceeds the batch's b_hat . x on average (cmdp.surrogates.units.split_noise / step_optimism).

Checked against Monte Carlo on dense problems whose true g, b, H and noise covariance are known: the trace
estimates from two halves against the exact traces, and the predicted excess against the measured mean of
b . x - b_hat . x over many noisy draws solved by the real CPO and PCPO backends.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cmdp.solvers import CPOProblem, PCPOProblem, solve
from cmdp.surrogates.units import GradientNoise, split_noise, step_optimism

P = 40  # parameters: the noise spreads over many directions, as in a policy network


def problem_data(seed: int) -> dict[str, np.ndarray]:
    """A fixed SPD H, true g and b, and the per-row covariance of the stacked (g, b) rows [2P, 2P] whose
    b-part is correlated with the g-part (the cost and reward advantages of a task move together)."""
    rng = np.random.default_rng(seed)
    q = np.linalg.qr(rng.normal(size=(P, P)))[0]
    H = q @ np.diag(np.linspace(0.5, 3.0, P)) @ q.T
    g, b = rng.normal(size=P), rng.normal(size=P)
    b = 0.5 * b + 0.5 * g  # partly aligned: the constraint binds against the reward direction
    root = rng.normal(size=(2 * P, 2 * P)) / math.sqrt(2 * P)
    root[P:, :P] += 0.6 * root[:P, :P]  # b-noise correlated with g-noise
    return {"H": H, "g": g, "b": b, "S": root @ root.T}


def test_split_noise_estimates_the_traces_without_bias():
    """The mean of split_noise over many batches equals tr(H^-1 Sigma_b) and tr(H^-1 Sigma_bg) of the
    full-batch mean, for unequal halves too. Catches a wrong scale (1/2 instead of n0 n1 / N^2, or the
    halves' own covariance instead of the full batch's), d_b in place of d_g in tau_bg, or M = H where I is
    asked for."""
    d = problem_data(0)
    H, S = d["H"], d["S"]
    Hinv = np.linalg.inv(H)
    rng = np.random.default_rng(1)
    chol = np.linalg.cholesky(S + 1e-12 * np.eye(2 * P))
    for n0, n1 in ((300, 300), (200, 400)):
        N = n0 + n1
        sigma = S / N  # covariance of the full-batch mean
        exact = GradientNoise(tau_bb=float(np.trace(Hinv @ sigma[P:, P:])),
                              tau_bg=float(np.trace(Hinv @ sigma[P:, :P])))
        exact_l2 = float(np.trace(sigma[P:, P:]))
        est, est_l2 = [], []
        for _ in range(400):
            rows = rng.normal(size=(N, 2 * P)) @ chol.T
            h0, h1 = rows[:n0].mean(0), rows[n0:].mean(0)
            db = h0[P:] - h1[P:]
            hinv_db = np.linalg.solve(H, db)
            est.append(split_noise((h0[P:], h1[P:]), (h0[:P], h1[:P]), (n0, n1), hinv_db, hinv_db))
            est_l2.append(split_noise((h0[P:], h1[P:]), (h0[:P], h1[:P]), (n0, n1), hinv_db, db).tau_bb)
        assert np.mean([e.tau_bb for e in est]) == pytest.approx(exact.tau_bb, rel=0.05)
        assert np.mean([e.tau_bg for e in est]) == pytest.approx(exact.tau_bg, rel=0.08)
        assert np.mean(est_l2) == pytest.approx(exact_l2, rel=0.05)


def _monte_carlo(kind: str, c: float, draws: int = 3000) -> tuple[float, float, float]:
    """Mean of b . x - b_hat . x over noisy (g_hat, b_hat) solved by the real backend, the mean predicted
    excess (step_optimism with the exact traces), and the share of draws with the cost constraint active."""
    d = problem_data(2)
    H, g, b, S = d["H"], d["g"], d["b"], 0.02 * d["S"]
    Hinv = np.linalg.inv(H)
    metric_inv = Hinv if kind in ("cpo", "pcpo-kl") else np.eye(P)
    noise = GradientNoise(tau_bb=float(np.trace(metric_inv @ S[P:, P:])), tau_bg=float(np.trace(Hinv @ S[P:, :P])))
    rng = np.random.default_rng(3)
    chol = np.linalg.cholesky(S + 1e-12 * np.eye(2 * P))
    excess, predicted, active = [], [], 0
    for _ in range(draws):
        n = chol @ rng.normal(size=2 * P)
        g_hat, b_hat = g + n[:P], b + n[P:]
        if kind == "cpo":
            sol = solve(CPOProblem(g=g_hat, b=b_hat, c=c, delta=0.01, H=H), backend="analytic")
            active += sol.case == "both-active"
        else:
            sol = solve(PCPOProblem(g=g_hat, b=b_hat, c=c, delta=0.01, H=H, metric=kind[5:]), backend="analytic")
            active += b_hat @ sol.x + c > -1e-9
        excess.append(b @ sol.x - b_hat @ sol.x)
        predicted.append(step_optimism(sol.x, Hinv @ g_hat, metric_inv @ b_hat, noise))
    return float(np.mean(excess)), float(np.mean(predicted)), active / draws


@pytest.mark.parametrize("kind", ["cpo", "pcpo-kl", "pcpo-l2"])
def test_step_optimism_predicts_the_excess_of_the_true_cost_change(kind):
    """On the boundary the batch says b_hat . x = -c, but the true b . x is larger by about
    -(alpha tau_bg + beta tau_bb): the Monte Carlo mean of b . x - b_hat . x over 3000 noisy draws, solved
    by the real analytic backends, agrees with step_optimism's mean to 15%, and is clearly positive. Catches
    a sign error (the correction would then loosen c), beta and alpha swapped, or the wrong metric for the
    cost direction (H^-1 b for CPO and PCPO-kl, b for PCPO-l2)."""
    d = problem_data(2)
    scale = math.sqrt(2 * 0.01 / (d["b"] @ np.linalg.solve(d["H"], d["b"])))
    excess, predicted, active = _monte_carlo(kind, c=-0.3 * scale * (d["b"] @ np.linalg.solve(d["H"], d["b"])))
    assert active > 0.95
    assert excess > 0
    assert predicted == pytest.approx(excess, rel=0.15)


def test_no_cost_push_no_cost_optimism():
    """A step along H^-1 g_hat alone (the cost constraint inactive) has beta = 0, so only the cross term
    -alpha tau_bg is left; with tau_bg = 0 nothing is predicted. Catches the coefficients being read from
    the wrong columns of the span."""
    rng = np.random.default_rng(4)
    v, w = rng.normal(size=P), rng.normal(size=P)
    assert step_optimism(2.0 * v, v, w, GradientNoise(tau_bb=5.0, tau_bg=0.0)) == pytest.approx(0.0, abs=1e-9)
    assert step_optimism(2.0 * v, v, w, GradientNoise(tau_bb=5.0, tau_bg=0.1)) == pytest.approx(-0.2)
    assert step_optimism(-3.0 * w, v, w, GradientNoise(tau_bb=0.5, tau_bg=7.0)) == pytest.approx(1.5)
