r"""Closed-form solutions for one cost constraint: the CPO dual and the PCPO half-space projection.

The driver hands these primitives the problem in H-orthonormal span coordinates (metric the identity), so
with v = H^-1 g and w = H^-1 b the scalars below are q = g'H^-1 g = |g|^2, r = g'H^-1 b = g.b and
s = b'H^-1 b = |b|^2.

CPO dual, derived with g the gradient of the reward OBJECTIVE (maximised)
-----------------------------------------------------------------------------
Lagrangian L(x, lam, nu) = g.x - lam (1/2 x'x - delta) - nu (b.x + c), lam, nu >= 0. For lam > 0 it is
maximised at x = (g - nu b)/lam, which gives the dual function (to be minimised)

    D(lam, nu) = (q - 2 nu r + nu^2 s) / (2 lam) + lam delta - nu c.

Minimising over nu >= 0: nu*(lam) = max(0, (r + lam c)/s). Note the PLUS: SafePO and OmniSafe use
nu = max(0, lam c - r)/s, which is right only when g is the gradient of a loss (r of the opposite sign).
Substituting nu*:

    nu* > 0  (lam c + r > 0):   D_a(lam) = 1/2 (A/lam + B lam) - r c/s,  A = q - r^2/s,  B = 2 delta - c^2/s
    nu* = 0  (lam c + r <= 0):  D_b(lam) = 1/2 (q/lam + 2 delta lam)

D(lam) = D(lam, nu*(lam)) is convex in lam (a partial minimum of the jointly convex perspective D) and C^1,
so its minimum is the better of the two pieces, each minimised over its own interval: the free minimisers
sqrt(A/B) and sqrt(q/(2 delta)) clamped to {lam c + r > 0} and {lam c + r <= 0} (the interval bound is -r/c;
the anchors' r/c has the flipped sign). Then x = (g - nu b)/lam = (g - (r/s) b)/lam - (c/s) b on the first
piece, which stays defined when A = 0 (g parallel to b): lam -> 0 and x = -(c/s) b, the minimum-KL point of
the constraint boundary (the optimal set is then a whole slice of the trust region, and this is its centre).

Cases handled before the dual: b = 0 (no direction changes the cost: TRPO step if c <= 0, else infeasible),
c > 0 with B <= 0 (the half-space misses the trust region, or touches it in one point, which is the
recovery step itself): infeasible, recovery step x = -sqrt(2 delta/s) w.
"""

from __future__ import annotations

import math
from typing import SupportsInt

import numpy as np

from cmdp.errors import BadInputError
from cmdp.solvers.active_set import project_exact
from cmdp.solvers.reduction import Metric, ProjectionCoords, TrustRegionCoords
from cmdp.solvers.registry import ActionAnswer, Backend, Primitive, UnsupportedProblemError, register_backend

# g is treated as parallel to b when the squared sine of their angle (in H) is below this; it is below the
# rank tolerance of the span coordinates (cmdp.solvers.reduction), so a direction the span keeps is never
# treated as parallel here.
_PARALLEL_TOL = 1e-14
STATUS = "closed-form"


def _single_row(B: np.ndarray, c: np.ndarray, metric: Metric) -> tuple[np.ndarray, float]:
    if B.shape[0] != 1:
        raise UnsupportedProblemError(f"the analytic backend takes one cost constraint, got m = {B.shape[0]}")
    if not metric.is_identity:
        raise UnsupportedProblemError("the analytic backend works in orthonormal span coordinates only")
    return B[0], float(c[0])


def _infeasible(k: int) -> Primitive:
    return Primitive(np.zeros(k), 0.0, np.zeros(1), STATUS, ok=True, infeasible=True)


