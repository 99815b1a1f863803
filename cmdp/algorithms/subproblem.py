"""The step an algorithm's middle part proposes, and the convex subproblem behind the constrained ones.

CPO, PCPO and MACPO build a :class:`cmdp.solvers.CPOProblem` or :class:`cmdp.solvers.PCPOProblem` from the
surrogates, solve it with ``--solver`` (``--solver-fallback`` when that fails, ``--verify-solver`` to check
it) and hand the step with its line-search rule to the shared pipeline (:mod:`cmdp.algorithms.second_order`).
:func:`subproblem_proposal` is that common body; each algorithm names its problem and its KL bound.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cmdp import distributed
from cmdp.algorithms.line_search import Acceptance
from cmdp.config import TrainConfig
from cmdp.errors import BadInputError
from cmdp.solvers import CPOProblem, PCPOProblem, Solution, available_backends, solve, verify
from cmdp.surrogates import SurrogateData

NAN = math.nan


@dataclass(frozen=True)
class ProposedStep:
    """What an algorithm's middle part hands back: the step (None to skip), the line search's rule, the
    solver bookkeeping, the algorithm's multiplier for the log, and for CPO's recovery step the linearised
    violation b.x + c it leaves (``recovery_violation``; NaN otherwise)."""

    x: np.ndarray | None
    acceptance: Acceptance | None
    case: str
    multiplier: float = NAN
    outcome: SolveOutcome | None = None
    recovery_violation: float = NAN

    def __post_init__(self) -> None:
        if (self.x is None) != (self.acceptance is None):
            raise BadInputError("a proposed step needs both a step x and its line-search rule, or neither")


@dataclass(frozen=True)
class SolveOutcome:
    """The solver's answer (None when the update is skipped, with ``skip_reason``), the backend that gave
    it, and with ``verify_solver`` the relative difference of its step from the reference's."""

    solution: Solution | None
    backend: str
    disagreement: float
    skip_reason: str
    time: float


def _failure(sol: Solution) -> str:
    if not sol.ok:
        return f"status {sol.status!r}"
    if not np.all(np.isfinite(sol.x)):
        return "non-finite step"
    return ""


def solve_subproblem(problem: CPOProblem | PCPOProblem, train: TrainConfig) -> SolveOutcome:
    """Solve with ``train.solver``; on a failure (an exception, a failed status or a non-finite step) try
    ``train.solver_fallback`` (when set and different), else skip. Never returns a garbage step."""
    start = time.perf_counter()
    reasons = []
    backends = [train.solver]
    if train.solver_fallback not in ("", train.solver):
        backends.append(train.solver_fallback)
    for backend in backends:
        try:
            sol = solve(problem, backend=backend)
        except Exception as err:  # noqa: BLE001 (any solver failure is reported and survived)
            reasons.append(f"{backend}: {type(err).__name__}: {err}")
            continue
        why = _failure(sol)
        if why:
            reasons.append(f"{backend}: {why}")
            continue
        if reasons:
            warnings.warn(f"solver {train.solver!r} failed ({'; '.join(reasons)}); used {backend!r}",
                          stacklevel=2)
        disagreement = _verify(problem, backend, train) if train.verify_solver else NAN
        return SolveOutcome(sol, backend, disagreement, "", time.perf_counter() - start)
    reason = "; ".join(reasons)
    warnings.warn(f"update skipped: every solver failed ({reason})", stacklevel=2)
    return SolveOutcome(None, "", NAN, reason, time.perf_counter() - start)


def _verify(problem: CPOProblem | PCPOProblem, backend: str, train: TrainConfig) -> float:
    """Relative difference |x - x_ref| / max(|x|, |x_ref|) of ``backend``'s step from the reference's."""
    if backend == train.verify_solver:
        return 0.0
    try:
        report = verify(problem, backends=[backend], reference=train.verify_solver)
        disagreement = report.per_backend[backend].x
    except Exception as err:  # noqa: BLE001 (a failing reference is reported, not fatal)
        warnings.warn(f"verification with {train.verify_solver!r} failed: {type(err).__name__}: {err}",
                      stacklevel=3)
        return math.inf
    if not disagreement <= train.verify_tolerance:
        warnings.warn(f"SOLVER DISAGREEMENT: {backend!r} and reference {train.verify_solver!r} steps differ "
                      f"by {disagreement:.3g} (relative), above the tolerance {train.verify_tolerance:g}",
                      stacklevel=3)
    return disagreement


