"""``solve(problem, backend=...)``: the one entry point to every backend."""

from __future__ import annotations

import time

from cmdp.errors import BadInputError
from cmdp.solvers.driver import run_cpo, run_pcpo
from cmdp.solvers.problems import CPOProblem, PCPOProblem
from cmdp.solvers.reduction import DEFAULT_RANK_TOL
from cmdp.solvers.registry import get_backend, registered
from cmdp.solvers.solution import Solution, build_solution


def _kind(problem: object) -> str:
    if isinstance(problem, CPOProblem):
        return "cpo"
    if isinstance(problem, PCPOProblem):
        return "pcpo"
    raise TypeError(f"problem must be a CPOProblem or a PCPOProblem, got {type(problem).__name__}")


def available_backends(problem_type: type | str | None = None) -> list[str]:
    """Installed backend names, optionally only those that take ``problem_type``.

    ``problem_type`` may be CPOProblem, PCPOProblem, "cpo", "pcpo" or "actions" (the action projection,
    :func:`cmdp.solvers.solve_action_projection`).
    """
    backends = registered()
    if problem_type is None:
        return sorted(backends)
    if isinstance(problem_type, str):
        kind = problem_type.lower()
    else:
        kind = {CPOProblem: "cpo", PCPOProblem: "pcpo"}.get(problem_type, "")
    if kind not in ("cpo", "pcpo", "actions"):
        raise BadInputError(
            f"problem_type must be CPOProblem, PCPOProblem, 'cpo', 'pcpo' or 'actions', got {problem_type!r}")
    return sorted(name for name, b in backends.items() if kind in b.problems)


def solve(
    problem: CPOProblem | PCPOProblem,
    backend: str = "analytic",
    formulation: str = "auto",
    rank_tol: float = DEFAULT_RANK_TOL,
    polish: bool = True,
    **options: object,
) -> Solution:
    """Solve a CPO or PCPO subproblem with the named backend.

    Args:
        problem: the subproblem.
        backend: one of :func:`available_backends` ("analytic", "clarabel", "cvxpy" for CPO; also "osqp" and
            "qpsolvers" for PCPO).
        formulation: "full" (the problem in R^n; needs a dense H), "reduced" (the exact problem in
            span{H^-1 g, H^-1 b_i}), or "auto" (full when H is dense and the backend has a full form).
        rank_tol: span directions this close to dependent (squared sine of the angle) are merged.
        polish: refine the interior-point answers of the conic backends on their active set
            (:mod:`cmdp.solvers.polish`); the status then ends in "; polished" (or "; polish rejected").
        **options: passed to the backend (solver settings; ``solver=`` for qpsolvers and cvxpy).

    Raises:
        UnknownBackendError, UnsupportedProblemError (both ValueError): the backend cannot take this
        problem; the message lists those that can.

    A backend failure does not raise: the solution has ``ok=False``, NaN x and the backend's status.
    """
    kind = _kind(problem)
    chosen = get_backend(backend, kind)
    start = time.perf_counter()
    if isinstance(problem, CPOProblem):
        step = run_cpo(problem, chosen, formulation=formulation, rank_tol=rank_tol, polish=polish, **options)
    else:
        step = run_pcpo(problem, chosen, formulation=formulation, rank_tol=rank_tol, polish=polish, **options)
    return build_solution(problem, step, chosen.name, time.perf_counter() - start)
