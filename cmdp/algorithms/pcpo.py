"""PCPO (Yang et al. 2020): a natural-gradient reward step, then a projection onto the linearised constraint.

    x_r = sqrt(2 delta / q) H^-1 g                 (H^-1 g by CG; the anchors wrongly use H g here)
    x   = argmin 1/2 (x - x_r)' L (x - x_r)  s.t.  b.x + c <= 0,   L = H ("kl") or I ("l2") (``projection``)

with c = (J_c(pi_k) - d) / T in the per-step units of b.x. The projection is solved by ``--solver``
(analytic, osqp, clarabel, qpsolvers or cvxpy).

Line search (backtracking 0.8): a trial passes when the mean KL is within the step's own quadratic model,
max(delta, 1/2 x'Hx) (a projection that heads back to the feasible set may leave the reward step's trust
region), the cost surrogate rose by at most max(-c, 0), and, when the current policy is feasible (c <= 0),
the reward surrogate did not get worse (the anchors never check this). No trial passing keeps the policy.

Several constraints (``--cost-keys``): the projection is onto the intersection of the m half-spaces
b_i.x + c_i <= 0 (a QP); the analytic backend takes one, so a run on the default ``--solver analytic`` uses
``clarabel`` (with a notice; ``osqp``, ``qpsolvers``, ``cvxpy`` also take m), as CPO does. The line search
lets each cost surrogate rise by at most max(-c_i, 0); ``multiplier`` logs sum_i nu_i.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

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
from cmdp.config import TrainConfig, setting
from cmdp.errors import choice_error
from cmdp.policies import ActorCritic
from cmdp.solvers.problems import PCPO_METRICS
from cmdp.surrogates import NaturalDirections, SurrogateData, pcpo_problem


@dataclass
class PCPOConfig(SecondOrderConfig):
    projection: Literal["kl", "l2"] = setting(
        "kl", "metric of the projection onto the cost constraint: kl (L = H) or l2 (L = I)", choices=PCPO_METRICS)

    def validate(self) -> None:
        super().validate()
        if self.projection not in PCPO_METRICS:
            raise choice_error("PCPO projection", self.projection, PCPO_METRICS)


class PCPO(SecondOrderAlgorithm):
    Config = PCPOConfig
    uses_solver = True
    max_constraints = None

    def __init__(self, agent: ActorCritic, config: PCPOConfig, train: TrainConfig) -> None:
        train = several_constraint_backends(train, "pcpo")
        check_backends(train, "pcpo")
        super().__init__(agent, config, train)

    def propose(self, data: SurrogateData, directions: NaturalDirections) -> ProposedStep:
        delta, c = self.config.target_kl, data.c
        try:
            problem = pcpo_problem(data, delta, self.config.projection, directions)
        except ValueError as err:  # non-finite data or a CG answer that is not H^-1 of anything
            return ProposedStep(None, None, "failed", outcome=SolveOutcome(None, "", float("nan"),
                                                                          f"bad subproblem: {err}", 0.0))
        outcome = solve_subproblem(problem, self.train)
        if outcome.solution is None:
            return ProposedStep(None, None, "failed", outcome=outcome)
        solution = outcome.solution
        step_kl = solution.trust_constraint + delta  # 1/2 x'Hx of the projected step
        if data.m == 1:
            acceptance = Acceptance(kl_max=max(delta, step_kl), cost_rise_max=max(-c, 0.0), reward_gain=c <= 0)
        else:
            acceptance = Acceptance(kl_max=max(delta, step_kl), cost_rise_max=tuple(max(-ci, 0.0) for ci in c),
                                    reward_gain=bool(np.all(c <= 0)))
        return ProposedStep(solution.x, acceptance, solution.case, multiplier=float(np.sum(solution.nu)),
                            outcome=outcome)