def several_constraint_backends(train: TrainConfig, problem_kind: str) -> TrainConfig:
    """With m > 1 constraints the analytic dual does not apply (it takes one): a run on the default
    ``--solver analytic`` moves to ``clarabel`` with a printed notice, an ``analytic`` fallback to ``cvxpy``;
    ``--verify-solver analytic`` (asked for explicitly) is refused. One constraint: ``train`` unchanged."""
    if train.n_costs == 1:
        return train
    if train.verify_solver == "analytic":
        able = [b for b in available_backends(problem_kind) if b != "analytic"]
        raise BadInputError(f"bad value for verify_solver: 'analytic' with {train.n_costs} constraints; the "
                            f"analytic dual takes one; valid: {', '.join(able)}")
    changes: dict[str, str] = {}
    if train.solver == "analytic":
        changes["solver"] = "clarabel"
    if train.solver_fallback == "analytic":
        changes["solver_fallback"] = "cvxpy" if changes.get("solver", train.solver) != "cvxpy" else "clarabel"
    if changes and distributed.is_main():
        print(f"{train.algo}: {train.n_costs} constraints: the analytic dual takes one, so "
              + ", ".join(f"{k.replace('_', '-')} {v}" for k, v in changes.items()) + " (docs/algorithms.md)")
    return dataclasses.replace(train, solver=changes.get("solver", train.solver),
                               solver_fallback=changes.get("solver_fallback", train.solver_fallback))


def check_backends(train: TrainConfig, problem_kind: str) -> None:
    """Refuse unknown or unsuitable solver names before the run starts (bad input)."""
    able = available_backends(problem_kind)
    for flag, name in (("solver", train.solver), ("solver_fallback", train.solver_fallback),
                       ("verify_solver", train.verify_solver)):
        if name and name not in able:
            raise BadInputError(f"bad value for {flag}: {name!r}; valid for {problem_kind.upper()}: "
                                f"{', '.join(able)}")


def subproblem_proposal(data: SurrogateData, problem: Callable[[SurrogateData], CPOProblem | PCPOProblem],
                        train: TrainConfig, kl_max: Callable[[Solution], float],
                        recovery_case: str | None = None) -> ProposedStep:
    """The common body of CPO's and PCPO's step (and MACPO's per agent): build ``problem(data)``, solve it
    (:func:`solve_subproblem`: fallback and verification as configured), and accept line-search trials by
    :meth:`Acceptance.for_constraints` with the KL bound ``kl_max(solution)``.

    A problem that cannot be built (non-finite data, a CG answer that is not H^-1 of anything) or a solve
    that fails everywhere gives no step (case "failed"). A solution in ``recovery_case`` (CPO's "infeasible",
    whose nu is the violation left, not a multiplier) logs ``recovery_violation`` sum_i nu_i; any other logs
    ``multiplier`` sum_i nu_i.
    """
    # The constraint value(s) c in b's per-step units, one per constraint (cmdp.surrogates.units): the
    # subproblem's half-spaces b_i.x + c_i <= 0 and the line search's cost bounds both read it.
    c = data.c
    try:
        built = problem(data)
    except ValueError as err:  # non-finite data or a CG answer that is not H^-1 of anything
        return ProposedStep(None, None, "failed", outcome=SolveOutcome(None, "", NAN, f"bad subproblem: {err}", 0.0))
    outcome = solve_subproblem(built, train)
    if outcome.solution is None:
        return ProposedStep(None, None, "failed", outcome=outcome)
    solution = outcome.solution
    acceptance = Acceptance.for_constraints(c, kl_max(solution))
    nu = float(np.sum(solution.nu))
    if solution.case == recovery_case:
        return ProposedStep(solution.x, acceptance, solution.case, outcome=outcome, recovery_violation=nu)
    return ProposedStep(solution.x, acceptance, solution.case, multiplier=nu, outcome=outcome)
