"""Clarabel (interior point, conic) through its own Python API: the CPO problem as an SOCP, the recovery
problem and the projection as QPs over a second-order cone / the nonnegative orthant.

Clarabel's form: min 1/2 y'Py + q'y s.t. A y + s = b, s in a product of cones. The trust region
1/2 y'My <= delta is the cone (sqrt(2 delta), R y) in SOC, with R'R = M (R = I in orthonormal span
coordinates, the Cholesky factor of H in the full space).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

import clarabel
import numpy as np
import scipy.sparse as sp

from cmdp.errors import BadInputError
from cmdp.solvers.active_set import least_violation_method
from cmdp.solvers.reduction import Metric, ProjectionCoords, TrustRegionCoords
from cmdp.solvers.registry import Backend, Primitive, register_backend

# A little tighter than Clarabel's 1e-8 defaults; x of an LP over a ball is only as accurate as the square
# root of the gap, which the driver's polishing (cmdp.solvers.polish) repairs. Tighter still often ends in
# AlmostSolved.
DEFAULT_SETTINGS = {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9}
_SOLVED = ("Solved",)
# Stopped short of the tolerance: the iterate is kept as a start for polishing (which certifies it or not).
_ALMOST = ("AlmostSolved", "InsufficientProgress", "MaxIterations")
_STALLED = ("AlmostSolved", "InsufficientProgress", "NumericalError", "MaxIterations")
# An almost-certain infeasibility is taken as one: the driver then checks that the recovery step does
# violate a constraint.
_INFEASIBLE = ("PrimalInfeasible", "AlmostPrimalInfeasible")


class _Solution(Protocol):
    """What this module reads of Clarabel's DefaultSolution (primal x, cone duals z, the status enum)."""

    x: Sequence[float]
    z: Sequence[float]
    status: object


def _settings(options: dict[str, object], tightened: bool = True) -> clarabel.DefaultSettings:
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    for key, value in {**(DEFAULT_SETTINGS if tightened else {}), **options}.items():
        if not hasattr(settings, key):
            valid = sorted(k for k in dir(settings) if not k.startswith("_"))
            raise BadInputError(f"unknown Clarabel setting {key!r}; valid settings: {valid}")
        setattr(settings, key, value)
    return settings


def _final(status: str) -> str:
    """The status of the last attempt (after a retry the string holds both)."""
    return status.rsplit(": ", 1)[-1]


def _factor(metric: Metric) -> sp.csc_matrix:
    """R with R'R = M as a sparse matrix (the identity, or the Cholesky factor of the full-space H)."""
    return sp.identity(metric.dim, format="csc") if metric.is_identity else sp.csc_matrix(metric.factor)


def _run(
    P: sp.spmatrix, q: np.ndarray, A: sp.spmatrix, b: np.ndarray, cones: list, options: dict[str, object]
) -> tuple[_Solution, str]:
    """Solve; if the tightened defaults stall (and the caller set no options), retry at Clarabel's own."""
    data = (sp.triu(P, format="csc"), q, sp.csc_matrix(A), b, cones)
    sol = clarabel.DefaultSolver(*data, _settings(options)).solve()
    status = str(sol.status).split(".")[-1]
    if status in _STALLED and not options:
        retry = clarabel.DefaultSolver(*data, _settings({}, tightened=False)).solve()
        retry_status = str(retry.status).split(".")[-1]
        return retry, f"{status}, retried at Clarabel defaults: {retry_status}"
    return sol, status


def _soc_rows(R: sp.spmatrix, delta: float, extra_cols: int = 0) -> tuple[sp.spmatrix, np.ndarray]:
    """Rows of A and b for (sqrt(2 delta), R y) in SOC: s = b - A y with A = [0; -R]."""
    k = R.shape[1]
    A = sp.vstack([sp.csc_matrix((1, k)), -R])
    if extra_cols:
        A = sp.hstack([A, sp.csc_matrix((A.shape[0], extra_cols))])
    b = np.zeros(R.shape[0] + 1)
    b[0] = math.sqrt(2 * delta)
    return A, b


def _action_qp(mu: np.ndarray, G: np.ndarray, h: np.ndarray,
               options: dict[str, object]) -> tuple[np.ndarray, np.ndarray, bool, bool, str]:
    """min 1/2 |x - mu|^2 s.t. G x <= h: (x, nu, ok, infeasible, status); x = mu where Clarabel gave nothing."""
    k, M = mu.size, h.size
    sol, status = _run(sp.identity(k, format="csc"), -mu, sp.csc_matrix(G), h, [clarabel.NonnegativeConeT(M)],
                       options)
    if _final(status) in _INFEASIBLE:
        return mu.copy(), np.zeros(M), True, True, status
    x = np.asarray(sol.x, float)
    if x.size != k or not np.all(np.isfinite(x)):
        return mu.copy(), np.zeros(M), False, False, status
    return x, np.maximum(np.asarray(sol.z, float), 0.0), _final(status) in _SOLVED, False, status


