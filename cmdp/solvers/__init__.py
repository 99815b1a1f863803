"""Convex subproblems of constrained policy optimisation and their solvers (numpy/scipy only, no torch).

- :class:`CPOProblem`, :class:`PCPOProblem` and :func:`solve` (backends: analytic, clarabel, osqp,
  qpsolvers, cvxpy, whichever are installed; :func:`available_backends`), :func:`verify` to compare them;
- the per-step action projection of a safety layer: :func:`project_actions`, :func:`solve_action_projection`
  (:class:`ActionProjectionProblem` -> :class:`ActionProjection`; backends analytic, osqp, clarabel, cvxpy);
- :func:`conjugate_gradient` for H^-1 v with only H-vector products;
- Lagrange-multiplier updates (:mod:`cmdp.solvers.multipliers`);
- the exact optimum of a finite CMDP, :func:`solve_cmdp_lp`, and exact policy evaluation.
"""

from cmdp.solvers.cg import CGResult, conjugate_gradient
from cmdp.solvers.cmdp_lp import CMDPInfeasibleError, CMDPSolution, evaluate_policy, solve_cmdp_lp
from cmdp.solvers.multipliers import (
    MULTIPLIER_KINDS,
    AdamMultiplier,
    PIDMultiplier,
    ProjectedGradientMultiplier,
    make_multiplier,
)
from cmdp.solvers.problems import CPOProblem, PCPOProblem
from cmdp.solvers.projection import (
    ACTION_STATUSES,
    ActionProjection,
    ActionProjectionProblem,
    project_actions,
    solve_action_projection,
)
from cmdp.solvers.registry import UnknownBackendError, UnsupportedProblemError
from cmdp.solvers.solution import CPO_CASES, PCPO_CASES, Solution
from cmdp.solvers.solve import available_backends, solve
from cmdp.solvers.verify import VerifyReport, verify

__all__ = [
    "ACTION_STATUSES",
    "ActionProjection",
    "ActionProjectionProblem",
    "CPO_CASES",
    "MULTIPLIER_KINDS",
    "PCPO_CASES",
    "AdamMultiplier",
    "CGResult",
    "CMDPInfeasibleError",
    "CMDPSolution",
    "CPOProblem",
    "PCPOProblem",
    "PIDMultiplier",
    "ProjectedGradientMultiplier",
    "Solution",
    "UnknownBackendError",
    "UnsupportedProblemError",
    "VerifyReport",
    "available_backends",
    "conjugate_gradient",
    "evaluate_policy",
    "make_multiplier",
    "project_actions",
    "solve",
    "solve_action_projection",
    "solve_cmdp_lp",
    "verify",
]
