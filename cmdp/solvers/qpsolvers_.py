"""The PCPO projection QP through qpsolvers, so any QP solver it knows can be used: ``solver=`` picks one
of ``qpsolvers.available_solvers`` (default: clarabel when installed, else the first available).

Uses ``qpsolvers.solve_problem`` (the same interface as ``solve_qp``) to get the inequality multipliers.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import qpsolvers
import scipy.sparse as sp

from cmdp.errors import BadInputError
from cmdp.solvers.reduction import ProjectionCoords
from cmdp.solvers.registry import Backend, Primitive, register_backend, solver_option

# Tight tolerances for the solvers that are commonly installed; other solvers run at their defaults.
SOLVER_DEFAULTS: dict[str, dict[str, object]] = {
    "clarabel": {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9},
    "osqp": {"eps_abs": 1e-9, "eps_rel": 1e-9, "eps_prim_inf": 1e-12, "polishing": True, "max_iter": 20_000},
    "scs": {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iters": 100_000},
    "proxqp": {"eps_abs": 1e-12},
}


def default_solver() -> str:
    available = list(qpsolvers.available_solvers)
    if not available:
        raise BadInputError("qpsolvers finds no QP solver installed")
    return "clarabel" if "clarabel" in available else available[0]


@register_backend
class QPSolversBackend(Backend):
    name = "qpsolvers"
    problems = ("pcpo",)
    polishable = True

    def projection(self, coords: ProjectionCoords, **options: object) -> Primitive:
        solver = solver_option(options)
        name = default_solver() if solver is None else solver
        if name not in qpsolvers.available_solvers:
            raise BadInputError(f"unknown qpsolvers solver {name!r}; installed: {sorted(qpsolvers.available_solvers)}")
        # Posed in whitened variables u = R y (R'R = M): P = I, G = B R^-1, the same QP, which the solvers
        # handle far better than P = H when H is ill-conditioned.
        w = coords.metric.whitener()
        k = coords.y0.size
        P, G = np.eye(k), w.functionals(coords.B)
        if name in qpsolvers.sparse_solvers:  # they want CSC matrices (and warn on dense ones)
            P, G = sp.identity(k, format="csc"), sp.csc_matrix(G)
        problem = qpsolvers.Problem(P=P, q=-w.to_u(coords.y0), G=G, h=-coords.c)
        # Solver-specific settings, forwarded as they are: qpsolvers types them per solver, not here.
        settings: dict[str, Any] = {**SOLVER_DEFAULTS.get(name, {}), **options}
        with warnings.catch_warnings():  # a solver's "terminated with status ..." is reported in the status
            warnings.simplefilter("ignore", UserWarning)
            sol = qpsolvers.solve_problem(problem, solver=name, **settings)
            status = f"{name}: {_describe(sol)}"
            if not sol.found and not options and name in SOLVER_DEFAULTS:
                # The tightened tolerances stalled: retry at the solver's own defaults (polishing certifies).
                sol = qpsolvers.solve_problem(problem, solver=name)
                status += f", retried at defaults: {_describe(sol)}"
        m = coords.c.size
        usable = sol.x is not None and sol.z is not None and np.all(np.isfinite(sol.x)) and np.all(np.isfinite(sol.z))
        if not usable:
            return Primitive(np.zeros(k), 0.0, np.full(m, np.nan), status, ok=False)
        x = w.from_u(np.asarray(sol.x, float))
        # An answer that is not "found" may still be close (e.g. Clarabel's AlmostSolved): a start for polishing.
        return Primitive(
            x, 0.0, np.maximum(np.asarray(sol.z, float), 0.0), status, ok=bool(sol.found), almost=not sol.found
        )


def _describe(sol: qpsolvers.Solution) -> str:
    extra = sol.extras.get("status") if isinstance(sol.extras, dict) else None
    word = "found" if sol.found else "not found"
    return f"{word} ({str(extra).split('.')[-1]})" if extra is not None else word