def _slack_qp(P: sp.csc_matrix, A: sp.csc_matrix, h: np.ndarray, options: dict[str, object]) -> np.ndarray:
    """min 1/2 z'Pz s.t. A z <= h: the minimiser z (the action projection's least-violation problem)."""
    sol, _ = _run(P, np.zeros(P.shape[0]), A, h, [clarabel.NonnegativeConeT(h.size)], options)
    return np.asarray(sol.x, float)


@register_backend
class ClarabelBackend(Backend):
    name = "clarabel"
    problems = ("cpo", "pcpo", "actions")
    polishable = True

    project_one = least_violation_method(_action_qp, _slack_qp)

    def trust_region_lp(self, coords: TrustRegionCoords, **options: object) -> Primitive:
        B, c, k, m = coords.B, coords.c, coords.g.size, coords.c.size
        R = _factor(coords.metric)
        A_soc, b_soc = _soc_rows(R, coords.delta)
        A = sp.vstack([sp.csc_matrix(B), A_soc])
        b = np.concatenate([-c, b_soc])
        cones = [clarabel.NonnegativeConeT(m), clarabel.SecondOrderConeT(R.shape[0] + 1)]
        sol, status = _run(sp.csc_matrix((k, k)), -coords.g, A, b, cones, options)
        if _final(status) in _INFEASIBLE:
            return Primitive(np.zeros(k), math.nan, np.full(m, math.nan), status, ok=True, infeasible=True)
        z = np.asarray(sol.z)
        # Stationarity g - B'nu = z_0 R'(R y)/sqrt(2 delta) on the cone boundary: lam = z_0 / sqrt(2 delta).
        return Primitive(
            np.asarray(sol.x),
            float(z[m]) / b_soc[0],
            z[:m].copy(),
            status,
            ok=_final(status) in _SOLVED,
            almost=_final(status) in _ALMOST,
        )

    def trust_region_recovery(
        self, B: np.ndarray, c: np.ndarray, delta: float, metric: Metric, **options: object
    ) -> Primitive:
        # min |t| (the same minimiser as 1/2 |t|^2; as a cone epigraph Clarabel solves it far more reliably)
        # over (y, t, s): B y - t <= -c, -t <= 0, (sqrt(2 delta), R y) in SOC, (s, t) in SOC, minimise s.
        m, k = B.shape
        R = _factor(metric)
        n_var = k + m + 1
        q = np.zeros(n_var)
        q[-1] = 1.0
        A_soc, b_soc = _soc_rows(R, delta, extra_cols=m + 1)
        epigraph = sp.hstack(
            [
                sp.csc_matrix((m + 1, k)),
                sp.vstack([sp.csc_matrix((1, m)), -sp.identity(m)]),
                sp.vstack([-sp.identity(1), sp.csc_matrix((m, 1))]),
            ]
        )
        A = sp.vstack(
            [
                sp.hstack([sp.csc_matrix(B), -sp.identity(m), sp.csc_matrix((m, 1))]),
                sp.hstack([sp.csc_matrix((m, k)), -sp.identity(m), sp.csc_matrix((m, 1))]),
                A_soc,
                epigraph,
            ]
        )
        b = np.concatenate([-c, np.zeros(m), b_soc, np.zeros(m + 1)])
        cones = [
            clarabel.NonnegativeConeT(2 * m),
            clarabel.SecondOrderConeT(R.shape[0] + 1),
            clarabel.SecondOrderConeT(m + 1),
        ]
        sol, status = _run(sp.csc_matrix((n_var, n_var)), q, A, b, cones, options)
        x, z = np.asarray(sol.x), np.asarray(sol.z)
        # The trust multiplier of min |t| times |t| is that of min 1/2 |t|^2 (gradients t/|t| and t).
        lam = float(z[2 * m]) / b_soc[0] * float(np.linalg.norm(x[k : k + m]))
        return Primitive(
            x[:k].copy(),
            lam,
            x[k : k + m].copy(),
            status,
            ok=_final(status) in _SOLVED,
            almost=_final(status) in _ALMOST,
        )

    def projection(self, coords: ProjectionCoords, **options: object) -> Primitive:
        # Posed in whitened variables u = R y (R'R = M): min 1/2 |u - R y0|^2 s.t. (B R^-1) u + c <= 0. The
        # same QP, but with P = I: given P = H directly, Clarabel can stall on an ill-conditioned H.
        k, m = coords.y0.size, coords.c.size
        w = coords.metric.whitener()
        u0 = w.to_u(coords.y0)
        sol, status = _run(
            sp.identity(k, format="csc"),
            -u0,
            sp.csc_matrix(w.functionals(coords.B)),
            -coords.c,
            [clarabel.NonnegativeConeT(m)],
            options,
        )
        if _final(status) in _INFEASIBLE:
            return Primitive(np.zeros(k), 0.0, np.full(m, math.nan), status, ok=True, infeasible=True)
        return Primitive(
            w.from_u(np.asarray(sol.x)),
            0.0,
            np.asarray(sol.z).copy(),
            status,
            ok=_final(status) in _SOLVED,
            almost=_final(status) in _ALMOST,
        )
