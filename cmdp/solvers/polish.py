"""Active-set polishing of interior-point answers: the trust-region problems and the projections.

Why: on a curved cone, complementarity is only quadratic in the angle between the primal and dual
iterates, so an interior-point solver that stops at duality gap eps leaves x wrong by about sqrt(eps)
(measured: 1e-5 relative with Clarabel at 1e-9 gaps); the projection QPs lose accuracy the same way at
weakly active constraints. Polishing, as OSQP does for QPs, takes the active set the solver found (and,
for few constraints, every other one) and solves the equality-constrained problem exactly with dense
linear algebra. A polished point is accepted only if it satisfies the full KKT conditions (feasibility,
multiplier signs, stationarity) to 1e-9, and (on the trust-region problems, whose optimum is not unique
in degenerate cases) lies within 1e-2 of the problem's size of the solver's own answer; a convex problem
with a unique optimum has no other such point, so a wrong active-set guess is rejected, never returned.
Otherwise the raw answer stays, marked "polish rejected".
Polishing also rescues an answer the solver stopped at reduced accuracy (Clarabel's AlmostSolved or
InsufficientProgress on a degenerate problem), since the KKT check certifies it.

Everything happens in whitened coordinates u = R y (metric the identity, radius rho = sqrt(2 delta)).
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import TypeVar

import numpy as np
import scipy.optimize

from cmdp.solvers.reduction import Metric
from cmdp.solvers.registry import Primitive

_ACTIVE_TOL = 1e-5  # relative slack / multiplier size below which a constraint may be active
_KKT_TOL = 1e-9  # the polished point must satisfy the KKT conditions to this (relative)
_NEAR_RAW = 1e-2  # ... and lie this close (relative to the problem's size) to the solver's answer
_ENUMERATE_UP_TO = 6  # constraints; with more, only the guessed active sets are tried

T = TypeVar("T")


def _scales(B: np.ndarray, c: np.ndarray, rho: float) -> np.ndarray:
    return np.maximum(np.linalg.norm(B, axis=1) * rho + np.abs(c), 1e-300)


def _indices(mask: np.ndarray) -> tuple[int, ...]:
    """The positions where ``mask`` holds, as Python ints (an active set)."""
    return tuple(int(i) for i in np.flatnonzero(mask))


def _lstsq(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.lstsq(A, b, rcond=None)[0]


def _multipliers(A_T: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """nu >= 0 with A_T nu = rhs as nearly as possible (non-negative least squares: when the active
    constraints are dependent the minimum-norm multipliers may be negative although valid ones exist)."""
    if A_T.shape[1] == 0:
        return np.zeros(0)
    return scipy.optimize.nnls(A_T, rhs)[0]


def _unique(sets: list[T]) -> list[T]:
    return list(dict.fromkeys(sets))


def _candidate_sets(m: int, guesses: list[tuple[int, ...]]) -> list[tuple[int, ...]]:
    """The active sets the solver's answer suggests, then (for few constraints) every other subset: the
    KKT check, not the guess, decides, so a near-active constraint cannot mislead the polish."""
    sets = [tuple(int(i) for i in guess) for guess in guesses]
    if m <= _ENUMERATE_UP_TO:
        sets += [subset for r in range(m + 1) for subset in itertools.combinations(range(m), r)]
    return _unique(sets)


def _polished(raw: Primitive, y: np.ndarray, nu: np.ndarray, lam: float | None = None) -> Primitive:
    """The raw answer replaced by its certified polish (multipliers clipped at 0; lam kept when not given)."""
    return dataclasses.replace(raw, y=y, lam=raw.lam if lam is None else float(lam), nu=np.maximum(nu, 0.0),
                               status=f"{raw.status}; polished", polished=True, ok=True)


def _rejected(raw: Primitive) -> Primitive:
    """The raw answer, marked: no active set gave a certified polish."""
    return dataclasses.replace(raw, status=f"{raw.status}; polish rejected")


def _near(u: np.ndarray, u_raw: np.ndarray, size: float) -> bool:
    """u within _NEAR_RAW * size of the raw answer, ``size`` the problem's length scale (trust radius or
    |x_r|): a sanity guard only, since a point passing the KKT check is the optimum when it is unique."""
    return bool(np.linalg.norm(u - u_raw) <= _NEAR_RAW * size)


def _equality_lp(
    g: np.ndarray, B_A: np.ndarray, c_A: np.ndarray, rho: float, trust: bool
) -> tuple[np.ndarray, float, np.ndarray] | None:
    """max g.u s.t. B_A u = -c_A and |u| = rho (trust) or the minimum-norm such u (not trust)."""
    k = g.size
    if B_A.shape[0] == 0:
        norm_g = float(np.linalg.norm(g))
        if not trust or norm_g == 0:
            return (np.zeros(k), 0.0, np.zeros(0)) if norm_g == 0 else None
        return rho * g / norm_g, norm_g / rho, np.zeros(0)
    u0 = _lstsq(B_A, -c_A)  # minimum-norm point of the affine set (in the row space of B_A)
    if np.linalg.norm(B_A @ u0 + c_A) > _KKT_TOL * (np.linalg.norm(B_A) * rho + np.linalg.norm(c_A)):
        return None  # inconsistent equalities
    if not trust:
        return u0, 0.0, _multipliers(B_A.T, g)
    d = g - B_A.T @ _lstsq(B_A.T, g)  # g projected onto null(B_A)
    room = rho * rho - float(u0 @ u0)
    norm_d = np.linalg.norm(d)
    if room <= 0 or norm_d <= _KKT_TOL * np.linalg.norm(g):
        return None
    t = np.sqrt(room) / norm_d
    u = u0 + t * d
    lam = 1.0 / t
    return u, lam, _multipliers(B_A.T, g - lam * u)


def polish_trust_region_lp(
    g: np.ndarray, B: np.ndarray, c: np.ndarray, delta: float, metric: Metric, raw: Primitive
) -> Primitive:
    """Polish a solved max g.y s.t. B y + c <= 0, 1/2 y'My <= delta; returns ``raw`` if no point passes."""
    w = metric.whitener()
    g_u, B_u, u_raw = w.functionals(g[None, :])[0], w.functionals(B), w.to_u(raw.y)
    rho = np.sqrt(2 * delta)
    scale = _scales(B_u, c, rho)
    norm_g = max(float(np.linalg.norm(g_u)), 1e-300)
    slack = -(B_u @ u_raw + c) / scale
    weight = raw.nu * np.linalg.norm(B_u, axis=1) / norm_g
    by_slack = _indices(slack < _ACTIVE_TOL)
    by_nu = _indices(weight > _ACTIVE_TOL)
    sets = _candidate_sets(c.size, [by_slack, by_nu, tuple(sorted(set(by_slack) | set(by_nu)))])
    trusts = _unique(
        [bool(np.linalg.norm(u_raw) >= rho * (1 - _ACTIVE_TOL)), bool(raw.lam * rho / norm_g > _ACTIVE_TOL)]
        + [True, False]
    )
    for active, trust in itertools.product(sets, trusts):
        idx = list(active)
        found = _equality_lp(g_u, B_u[idx], c[idx], rho, trust)
        if found is None:
            continue
        u, lam, nu_A = found
        nu = np.zeros(c.size)
        nu[idx] = nu_A
        ok = (
            np.all(nu * np.linalg.norm(B_u, axis=1) >= -_KKT_TOL * norm_g)
            and np.all(B_u @ u + c <= _KKT_TOL * scale)
            and np.linalg.norm(u) <= rho * (1 + _KKT_TOL)
            and np.linalg.norm(g_u - lam * u - B_u.T @ nu) <= 1e-8 * norm_g
            and _near(u, u_raw, rho)
        )
        if ok:
            return _polished(raw, w.from_u(u), nu, lam)
    return _rejected(raw)


