"""The answer of a backend, with the quantities every caller checks computed the same way for all backends.

Case names (``Solution.case``)
------------------------------
CPO:
- ``"cost-inactive"``: the cost constraints do not bind at the natural-gradient step sqrt(2 delta/q) H^-1 g,
  which is the answer (nu = 0, lam = sqrt(q / (2 delta))): a plain TRPO step.
- ``"both-active"``: the trust region and at least one cost constraint bind (lam > 0, some nu > 0).
- ``"cost-active"``: cost constraints bind but the trust region does not (lam = 0). This happens when g is a
  combination of the binding b_i, e.g. g parallel to b; the optimal set is then a slice of the trust
  region and x is its minimum-KL point (for m = 1: x = -(c/s) H^-1 b).
- ``"zero-gradient"``: g = 0; every feasible point is optimal and x is the minimum-KL feasible point
  (0 when c <= 0), lam = nu = 0.
- ``"infeasible"``: no x satisfies all constraints inside the trust region (or exactly one point does,
  which is then this step). x is the recovery step, the point of the trust region closest to the
  constraint set in the least-squares sense: it minimises sum_i d_i(x)^2 with
  d_i(x) = max(0, b_i.x + c_i) / sqrt(2 delta b_i'H^-1 b_i), the H-distance from x to the i-th half-space
  in units of the trust-region radius (so rescaling a constraint does not change the step). For m = 1
  this is -sqrt(2 delta/(b'H^-1 b)) H^-1 b. Here ``nu`` holds the violations (b_i.x + c_i)_+ left at x
  and ``lam`` the trust-region multiplier of the recovery problem min 1/2 sum_i d_i(x)^2.
PCPO:
- ``"no-projection"``: the reward step satisfies the constraints; x = x_r.
- ``"projected"``: x is the projection of x_r onto the constraint set, nu its multipliers.
- ``"infeasible"``: the half-spaces have no common point (dependent b_i, e.g. b = 0 with c > 0); x is the
  projection onto {B x + c <= p*}, where p* are the violations left at the points that minimise the sum of
  squared L-distances to the half-spaces (x = x_r when b = 0).
For PCPO, ``lam`` is the multiplier of the reward step's trust region, sqrt(q / (2 delta)).
A failed backend gives case ``"failed"`` (with ``ok`` False).

KKT residual
------------
``kkt_residual`` is the largest of these relative violations, computed in the full space with the
problem's own H (so for an operator H with conjugate-gradient H^-1 g and H^-1 b it also shows the CG error):
stationarity |grad of Lagrangian| / (largest term in it), in the dual norm |r|_{H^-1} for a dense H (the
2-norm for an operator H, where an ill-conditioned H can make it large for an x right to rounding),
primal feasibility (b_i.x + c_i)_+ / (|b_i| |x| + |c_i|) and (1/2 x'Hx - delta)_+ / delta, negative
multipliers and complementarity products scaled by the total "lam delta + sum nu_i (|b_i||x| + |c_i|)".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from cmdp.errors import BadInputError
from cmdp.solvers.problems import CPOProblem, PCPOProblem

CPO_CASES = ("cost-inactive", "both-active", "cost-active", "zero-gradient", "infeasible")
PCPO_CASES = ("no-projection", "projected", "infeasible")
_TINY = 1e-300
# The trust region counts as slack when lam <= this times the multiplier of the plain TRPO step.
_INACTIVE_LAM_TOL = 1e-7
# A constraint counts as satisfied at the reward/TRPO step when b.x + c <= this * (|b||x| + |c|).
_FEASIBLE_TOL = 1e-9


@dataclass(frozen=True)
class Step:
    """Internal: what the driver hands over to :func:`build_solution`."""

    x: np.ndarray
    lam: float
    nu: np.ndarray  # (m,)
    status: str
    ok: bool
    kind: str  # "cpo", "zero-gradient", "recovery", "projection"
    system: str
    reference_step: np.ndarray  # TRPO step (CPO) or x_r (PCPO)
    relax: np.ndarray  # (m,) PCPO relaxation p*, zeros otherwise
    infeasible: bool = False
    recovery_weights: np.ndarray | None = None  # (m,) row weights of the recovery problem


@dataclass(frozen=True)
class Solution:
    """A solved CPO or PCPO subproblem.

    Attributes:
        x: the step (n,), in parameter units; all NaN when ``ok`` is False.
        lam: trust-region multiplier (float, >= 0).
        nu: cost multiplier(s): a float for one constraint, an (m,) array for several.
        case: see the module docstring (``CPO_CASES`` / ``PCPO_CASES``).
        status: the backend's own status string.
        ok: False when the backend failed (then x, lam, nu are NaN; do not use them).
        objective: g . x.
        cost_constraint: b . x + c (float, or (m,) array), <= 0 when feasible.
        trust_constraint: 1/2 x'Hx - delta, <= 0 inside the trust region.
        kkt_residual: relative KKT violation (module docstring); NaN when not ok.
        solve_time: wall-clock seconds spent in :func:`cmdp.solvers.solve` for this answer.
        backend: backend name.
        formulation: coordinate system the backend worked in: "full", "orthonormal" or "cholesky".
    """

    x: np.ndarray
    lam: float
    nu: float | np.ndarray
    case: str
    status: str
    ok: bool
    objective: float
    cost_constraint: float | np.ndarray
    trust_constraint: float
    kkt_residual: float
    solve_time: float
    backend: str
    formulation: str


def _per_constraint(values: np.ndarray, scalar: bool) -> float | np.ndarray:
    return float(values[0]) if scalar else values.copy()


def _constraint_scales(B: np.ndarray, c: np.ndarray, x: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
    """|b_i| |x| + |c_i|, the size of the terms of b_i.x + c_i; with |x| at least |reference| (the TRPO
    step or x_r), so that a step that is (nearly) zero does not make every rounding error relative 1."""
    size = np.linalg.norm(x) if reference is None else max(np.linalg.norm(x), np.linalg.norm(reference))
    return np.maximum(np.linalg.norm(B, axis=1) * size + np.abs(c), _TINY)


def _dual_norm_fn(problem: CPOProblem | PCPOProblem, metric: str = "kl"):
    """r -> |r|_{H^-1} = sqrt(r'H^-1 r) (the norm dual to the trust region's) for a dense H, |r| for the
    identity metric or an operator H (no H^-1 at hand). In the dual norm a gradient residual does not grow
    with cond(H) for an x that is right to rounding; in the 2-norm it can (H x magnifies x's error)."""
    chol = problem.cholesky_upper() if metric == "kl" else None
    if chol is None:
        return np.linalg.norm

    def dual(r: np.ndarray) -> float:
        return float(np.linalg.norm(scipy.linalg.solve_triangular(chol, r, trans="T", lower=False)))

    return dual


def _satisfied(B: np.ndarray, c: np.ndarray, x: np.ndarray) -> bool:
    return bool(np.all(B @ x + c <= _FEASIBLE_TOL * _constraint_scales(B, c, x)))


def cpo_kkt_residual(problem: CPOProblem, step: Step, Hx: np.ndarray) -> float:
    """Relative KKT violation of the CPO problem (or of the recovery problem for an infeasible step)."""
    d = problem._data
    norm = _dual_norm_fn(problem)
    x, lam, nu = step.x, step.lam, step.nu
    kl = 0.5 * float(x @ Hx)
    cost = d.B @ x + d.c
    cscale = _constraint_scales(d.B, d.c, x, step.reference_step)
    trust_feas = max(0.0, kl - d.delta) / d.delta
    if step.kind == "recovery":
        # min 1/2 |W (Bx + c)_+|^2 s.t. 1/2 x'Hx <= delta: B'W^2 p + lam Hx = 0, nu = p = (Bx + c)_+.
        p = np.maximum(cost, 0.0)
        weights = step.recovery_weights
        if weights is None:
            raise BadInputError("a recovery step must carry its recovery_weights")
        pull = d.B.T @ (weights**2 * p)
        grad = pull + lam * Hx
        # Scale by the size of the separate pulls: at an interior minimiser they cancel to ~0.
        pulls = sum(norm(b) * w * w * p_i for b, w, p_i in zip(d.B, weights, p, strict=True) if p_i > 0)
        gscale = max(pulls, lam * norm(Hx), _TINY)
        oscale = max(float((weights * p) @ (weights * p)), lam * d.delta, _TINY)
        nu_err = np.linalg.norm(nu - p) / max(np.linalg.norm(p), np.max(cscale) * 1e-12, _TINY)
        return float(
            max(
                norm(grad) / gscale,
                trust_feas,
                max(0.0, -lam) * d.delta / oscale,
                lam * abs(kl - d.delta) / oscale,
                nu_err,
            )
        )
    Bnu = d.B.T @ nu
    grad = d.g - lam * Hx - Bnu
    gscale = max(norm(d.g), lam * norm(Hx), norm(Bnu), _TINY)
    oscale = max(abs(lam) * d.delta + float(np.abs(nu) @ cscale), float(np.linalg.norm(d.g) * np.linalg.norm(x)),
                 _TINY)
    parts = [
        norm(grad) / gscale,
        trust_feas,
        float(np.max(np.maximum(cost, 0.0) / cscale)),
        max(0.0, -lam) * d.delta / oscale,
        float(np.max(np.maximum(-nu, 0.0) * cscale)) / oscale,
        abs(lam) * abs(kl - d.delta) / oscale,
        float(np.max(np.abs(nu * cost))) / oscale,
    ]
    return float(max(parts))


def pcpo_kkt_residual(problem: PCPOProblem, step: Step) -> float:
    """Relative KKT violation of the projection onto {B x + c <= p*} (p* = 0 unless infeasible)."""
    d = problem._data
    norm = _dual_norm_fn(problem, problem.metric)
    x, nu, x_r = step.x, step.nu, step.reference_step
    diff = x - x_r
    L_diff = problem.metric_times(diff)
    c = d.c - step.relax
    cost = d.B @ x + c
    cscale = _constraint_scales(d.B, c, x, x_r)
    Bnu = d.B.T @ nu
    grad = L_diff + Bnu
    gscale = max(norm(L_diff), norm(Bnu), norm(problem.metric_times(x_r)), _TINY)
    # Complementarity is measured against the size of the problem, |x_r|_L^2, so that solver noise in a
    # zero multiplier of a slack constraint does not count as a violation.
    oscale = max(float(np.abs(nu) @ cscale), abs(float(diff @ L_diff)), float(x_r @ problem.metric_times(x_r)), _TINY)
    parts = [
        norm(grad) / gscale,
        float(np.max(np.maximum(cost, 0.0) / cscale)),
        float(np.max(np.maximum(-nu, 0.0) * cscale)) / oscale,
        float(np.max(np.abs(nu * cost))) / oscale,
    ]
    return float(max(parts))


def _cpo_case(problem: CPOProblem, step: Step) -> str:
    if step.kind == "recovery":
        return "infeasible"
    if step.kind == "zero-gradient":
        return "zero-gradient"
    if _satisfied(problem.B, problem.c_vector, step.reference_step):
        return "cost-inactive"
    # The trust region binds iff its multiplier is positive: judged against the multiplier of the plain
    # TRPO step, sqrt(q / (2 delta)) = g . x_trpo / (2 delta) (recomputing 1/2 x'Hx - delta instead is
    # at the mercy of rounding when H is ill-conditioned).
    lam_trpo = max(float(problem._data.g @ step.reference_step), 0.0) / (2 * problem._data.delta)
    return "cost-active" if step.lam <= _INACTIVE_LAM_TOL * lam_trpo else "both-active"


def _pcpo_case(problem: PCPOProblem, step: Step) -> str:
    if step.infeasible:
        return "infeasible"
    return "no-projection" if _satisfied(problem.B, problem.c_vector, step.reference_step) else "projected"


def build_solution(problem: CPOProblem | PCPOProblem, step: Step, backend: str, solve_time: float) -> Solution:
    """Derive objective, constraint values, KKT residual and case from a driver step."""
    d = problem._data
    scalar = d.scalar_constraint
    if not step.ok:
        nan_nu = np.full(problem.m, np.nan)
        return Solution(
            x=np.full(problem.n, np.nan),
            lam=float("nan"),
            nu=_per_constraint(nan_nu, scalar),
            case="failed",
            status=step.status,
            ok=False,
            objective=float("nan"),
            cost_constraint=_per_constraint(nan_nu, scalar),
            trust_constraint=float("nan"),
            kkt_residual=float("nan"),
            solve_time=solve_time,
            backend=backend,
            formulation=step.system,
        )
    Hx = problem.H_times(step.x)
    kl = 0.5 * float(step.x @ Hx)
    if isinstance(problem, CPOProblem):
        case = _cpo_case(problem, step)
        kkt = cpo_kkt_residual(problem, step, Hx)
    else:
        case = _pcpo_case(problem, step)
        kkt = pcpo_kkt_residual(problem, step)
    return Solution(
        x=step.x,
        lam=float(step.lam),
        nu=_per_constraint(step.nu, scalar),
        case=case,
        status=step.status,
        ok=True,
        objective=float(d.g @ step.x),
        cost_constraint=_per_constraint(d.B @ step.x + d.c, scalar),
        trust_constraint=kl - d.delta,
        kkt_residual=kkt,
        solve_time=solve_time,
        backend=backend,
        formulation=step.system,
    )
