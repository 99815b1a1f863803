r"""Exact Euclidean projection onto a polyhedron, batched over environments (numpy only).

For every env e: x_e = argmin_x 1/2 |x - mu_e|^2 s.t. G_e x <= h_e, with mu [E, k], G [E, M, k], h [E, M].

The method is the dual active-set method of Goldfarb and Idnani (1983) with the identity Hessian, run in
lockstep over the E envs (each env keeps its own active set; an iteration does one step in every env that is
not finished). It starts from the unconstrained minimiser x = mu and adds violated constraints one at a time
(the most violated by distance first); adding constraint p moves x along z = P n_p (P the projection onto
the null space of the active normals) while the multipliers move along (-r, 1), r = N_A^+ n_p, and a
constraint whose multiplier would turn negative is dropped (a partial step). Every iterate satisfies the KKT
conditions of the problem restricted to its active set, the dual objective increases at every step, so the
method ends after finitely many steps in the exact optimum (up to rounding), with multipliers nu >= 0 and
x = mu - G'nu. It handles what a primal method stumbles on: parallel or repeated rows (a row that is a
combination of the active ones is added only after a partial step made room for it), zero rows and M > k.

When n_p lies in the span of the active normals and no active multiplier can decrease (r <= 0), the
constraints are inconsistent (Farkas): that env is reported infeasible. :func:`least_violation` then gives the
smallest violations p* (in the least-squares sense) that make the set non-empty,

    p* = argmin_{p >= 0} |p|^2 s.t. {x : G x <= h + p} is non-empty,

found exactly from the dual of min 1/2 |t|^2 s.t. G x - t <= h: p* = lambda* = the projection of -h onto the
cone {lambda >= 0, G'lambda = 0}. With N an orthonormal basis of the left null space of G (lambda = N z) that
is again a projection of the same form, min 1/2 |z + N'h|^2 s.t. -N z <= 0, which is always feasible
(z = 0), so the same active-set method solves it. The least-violation point is then the projection of mu onto
{G x <= h + p*}.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np
import scipy.sparse as sp

_TINY = 1e-300
# A row counts as violated when G_i x - h_i > VIOLATION_RTOL * (|G_i| (|x| + |mu|) + |h_i|).
VIOLATION_RTOL = 1e-11
# n_p counts as in the span of the active normals when |P n_p|^2 <= DEPENDENCE_RTOL |n_p|^2.
DEPENDENCE_RTOL = 1e-12
# Multiplier direction entries below this fraction of the largest count as zero (rounding, not a direction).
_R_RTOL = 1e-12
# Singular values below this fraction of the largest (times max(M, k)) span the left null space of G.
NULL_RTOL = 1e-10


def default_max_iter(M: int) -> int:
    """Generous cap on lockstep iterations: each adds or drops one constraint, and the dual objective grows."""
    return 20 * M + 50


def goldfarb_idnani(
    mu: np.ndarray, G: np.ndarray, h: np.ndarray, max_iter: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The projections of the rows of ``mu`` [E, k] onto {x : G[e] x <= h[e]} (G [E, M, k], h [E, M]).

    Returns (x [E, k], nu [E, M] >= 0, infeasible [E] bool, converged [E] bool, iterations [E] int). For an
    infeasible env x and nu are those of the last iterate (use :func:`least_violation`).
    """
    E, M, k = G.shape
    x = np.array(mu, dtype=np.float64, copy=True)
    u = np.zeros((E, M))
    active = np.zeros((E, M), dtype=bool)
    adding = np.full(E, -1)
    done = np.zeros(E, dtype=bool)
    infeasible = np.zeros(E, dtype=bool)
    iterations = np.zeros(E, dtype=np.int64)
    K = G @ G.transpose(0, 2, 1)  # [E, M, M], the Gram matrix of the rows
    norms = np.sqrt(np.maximum(np.einsum("eii->ei", K), 0.0))
    mu_norm = np.linalg.norm(mu, axis=1)
    eye = np.eye(M, dtype=bool)
    cap = default_max_iter(M) if max_iter is None else max_iter
    for _ in range(cap):
        need = (adding < 0) & ~done
        if need.any():
            rows = np.flatnonzero(need)
            v = np.einsum("emk,ek->em", G[rows], x[rows]) - h[rows]
            tol = VIOLATION_RTOL * (norms[rows] * (np.linalg.norm(x[rows], axis=1) + mu_norm[rows])[:, None]
                                    + np.abs(h[rows]))
            score = np.where(~active[rows] & (v > tol), v / np.maximum(norms[rows], _TINY), -np.inf)
            best = np.argmax(score, axis=1)
            has = np.isfinite(score[np.arange(rows.size), best])
            done[rows[~has]] = True
            adding[rows[has]] = best[has]
        idx = np.flatnonzero(~done)
        if idx.size == 0:
            break
        iterations[idx] += 1
        L = idx.size
        ar = np.arange(L)
        p = adding[idx]
        Ai = active[idx]
        Ki = K[idx]
        KA = np.where(Ai[:, :, None] & Ai[:, None, :], Ki, eye)
        rhs = np.where(Ai, Ki[ar, :, p], 0.0)
        r = np.where(Ai, np.linalg.solve(KA, rhs[..., None])[..., 0], 0.0)
        n_p = G[idx, p]
        z = n_p - np.einsum("emk,em->ek", G[idx], r)
        zz = np.einsum("ek,ek->e", z, z)
        dependent = zz <= DEPENDENCE_RTOL * norms[idx, p] ** 2
        v_p = np.einsum("ek,ek->e", n_p, x[idx]) - h[idx, p]
        with np.errstate(divide="ignore", invalid="ignore"):
            t2 = np.where(dependent, np.inf, np.maximum(v_p, 0.0) / np.where(dependent, 1.0, zz))
            r_tol = _R_RTOL * np.max(np.abs(r), axis=1, keepdims=True)
            ratio = np.where(Ai & (r > r_tol), u[idx] / np.where(r > r_tol, r, 1.0), np.inf)
        drop = np.argmin(ratio, axis=1)
        t1 = ratio[ar, drop]
        t = np.minimum(t1, t2)
        stuck = ~np.isfinite(t)
        infeasible[idx[stuck]] = True
        done[idx[stuck]] = True
        go = ~stuck
        step = np.where(dependent, 0.0, t)[:, None] * z
        x[idx[go]] -= step[go]
        u_new = u[idx] - np.where(np.isfinite(t), t, 0.0)[:, None] * r
        u_new[ar, p] += np.where(np.isfinite(t), t, 0.0)
        u[idx[go]] = np.maximum(u_new[go], 0.0)
        full = go & (t2 <= t1)
        active[idx[full], p[full]] = True
        adding[idx[full]] = -1
        part = go & ~full
        active[idx[part], drop[part]] = False
        u[idx[part], drop[part]] = 0.0
    converged = done.copy()
    return x, u, infeasible, converged, iterations