def _least_squares_in_ball(A: np.ndarray, c: np.ndarray, rho: float) -> tuple[np.ndarray, float]:
    """min 1/2 |A u + c|^2 s.t. |u| <= rho (minimum-norm minimiser if interior); returns (u, lam)."""
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    keep = s > 1e-12 * (s[0] if s.size else 0.0)
    U, s, Vt = U[:, keep], s[keep], Vt[keep]
    beta = U.T @ c
    interior = -(Vt.T @ (beta / s))
    if np.linalg.norm(interior) <= rho:
        return interior, 0.0

    def radius_excess(lam: float) -> float:  # |u(lam)| - rho, decreasing in lam
        return float(np.linalg.norm(s * beta / (s * s + lam))) - rho

    upper = float(np.sum(np.abs(s * beta))) / rho
    lam = scipy.optimize.brentq(radius_excess, 0.0, upper, xtol=1e-15 * upper, rtol=4 * np.finfo(float).eps)
    return -(Vt.T @ (s * beta / (s * s + lam))), lam


def polish_recovery(B: np.ndarray, c: np.ndarray, delta: float, metric: Metric, raw: Primitive) -> Primitive:
    """Polish a solved min 1/2 |(B y + c)_+|^2 s.t. 1/2 y'My <= delta; returns ``raw`` if no point passes."""
    w = metric.whitener()
    B_u, u_raw = w.functionals(B), w.to_u(raw.y)
    rho = np.sqrt(2 * delta)
    scale = _scales(B_u, c, rho)
    relative = (B_u @ u_raw + c) / scale
    # Violations near zero are ambiguous at the solver's accuracy: try with and without them.
    candidates = [_indices(relative > t) for t in (_ACTIVE_TOL, 1e-8, -_ACTIVE_TOL)]
    candidates.append(_indices(raw.nu / scale > _ACTIVE_TOL))
    for violated in _candidate_sets(c.size, candidates):
        idx = list(violated)
        if not idx:
            continue
        u, lam = _least_squares_in_ball(B_u[idx], c[idx], rho)
        values = B_u @ u + c
        others = np.setdiff1d(np.arange(c.size), idx)
        ok = np.all(values[idx] > 0) and np.all(values[others] <= _KKT_TOL * scale[others]) and _near(u, u_raw, rho)
        if ok:
            return _polished(raw, w.from_u(u), values, lam)
    return _rejected(raw)


