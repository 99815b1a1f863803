"""Coordinates in which the backends solve a subproblem: the full space, or the exact small span.

Why the span is exact. CPO: the KKT conditions give x = (H^-1 g - sum_i nu_i H^-1 b_i) / lam when lam > 0,
the recovery and minimum-KL steps are combinations of the H^-1 b_i, so every answer lies in
Z = span{v = H^-1 g, w_i = H^-1 b_i}. Writing x = Z y: g . x = (Z'g) . y, b_i . x = (B Z)_i . y and
x'Hx = y'Gy with the Gram matrix G = Z'HZ ((m+1) x (m+1), from m + 1 products by H). PCPO:
x - x_r = -L^-1 B' nu, so x = x_r + Z_L y with Z_L = [L^-1 b_i] and Gram Z_L' L Z_L.

Backends get one of three coordinate systems:

- "full": y = x, the metric is H itself (dense H only);
- "orthonormal": y in an L-orthonormal basis E = Z T of the span, metric the identity (k' <= m + 1 dims);
  directions that are (numerically) dependent, e.g. g parallel to b, are dropped, which is exact;
- "cholesky": also metric-orthonormal, but built by a pivoted Cholesky factorisation of the Gram matrix
  instead of an eigendecomposition; the cvxpy reference uses it so that it does not share the
  orthonormalisation code it is meant to check.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.linalg.lapack
import scipy.optimize

from cmdp.errors import BadInputError
from cmdp.solvers.problems import CPOProblem, PCPOProblem

# Span directions whose normalised Gram eigenvalue (about sin^2 of an angle, in the metric) falls below this
# are treated as dependent and dropped. These eigenvalues are accurate to ~1e-15 (they come from the unit-
# diagonal Gram matrix), and an ill-conditioned H really does make them as small as 1e-12 in a generic
# problem, so the threshold sits just above rounding.
DEFAULT_RANK_TOL = 1e-13
COORDINATE_SYSTEMS = ("full", "orthonormal", "cholesky")


@dataclass(frozen=True)
class Metric:
    """The quadratic form y' M y of a coordinate system: the identity (``matrix`` None) of size ``dim``,
    or a dense SPD matrix with its upper-triangular Cholesky factor R, R'R = M (the full-space H)."""

    dim: int
    matrix: np.ndarray | None = None
    factor: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.matrix is not None and self.factor is None:
            object.__setattr__(self, "factor", scipy.linalg.cholesky(self.matrix, lower=False))

    @property
    def is_identity(self) -> bool:
        return self.matrix is None

    def dense(self) -> np.ndarray:
        return np.eye(self.dim) if self.matrix is None else self.matrix

    def norm_sq(self, y: np.ndarray) -> float:
        return float(y @ y) if self.matrix is None else float(y @ self.matrix @ y)

    def root(self) -> np.ndarray:
        """R with R'R = M (the identity matrix for the identity)."""
        if self.matrix is None:
            return np.eye(self.dim)
        assert self.factor is not None, "__post_init__ factors every matrix"
        return self.factor

    def whitener(self) -> Whitener:
        """Maps to coordinates u = R y in which the metric is the identity."""
        return Whitener(self)


class Whitener:
    """u = R y with R'R = M; a linear functional a . y becomes (R^-T a) . u."""

    def __init__(self, metric: Metric) -> None:
        self._R = None if metric.matrix is None else metric.factor

    def to_u(self, y: np.ndarray) -> np.ndarray:
        return y.copy() if self._R is None else self._R @ y

    def from_u(self, u: np.ndarray) -> np.ndarray:
        return u.copy() if self._R is None else scipy.linalg.solve_triangular(self._R, u, lower=False)

    def functionals(self, A: np.ndarray) -> np.ndarray:
        """Rows a_i (., dim) of functionals a_i . y -> rows of a_i . R^-1."""
        if self._R is None:
            return A.copy()
        return scipy.linalg.solve_triangular(self._R, A.T, trans="T", lower=False).T


@dataclass(frozen=True)
class TrustRegionCoords:
    """A CPO problem in coordinates y: max g.y s.t. B y + c <= 0, 1/2 y'My <= delta; x = to_x(y)."""

    g: np.ndarray  # (k,)
    B: np.ndarray  # (m, k)
    c: np.ndarray  # (m,)
    delta: float
    metric: Metric
    to_x: Callable[[np.ndarray], np.ndarray]
    system: str
    trpo_step: np.ndarray  # x of the plain natural-gradient step sqrt(2 delta / q) H^-1 g (zeros if g = 0)


