"""The two convex subproblems of a trust-region policy update, as validated data.

Both problems live in parameter space R^n and share the same data:

- ``g`` (n,): gradient of the reward surrogate (the objective to *maximise*, not a loss);
- ``b`` (n,) or (m, n): gradient(s) of the cost surrogate(s); ``c`` scalar or (m,): current constraint
  value(s) J_c - d, in the same units as ``b . x`` (see docs/algorithms.md, section 0: units);
- ``delta`` > 0: the trust-region size (target KL);
- ``H``: the metric (Fisher information), either a dense symmetric positive-definite (n, n) array, a callable
  ``v -> H v`` given together with ``Hinv_g = H^-1 g`` (n,) and ``Hinv_b = H^-1 b`` (same shape as ``b``)
  (e.g. from :func:`cmdp.solvers.conjugate_gradient`), or ``None`` for the identity.

The optimum of either problem lies in span{H^-1 g, H^-1 b_1, ..., H^-1 b_m}, so with the precomputed solves
the backends can solve it exactly in that (m+1)-dimensional span, at the cost of m + 1 products by H:
see :mod:`cmdp.solvers.reduction`. (With H^-1 g, H^-1 b from a few CG iterations, that is the exact
optimum over the span they define.)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import scipy.linalg

from cmdp.errors import BadInputError

Operator = Callable[[np.ndarray], np.ndarray]
PCPO_METRICS = ("kl", "l2")
# Relative asymmetry tolerated in a dense H (rounding in an explicit Fisher); H is then symmetrised.
_SYMMETRY_TOL = 1e-8


def _vector(name: str, value: Any) -> np.ndarray:
    array = np.array(value, dtype=np.float64)
    if array.ndim != 1 or array.size == 0:
        raise BadInputError(f"{name} must be a non-empty 1-D array, got shape {array.shape}")
    _check_finite(name, array)
    return array


def _check_finite(name: str, array: np.ndarray) -> None:
    if not np.all(np.isfinite(array)):
        bad = np.argwhere(~np.isfinite(array))[0]
        raise BadInputError(f"{name} has a non-finite entry at index {tuple(int(i) for i in bad)}: "
                            f"{array[tuple(bad)]!r}")


@dataclass(frozen=True)
class _Checked:
    """What validation derives from the user's arguments (shared by both problem types)."""

    g: np.ndarray  # (n,)
    B: np.ndarray  # (m, n)
    c: np.ndarray  # (m,)
    delta: float
    H_dense: np.ndarray | None  # (n, n) symmetric; None when H is an operator or the identity
    H_operator: Operator | None
    H_cholesky: np.ndarray | None  # upper-triangular R with R'R = H (dense H only)
    Hinv_g: np.ndarray | None  # (n,)
    Hinv_B: np.ndarray | None  # (m, n)
    scalar_constraint: bool  # b was given 1-D (or m == 1): nu is reported as a float


