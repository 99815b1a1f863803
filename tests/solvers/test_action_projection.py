"""The safety layer's action projection: every backend against an independent cvxpy formulation written here,
KKT conditions checked from x and the multipliers, infeasible sets, bad input."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest

from cmdp.errors import BadInputError, UnknownBackendError
from cmdp.solvers import ActionProjectionProblem, available_backends, project_actions, solve_action_projection

BACKENDS = ["analytic", "osqp", "clarabel", "cvxpy"]
# Interior-point / ADMM answers agree with the reference to about this (relative to the action's size).
TOL = {"analytic": 1e-7, "osqp": 1e-6, "clarabel": 1e-6, "cvxpy": 1e-6}


def reference(mu: np.ndarray, G: np.ndarray, h: np.ndarray, lo=None, hi=None) -> tuple[np.ndarray, bool]:
    """argmin 1/2|a - mu|^2 s.t. G a <= h (and the box), as cvxpy reads it; (x, infeasible). For an empty set
    the least-violation point: min |(G a - h)_+|^2 first, then the projection onto the relaxed set (box
    bounds are rows like the others)."""
    k = mu.size
    if hi is not None:
        G, h = np.vstack([G, np.eye(k)]), np.concatenate([h, np.broadcast_to(hi, (k,))])
    if lo is not None:
        G, h = np.vstack([G, -np.eye(k)]), np.concatenate([h, -np.broadcast_to(lo, (k,))])
    a = cp.Variable(k)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(a - mu)), [G @ a <= h])
    prob.solve(solver="CLARABEL", tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    if prob.status == cp.OPTIMAL:
        return a.value, False
    assert prob.status == cp.INFEASIBLE
    b = cp.Variable(mu.size)
    cp.Problem(cp.Minimize(cp.sum_squares(cp.pos(G @ b - h)))).solve(solver="CLARABEL")
    p = np.maximum(G @ b.value - h, 0.0)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(a - mu)), [G @ a <= h + p + 1e-9])
    prob.solve(solver="CLARABEL")
    return a.value, True


def instances(m: int, kind: str, seed: int, E: int = 4, k: int = 3):
    """Batched random instances of one kind: mu [E, k], G [E, m, k], h [E, m]."""
    rng = np.random.default_rng(1000 * m + seed)
    mu = 2 * rng.normal(size=(E, k))
    G = rng.normal(size=(E, m, k))
    h = rng.normal(size=(E, m)) + 0.5
    if kind == "parallel" and m >= 2:  # a repeated row, a scaled copy and an opposite row
        G[:, 1] = G[:, 0]
        h[:, 1] = h[:, 0] - 0.3
        if m >= 3:
            G[:, 2] = 3.0 * G[:, 0]
        if m >= 4:
            G[:, 3] = -G[:, 0]
            h[:, 3] = np.abs(h[:, 3]) + 1.0
    if kind == "zero":
        G[:, -1] = 0.0
        h[:, -1] = np.abs(h[:, -1])
    if kind == "feasible":
        h = np.einsum("emk,ek->em", G, mu) + rng.uniform(0.01, 1.0, size=(E, m))
    return mu, G, h


def check_kkt(problem: ActionProjectionProblem, s, tol: float) -> None:
    """Independent KKT check of the answer: x - mu + G'nu + box terms = 0, nu >= 0, G x <= h + p*,
    nu_i (G_i x - h_i - p*_i) = 0 (relative to the problem's size)."""
    scale = 1.0 + np.abs(problem.mu).max()
    grad = s.x - problem.mu + np.einsum("emk,em->ek", problem.G, s.multipliers) + s.hi_multipliers - s.lo_multipliers
    assert np.abs(grad).max() <= tol * scale * (1 + np.abs(s.multipliers).max())
    for nu in (s.multipliers, s.lo_multipliers, s.hi_multipliers):
        assert np.all(nu >= 0)
    slack = np.einsum("emk,ek->em", problem.G, s.x) - problem.h - s.relaxation
    assert slack.max() <= tol * scale
    assert np.abs(s.multipliers * slack).max() <= tol * scale**2 * (1 + np.abs(s.multipliers).max())
    ok = ~s.infeasible  # box rows are relaxed like the others when the set is empty
    if problem.hi is not None:
        assert np.all(s.x[ok] <= problem.hi[ok] + tol * scale)
    if problem.lo is not None:
        assert np.all(s.x[ok] >= problem.lo[ok] - tol * scale)


def test_backends_for_actions_are_registered():
    """Catches a backend that forgot to declare the "actions" problem kind (or failed to import)."""
    assert set(BACKENDS) <= set(available_backends("actions"))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("kind", ["random", "parallel", "zero", "feasible", "box"])
@pytest.mark.parametrize("m", range(1, 9))
def test_every_backend_matches_the_cvxpy_formulation(backend, kind, m):
    """x agrees with an independent cvxpy formulation on batched instances (m = 1..8; repeated, scaled and
    opposite rows; zero rows; already-feasible mu; box bounds), the KKT conditions hold, and the status says
    whether the set was empty. Catches a wrong active-set step (a dropped constraint that should bind, a
    partial step with the wrong sign), a lost box row, or a multiplier of the wrong sign."""
    mu, G, h = instances(m, kind, seed=1)
    lo = hi = None
    if kind == "box":
        lo, hi = -0.5, np.array([0.4, 0.8, 1.2])
    problem = ActionProjectionProblem(mu, G, h, lo=lo, hi=hi)
    s = solve_action_projection(problem, backend=backend)
    assert np.all(np.isfinite(s.x))
    for e in range(mu.shape[0]):
        x_ref, empty = reference(mu[e], G[e], h[e], lo, hi)
        assert (s.status[e] == "infeasible") == empty, (e, s.status[e], s.backend_status[e])
        assert np.abs(s.x[e] - x_ref).max() <= 1e-6 * (1 + np.abs(mu[e]).max()), (e, s.status[e])
        if kind == "feasible":
            assert s.status[e] == "feasible"
            assert np.abs(s.x[e] - mu[e]).max() <= TOL[backend]
    check_kkt(problem, s, tol=1e-5 if backend != "analytic" else 1e-8)


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_single_row_is_the_closed_form_half_space_projection(backend):
    """m = 1: a = mu - max(0, g.mu - h)/|g|^2 g, typed here from the formula. Catches a sign slip in the
    closed form (projecting onto the wrong side) or a missing max(0, .)."""
    rng = np.random.default_rng(3)
    mu, g, h = rng.normal(size=(16, 4)), rng.normal(size=(16, 1, 4)), rng.normal(size=(16, 1))
    want = mu - (np.maximum(0, np.einsum("ek,ek->e", g[:, 0], mu) - h[:, 0])
                 / np.einsum("ek,ek->e", g[:, 0], g[:, 0]))[:, None] * g[:, 0]
    assert np.allclose(project_actions(mu, g, h, backend=backend), want, atol=10 * TOL[backend])


@pytest.mark.parametrize("backend", BACKENDS)
def test_contradicting_rows_give_the_least_violation_point_and_say_so(backend):
    """a <= -1 and a >= 1 (k = 1) cannot both hold: the least-squares relaxation is p* = (1, 1), so the
    least-violation point is a = 0 whatever mu, with status "infeasible" and no NaN. Catches an infeasible
    env answered with NaN, with mu unchanged, or reported as projected."""
    mu = np.array([[3.0], [-0.2], [0.0]])
    G = np.array([[1.0], [-1.0]])
    s = solve_action_projection(ActionProjectionProblem(mu, G, [-1.0, -1.0]), backend=backend)
    assert s.status == ("infeasible",) * 3 and s.ok.all()
    assert np.allclose(s.x, 0.0, atol=1e-6)
    assert np.allclose(s.relaxation, 1.0, atol=1e-6)
    assert np.allclose(s.violation, 1.0, atol=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_zero_row_with_a_negative_bound_is_infeasible_and_leaves_the_rest_projected(backend):
    """0 . a <= -1 holds for no a; the other rows must still be honoured at the least-violation point.
    Catches a zero row that makes the backend return garbage for the whole env (or NaN)."""
    mu = np.array([[2.0, 2.0]])
    G = np.array([[[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]])
    s = solve_action_projection(ActionProjectionProblem(mu, G, [[1.0, -1.0, 0.5]]), backend=backend)
    assert s.status == ("infeasible",)
    assert np.allclose(s.x, [[1.0, 0.5]], atol=1e-6)
    assert np.allclose(s.relaxation, [[0.0, 1.0, 0.0]], atol=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("seed", range(3))
def test_random_infeasible_sets_match_the_reference_least_violation_point(backend, seed):
    """More rows than dimensions with offsets that empty the set: x agrees with the reference two-stage
    least-violation formulation. Catches a wrong relaxation p* (e.g. the projection onto the null space done
    with the wrong sign or the wrong basis)."""
    rng = np.random.default_rng(10 + seed)
    E, m, k = 4, 6, 2
    mu, G = rng.normal(size=(E, k)), rng.normal(size=(E, m, k))
    h = -1.0 - np.abs(rng.normal(size=(E, m)))  # every row excludes a ball around 0: usually empty
    s = solve_action_projection(ActionProjectionProblem(mu, G, h), backend=backend)
    for e in range(E):
        x_ref, empty = reference(mu[e], G[e], h[e])
        assert (s.status[e] == "infeasible") == empty
        assert np.abs(s.x[e] - x_ref).max() <= 1e-5 * (1 + np.abs(x_ref).max())


def test_the_analytic_multipliers_certify_the_projection_exactly():
    """x = mu - G'nu to rounding, and active rows are exactly those with equality: the active-set method's
    invariant. Catches an x update that drifted from the multipliers (a step applied twice)."""
    mu, G, h = instances(8, "random", seed=7, E=64, k=4)
    s = solve_action_projection(ActionProjectionProblem(mu, G, h))
    ok = np.array([st != "infeasible" for st in s.status])
    assert ok.sum() > 10
    resid = s.x - mu + np.einsum("emk,em->ek", G, s.multipliers)
    assert np.abs(resid[ok]).max() < 1e-10 * (1 + np.abs(s.multipliers).max())
    assert np.all(s.kkt_residual[ok] < 1e-9)
    assert not np.any(s.active & (np.einsum("emk,ek->em", G, s.x) - h < -1e-6))


def test_a_row_with_an_infinite_bound_never_binds():
    """h = +inf and infinite box bounds are rows that never bind (not NaN from inf - inf)."""
    mu = np.array([[1.0, -3.0]])
    x = project_actions(mu, [[1.0, 0.0], [0.0, 1.0]], [np.inf, -4.0], lo=[-np.inf, -10.0], hi=[np.inf, np.inf])
    assert np.allclose(x, [[1.0, -4.0]])


def test_bad_input_names_the_bad_value():
    """Shape mismatches, NaN, lo > hi and unknown backends are refused with messages naming what is wrong."""
    with pytest.raises(BadInputError, match="G must have shape"):
        project_actions(np.zeros((2, 3)), np.zeros((2, 1, 2)), np.zeros((2, 1)))
    with pytest.raises(BadInputError, match="h must have shape"):
        project_actions(np.zeros((2, 3)), np.zeros((2, 1, 3)), np.zeros((2, 2)))
    with pytest.raises(BadInputError, match="mu has a non-finite"):
        project_actions([[np.nan]], [[1.0]], [0.0])
    with pytest.raises(BadInputError, match="lo"):
        project_actions([[0.0]], [[1.0]], [0.0], lo=1.0, hi=0.0)
    with pytest.raises(UnknownBackendError, match="analytic"):
        project_actions([[0.0]], [[1.0]], [0.0], backend="nope")
