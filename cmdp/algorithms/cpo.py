"""CPO (Achiam et al. 2017): each update solves the trust-region subproblem

    maximise g.x   subject to   b.x + c <= 0,   1/2 x'Hx <= delta

with g, b the gradients of the per-step reward and cost surrogates, c = (J_c(pi_k) - d) / T in the same
per-step units (cmdp.surrogates.units), H the damped Fisher as a product with H^-1 g, H^-1 b from CG. The
solver backend is ``--solver`` (analytic dual, Clarabel SOCP or cvxpy); when no x satisfies both
constraints it returns the recovery step -sqrt(2 delta / b'H^-1 b) H^-1 b (case "infeasible").

Line search (backtracking 0.8): a trial passes when the mean KL is <= delta, the cost surrogate rose by at
most max(-c, 0), and, when the current policy is feasible (c <= 0, so x = 0 was a candidate and the solver's
g.x >= 0), the reward surrogate did not get worse. When no trial passes the old policy is kept.

Several constraints (``--cost-keys K1,...,Km``): b is the m x n matrix of the cost surrogates' gradients and c
the m per-step gaps, each against its own limit: maximise g.x s.t. b_i.x + c_i <= 0 (i = 1..m), 1/2 x'Hx <=
delta. The analytic dual handles one constraint only, so with m > 1 a run left on the default ``--solver
analytic`` uses ``clarabel`` (the SOCP; a notice says so) and an ``analytic`` fallback becomes ``cvxpy``; an
explicit ``--verify-solver analytic`` is refused (exit 2). Line search: every cost surrogate i may rise by at
most max(-c_i, 0); the reward must not get worse when every c_i <= 0. The log's ``multiplier`` is sum_i nu_i.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cmdp.algorithms.second_order import (
    Acceptance,
    ProposedStep,
    SecondOrderAlgorithm,
    SecondOrderConfig,
    SolveOutcome,
    check_backends,
    several_constraint_backends,
    solve_subproblem,
)
from cmdp.config import TrainConfig
from cmdp.policies import ActorCritic
from cmdp.surrogates import NaturalDirections, SurrogateData, cpo_problem


@dataclass
class CPOConfig(SecondOrderConfig):
    pass


class CPO(SecondOrderAlgorithm):
    Config = CPOConfig
    uses_solver = True
    max_constraints = None

    def __init__(self, agent: ActorCritic, config: CPOConfig, train: TrainConfig) -> None:
        train = several_constraint_backends(train, "cpo")
        check_backends(train, "cpo")
        super().__init__(agent, config, train)

    def propose(self, data: SurrogateData, directions: NaturalDirections) -> ProposedStep:
        delta, c = self.config.target_kl, data.c
        try:
            problem = cpo_problem(data, delta, directions)
        except ValueError as err:  # non-finite data or a CG answer that is not H^-1 of anything
            return ProposedStep(None, None, "failed", outcome=SolveOutcome(None, "", float("nan"),
                                                                          f"bad subproblem: {err}", 0.0))
        outcome = solve_subproblem(problem, self.train)
        if outcome.solution is None:
            return ProposedStep(None, None, "failed", outcome=outcome)
        solution = outcome.solution
        if data.m == 1:
            acceptance = Acceptance(kl_max=delta, cost_rise_max=max(-c, 0.0), reward_gain=c <= 0)
        else:
            acceptance = Acceptance(kl_max=delta, cost_rise_max=tuple(max(-ci, 0.0) for ci in c),
                                    reward_gain=bool(np.all(c <= 0)))
        return ProposedStep(solution.x, acceptance, solution.case, multiplier=float(np.sum(solution.nu)),
                            outcome=outcome)