def _check(g: Any, b: Any, c: Any, delta: Any, H: Any, Hinv_g: Any, Hinv_b: Any, need_Hinv_b: bool = True) -> _Checked:
    g_arr = _vector("g", g)
    n = g_arr.size
    b_arr = np.array(b, dtype=np.float64)
    if b_arr.ndim == 1:
        B = b_arr[None, :]
    elif b_arr.ndim == 2 and b_arr.shape[0] >= 1:
        B = b_arr
    else:
        raise BadInputError(f"b must have shape (n,) or (m, n) with n = len(g) = {n}, got shape {b_arr.shape}")
    if B.shape[1] != n:
        raise BadInputError(f"b has {B.shape[1]} columns but g has n = {n} entries; b must be (n,) or (m, n)")
    _check_finite("b", B)
    m = B.shape[0]
    c_arr = np.array(c, dtype=np.float64)
    if c_arr.ndim == 0 and m == 1:
        c_arr = np.full(m, float(c_arr))
    elif c_arr.ndim != 1 or c_arr.size != m:
        raise BadInputError(
            f"c must be a scalar (one constraint) or have shape ({m},) to match b with m = {m} rows, got {np.shape(c)}"
        )
    _check_finite("c", c_arr)
    delta_f = float(delta)
    if not (np.isfinite(delta_f) and delta_f > 0):
        raise BadInputError(f"delta must be a finite number > 0 (the trust-region size), got {delta!r}")

    H_dense = H_operator = H_chol = None
    if H is None:
        pass
    elif callable(H):
        H_operator = H
    else:
        H_dense = np.array(H, dtype=np.float64)
        if H_dense.shape != (n, n):
            raise BadInputError(
                f"H must be a dense ({n}, {n}) array, a callable v -> Hv or None; got shape {H_dense.shape}"
            )
        _check_finite("H", H_dense)
        asym = np.max(np.abs(H_dense - H_dense.T))
        if asym > _SYMMETRY_TOL * max(np.max(np.abs(H_dense)), 1e-300):
            raise BadInputError(
                f"H must be symmetric: max |H - H'| = {asym:.3g} relative to max |H| = {np.max(np.abs(H_dense)):.3g}"
            )
        H_dense = 0.5 * (H_dense + H_dense.T)
        try:
            H_chol = scipy.linalg.cholesky(H_dense, lower=False)
        except np.linalg.LinAlgError as err:
            raise BadInputError(f"H must be positive definite (Cholesky failed: {err}); add damping") from err

    Hinv_g_arr = Hinv_B = None
    if H_operator is not None and (Hinv_g is None or (need_Hinv_b and Hinv_b is None)):
        needed = "Hinv_g and Hinv_b" if need_Hinv_b else "Hinv_g"
        raise BadInputError(
            f"H is a callable, so {needed} (precomputed H^-1 g and H^-1 b, e.g. by "
            "conjugate_gradient) must be given as well"
        )
    if Hinv_g is not None:
        Hinv_g_arr = _vector("Hinv_g", Hinv_g)
        if Hinv_g_arr.size != n:
            raise BadInputError(f"Hinv_g must have shape ({n},) like g, got {Hinv_g_arr.shape}")
    if Hinv_b is not None:
        Hinv_b_arr = np.array(Hinv_b, dtype=np.float64)
        if Hinv_b_arr.shape != b_arr.shape:
            raise BadInputError(f"Hinv_b must have the shape of b, {b_arr.shape}, got {Hinv_b_arr.shape}")
        _check_finite("Hinv_b", Hinv_b_arr)
        Hinv_B = Hinv_b_arr.reshape(m, n)
    if (Hinv_g_arr is None) != (Hinv_B is None) and need_Hinv_b:
        raise BadInputError("give both Hinv_g and Hinv_b, or neither")
    # H^-1 positive definite: g'H^-1 g >= 0 and b_i'H^-1 b_i >= 0 (catches a sign slip or a diverged CG).
    if Hinv_g_arr is not None and g_arr @ Hinv_g_arr < 0:
        raise BadInputError(f"g . Hinv_g = {g_arr @ Hinv_g_arr:.6g} < 0: "
                            "Hinv_g is not H^-1 g for a positive-definite H")
    if Hinv_B is not None:
        s_diag = np.einsum("ij,ij->i", B, Hinv_B)
        if np.any(s_diag < 0):
            i = int(np.argmin(s_diag))
            raise BadInputError(
                f"b[{i}] . Hinv_b[{i}] = {s_diag[i]:.6g} < 0: Hinv_b is not H^-1 b for a positive-definite H"
            )
    return _Checked(
        g=g_arr,
        B=B,
        c=c_arr,
        delta=delta_f,
        H_dense=H_dense,
        H_operator=H_operator,
        H_cholesky=H_chol,
        Hinv_g=Hinv_g_arr,
        Hinv_B=Hinv_B,
        scalar_constraint=(m == 1),
    )


