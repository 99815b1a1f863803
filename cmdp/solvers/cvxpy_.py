"""The reference formulations, written to be read, in cvxpy with any installed conic solver.

``solver=`` picks a cvxpy solver (default CLARABEL, at tight tolerances; other solvers at their defaults
unless options are given). In span coordinates this backend works in a basis built by pivoted Cholesky
(:func:`cmdp.solvers.reduction.cholesky_coefficients`) rather than the eigendecomposition-based basis the
other backends share, so it checks that code too.
It also finds the least-squares relaxation of an inconsistent PCPO projection on its own.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import cvxpy as cp
import numpy as np

from cmdp.errors import BadInputError, SolverRunError
from cmdp.solvers.active_set import relaxed_bound
from cmdp.solvers.reduction import Metric, ProjectionCoords, TrustRegionCoords
from cmdp.solvers.registry import Backend, Primitive, register_backend, solver_option

DEFAULT_SOLVER = "CLARABEL"
# An almost-certain infeasibility is taken as one (the driver checks the recovery step violates a constraint).
_INFEASIBLE = (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE)
SOLVER_DEFAULTS: dict[str, dict[str, object]] = {
    "CLARABEL": {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9},
}


def _half_norm_sq(y: cp.Expression, metric: Metric) -> cp.Expression:
    """1/2 y'My, written 1/2 |R y|^2 with R'R = M (the Cholesky factor): as a quad_form with an
    ill-conditioned M the solver can fail outright."""
    if metric.is_identity:
        return 0.5 * cp.sum_squares(y)
    return 0.5 * cp.sum_squares(metric.root() @ y)


def _trust_region(y: cp.Variable, metric: Metric, delta: float) -> tuple[cp.Constraint, float]:
    """1/2 y'My <= delta, written |R y| <= sqrt(2 delta) with R'R = M: the same set as a quad_form
    constraint, but a second-order cone the solver handles more accurately. Returns the constraint and
    the factor turning its multiplier into lam (the multiplier of 1/2 y'My <= delta): 1/sqrt(2 delta)."""
    radius = math.sqrt(2 * delta)
    Ry = y if metric.is_identity else metric.root() @ y
    return cp.norm(Ry, 2) <= radius, 1.0 / radius


def _solve(problem: cp.Problem, solver: str | None, options: dict[str, object]) -> tuple[str, bool, bool]:
    """Solve; return (status, ok, infeasible). An inaccurate answer is not ok, but callers keep its values
    as a start for polishing. If the tightened default tolerances stall, retry at the solver's own."""
    name = (solver or DEFAULT_SOLVER).upper()
    if name not in cp.installed_solvers():
        raise BadInputError(f"unknown cvxpy solver {name!r}; installed: {cp.installed_solvers()}")
    attempts = [{**SOLVER_DEFAULTS.get(name, {}), **options}]
    if not options and name in SOLVER_DEFAULTS:
        attempts.append({})
    statuses = []
    with warnings.catch_warnings():  # "may be inaccurate": reported in the status instead
        warnings.simplefilter("ignore", UserWarning)
        for settings in attempts:
            try:
                problem.solve(solver=name, **settings)
                statuses.append(problem.status)
            except cp.error.SolverError:
                statuses.append("solver error")
            if statuses[-1] in (cp.OPTIMAL, *_INFEASIBLE):
                break
    final = statuses[-1]
    status = f"{name}: " + ", retried at defaults: ".join(statuses)
    return status, final == cp.OPTIMAL, final in _INFEASIBLE


def _nan_result(k: int, m: int, status: str, ok: bool, infeasible: bool) -> Primitive:
    return Primitive(np.zeros(k), math.nan, np.full(m, math.nan), status, ok=ok, infeasible=infeasible)


def _value(variable: cp.Variable) -> np.ndarray:
    """A solved variable's value: cvxpy sets it when the status is optimal, and _inaccurate checks it is set."""
    value = variable.value
    if value is None:
        raise SolverRunError(f"cvxpy left the variable {variable.name()} without a value")
    return np.asarray(value)


def _inaccurate(problem: cp.Problem, variable: cp.Variable) -> bool:
    """Stopped short of the tolerance (inaccurate, or at the iteration limit) but with values: a start for
    polishing, which certifies it or not."""
    return problem.status in (cp.OPTIMAL_INACCURATE, cp.USER_LIMIT) and variable.value is not None


@register_backend
class CvxpyBackend(Backend):
    name = "cvxpy"
    problems = ("cpo", "pcpo", "actions")
    reduced_system = "cholesky"
    self_relaxing = True
    polishable = True

    def trust_region_lp(self, coords: TrustRegionCoords, **options: object) -> Primitive:
        solver = solver_option(options)
        y = cp.Variable(coords.g.size)
        cost = coords.B @ y + coords.c <= 0
        trust, to_lam = _trust_region(y, coords.metric, coords.delta)
        problem = cp.Problem(cp.Maximize(coords.g @ y), [cost, trust])
        status, ok, infeasible = _solve(problem, solver, options)
        if not ok and not _inaccurate(problem, y):
            return _nan_result(coords.g.size, coords.c.size, status, ok=infeasible, infeasible=infeasible)
        lam = float(np.ravel(trust.dual_value)[0]) * to_lam
        return Primitive(_value(y), lam, np.asarray(cost.dual_value, float), status, ok=ok, almost=not ok)

    def trust_region_recovery(
        self,
        B: np.ndarray,
        c: np.ndarray,
        delta: float,
        metric: Metric,
        **options: object,
    ) -> Primitive:
        solver = solver_option(options)
        y = cp.Variable(B.shape[1])
        violation = cp.Variable(c.size, nonneg=True)  # t >= (B y + c)_+
        trust, to_lam = _trust_region(y, metric, delta)
        # min |t| has the minimiser of min 1/2 |t|^2 and is the form the conic solvers handle best.
        problem = cp.Problem(cp.Minimize(cp.norm(violation, 2)), [violation >= B @ y + c, trust])
        status, ok, _ = _solve(problem, solver, options)
        if not ok and not _inaccurate(problem, y):
            return _nan_result(B.shape[1], c.size, status, ok=False, infeasible=False)
        # The multiplier for min |t|, times |t|, is the one for min 1/2 |t|^2 (gradients t/|t| and t).
        lam = float(np.ravel(trust.dual_value)[0]) * to_lam * float(np.linalg.norm(_value(violation)))
        return Primitive(_value(y), lam, np.asarray(_value(violation), float), status, ok=ok, almost=not ok)

    def projection(self, coords: ProjectionCoords, **options: object) -> Primitive:
        solver = solver_option(options)
        k, m = coords.y0.size, coords.c.size
        result = self._project(coords.y0, coords.B, coords.c, coords.metric, solver, options)
        if not result.infeasible:
            return result
        # No common point: relax each constraint by the least-squares violation, then project.
        y = cp.Variable(k)
        violation = cp.pos(coords.B @ y + coords.c)
        status, ok, _ = _solve(cp.Problem(cp.Minimize(cp.sum_squares(violation))), solver, options)
        if not ok:
            return _nan_result(k, m, status, ok=False, infeasible=False)
        relaxation = np.maximum(np.asarray(violation.value, float), 0.0)
        relaxed = self._project(coords.y0, coords.B, coords.c - relaxation, coords.metric, solver, options)
        if relaxed.infeasible:
            return _nan_result(k, m, relaxed.status + " (after relaxation)", ok=False, infeasible=False)
        return dataclasses.replace(relaxed, infeasible=True, relaxation=relaxation)

    def project_one(
        self, mu: np.ndarray, G: np.ndarray, h: np.ndarray, **options: object
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool, bool, str]:
        """The reference action projection, written as the problem reads; an empty set: p* = (G a - h)_+ at
        the minimiser of |(G a - h)_+|^2, then the projection onto {G a <= h + p*}."""
        solver = solver_option(options)
        M, k = G.shape
        result = self._project(mu, G, -h, Metric(k), solver, options)
        if not result.infeasible:
            ok = result.ok or result.almost
            x = result.y if ok else mu.copy()
            return x, np.maximum(result.nu, 0.0) if ok else np.zeros(M), np.zeros(M), False, result.ok, result.status
        a = cp.Variable(k)
        status, ok, _ = _solve(cp.Problem(cp.Minimize(cp.sum_squares(cp.pos(G @ a - h)))), solver, options)
        p = np.maximum(G @ a.value - h, 0.0) if a.value is not None else np.zeros(M)
        relaxed = self._project(mu, G, -relaxed_bound(G, h, mu, p), Metric(k), solver, options)
        good = (relaxed.ok or relaxed.almost) and not relaxed.infeasible
        x = relaxed.y if good else mu.copy()
        nu = np.maximum(relaxed.nu, 0.0) if good else np.zeros(M)
        return x, nu, p, True, ok and relaxed.ok, f"{result.status}; least violation: {relaxed.status}"

    @staticmethod
    def _project(
        y0: np.ndarray,
        B: np.ndarray,
        c: np.ndarray,
        metric: Metric,
        solver: str | None,
        options: dict[str, object],
    ) -> Primitive:
        y = cp.Variable(y0.size)
        cost = B @ y + c <= 0
        problem = cp.Problem(cp.Minimize(_half_norm_sq(y - y0, metric)), [cost])
        status, ok, infeasible = _solve(problem, solver, options)
        if not ok and not _inaccurate(problem, y):
            return _nan_result(y0.size, c.size, status, ok=infeasible, infeasible=infeasible)
        return Primitive(_value(y), 0.0, np.asarray(cost.dual_value, float), status, ok=ok, almost=not ok)
