"""Solve one subproblem with several backends and measure how far they are from a reference backend."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from cmdp.solvers.problems import CPOProblem, PCPOProblem
from cmdp.solvers.reduction import DEFAULT_RANK_TOL
from cmdp.solvers.solution import Solution
from cmdp.solvers.solve import available_backends, solve

# Denominator floor of the relative differences (two zeros agree).
_FLOOR = 1e-12


def relative_difference(a: float | np.ndarray, b: float | np.ndarray) -> float:
    """|a - b| / max(|a|, |b|, 1e-12), with vector norms for arrays; inf when either contains NaN."""
    a_arr, b_arr = np.atleast_1d(np.asarray(a, float)), np.atleast_1d(np.asarray(b, float))
    if not (np.all(np.isfinite(a_arr)) and np.all(np.isfinite(b_arr))):
        return float("inf")
    scale = max(float(np.linalg.norm(a_arr)), float(np.linalg.norm(b_arr)), _FLOOR)
    return float(np.linalg.norm(a_arr - b_arr) / scale)


@dataclass(frozen=True)
class BackendDisagreement:
    """One backend against the reference: relative differences in x, objective and multipliers."""

    x: float
    objective: float
    multipliers: float  # the larger of lam's and nu's
    same_case: bool

    @property
    def largest(self) -> float:
        return max(self.x, self.objective, self.multipliers)


@dataclass(frozen=True)
class VerifyReport:
    """Result of :func:`verify`.

    ``x_disagreement``, ``objective_disagreement`` and ``multiplier_disagreement`` are the largest relative
    differences (see :func:`relative_difference`) over the checked backends; ``max_disagreement`` the
    largest of the three (inf if a backend failed). ``per_backend`` and ``solutions`` give the detail.
    """

    reference: str
    solutions: dict[str, Solution]
    per_backend: dict[str, BackendDisagreement] = field(default_factory=dict)

    def _largest(self, part: str) -> float:
        """The largest ``BackendDisagreement.<part>`` over the checked backends (0 with none)."""
        return max((getattr(d, part) for d in self.per_backend.values()), default=0.0)

    @property
    def x_disagreement(self) -> float:
        return self._largest("x")

    @property
    def objective_disagreement(self) -> float:
        return self._largest("objective")

    @property
    def multiplier_disagreement(self) -> float:
        return self._largest("multipliers")

    @property
    def max_disagreement(self) -> float:
        return self._largest("largest")

    @property
    def cases_agree(self) -> bool:
        return all(d.same_case for d in self.per_backend.values())

    @property
    def all_ok(self) -> bool:
        return all(s.ok for s in self.solutions.values())

    @property
    def worst_backend(self) -> str | None:
        if not self.per_backend:
            return None
        return max(self.per_backend, key=lambda name: self.per_backend[name].largest)


def verify(
    problem: CPOProblem | PCPOProblem,
    backends: Sequence[str] | None = None,
    reference: str = "cvxpy",
    formulation: str = "auto",
    rank_tol: float = DEFAULT_RANK_TOL,
    polish: bool = True,
    **options: object,
) -> VerifyReport:
    """Solve ``problem`` with ``reference`` and each of ``backends`` (default: every other installed backend
    that takes the problem and its number of constraints) and report the disagreements.

    ``formulation``, ``rank_tol``, ``polish`` and the backend ``options`` go to every :func:`solve` call.
    """
    if backends is None:
        kind = "cpo" if isinstance(problem, CPOProblem) else "pcpo"
        names = [b for b in available_backends(kind) if b != reference and not (b == "analytic" and problem.m > 1)]
    else:
        names = [b for b in backends if b != reference]
    ref = solve(problem, backend=reference, formulation=formulation, rank_tol=rank_tol, polish=polish, **options)
    solutions = {reference: ref}
    per_backend = {}
    for name in names:
        sol = solve(problem, backend=name, formulation=formulation, rank_tol=rank_tol, polish=polish, **options)
        solutions[name] = sol
        per_backend[name] = BackendDisagreement(
            x=relative_difference(sol.x, ref.x),
            objective=relative_difference(sol.objective, ref.objective),
            multipliers=max(relative_difference(sol.lam, ref.lam), relative_difference(sol.nu, ref.nu)),
            same_case=sol.case == ref.case,
        )
    return VerifyReport(reference=reference, solutions=solutions, per_backend=per_backend)