def least_violation(G: np.ndarray, h: np.ndarray) -> np.ndarray:
    """p* [E, M] >= 0: the least-squares smallest relaxation making {x : G[e] x <= h[e] + p*[e]} non-empty
    (zero where the set already is); the module docstring derives it. G [E, M, k], h [E, M]."""
    E, M, k = G.shape
    U, S, _ = np.linalg.svd(G, full_matrices=True)  # U [E, M, M]; S [E, min(M, k)]
    s_full = np.zeros((E, M))
    s_full[:, : S.shape[1]] = S
    top = np.max(s_full, axis=1, keepdims=True)
    null = s_full <= NULL_RTOL * max(M, k) * np.maximum(top, _TINY)
    N = U * null[:, None, :]  # left null space of G, as orthonormal columns (zero columns elsewhere)
    z0 = -np.einsum("emj,em->ej", N, h)
    z, _, _, _, _ = goldfarb_idnani(z0, -N, np.zeros((E, M)))
    return np.maximum(np.einsum("emj,ej->em", N, z), 0.0)


# The relaxed set {G x <= h + p*} can be a single point; a little slack keeps rounding in p* from emptying it.
RELAXATION_SLACK = 1e-9


def relaxed_bound(G: np.ndarray, h: np.ndarray, mu: np.ndarray, p: np.ndarray) -> np.ndarray:
    """h + p* plus a relative slack of RELAXATION_SLACK (G [..., M, k], h and p [..., M], mu [..., k])."""
    norms = np.linalg.norm(G, axis=-1)
    scale = norms * np.linalg.norm(mu, axis=-1)[..., None] + np.abs(h) + p
    return h + p + RELAXATION_SLACK * np.where(p > 0, scale, 0.0)