def cpo_dual(g: np.ndarray, b: np.ndarray, c: float, delta: float) -> tuple[np.ndarray, float, float] | None:
    """The CPO optimum (x, lam, nu) in identity-metric coordinates, or None if infeasible. Needs g != 0."""
    q, s, r = float(g @ g), float(b @ b), float(g @ b)
    if s == 0.0:  # b vanishes on the span: the constraint is c <= 0, whatever x
        if c > 0:
            return None
        lam = math.sqrt(q / (2 * delta))
        return g / lam, lam, 0.0
    B = 2 * delta - c * c / s
    if c > 0 and B <= 0:
        return None
    perp = g - (r / s) * b
    A = float(perp @ perp)
    if A <= _PARALLEL_TOL * q:
        A, perp = 0.0, np.zeros_like(g)

    # Intervals of lam > 0 on which nu* > 0 (piece a) and nu* = 0 (piece b).
    inf = math.inf
    if c > 0:
        a_lo, a_hi = max(-r / c, 0.0), inf
        b_lo, b_hi = (0.0, -r / c) if r < 0 else (inf, -inf)
    elif c < 0:
        a_lo, a_hi = (0.0, -r / c) if r > 0 else (inf, -inf)
        b_lo, b_hi = max(-r / c, 0.0), inf
    else:
        a_lo, a_hi, b_lo, b_hi = (0.0, inf, inf, -inf) if r > 0 else (inf, -inf, 0.0, inf)

    def dual_a(lam: float) -> float:
        if lam == 0.0:
            return -r * c / s if A == 0.0 else inf
        return 0.5 * (A / lam + B * lam) - r * c / s

    def dual_b(lam: float) -> float:
        return 0.5 * (q / lam + 2 * delta * lam) if lam > 0 else inf

    best: tuple[float, float, str] | None = None
    if a_lo <= a_hi:
        free = math.sqrt(A / B) if B > 0 else inf
        lam_a = min(max(free, a_lo), a_hi)
        best = (dual_a(lam_a), lam_a, "a")
    if b_lo <= b_hi:
        lam_b = min(max(math.sqrt(q / (2 * delta)), b_lo), b_hi)
        if best is None or dual_b(lam_b) <= best[0]:
            best = (dual_b(lam_b), lam_b, "b")
    assert best is not None  # the two intervals cover lam > 0
    _, lam, piece = best
    if piece == "b":
        return g / lam, lam, 0.0
    nu = max(0.0, (r + lam * c) / s)
    x = -(c / s) * b if lam == 0.0 else perp / lam - (c / s) * b
    return x, lam, nu


@register_backend
class AnalyticBackend(Backend):
    """Closed forms (m = 1 only): the CPO dual, the recovery step, the PCPO projection; and the batched action
    projection (any number of rows: closed form for one, the exact active-set method of
    :mod:`cmdp.solvers.active_set` for several; ``max_constraints`` applies to CPO and PCPO only)."""

    name = "analytic"
    problems = ("cpo", "pcpo", "actions")
    supports_full = False
    max_constraints = 1

    def trust_region_lp(self, coords: TrustRegionCoords, **options: object) -> Primitive:
        _no_options(options)
        b, c = _single_row(coords.B, coords.c, coords.metric)
        found = cpo_dual(coords.g, b, c, coords.delta)
        if found is None:
            return _infeasible(coords.g.size)
        y, lam, nu = found
        return Primitive(y, lam, np.array([nu]), STATUS, ok=True)

    def trust_region_recovery(
        self, B: np.ndarray, c: np.ndarray, delta: float, metric: Metric, **options: object
    ) -> Primitive:
        """min 1/2 (b.y + c)_+^2 over the ball: y = -sqrt(2 delta/s) b; nu the violation left."""
        _no_options(options)
        b, c0 = _single_row(B, c, metric)
        s = float(b @ b)
        if s == 0.0:
            return Primitive(np.zeros_like(b), 0.0, np.array([max(c0, 0.0)]), STATUS, ok=True)
        y = -math.sqrt(2 * delta / s) * b
        violation = max(c0 - math.sqrt(2 * delta * s), 0.0)
        # Stationarity b * violation + lam y = 0 with y along -b.
        return Primitive(y, violation * math.sqrt(s / (2 * delta)), np.array([violation]), STATUS, ok=True)

    def projection(self, coords: ProjectionCoords, **options: object) -> Primitive:
        """Projection onto one half-space: y = y0 - max(0, (b.y0 + c)/s) b."""
        _no_options(options)
        b, c0 = _single_row(coords.B, coords.c, coords.metric)
        violation = float(b @ coords.y0) + c0
        s = float(b @ b)
        if violation <= 0:
            return Primitive(coords.y0.copy(), 0.0, np.zeros(1), STATUS, ok=True)
        if s == 0.0:
            return Primitive(coords.y0.copy(), 0.0, np.zeros(1), STATUS, ok=True, infeasible=True)
        nu = violation / s
        return Primitive(coords.y0 - nu * b, 0.0, np.array([nu]), STATUS, ok=True)


    def project_actions(self, mu: np.ndarray, G: np.ndarray, h: np.ndarray, **options: object) -> ActionAnswer:
        """All E envs at once (vectorised); option ``max_iter`` caps the active-set iterations."""
        unknown = sorted(set(options) - {"max_iter"})
        if unknown:
            raise BadInputError(f"unknown analytic action-projection options {unknown}; valid: ['max_iter']")
        max_iter = options.get("max_iter")
        if max_iter is not None and not isinstance(max_iter, SupportsInt):
            raise BadInputError(f"max_iter must be an integer, got {max_iter!r}")
        x, nu, relax, infeasible, converged = project_exact(mu, G, h, None if max_iter is None else int(max_iter))
        status = tuple("active-set" if c else "active-set: iteration limit" for c in converged)
        return ActionAnswer(x, nu, relax, infeasible, converged, status)


def _no_options(options: dict[str, object]) -> None:
    if options:
        raise BadInputError(f"the analytic backend takes no solver options, got {sorted(options)}")