def polish_projection(
    y0: np.ndarray, B: np.ndarray, c: np.ndarray, metric: Metric, raw: Primitive, size: float = 0.0
) -> Primitive:
    """Polish a solved min 1/2 (y - y0)'M(y - y0) s.t. B y + c <= 0; returns ``raw`` if no point passes.

    ``size`` is the problem's length scale in the metric (|x_r|_L for PCPO; the coordinates may be
    centred on x_r, so that |y0| = 0).
    """
    w = metric.whitener()
    B_u, u_raw, u0 = w.functionals(B), w.to_u(raw.y), w.to_u(y0)
    size = max(size, float(np.linalg.norm(u0)), float(np.linalg.norm(u_raw)), 1e-300)
    scale = _scales(B_u, c, size)
    row_norms = np.linalg.norm(B_u, axis=1)
    step = max(float(np.linalg.norm(u_raw - u0)), 1e-300)
    by_slack = _indices(-(B_u @ u_raw + c) / scale < _ACTIVE_TOL)
    by_nu = _indices(np.nan_to_num(raw.nu) * row_norms / step > _ACTIVE_TOL)
    for active in _candidate_sets(c.size, [by_nu, by_slack, tuple(sorted(set(by_slack) & set(by_nu)))]):
        idx = list(active)
        nu = np.zeros(c.size)
        u = u0.copy()
        if idx:
            B_A = B_u[idx]
            u = u0 - _lstsq(B_A, B_A @ u0 + c[idx])  # projection of u0 onto {B_A u = -c_A}
            nu[idx] = _multipliers(B_A.T, u0 - u)
        values = B_u @ u + c
        ok = (
            np.all(nu * row_norms >= -_KKT_TOL * step)
            and np.all(values <= _KKT_TOL * scale)
            # complementarity: an inconsistent active set gives a least-squares compromise, not a point on it
            and np.all(np.abs(values[idx]) <= _KKT_TOL * scale[idx])
            and np.linalg.norm(u - u0 + B_u.T @ nu) <= 1e-8 * max(float(np.linalg.norm(u - u0)), _KKT_TOL * size)
        )  # no closeness guard: the projection's optimum is unique, so a KKT point is it
        if ok:
            return _polished(raw, w.from_u(u), nu)
    return _rejected(raw)
