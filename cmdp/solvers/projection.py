r"""The per-step action projection of a safety layer, batched over environments (problem kind "actions").

For every env e (mu [E, k], G [E, m, k], h [E, m], optional box lo, hi [E, k] or [k]):

    x[e] = argmin_a 1/2 |a - mu[e]|^2   s.t.   G[e] a <= h[e],   lo[e] <= a <= hi[e].

    from cmdp.solvers import project_actions, solve_action_projection, ActionProjectionProblem
    a = project_actions(mu, G, h)                                   # [E, k], the analytic backend
    s = solve_action_projection(ActionProjectionProblem(mu, G, h, lo=-1, hi=1), backend="osqp")
    s.x, s.multipliers, s.active, s.status, s.kkt_residual

Backends (``available_backends("actions")``): ``analytic`` (one row: the closed form
a = mu - max(0, g.mu - h)/|g|^2 g; several rows or a box: the exact Goldfarb-Idnani active-set method of
:mod:`cmdp.solvers.active_set`, vectorised over E), ``osqp``, ``clarabel`` and the reference ``cvxpy``
(these three env by env). Box bounds become rows (a_j <= hi_j, -a_j <= -lo_j); an infinite bound or an
infinite h_i is a row that never binds.

Status per env: ``"feasible"`` (mu already satisfies every row; x = mu), ``"projected"``, ``"infeasible"``
(the rows contradict each other: x is the least-violation point, the projection of mu onto
{G a <= h + p*} with p* the least-squares smallest relaxation that makes the set non-empty; ``relaxation``
holds p*) or ``"inaccurate"`` (the backend stopped short of its accuracy; x is its last finite iterate, or mu).
x is never NaN.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from cmdp.errors import BadInputError
from cmdp.solvers.active_set import violation_tolerance
from cmdp.solvers.registry import ActionAnswer, get_backend

ACTION_STATUSES = ("feasible", "projected", "infeasible", "inaccurate")
# The backends that take the action projection (those installed: available_backends("actions")).
ACTION_BACKENDS = ("analytic", "osqp", "clarabel", "cvxpy")
_TINY = 1e-300
# A row is reported active when it holds with equality at x to this relative tolerance.
_ACTIVE_RTOL = 1e-8


def _finite(name: str, array: np.ndarray) -> None:
    if not np.all(np.isfinite(array)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(array))[0])
        raise BadInputError(f"{name} has a non-finite entry at index {bad}: {array[bad]!r}; valid: finite numbers")


@dataclass(frozen=True, init=False)
class ActionProjectionProblem:
    """Validated data of E projections. ``mu`` [E, k] (or [k]: one env), ``G`` [E, m, k] (or [m, k], the same
    rows for every env), ``h`` [E, m] (or [m]; +inf: a row that never binds), ``lo``/``hi`` None, a scalar,
    [k] or [E, k] (+-inf entries: unbounded). Arrays are float64 copies."""

    mu: np.ndarray
    G: np.ndarray
    h: np.ndarray
    lo: np.ndarray | None
    hi: np.ndarray | None

    def __init__(self, mu: object, G: object, h: object, lo: object = None, hi: object = None) -> None:
        mu_a = np.array(mu, dtype=np.float64)
        if mu_a.ndim == 1:
            mu_a = mu_a[None]
        if mu_a.ndim != 2 or mu_a.shape[1] == 0:
            raise BadInputError(f"mu must have shape [E, k] (or [k]), got {mu_a.shape}")
        E, k = mu_a.shape
        G_a = np.array(G, dtype=np.float64)
        if G_a.ndim == 2:
            G_a = np.broadcast_to(G_a, (E, *G_a.shape)).copy()
        if G_a.ndim != 3 or G_a.shape[0] != E or G_a.shape[2] != k:
            raise BadInputError(f"G must have shape [E, m, k] = [{E}, m, {k}] (or [m, {k}]) to match mu {mu_a.shape}, "
                                f"got {G_a.shape}")
        m = G_a.shape[1]
        h_a = np.array(h, dtype=np.float64)
        if h_a.ndim == 1 and h_a.shape[0] == m:
            h_a = np.broadcast_to(h_a, (E, m)).copy()
        if h_a.shape != (E, m):
            raise BadInputError(f"h must have shape [E, m] = [{E}, {m}] (or [{m}]) to match G {G_a.shape}, "
                                f"got {h_a.shape}")
        _finite("mu", mu_a)
        _finite("G", G_a)
        if np.any(np.isnan(h_a)) or np.any(h_a == -np.inf):
            raise BadInputError("h has a NaN or -inf entry; valid: finite numbers or +inf (a row that never binds)")
        bounds: list[np.ndarray | None] = []
        for name, value, sign in (("lo", lo, -1.0), ("hi", hi, 1.0)):
            if value is None:
                bounds.append(None)
                continue
            b = np.array(value, dtype=np.float64)
            try:
                b = np.broadcast_to(b, (E, k)).copy()
            except ValueError:
                raise BadInputError(f"{name} must be a scalar, [k] = [{k}] or [E, k] = [{E}, {k}], "
                                    f"got {b.shape}") from None
            if np.any(np.isnan(b)) or np.any(b == -sign * np.inf):
                raise BadInputError(f"{name} has a NaN or {'+' if sign < 0 else '-'}inf entry; valid: finite "
                                    f"numbers or {'-' if sign < 0 else '+'}inf (unbounded)")
            bounds.append(b)
        if bounds[0] is not None and bounds[1] is not None and np.any(bounds[0] > bounds[1]):
            e, j = (int(i) for i in np.argwhere(bounds[0] > bounds[1])[0])
            raise BadInputError(f"lo[{e}, {j}] = {bounds[0][e, j]} > hi[{e}, {j}] = {bounds[1][e, j]}; valid: lo <= hi")
        for name, value in (("mu", mu_a), ("G", G_a), ("h", h_a), ("lo", bounds[0]), ("hi", bounds[1])):
            object.__setattr__(self, name, value)

    @property
    def E(self) -> int:
        """Number of envs."""
        return self.mu.shape[0]

    @property
    def k(self) -> int:
        """Action dimension."""
        return self.mu.shape[1]

    @property
    def m(self) -> int:
        """Number of rows of G (box bounds not counted)."""
        return self.G.shape[1]

    def rows(self) -> tuple[np.ndarray, np.ndarray]:
        """All constraints as rows (G_all [E, M, k], h_all [E, M]): G, then hi's rows, then lo's. A row with an
        infinite bound becomes the zero row with bound 0, which never binds."""
        G_parts, h_parts = [self.G], [self.h]
        eye = np.broadcast_to(np.eye(self.k), (self.E, self.k, self.k))
        if self.hi is not None:
            G_parts.append(eye)
            h_parts.append(self.hi)
        if self.lo is not None:
            G_parts.append(-eye)
            h_parts.append(-self.lo)
        G_all, h_all = np.concatenate(G_parts, axis=1), np.concatenate(h_parts, axis=1)
        never = np.isinf(h_all)
        if never.any():
            G_all = np.where(never[..., None], 0.0, G_all)
            h_all = np.where(never, 0.0, h_all)
        return G_all, h_all


@dataclass(frozen=True)
class ActionProjection:
    """The answer for E envs.

    Attributes:
        x: [E, k] the projected actions (never NaN).
        multipliers: [E, m] >= 0, of the rows of G (of the relaxed rows for an infeasible env).
        lo_multipliers, hi_multipliers: [E, k] >= 0, of the box bounds (zeros without a box).
        active: [E, m] bool, the rows of G that hold with equality at x (relative 1e-8; relaxed rows when infeasible).
        relaxation: [E, m] p* >= 0 of an infeasible env (zeros otherwise).
        violation: [E, m] (G x - h)_+, what is left of each row at x.
        status: per env, one of ACTION_STATUSES.
        ok: [E] bool, the backend reached its accuracy (also for an infeasible env's least-violation point).
        kkt_residual: [E] the largest relative KKT violation (stationarity, feasibility of the relaxed rows,
            complementarity), computed here from x and the multipliers.
        backend_status: per env, the backend's own status string.
        backend: its name; solve_time: wall-clock seconds of the backend call.
    """

    x: np.ndarray
    multipliers: np.ndarray
    lo_multipliers: np.ndarray
    hi_multipliers: np.ndarray
    active: np.ndarray
    relaxation: np.ndarray
    violation: np.ndarray
    status: tuple[str, ...]
    ok: np.ndarray
    kkt_residual: np.ndarray
    backend_status: tuple[str, ...]
    backend: str
    solve_time: float

    @property
    def infeasible(self) -> np.ndarray:
        """[E] bool: the env's rows contradict each other."""
        return np.array([s == "infeasible" for s in self.status], dtype=bool)


def _answer(problem: ActionProjectionProblem, backend: str, **options: object) -> tuple[ActionAnswer, float]:
    chosen = get_backend(backend, "actions")
    G_all, h_all = problem.rows()
    start = time.perf_counter()
    answer = chosen.project_actions(problem.mu, G_all, h_all, **options)
    return answer, time.perf_counter() - start


def kkt_residual(mu: np.ndarray, G: np.ndarray, h: np.ndarray, x: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """[E] relative KKT violation of x, nu for min 1/2|x - mu|^2 s.t. G x <= h (h already relaxed)."""
    norms = np.linalg.norm(G, axis=2)
    size = np.linalg.norm(x, axis=1) + np.linalg.norm(mu, axis=1)
    row_scale = norms * size[:, None] + np.abs(h) + _TINY
    slack = np.einsum("emk,ek->em", G, x) - h
    pull = np.einsum("emk,em->ek", G, nu)
    # Each residual relative to the size of its terms: |x|, |mu|, nu_i |G_i| (stationarity); the objective's
    # scale (|x| + |mu|)^2 and nu_i (|G_i| |x| + |h_i|) for complementarity (nu_i (G_i x - h_i) is a squared
    # action), so that solver noise in the multiplier of a slack row is not a violation.
    stat_scale = np.maximum(size + np.einsum("em,em->e", nu, norms), _TINY)
    stationarity = np.linalg.norm(x - mu + pull, axis=1) / stat_scale
    feasibility = np.max(np.maximum(slack, 0.0) / row_scale, axis=1)
    comp_scale = np.maximum(size**2 + np.einsum("em,em->e", nu, row_scale), _TINY)
    complementarity = np.max(np.abs(nu * slack), axis=1) / comp_scale
    return np.maximum(np.maximum(stationarity, feasibility), complementarity)


def solve_action_projection(problem: ActionProjectionProblem, backend: str = "analytic",
                            **options: object) -> ActionProjection:
    """Project every env's ``mu`` onto its constraint set with the named backend (module docstring).

    ``options`` go to the backend (analytic: ``max_iter``; osqp/clarabel: their settings; cvxpy: ``solver=``
    and its settings). Raises UnknownBackendError / UnsupportedProblemError naming the backends that can."""
    answer, seconds = _answer(problem, backend, **options)
    G_all, h_all = problem.rows()
    E, k, m = problem.E, problem.k, problem.m
    x = np.where(np.isfinite(answer.x), answer.x, problem.mu)
    nu = np.where(np.isfinite(answer.nu), np.maximum(answer.nu, 0.0), 0.0)
    relax = np.where(np.isfinite(answer.relaxation), answer.relaxation, 0.0)
    h_relaxed = h_all + relax
    mu_ok = np.all(np.einsum("emk,ek->em", G_all, problem.mu) - h_all
                   <= violation_tolerance(G_all, h_all, problem.mu, problem.mu), axis=1)
    status = tuple(
        "infeasible" if answer.infeasible[e] else "inaccurate" if not answer.ok[e]
        else "feasible" if mu_ok[e] else "projected" for e in range(E))
    slack = np.einsum("emk,ek->em", G_all, x) - h_relaxed
    norms = np.linalg.norm(G_all, axis=2)
    tol = _ACTIVE_RTOL * (norms * (np.linalg.norm(x, axis=1) + np.linalg.norm(problem.mu, axis=1))[:, None]
                          + np.abs(h_all)) + _TINY
    active = (slack >= -tol) & (norms > 0)
    n_hi = k if problem.hi is not None else 0
    zeros = np.zeros((E, k))
    return ActionProjection(
        x=x,
        multipliers=nu[:, :m].copy(),
        lo_multipliers=nu[:, m + n_hi:].copy() if problem.lo is not None else zeros,
        hi_multipliers=nu[:, m:m + n_hi].copy() if problem.hi is not None else zeros.copy(),
        active=active[:, :m].copy(),
        relaxation=relax[:, :m].copy(),
        violation=np.maximum(np.einsum("emk,ek->em", problem.G, x) - problem.h, 0.0),
        status=status,
        ok=np.asarray(answer.ok, dtype=bool).copy(),
        kkt_residual=kkt_residual(problem.mu, G_all, h_relaxed, x, nu),
        backend_status=answer.status,
        backend=backend,
        solve_time=seconds,
    )


def project_actions(mu: object, G: object, h: object, backend: str = "analytic", lo: object = None,
                    hi: object = None, **options: object) -> np.ndarray:
    """The projected actions [E, k] only (see :func:`solve_action_projection` for multipliers and status):
    per env e, argmin 1/2 |a - mu[e]|^2 s.t. G[e] a <= h[e] (and lo <= a <= hi). Shapes as
    :class:`ActionProjectionProblem`; an infeasible env gets its least-violation point, never NaN."""
    problem = ActionProjectionProblem(mu, G, h, lo=lo, hi=hi)
    answer, _ = _answer(problem, backend, **options)
    return np.where(np.isfinite(answer.x), answer.x, problem.mu)