class _ProblemMixin:
    """Shared read-only views of validated problem data."""

    _data: _Checked

    @property
    def n(self) -> int:
        """Number of parameters."""
        return self._data.g.size

    @property
    def m(self) -> int:
        """Number of cost constraints."""
        return self._data.B.shape[0]

    @property
    def B(self) -> np.ndarray:
        """Cost gradients as an (m, n) array."""
        return self._data.B

    @property
    def c_vector(self) -> np.ndarray:
        """Constraint values as an (m,) array."""
        return self._data.c

    @property
    def is_dense(self) -> bool:
        """True when H was given as a dense array (or None, the identity)."""
        return self._data.H_operator is None

    @property
    def dense_H(self) -> np.ndarray:
        """H as a dense (n, n) array (the identity when H is None). Not available for an operator H."""
        if self._data.H_operator is not None:
            raise BadInputError("H was given as a callable; no dense H is available")
        return self._data.H_dense if self._data.H_dense is not None else np.eye(self.n)

    def H_times(self, x: np.ndarray) -> np.ndarray:
        """H x for a vector x (n,)."""
        d = self._data
        if d.H_operator is not None:
            return np.asarray(d.H_operator(x), dtype=np.float64).reshape(self.n)
        return d.H_dense @ x if d.H_dense is not None else np.array(x, dtype=np.float64)

    def H_times_columns(self, X: np.ndarray) -> np.ndarray:
        """H X for the columns of X (n, k)."""
        d = self._data
        if d.H_operator is not None:
            return np.column_stack([self.H_times(X[:, j]) for j in range(X.shape[1])]).reshape(X.shape)
        return d.H_dense @ X if d.H_dense is not None else np.array(X, dtype=np.float64)

    def solve_H(self) -> tuple[np.ndarray, np.ndarray]:
        """(H^-1 g (n,), H^-1 B' (n, m)): the given Hinv_g/Hinv_b, else Cholesky solves of a dense H."""
        d = self._data
        if d.Hinv_g is not None and d.Hinv_B is not None:
            return d.Hinv_g, d.Hinv_B.T
        if d.H_cholesky is None:  # identity
            return d.g.copy(), d.B.T.copy()
        factor = (d.H_cholesky, False)
        rhs = np.column_stack([d.g, d.B.T])
        sol = scipy.linalg.cho_solve(factor, rhs)
        return sol[:, 0], sol[:, 1:]

    def cholesky_upper(self) -> np.ndarray | None:
        """Upper-triangular R with R'R = H for a dense H; None for the identity or an operator."""
        return self._data.H_cholesky


@dataclass(frozen=True, eq=False)
class CPOProblem(_ProblemMixin):
    """CPO trust-region subproblem (Achiam et al. 2017)::

        maximise  g . x   subject to   b_i . x + c_i <= 0 (i = 1..m),   1/2 x' H x <= delta

    Shapes: g (n,), b (n,) or (m, n), c scalar or (m,), delta > 0, H dense (n, n) SPD, a callable
    v -> Hv with Hinv_g (n,) and Hinv_b (shape of b), or None (identity).
    """

    g: Any
    b: Any
    c: Any
    delta: float
    H: Any = None
    Hinv_g: Any = None
    Hinv_b: Any = None
    _data: _Checked = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_data", _check(self.g, self.b, self.c, self.delta, self.H, self.Hinv_g, self.Hinv_b))


@dataclass(frozen=True, eq=False)
class PCPOProblem(_ProblemMixin):
    """PCPO step (Yang et al. 2020): a natural-gradient reward step, then a projection::

        x_r = sqrt(2 delta / (g' H^-1 g)) H^-1 g
        x   = argmin 1/2 (x - x_r)' L (x - x_r)   subject to   b_i . x + c_i <= 0

    with L = H for ``metric="kl"`` and L = I for ``metric="l2"``. Shapes as in :class:`CPOProblem`; with a
    callable H and metric "l2", Hinv_b may be omitted (the L2 projection needs no H^-1 b).
    """

    g: Any
    b: Any
    c: Any
    delta: float
    H: Any = None
    metric: Literal["kl", "l2"] = "kl"
    Hinv_g: Any = None
    Hinv_b: Any = None
    _data: _Checked = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.metric not in PCPO_METRICS:
            raise BadInputError(f"metric must be one of {PCPO_METRICS}, got {self.metric!r}")
        object.__setattr__(
            self,
            "_data",
            _check(
                self.g,
                self.b,
                self.c,
                self.delta,
                self.H,
                self.Hinv_g,
                self.Hinv_b,
                need_Hinv_b=self.metric == "kl",
            ),
        )

    def solve_H(self) -> tuple[np.ndarray, np.ndarray]:
        d = self._data
        if d.H_operator is not None and d.Hinv_B is None:  # metric l2 without Hinv_b
            assert d.Hinv_g is not None, "_check requires Hinv_g with an operator H"
            return d.Hinv_g, np.full((self.n, self.m), np.nan)
        return super().solve_H()

    def reward_step(self, Hinv_g: np.ndarray | None = None) -> np.ndarray:
        """x_r = sqrt(2 delta / (g' H^-1 g)) H^-1 g, or 0 when g = 0."""
        v = self.solve_H()[0] if Hinv_g is None else Hinv_g
        q = float(self._data.g @ v)
        return np.sqrt(2.0 * self._data.delta / q) * v if q > 0 else np.zeros(self.n)

    def metric_times(self, x: np.ndarray) -> np.ndarray:
        """L x: H x for the KL metric, x for the L2 metric."""
        return self.H_times(x) if self.metric == "kl" else np.array(x, dtype=np.float64)


Problem = CPOProblem | PCPOProblem