@dataclass(frozen=True)
class ProjectionCoords:
    """A projection in coordinates y: min 1/2 (y - y0)'M(y - y0) s.t. B y + c <= 0; x = to_x(y)."""

    y0: np.ndarray  # (k,)
    B: np.ndarray  # (m, k)
    c: np.ndarray  # (m,)
    metric: Metric
    to_x: Callable[[np.ndarray], np.ndarray]
    system: str
    x_r: np.ndarray  # (n,) the reward step being projected


def orthonormal_coefficients(gram: np.ndarray, rank_tol: float = DEFAULT_RANK_TOL) -> np.ndarray:
    """T (k, k') such that T' gram T = I, spanning the range of the PSD matrix ``gram`` (k, k).

    Columns are first scaled to unit norm so the rank decision is about angles, not about the scale of
    v against w (which differ by orders of magnitude when H is ill-conditioned).
    """
    k = gram.shape[0]
    diag = np.diag(gram).copy()
    keep = diag > 0
    if not np.any(keep):
        return np.zeros((k, 0))
    d = np.sqrt(diag[keep])
    corr = gram[np.ix_(keep, keep)] / np.outer(d, d)
    eigval, eigvec = np.linalg.eigh(0.5 * (corr + corr.T))
    sel = eigval > rank_tol * max(float(eigval[-1]), 1.0)
    T = np.zeros((k, int(sel.sum())))
    T[keep] = eigvec[:, sel] / np.sqrt(eigval[sel]) / d[:, None]
    return T


def cholesky_coefficients(gram: np.ndarray, rank_tol: float = DEFAULT_RANK_TOL) -> np.ndarray:
    """T (k, k') with T' gram T = I from a pivoted Cholesky factorisation (LAPACK dpstrf) of the
    unit-diagonal form of ``gram``: the "cholesky" coordinates, a second construction independent of
    :func:`orthonormal_coefficients` (eigendecomposition), so that the backend using it (cvxpy) checks it.
    The factorisation stops when the largest remaining pivot (a squared sine) is below rank_tol."""
    k = gram.shape[0]
    diag = np.diag(gram).copy()
    keep = np.flatnonzero(diag > 0)
    if keep.size == 0:
        return np.zeros((k, 0))
    d = np.sqrt(diag[keep])
    corr = gram[np.ix_(keep, keep)] / np.outer(d, d)
    factor, piv, rank, info = scipy.linalg.lapack.dpstrf(0.5 * (corr + corr.T), tol=rank_tol, lower=1)
    if info < 0:
        raise BadInputError(f"dpstrf failed (info = {info})")
    chosen = piv[:rank] - 1  # LAPACK pivots are 1-based
    L = np.tril(factor)[:rank, :rank]  # corr[chosen][:, chosen] = L L'
    T = np.zeros((k, rank))
    T[keep[chosen]] = scipy.linalg.solve_triangular(L, np.eye(rank), lower=True).T / d[chosen][:, None]
    return T


