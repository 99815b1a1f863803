"""The exact optimum of a finite discounted CMDP: the occupancy-measure linear program (Altman 1999).

With mu(s, a) = sum_t gamma^t Pr(s_t = s, a_t = a) (total mass 1 / (1 - gamma)):

    maximise  sum mu R   s.t.  sum_a mu(s', a) = rho0(s') + gamma sum_{s,a} P(s, a, s') mu(s, a),
                               mu >= 0,  sum mu C <= limit.

Several constraints: C of shape (m, S, A) and limit of shape (m,), one row ``sum mu C_i <= limit_i`` each; the
solution's cost_return and cost_multiplier are then (m,) arrays (floats for a C of shape (S, A)).

Returns are the discounted sums sum_t gamma^t r_t (NOT multiplied by 1 - gamma). The optimal policy is
pi(a | s) = mu(s, a) / sum_a mu(s, a), uniform in states the optimum never visits.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from cmdp.errors import BadInputError, CMDPInfeasibleError, SolverRunError

_ROW_TOL = 1e-8


@dataclass(frozen=True)
class CMDPSolution:
    """policy (S, A) rows summing to 1; reward_return and cost_return: discounted returns from rho0;
    occupancy (S, A): discounted state-action visitation mu; cost_multiplier: the LP dual of the cost
    limit (d reward_return / d limit); status: the solver's status. With m constraints cost_return and
    cost_multiplier are (m,) arrays, one entry per constraint."""

    policy: np.ndarray
    reward_return: float
    cost_return: float | np.ndarray
    occupancy: np.ndarray
    status: str
    cost_multiplier: float | np.ndarray


def _check_mdp(
    P: np.ndarray, R: np.ndarray, C: np.ndarray, rho0: np.ndarray, gamma: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    P, R, C, rho0 = (np.asarray(a, dtype=np.float64) for a in (P, R, C, rho0))
    if P.ndim != 3 or P.shape[0] != P.shape[2]:
        raise BadInputError(f"P must have shape (S, A, S) with P[s, a, s'], got {P.shape}")
    S, A = P.shape[:2]
    if R.shape != (S, A):
        raise BadInputError(f"R must have shape (S, A) = {(S, A)}, got {R.shape}")
    if C.shape != (S, A) and (C.ndim != 3 or C.shape[1:] != (S, A) or C.shape[0] < 1):
        raise BadInputError(f"C must have shape (S, A) = {(S, A)} or (m, S, A) = (m, {S}, {A}), got {C.shape}")
    if rho0.shape != (S,):
        raise BadInputError(f"rho0 must have shape (S,) = ({S},), got {rho0.shape}")
    for name, arr in (("P", P), ("R", R), ("C", C), ("rho0", rho0)):
        if not np.all(np.isfinite(arr)):
            raise BadInputError(f"{name} has non-finite entries")
    if np.any(P < 0) or np.max(np.abs(P.sum(axis=2) - 1)) > _ROW_TOL:
        raise BadInputError("each P[s, a, :] must be a probability distribution (>= 0, summing to 1)")
    if np.any(rho0 < 0) or abs(rho0.sum() - 1) > _ROW_TOL:
        raise BadInputError(f"rho0 must be a probability distribution, sums to {rho0.sum()!r}")
    if not 0.0 <= float(gamma) < 1.0:
        raise BadInputError(f"gamma must be in [0, 1), got {gamma!r}")
    return P, R, C, rho0


def _flow_matrix(P: np.ndarray, gamma: float) -> sp.csr_matrix:
    """M (S, S*A) with (M mu)(s') = sum_a mu(s', a) - gamma sum_{s,a} P(s, a, s') mu(s, a)."""
    S, A = P.shape[:2]
    out_flow = sp.kron(sp.identity(S), np.ones((1, A)))
    return sp.csr_matrix(out_flow - gamma * sp.csr_matrix(P.reshape(S * A, S).T))


def evaluate_policy(
    P: np.ndarray, R: np.ndarray, C: np.ndarray, rho0: np.ndarray, gamma: float, policy: np.ndarray
) -> tuple[float, float | np.ndarray]:
    """Exact discounted (reward_return, cost_return) of a stochastic policy (S, A) from rho0.

    V = (I - gamma P_pi)^-1 r_pi by a dense linear solve; returns rho0 . V for rewards and costs (a C of shape
    (m, S, A) gives an (m,) array of cost returns).
    """
    P, R, C, rho0 = _check_mdp(P, R, C, rho0, gamma)
    pi = np.asarray(policy, dtype=np.float64)
    if pi.shape != R.shape:
        raise BadInputError(f"policy must have shape (S, A) = {R.shape}, got {pi.shape}")
    if np.any(pi < 0) or np.max(np.abs(pi.sum(axis=1) - 1)) > _ROW_TOL:
        raise BadInputError("each policy row must be a probability distribution (>= 0, summing to 1)")
    P_pi = np.einsum("sa,sat->st", pi, P)
    costs = C.reshape(-1, *R.shape)
    rhs = np.column_stack([(pi * R).sum(axis=1), *[(pi * c).sum(axis=1) for c in costs]])
    values = np.linalg.solve(np.eye(P.shape[0]) - gamma * P_pi, rhs)
    cost = rho0 @ values[:, 1:]
    return float(rho0 @ values[:, 0]), (float(cost[0]) if C.ndim == 2 else cost)


@contextlib.contextmanager
def _silenced_stdout(silence: bool) -> Iterator[None]:
    """Send file descriptor 1 to /dev/null: HiGHS prints its banner from C++ when a process makes its first
    solver object, past Python's sys.stdout and whatever options cvxpy passes."""
    if not silence:
        yield
        return
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError):  # no file descriptor 1 to silence
        yield
        return
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def solve_cmdp_lp(
    P: np.ndarray,
    R: np.ndarray,
    C: np.ndarray,
    rho0: np.ndarray,
    gamma: float,
    limit: float | np.ndarray,
    solver: str | None = None,
    verbose: bool = False,
) -> CMDPSolution:
    """Optimal policy of max J_R s.t. J_C <= limit (discounted returns, see the module docstring).

    Args:
        P: transitions P[s, a, s'] (S, A, S); R, C: reward and cost R[s, a], C[s, a]; rho0 (S,): start
            distribution; gamma in [0, 1); limit: bound on the discounted cost return.
            Several constraints: C[i, s, a] of shape (m, S, A) and limit of shape (m,) (or one number for all).
        solver: a cvxpy LP solver (default HIGHS if installed, else CLARABEL).
        verbose: print the solver's log; otherwise the call prints nothing (not even HiGHS's banner).

    Raises:
        CMDPInfeasibleError: no policy has cost return <= limit (the message gives the least one).
        RuntimeError: the LP solver failed.
    """
    import cvxpy as cp  # imported here: cvxpy is slow to import and only this function needs it

    P, R, C, rho0 = _check_mdp(P, R, C, rho0, gamma)
    S, A = R.shape
    m = 1 if C.ndim == 2 else C.shape[0]
    C_rows = C.reshape(m, S * A)
    limits = np.broadcast_to(np.asarray(limit, dtype=np.float64), (m,)) if np.ndim(limit) == 0 else \
        np.asarray(limit, dtype=np.float64)
    if limits.shape != (m,):
        raise BadInputError(f"limit must be one number or {m} (one per constraint of C), got shape {limits.shape}")
    if not np.all(np.isfinite(limits)):
        raise BadInputError(f"limit must be finite, got {limit!r}")
    limit = float(limits[0]) if m == 1 else limits
    name = solver or ("HIGHS" if "HIGHS" in cp.installed_solvers() else "CLARABEL")
    mu = cp.Variable(S * A, nonneg=True)
    flow = _flow_matrix(P, gamma) @ mu == rho0
    cost = C_rows @ mu <= limits
    problem = cp.Problem(cp.Maximize(R.reshape(-1) @ mu), [flow, cost])
    with _silenced_stdout(not verbose):
        problem.solve(solver=name, verbose=verbose)
    if problem.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
        least = []
        for row in C_rows:  # the least achievable cost of each constraint alone
            alone = cp.Problem(cp.Minimize(row @ mu), [flow])
            with _silenced_stdout(not verbose):
                alone.solve(solver=name, verbose=verbose)
            least.append(float(alone.value))
        if m == 1:
            raise CMDPInfeasibleError(
                f"no policy has discounted cost return <= limit = {limits[0]:.10g}; the least "
                f"achievable is {least[0]:.10g}"
            )
        raise CMDPInfeasibleError(
            f"no policy meets all {m} limits {np.array2string(limits, precision=10)} at once; the least "
            f"achievable cost of each alone is {np.array2string(np.array(least), precision=10)}"
        )
    if problem.status != cp.OPTIMAL:
        raise SolverRunError(f"the CMDP linear program was not solved: {name} status {problem.status!r}")
    if mu.value is None:  # cvxpy sets it at an optimal status
        raise SolverRunError(f"the CMDP linear program gave no occupancy: {name} status {problem.status!r}")
    occupancy = np.maximum(mu.value, 0.0).reshape(S, A)
    visits = occupancy.sum(axis=1, keepdims=True)
    # A state's visitation is at least rho0(s) > 0 or a positive multiple of its inflow; below 1e-12 of the
    # total mass it is solver noise, and the policy there does not change the returns.
    visited = visits > 1e-12 * visits.sum()
    policy = np.where(visited, occupancy / np.where(visited, visits, 1.0), 1.0 / A)
    return CMDPSolution(
        policy=policy,
        reward_return=float(R.reshape(-1) @ occupancy.reshape(-1)),
        cost_return=float(C_rows[0] @ occupancy.reshape(-1)) if C.ndim == 2 else C_rows @ occupancy.reshape(-1),
        occupancy=occupancy,
        status=f"{name}: {problem.status}",
        cost_multiplier=float(np.ravel(cost.dual_value)[0]) if C.ndim == 2 else np.asarray(cost.dual_value),
    )
