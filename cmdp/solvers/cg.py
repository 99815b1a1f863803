"""Conjugate gradient for H x = b with only products v -> H v (the Fisher-vector product)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cmdp.errors import BadInputError


@dataclass(frozen=True)
class CGResult:
    """x (n,): the approximate solution; residual_norms (iterations + 1,): |b - H x_k| for k = 0..iterations
    (the recursively updated residual); iterations: steps taken; converged: |r| <= tol |b| was reached;
    breakdown: stopped because p'Hp <= 0 (H not positive definite along p)."""

    x: np.ndarray
    residual_norms: np.ndarray
    iterations: int
    converged: bool
    breakdown: bool = False


def conjugate_gradient(
    matvec: Callable[[np.ndarray], np.ndarray],
    b: np.ndarray,
    iters: int = 15,
    tol: float = 1e-10,
    x0: np.ndarray | None = None,
) -> CGResult:
    """Solve H x = b for symmetric positive-definite H given as ``matvec(v) = H v``.

    Args:
        matvec: v (n,) -> H v (n,).
        b: right-hand side (n,).
        iters: at most this many iterations (one matvec each, plus one for a nonzero x0).
        tol: stop when |r_k| <= tol * |b| (relative residual).
        x0: starting point (default zeros).
    """
    b = np.asarray(b, dtype=np.float64)
    if b.ndim != 1:
        raise BadInputError(f"b must be a 1-D array, got shape {b.shape}")
    if iters < 0:
        raise BadInputError(f"iters must be >= 0, got {iters}")
    if not tol >= 0:
        raise BadInputError(f"tol must be >= 0, got {tol}")
    if x0 is None:
        x = np.zeros_like(b)
        r = b.copy()
    else:
        x = np.array(x0, dtype=np.float64)
        if x.shape != b.shape:
            raise BadInputError(f"x0 must have the shape of b, {b.shape}, got {x.shape}")
        r = b - np.asarray(matvec(x), dtype=np.float64)
    target = tol * np.linalg.norm(b)
    p = r.copy()
    rr = float(r @ r)
    norms = [np.sqrt(rr)]
    breakdown = False
    k = 0
    while k < iters and norms[-1] > target:
        Hp = np.asarray(matvec(p), dtype=np.float64)
        curvature = float(p @ Hp)
        if curvature <= 0:
            breakdown = True
            break
        alpha = rr / curvature
        x = x + alpha * p
        r = r - alpha * Hp
        rr_new = float(r @ r)
        p = r + (rr_new / rr) * p
        rr = rr_new
        norms.append(np.sqrt(rr))
        k += 1
    return CGResult(
        x=x,
        residual_norms=np.array(norms),
        iterations=k,
        converged=bool(norms[-1] <= target),
        breakdown=breakdown,
    )
