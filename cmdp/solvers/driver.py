"""Compose a backend's primitives into a CPO or PCPO solve; the special cases live here, once.

CPO: g = 0 -> the minimum-KL feasible point (a projection of 0); otherwise the trust-region LP; if either
finds no feasible point, the recovery problem. PCPO: the projection of x_r, relaxed to the least-squares
violation when the half-spaces are inconsistent (see :func:`cmdp.solvers.reduction.pcpo_coordinates`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from cmdp.errors import BadInputError
from cmdp.solvers.polish import polish_projection, polish_recovery, polish_trust_region_lp
from cmdp.solvers.problems import CPOProblem, PCPOProblem
from cmdp.solvers.reduction import (
    DEFAULT_RANK_TOL,
    Metric,
    ProjectionCoords,
    TrustRegionCoords,
    cpo_coordinates,
    pcpo_coordinates,
)
from cmdp.solvers.registry import Backend, Primitive, UnsupportedProblemError, registered
from cmdp.solvers.solution import Step

FORMULATIONS = ("auto", "full", "reduced")
# A zero-gradient minimum-KL point counts as inside the trust region up to this relative slack.
_TRUST_SLACK = 1e-9


def resolve_system(problem: CPOProblem | PCPOProblem, backend: Backend, formulation: str) -> str:
    """The coordinate system ("full", "orthonormal", "cholesky") for ``formulation`` on this backend."""
    if formulation not in FORMULATIONS:
        raise BadInputError(f"formulation must be one of {FORMULATIONS}, got {formulation!r}")
    full_possible = problem.is_dense or (isinstance(problem, PCPOProblem) and problem.metric == "l2")
    if formulation == "full":
        if not backend.supports_full:
            raise UnsupportedProblemError(
                f"backend {backend.name!r} has no full-space formulation; use formulation='reduced'"
            )
        if not full_possible:
            raise UnsupportedProblemError(
                "formulation='full' needs a dense H (H is a callable here); use formulation='reduced'"
            )
        return "full"
    if formulation == "auto" and backend.supports_full and full_possible:
        return "full"
    return backend.reduced_system


def check_constraint_count(problem: CPOProblem | PCPOProblem, backend: Backend, kind: str) -> None:
    if backend.max_constraints is not None and problem.m > backend.max_constraints:
        able = sorted(
            b.name
            for b in registered().values()
            if kind in b.problems and (b.max_constraints is None or b.max_constraints >= problem.m)
        )
        raise UnsupportedProblemError(
            f"backend {backend.name!r} takes at most {backend.max_constraints} cost "
            f"constraint(s), this problem has m = {problem.m}; backends that can: "
            f"{able}"
        )


def _failed(problem: CPOProblem | PCPOProblem, prim: Primitive, system: str, reference: np.ndarray) -> Step:
    nan = np.full(problem.m, np.nan)
    return Step(x=np.full(problem.n, np.nan), lam=math.nan, nu=nan, status=prim.status, ok=False, kind="failed",
                system=system, reference_step=reference, relax=np.zeros(problem.m))


class _NoFreeDirection(Backend):
    """Stand-in for any backend when the coordinates are empty (g = 0 and every b_i = 0 on the span)."""

    name = "none"
    problems = ("cpo", "pcpo")

    def trust_region_lp(self, coords: TrustRegionCoords, **options: object) -> Primitive:
        return Primitive(np.zeros(0), 0.0, np.zeros(coords.c.size), _TRIVIAL, True, bool(np.any(coords.c > 0)))

    def trust_region_recovery(
        self, B: np.ndarray, c: np.ndarray, delta: float, metric: Metric, **options: object
    ) -> Primitive:
        return Primitive(np.zeros(0), 0.0, np.maximum(c, 0.0), _TRIVIAL, True)

    def projection(self, coords: ProjectionCoords, **options: object) -> Primitive:
        return Primitive(np.zeros(0), 0.0, np.zeros(coords.c.size), _TRIVIAL, True, bool(np.any(coords.c > 0)))


_TRIVIAL = "trivial (no free direction)"


def run_cpo(
    problem: CPOProblem,
    backend: Backend,
    formulation: str = "auto",
    rank_tol: float = DEFAULT_RANK_TOL,
    polish: bool = True,
    **options: object,
) -> Step:
    check_constraint_count(problem, backend, "cpo")
    system = resolve_system(problem, backend, formulation)
    raw = cpo_coordinates(problem, system, rank_tol)
    if raw.g.size == 0:
        backend, options = _NoFreeDirection(), {}
    # The backends see normalised units: y = rho y' (trust radius 1) and an objective of unit size, so that
    # their absolute tolerances mean the same whatever the scale of g, b and delta.
    rho = np.sqrt(2 * problem._data.delta)
    gamma = float(np.linalg.norm(raw.g)) or 1.0
    coords = dataclasses.replace(raw, g=raw.g / gamma, c=raw.c / rho, delta=0.5)
    row = _row_norms(coords.B, coords.metric)  # and each constraint row of unit metric norm
    coords = dataclasses.replace(coords, B=coords.B / row[:, None], c=coords.c / row)
    polishing = polish and backend.polishable
    zeros = np.zeros(problem.m)

    def done(prim: Primitive, lam: float, nu: np.ndarray, kind: str) -> Step:
        return Step(x=raw.to_x(rho * prim.y), lam=lam, nu=nu, status=prim.status, ok=True, kind=kind, system=system,
                    reference_step=raw.trpo_step, relax=zeros)

    if not np.any(problem._data.g):
        origin = ProjectionCoords(y0=np.zeros(coords.g.size), B=coords.B, c=coords.c, metric=coords.metric,
                                  to_x=coords.to_x, system=system, x_r=np.zeros(problem.n))
        prim = backend.projection(origin, **options)
        if polishing and (prim.ok or prim.almost) and not prim.infeasible:
            prim = polish_projection(origin.y0, origin.B, origin.c, origin.metric, prim, 1.0)
        if not prim.ok:
            return _failed(problem, prim, system, raw.trpo_step)
        if not prim.infeasible and coords.metric.norm_sq(prim.y) <= 1 + _TRUST_SLACK:
            return done(prim, 0.0, zeros, "zero-gradient")
    elif _plainly_infeasible(coords):
        pass  # one constraint alone misses the trust region: no need to ask the solver
    else:
        prim = backend.trust_region_lp(coords, **options)
        if polishing and (prim.ok or prim.almost) and not prim.infeasible:
            prim = polish_trust_region_lp(coords.g, coords.B, coords.c, coords.delta, coords.metric, prim)
        if not prim.ok:
            return _failed(problem, prim, system, raw.trpo_step)
        if not prim.infeasible:
            # Back to the problem's units: g = lam H x + B'nu with x = rho y', g = gamma g', rows / row.
            return done(prim, gamma * prim.lam / rho, gamma * prim.nu / row, "cpo")
    return _recover(problem, raw, coords, backend, polishing, rho * row, system, options)


def _recover(
    problem: CPOProblem,
    raw: TrustRegionCoords,
    coords: TrustRegionCoords,
    backend: Backend,
    polishing: bool,
    row_scale: np.ndarray,
    system: str,
    options: dict[str, object],
) -> Step:
    """The recovery step in the normalised coordinates ``coords`` (trust radius 1, y = rho y'; row i of
    coords is row i of raw divided by ``row_scale[i] / rho``)."""
    rho = np.sqrt(2 * problem._data.delta)
    weights = recovery_weights(coords.B, coords.metric, coords.delta)
    rows = weights > 0  # a zero row (b_i = 0 on the span) is violated whatever x: it cannot steer the step
    if not np.any(rows):
        rec = Primitive(np.zeros(coords.g.size), 0.0, np.zeros(problem.m), _TRIVIAL, True)
    else:
        B_w, c_w = weights[rows, None] * coords.B[rows], weights[rows] * coords.c[rows]
        rec = backend.trust_region_recovery(B_w, c_w, coords.delta, coords.metric, **options)
        if polishing and (rec.ok or rec.almost):
            rec = polish_recovery(B_w, c_w, coords.delta, coords.metric, rec)
    if not rec.ok:
        return _failed(problem, rec, system, raw.trpo_step)
    if not _plainly_infeasible(coords) and np.all(coords.B @ rec.y + coords.c < -1e-6):
        # The solver's "infeasible" is contradicted by a recovery point strictly inside every constraint
        # (by 1e-6 of the trust radius; a touching or tiny feasible set is no contradiction): report it.
        return _failed(
            problem,
            dataclasses.replace(rec, status=f"{rec.status} (infeasibility not confirmed)"),
            system,
            raw.trpo_step,
        )
    y = rho * rec.y
    violations = np.maximum(raw.B @ y + raw.c, 0.0)  # in the problem's own units
    # The weighted objective is the same function of y in both units; the trust constraint is rho^2 times
    # larger in y', hence lam = lam' / rho^2.
    return Step(x=raw.to_x(y), lam=rec.lam / rho**2, nu=violations, status=rec.status, ok=True, kind="recovery",
                system=system, reference_step=raw.trpo_step, relax=np.zeros(problem.m), infeasible=True,
                recovery_weights=weights / row_scale)


def _plainly_infeasible(coords: TrustRegionCoords) -> bool:
    """Some constraint alone cannot be met in the trust region. In the normalised coordinates (radius 1,
    rows of unit metric norm) b_i.y ranges over [-1, 1], so that is c_i > 1, or c_i > 0 for a zero row."""
    zero_row = ~np.any(coords.B, axis=1)
    return bool(np.any(coords.c > 1 + 1e-12) or np.any(zero_row & (coords.c > 0)))


def recovery_weights(B: np.ndarray, metric: Metric, delta: float) -> np.ndarray:
    """w_i = 1 / (sqrt(2 delta) sqrt(b_i' M^-1 b_i)), 0 for a zero row: w_i (b_i.y + c_i)_+ is the metric
    distance from y to the i-th half-space in units of the trust-region radius (see solution.py)."""
    s = np.sum(metric.whitener().functionals(B) ** 2, axis=1)
    weights = np.zeros(B.shape[0])
    positive = s > 0
    weights[positive] = 1.0 / (np.sqrt(2 * delta) * np.sqrt(s[positive]))
    return weights


def run_pcpo(
    problem: PCPOProblem,
    backend: Backend,
    formulation: str = "auto",
    rank_tol: float = DEFAULT_RANK_TOL,
    polish: bool = True,
    **options: object,
) -> Step:
    check_constraint_count(problem, backend, "pcpo")
    system = resolve_system(problem, backend, formulation)
    raw, relax = pcpo_coordinates(problem, system, rank_tol)
    if raw.y0.size == 0:
        backend, options = _NoFreeDirection(), {}
    # Normalised units: y = sigma y' with sigma = |x_r|_L, so the reward step has length 1.
    sigma = np.sqrt(max(float(raw.x_r @ problem.metric_times(raw.x_r)), 0.0)) or np.sqrt(2 * problem._data.delta)
    row = _row_norms(raw.B, raw.metric)  # and constraint rows of unit metric norm
    coords = dataclasses.replace(raw, y0=raw.y0 / sigma, B=raw.B / row[:, None], c=raw.c / (sigma * row))
    shared_infeasible = bool(np.any(relax > 0))
    if not backend.self_relaxing and shared_infeasible:
        coords = dataclasses.replace(coords, c=coords.c - relax / (sigma * row))
    prim = backend.projection(coords, **options)
    if polish and backend.polishable and (prim.ok or prim.almost):
        own = prim.relaxation if prim.relaxation is not None else 0.0
        prim = polish_projection(coords.y0, coords.B, coords.c - own, coords.metric, prim, 1.0)
    if prim.polished and not backend.self_relaxing:
        prim = dataclasses.replace(prim, infeasible=False)  # a certified optimum of the (feasible) relaxed set
    if not prim.ok:
        return _failed(problem, prim, system, raw.x_r)
    if prim.infeasible and not backend.self_relaxing:
        # The relaxed set is never empty, so the backend is wrong here: report, do not guess.
        return _failed(problem, dataclasses.replace(prim, status=f"{prim.status} (after relaxation)"), system, raw.x_r)
    if backend.self_relaxing:
        infeasible = prim.infeasible
        relax = sigma * row * prim.relaxation if prim.relaxation is not None else np.zeros(problem.m)
    else:
        infeasible = shared_infeasible
    lam = _reward_multiplier(problem, raw.x_r)
    return Step(x=raw.to_x(sigma * prim.y), lam=lam, nu=sigma * prim.nu / row, status=prim.status, ok=True,
                kind="projection", system=system, reference_step=raw.x_r,
                relax=relax if infeasible else np.zeros(problem.m), infeasible=infeasible)


def _row_norms(B: np.ndarray, metric: Metric) -> np.ndarray:
    """|b_i|_{M^-1} per row, 1 for a zero row (left as it is)."""
    norms = np.sqrt(np.sum(metric.whitener().functionals(B) ** 2, axis=1))
    return np.where(norms > 0, norms, 1.0)


def _reward_multiplier(problem: PCPOProblem, x_r: np.ndarray) -> float:
    """sqrt(q / (2 delta)) = g . x_r / (2 delta), the multiplier of the reward step's trust region."""
    return max(float(problem._data.g @ x_r), 0.0) / (2 * problem._data.delta)
