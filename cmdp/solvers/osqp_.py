"""OSQP (ADMM with solution polishing) for the PCPO projection QP, in either metric.

min 1/2 y'My - (M y0)'y  s.t.  -inf <= B y <= -c. Both metrics arrive as M: H (KL, full space), the
identity (L2 full space, or any orthonormal span coordinates). OSQP takes no second-order cones, so it
offers no CPO trust-region problem.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
import osqp
import scipy.sparse as sp

from cmdp.errors import BadInputError
from cmdp.solvers._quiet import quiet_stdout
from cmdp.solvers.active_set import least_violation_method
from cmdp.solvers.reduction import ProjectionCoords
from cmdp.solvers.registry import Backend, Primitive, register_backend

# Polishing (an active-set refinement) makes the answer exact once ADMM finds the active set. The driver only
# hands OSQP projections onto non-empty sets (relaxed when needed), so infeasibility detection is tuned to
# fire only on clear cases: at OSQP's default 1e-4 it takes a thin feasible sliver for an empty set.
DEFAULT_SETTINGS = {
    "eps_abs": 1e-9,
    "eps_rel": 1e-9,
    "eps_prim_inf": 1e-12,
    "eps_dual_inf": 1e-12,
    "polishing": True,
    "max_iter": 20_000,
    "verbose": False,
}


class _Info(Protocol):
    status: str
    status_val: int


class _Result(Protocol):
    """What this module reads of OSQP's solve() result: primal x, constraint duals y, the info record."""

    x: np.ndarray
    y: np.ndarray
    info: _Info


def _action_qp(mu: np.ndarray, G: np.ndarray, h: np.ndarray,
               options: dict[str, object]) -> tuple[np.ndarray, np.ndarray, bool, bool, str]:
    """min 1/2 |x - mu|^2 s.t. G x <= h: (x, nu, ok, infeasible, status); x = mu where OSQP gave nothing."""
    k, M = mu.size, h.size
    sol = _osqp(sp.identity(k, format="csc"), -mu, sp.csc_matrix(G), np.full(M, -np.inf), h, options)
    status = str(sol.info.status)
    if sol.info.status_val == osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE:
        return mu.copy(), np.zeros(M), True, True, status
    x = np.asarray(sol.x, float)
    if not np.all(np.isfinite(x)):
        return mu.copy(), np.zeros(M), False, False, status
    ok = sol.info.status_val == osqp.SolverStatus.OSQP_SOLVED
    return x, np.maximum(np.asarray(sol.y, float), 0.0), ok, False, status


def _slack_qp(P: sp.csc_matrix, A: sp.csc_matrix, h: np.ndarray, options: dict[str, object]) -> np.ndarray:
    """min 1/2 z'Pz s.t. A z <= h: the minimiser z (the action projection's least-violation problem)."""
    sol = _osqp(P, np.zeros(P.shape[0]), A, np.full(h.size, -np.inf), h, options)
    return np.asarray(sol.x, float)


@register_backend
class OSQPBackend(Backend):
    name = "osqp"
    problems = ("pcpo", "actions")
    polishable = True

    project_one = least_violation_method(_action_qp, _slack_qp)

    def projection(self, coords: ProjectionCoords, **options: object) -> Primitive:
        k, m = coords.y0.size, coords.c.size
        M = coords.metric.dense()
        solver = osqp.OSQP()
        try:
            solver.setup(
                sp.triu(sp.csc_matrix(M), format="csc"),
                -(M @ coords.y0),
                sp.csc_matrix(coords.B),
                np.full(m, -np.inf),
                -coords.c,
                **{**DEFAULT_SETTINGS, **options},
            )
        except (TypeError, ValueError) as err:  # OSQP's message names the bad setting
            raise BadInputError(f"bad OSQP settings {sorted(options)}: {err}") from err
        with quiet_stdout():  # OSQP 1.1 prints a polishing note even with verbose=False
            res = solver.solve(raise_error=False)
        status = str(res.info.status)
        if res.info.status_val == osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE:
            return Primitive(np.zeros(k), 0.0, np.full(m, math.nan), status, ok=True, infeasible=True)
        ok = res.info.status_val == osqp.SolverStatus.OSQP_SOLVED
        almost = res.info.status_val in (
            osqp.SolverStatus.OSQP_SOLVED_INACCURATE,
            osqp.SolverStatus.OSQP_MAX_ITER_REACHED,
        )
        if not (ok or almost):
            return Primitive(np.zeros(k), 0.0, np.full(m, math.nan), status, ok=False)
        # OSQP's y is the multiplier of l <= By <= u: positive on an active upper bound.
        return Primitive(
            np.asarray(res.x, float),
            0.0,
            np.maximum(np.asarray(res.y, float), 0.0),
            status,
            ok=ok,
            almost=almost,
        )


def _osqp(P: sp.csc_matrix, q: np.ndarray, A: sp.csc_matrix, lower: np.ndarray, upper: np.ndarray,
          options: dict[str, object]) -> _Result:
    solver = osqp.OSQP()
    try:
        solver.setup(sp.triu(P, format="csc"), q, A, lower, upper, **{**ACTION_SETTINGS, **options})
    except (TypeError, ValueError) as err:
        raise BadInputError(f"bad OSQP settings {sorted(options)}: {err}") from err
    with quiet_stdout():
        return solver.solve(raise_error=False)


# For the action projection OSQP itself decides feasibility, so its infeasibility test keeps a usable
# tolerance (at 1e-12 it runs to the iteration limit on clearly empty sets).
ACTION_SETTINGS = {**DEFAULT_SETTINGS, "eps_prim_inf": 1e-7, "eps_dual_inf": 1e-7}
