"""Backend registry: each backend module registers itself with :func:`register_backend` when imported.

:func:`load_backends` imports the backend modules once; a module whose solver package is missing fails to
import and is recorded as unavailable (with the reason), so the rest keep working. Importing is lazy (on
the first :func:`cmdp.solvers.solve`) so that ``import cmdp.solvers`` stays cheap.

A backend solves three small primitives, each in the coordinates chosen by the driver
(:mod:`cmdp.solvers.reduction`); the driver (:mod:`cmdp.solvers.driver`) composes them into CPO and PCPO
solves, so special cases are handled once for every backend.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from cmdp.errors import BadInputError, UnknownBackendError, UnsupportedProblemError
from cmdp.solvers.reduction import Metric, ProjectionCoords, TrustRegionCoords

# Backend name -> module (a trailing underscore, as in qpsolvers, so a module never shadows its package).
BACKEND_MODULES = {
    "analytic": "analytic_",
    "clarabel": "clarabel_",
    "osqp": "osqp_",
    "qpsolvers": "qpsolvers_",
    "cvxpy": "cvxpy_",
}


@dataclass(frozen=True)
class Primitive:
    """What a backend primitive returns: coordinates y, multipliers and its own status.

    ``lam`` is the trust-region multiplier (0 for a projection), ``nu`` (m,) the cost-constraint
    multipliers (the remaining violations for a recovery). ``ok`` is True when the solver reached its
    requested accuracy or proved infeasibility; ``infeasible`` when it proved the constraints inconsistent;
    ``almost`` when it stopped at a reduced accuracy (then ``ok`` is False, but y is a usable start for
    polishing, which may certify it).
    """

    y: np.ndarray
    lam: float
    nu: np.ndarray
    status: str
    ok: bool
    infeasible: bool = False
    almost: bool = False
    relaxation: np.ndarray | None = None  # a self-relaxing projection's own p* (when infeasible)
    polished: bool = False  # set by cmdp.solvers.polish when it certified a KKT point


@dataclass(frozen=True)
class ActionAnswer:
    """What a backend's batched action projection (problem kind "actions") returns for E envs.

    ``x`` [E, k] the projections (for an infeasible env: the least-violation point, the projection onto
    {G x <= h + p*}), ``nu`` [E, M] >= 0 the multipliers of the rows (of the relaxed rows when infeasible),
    ``relaxation`` [E, M] the p* (zeros for a feasible env), ``infeasible`` [E] and ``ok`` [E] (the solver
    reached its accuracy) booleans, ``status`` the backend's own status per env.
    """

    x: np.ndarray
    nu: np.ndarray
    relaxation: np.ndarray
    infeasible: np.ndarray
    ok: np.ndarray
    status: tuple[str, ...]


class Backend:
    """Base of all backends. Subclasses set the class attributes and implement the primitives they support.

    - ``trust_region_lp``: max g.y s.t. B y + c <= 0, 1/2 y'My <= delta (sets ``infeasible`` when empty);
    - ``trust_region_recovery``: min 1/2 ||(B y + c)_+||^2 s.t. 1/2 y'My <= delta;
    - ``projection``: min 1/2 (y - y0)'M(y - y0) s.t. B y + c <= 0 (sets ``infeasible`` when empty; a
      ``self_relaxing`` backend then also returns the projection onto its own least-squares relaxation).
    """

    name: ClassVar[str]
    problems: ClassVar[tuple[str, ...]]  # subset of ("cpo", "pcpo", "actions")
    reduced_system: ClassVar[str] = "orthonormal"  # or "cholesky"
    supports_full: ClassVar[bool] = True
    max_constraints: ClassVar[int | None] = None
    self_relaxing: ClassVar[bool] = False
    polishable: ClassVar[bool] = False  # answers get active-set polishing (cmdp.solvers.polish)

    def trust_region_lp(self, coords: TrustRegionCoords, **options: object) -> Primitive:
        raise NotImplementedError

    def trust_region_recovery(
        self, B: np.ndarray, c: np.ndarray, delta: float, metric: Metric, **options: object
    ) -> Primitive:
        raise NotImplementedError

    def projection(self, coords: ProjectionCoords, **options: object) -> Primitive:
        raise NotImplementedError

    def project_actions(self, mu: np.ndarray, G: np.ndarray, h: np.ndarray, **options: object) -> ActionAnswer:
        """Problem kind "actions": per env e, argmin 1/2 |x - mu[e]|^2 s.t. G[e] x <= h[e] (mu [E, k],
        G [E, M, k], h [E, M], box bounds already folded in as rows, h finite). By default env by env with
        :meth:`project_one`; a backend that vectorises over E overrides this."""
        rows = [self.project_one(mu[e], G[e], h[e], **options) for e in range(mu.shape[0])]
        return ActionAnswer(
            x=np.stack([r[0] for r in rows]),
            nu=np.stack([r[1] for r in rows]),
            relaxation=np.stack([r[2] for r in rows]),
            infeasible=np.array([r[3] for r in rows], dtype=bool),
            ok=np.array([r[4] for r in rows], dtype=bool),
            status=tuple(r[5] for r in rows),
        )

    def project_one(
        self, mu: np.ndarray, G: np.ndarray, h: np.ndarray, **options: object
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool, bool, str]:
        """One env of :meth:`project_actions`: (x [k], nu [M], relaxation [M], infeasible, ok, status)."""
        raise NotImplementedError


_REGISTRY: dict[str, Backend] = {}
_UNAVAILABLE: dict[str, str] = {}
_loaded = False


def register_backend(cls: type[Backend]) -> type[Backend]:
    """Class decorator: make ``cls`` available under ``cls.name``."""
    _REGISTRY[cls.name] = cls()
    return cls


def load_backends() -> None:
    """Import every backend module once; record the import error of those whose package is missing."""
    global _loaded
    if _loaded:
        return
    for name, module in BACKEND_MODULES.items():
        try:
            importlib.import_module(f"cmdp.solvers.{module}")
        except ImportError as err:
            _UNAVAILABLE[name] = str(err)
    _loaded = True


def registered() -> dict[str, Backend]:
    load_backends()
    return dict(_REGISTRY)


def unavailable() -> dict[str, str]:
    """Backend name -> why its module could not be imported."""
    load_backends()
    return dict(_UNAVAILABLE)


def get_backend(name: str, problem_kind: str) -> Backend:
    """The backend ``name`` for a "cpo", "pcpo" or "actions" problem, or a clear error listing those that can."""
    backends = registered()
    able = sorted(b.name for b in backends.values() if problem_kind in b.problems)
    if name not in backends:
        why = f" (not installed: {_UNAVAILABLE[name]})" if name in _UNAVAILABLE else ""
        raise UnknownBackendError(
            f"unknown solver backend {name!r}{why}; available for {problem_kind.upper()} problems: {able}"
        )
    backend = backends[name]
    if problem_kind not in backend.problems:
        raise UnsupportedProblemError(
            f"backend {name!r} cannot solve {problem_kind.upper()} problems; backends that can: {able}"
        )
    return backend


def solver_option(options: dict[str, object]) -> str | None:
    """Take ``solver=`` (the name of a cvxpy or qpsolvers solver; None: the backend's choice) out of a
    backend's ``options``."""
    solver = options.pop("solver", None)
    if solver is not None and not isinstance(solver, str):
        raise BadInputError(f"solver must be a solver name (a string), got {solver!r}")
    return solver