def violation_tolerance(G: np.ndarray, h: np.ndarray, mu: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The tolerance [..., M] under which G_i x - h_i counts as satisfied (VIOLATION_RTOL, relative)."""
    norms = np.linalg.norm(G, axis=-1)
    size = np.linalg.norm(x, axis=-1) + np.linalg.norm(mu, axis=-1)
    return VIOLATION_RTOL * (norms * size[..., None] + np.abs(h))


def project_exact(
    mu: np.ndarray, G: np.ndarray, h: np.ndarray, max_iter: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Projections with the least-violation fallback: (x [E, k], nu [E, M], relaxation p* [E, M],
    infeasible [E], converged [E]). One row (M = 1) has the closed form x = mu - max(0, g.mu - h)/|g|^2 g."""
    E, M, k = G.shape
    relax = np.zeros((E, M))
    if M == 1:
        g = G[:, 0]
        v = np.einsum("ek,ek->e", g, mu) - h[:, 0]
        gg = np.einsum("ek,ek->e", g, g)
        violated = v > violation_tolerance(G, h, mu, mu)[:, 0]
        infeasible = violated & (gg <= 0.0)  # a zero row with h < 0: nothing moves it, mu is least violating
        nu = np.where(violated & ~infeasible, v / np.where(gg > 0, gg, 1.0), 0.0)
        relax[:, 0] = np.where(infeasible, v, 0.0)
        return mu - nu[:, None] * g, nu[:, None], relax, infeasible, np.ones(E, dtype=bool)
    x, nu, infeasible, converged, _ = goldfarb_idnani(mu, G, h, max_iter)
    if infeasible.any():
        rows = np.flatnonzero(infeasible)
        p = least_violation(G[rows], h[rows])
        x2, nu2, still, conv2, _ = goldfarb_idnani(mu[rows], G[rows], relaxed_bound(G[rows], h[rows], mu[rows], p),
                                                   max_iter)
        x[rows], nu[rows], relax[rows] = x2, nu2, p
        converged[rows] = conv2 & ~still
    return x, nu, relax, infeasible, converged


def least_violation_projection(
    mu: np.ndarray, G: np.ndarray, h: np.ndarray,
    action_qp: Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, bool, bool, str]],
    slack_qp: Callable[[sp.csc_matrix, sp.csc_matrix, np.ndarray], np.ndarray],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool, bool, str]:
    """One env of the action projection for a QP/conic backend, given its two solves: ``action_qp(mu, G,
    bound)`` projects ``mu`` onto {G a <= bound} and returns (x, nu, ok, infeasible, status); when {G a <= h} is
    empty, ``slack_qp(P, A, h)`` returns the minimiser (a, t) of 1/2 (a, t)'P(a, t) s.t. A (a, t) <= h, here
    min 1/2 |t|^2 s.t. G a - t <= h; p* is the violation at its a and the answer is the projection onto
    {G a <= h + p*} (``relaxed_bound``). Returns (x [k], nu [M], p* [M], infeasible, ok, status)."""
    M, k = G.shape
    x, nu, ok, infeasible, status = action_qp(mu, G, h)
    if not infeasible:
        return x, nu, np.zeros(M), False, ok, status
    P = sp.block_diag([sp.csc_matrix((k, k)), sp.identity(M)], format="csc")
    A = sp.hstack([sp.csc_matrix(G), -sp.identity(M)], format="csc")
    p = np.maximum(G @ slack_qp(P, A, h)[:k] - h, 0.0)
    x, nu, ok, still, relaxed = action_qp(mu, G, relaxed_bound(G, h, mu, p))
    return x, nu, p, True, ok and not still, f"{status}; least violation: {relaxed}"


ActionTuple = tuple[np.ndarray, np.ndarray, np.ndarray, bool, bool, str]


def least_violation_method(
    action_qp: Callable[..., tuple[np.ndarray, np.ndarray, bool, bool, str]],
    slack_qp: Callable[..., np.ndarray],
) -> Callable[..., ActionTuple]:
    """A backend's ``project_one`` from its two solves, each called with the caller's solver ``options`` as a
    keyword (``action_qp(mu, G, bound, options=...)``, ``slack_qp(P, A, h, options=...)``; see
    :func:`least_violation_projection`)."""

    def project_one(self: object, mu: np.ndarray, G: np.ndarray, h: np.ndarray, **options: object) -> ActionTuple:
        """One env of the action projection; an empty set gets the least-violation point
        (:func:`cmdp.solvers.active_set.least_violation_projection`)."""
        return least_violation_projection(mu, G, h, functools.partial(action_qp, options=options),
                                          functools.partial(slack_qp, options=options))

    return project_one