def _span(problem: CPOProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Z = [v, W] (n, m+1), its H-Gram matrix G = Z'HZ (m+1, m+1), and the coordinates of g (Z'g) and of
    the b_i (B Z) in it.

    G is formed with k = m + 1 products by H rather than from the dot products g.v, b.w it equals in exact
    arithmetic: then the coordinates describe the problem restricted to span Z exactly, even when v and W
    come from a few conjugate-gradient iterations.
    """
    v, W = problem.solve_H()
    Z = np.column_stack([v, W])
    G = Z.T @ problem.H_times_columns(Z)
    return Z, 0.5 * (G + G.T), Z.T @ problem._data.g, problem.B @ Z


def _trpo_step(v: np.ndarray, q: float, delta: float) -> np.ndarray:
    return np.sqrt(2.0 * delta / q) * v if q > 0 else np.zeros_like(v)


def cpo_coordinates(problem: CPOProblem, system: str, rank_tol: float = DEFAULT_RANK_TOL) -> TrustRegionCoords:
    """The CPO problem in the coordinate ``system`` ("full", "orthonormal" or "cholesky")."""
    d = problem._data
    if system == "full":
        v, _ = problem.solve_H()
        q = float(d.g @ v)
        metric = Metric(problem.n, None if d.H_dense is None else d.H_dense, d.H_cholesky)
        return TrustRegionCoords(
            d.g, d.B, d.c, d.delta, metric, lambda y: np.asarray(y, float), system, _trpo_step(v, q, d.delta)
        )
    Z, G, g_y, B_y = _span(problem)
    trpo = _trpo_step(Z[:, 0], float(d.g @ Z[:, 0]), d.delta)
    if system == "cholesky":
        T = cholesky_coefficients(G, rank_tol)
        ZT = Z @ T
        return TrustRegionCoords(T.T @ g_y, B_y @ T, d.c, d.delta, Metric(T.shape[1]), lambda y: ZT @ y, system, trpo)
    if system != "orthonormal":
        raise BadInputError(f"coordinate system must be one of {COORDINATE_SYSTEMS}, got {system!r}")
    T = orthonormal_coefficients(G, rank_tol)
    ZT = Z @ T
    return TrustRegionCoords(T.T @ g_y, B_y @ T, d.c, d.delta, Metric(T.shape[1]), lambda y: ZT @ y, system, trpo)


def pcpo_coordinates(
    problem: PCPOProblem, system: str, rank_tol: float = DEFAULT_RANK_TOL
) -> tuple[ProjectionCoords, np.ndarray]:
    """The PCPO projection in ``system``, and the relaxation p* (m,) of its constraints.

    p* is zero unless the half-spaces have no common point (possible only when the b_i are dependent,
    e.g. b = 0 with c > 0): then p* = (B x + c)_+ at a minimiser of sum_i dist_L(x, {b_i.x + c_i <= 0})^2
    (the L-distance is (b_i.x + c_i)_+ / |b_i|_{L^-1}; p* is the same at every minimiser), and the step is
    the projection onto {B x + c <= p*}, the set of those minimisers.
    The returned coordinates hold the unrelaxed c; the driver subtracts p* where the backend needs it.
    """
    d = problem._data
    v, W = problem.solve_H()
    x_r = _trpo_step(v, float(d.g @ v), d.delta)
    directions = W if problem.metric == "kl" else d.B.T  # columns L^-1 b_i
    # The L-Gram matrix from products by L (as in _span), and the constraint rows in these coordinates.
    L_directions = problem.H_times_columns(directions) if problem.metric == "kl" else directions
    gram = directions.T @ L_directions
    gram = 0.5 * (gram + gram.T)
    B_y = d.B @ directions
    shifted_c = d.B @ x_r + d.c  # constraint values at x_r
    T = orthonormal_coefficients(gram, rank_tol)
    relax = np.zeros(problem.m)
    if T.shape[1] < problem.m:  # dependent rows: the half-spaces may have no common point
        A = B_y @ T  # rows b_i in L-orthonormal coordinates: |A_i| = |b_i|_{L^-1}
        norms = np.linalg.norm(A, axis=1)
        unit = np.where(norms > 0, norms, 1.0)
        # Violations measured as L-distances to the half-spaces, so rescaling a row changes nothing.
        relax = unit * least_squares_violation(A / unit[:, None], shifted_c / unit)
        size = np.sqrt(2 * d.delta) if problem.metric == "kl" else np.linalg.norm(x_r)
        relax[relax <= 1e-10 * (np.abs(shifted_c) + norms * size)] = 0.0  # rounding
    if system == "full":
        metric = Metric(problem.n, d.H_dense, d.H_cholesky) if problem.metric == "kl" else Metric(problem.n)
        coords = ProjectionCoords(x_r, d.B, d.c, metric, lambda y: np.asarray(y, float), system, x_r)
    elif system == "cholesky":
        T = cholesky_coefficients(gram, rank_tol)
        DT = directions @ T
        coords = ProjectionCoords(
            np.zeros(T.shape[1]), B_y @ T, shifted_c, Metric(T.shape[1]), lambda y: x_r + DT @ y, system, x_r
        )
    elif system == "orthonormal":
        DT = directions @ T
        coords = ProjectionCoords(
            np.zeros(T.shape[1]), B_y @ T, shifted_c, Metric(T.shape[1]), lambda y: x_r + DT @ y, system, x_r
        )
    else:
        raise BadInputError(f"coordinate system must be one of {COORDINATE_SYSTEMS}, got {system!r}")
    return coords, relax


def least_squares_violation(A: np.ndarray, c: np.ndarray) -> np.ndarray:
    """p* = (A y* + c)_+ where y* minimises ||(A y + c)_+||^2 (A (m, k), c (m,)); unique even if y* is not.

    Posed as a bounded least squares in (y, t): min ||A y + c - t||^2 with t <= 0, so the residual is the
    positive part at the optimum (scipy's BVLS, exact for these few variables).
    """
    m, k = A.shape
    M = np.hstack([A, -np.eye(m)])
    lower = np.concatenate([np.full(k, -np.inf), np.full(m, -np.inf)])
    upper = np.concatenate([np.full(k, np.inf), np.zeros(m)])
    res = scipy.optimize.lsq_linear(M, -c, bounds=(lower, upper), method="bvls")
    return np.maximum(A @ res.x[:k] + c, 0.0)
