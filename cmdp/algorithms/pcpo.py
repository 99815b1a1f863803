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

from cmdp.algorithms.second_order import SubproblemAlgorithm, SubproblemConfig
from cmdp.algorithms.subproblem import ProposedStep, subproblem_proposal
from cmdp.config import setting
from cmdp.errors import choice_error
from cmdp.solvers import Solution
from cmdp.solvers.problems import PCPO_METRICS
from cmdp.surrogates import NaturalDirections, SurrogateData, pcpo_problem


@dataclass
class PCPOConfig(SubproblemConfig):
    projection: Literal["kl", "l2"] = setting(
        "kl", "metric of the projection onto the cost constraint: kl (L = H) or l2 (L = I)", choices=PCPO_METRICS)

    def validate(self) -> None:
        super().validate()
        if self.projection not in PCPO_METRICS:
            raise choice_error("PCPO projection", self.projection, PCPO_METRICS)


class PCPO(SubproblemAlgorithm):
    Config = PCPOConfig
    config: PCPOConfig
    problem_kind = "pcpo"

    def cost_metric_is_fisher(self) -> bool:
        return self.config.projection == "kl"

    def propose(self, data: SurrogateData, directions: NaturalDirections) -> ProposedStep:
        delta, projection = self.config.target_kl, self.config.projection

        def kl_max(solution: Solution) -> float:
            """max(delta, 1/2 x'Hx): the projected step's own quadratic KL model (it may leave the reward
            step's trust region on its way back to the feasible set)."""
            return max(delta, solution.trust_constraint + delta)

        return subproblem_proposal(data, lambda d: pcpo_problem(d, delta, projection, directions), self.train,
                                   kl_max=kl_max)
