"""CPO (Achiam et al. 2017): each update solves the trust-region subproblem

    maximise g.x   subject to   b.x + c <= 0,   1/2 x'Hx <= delta

with g, b the gradients of the per-step reward and cost surrogates, c = (J_c(pi_k) - d) / T in the same
per-step units (cmdp.surrogates.units), H the damped Fisher as a product with H^-1 g, H^-1 b from CG. The
solver backend is ``--solver`` (analytic dual, Clarabel SOCP or cvxpy); when no x satisfies both
constraints it returns the recovery step -sqrt(2 delta / b'H^-1 b) H^-1 b (case "infeasible"); such an
epoch logs the violation b.x + c the step leaves as ``recovery_violation`` and ``multiplier`` NaN (there is no
cost dual), every other epoch the dual nu of the cost constraint as ``multiplier``.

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

from cmdp.algorithms.second_order import SubproblemAlgorithm, SubproblemConfig
from cmdp.algorithms.subproblem import ProposedStep, subproblem_proposal
from cmdp.config import TrainConfig
from cmdp.surrogates import NaturalDirections, SurrogateData, cpo_problem


@dataclass
class CPOConfig(SubproblemConfig):
    pass


class CPO(SubproblemAlgorithm):
    Config = CPOConfig
    problem_kind = "cpo"

    def propose(self, data: SurrogateData, directions: NaturalDirections) -> ProposedStep:
        return cpo_proposal(data, directions, self.config.target_kl, self.train)


def cpo_proposal(data: SurrogateData, directions: NaturalDirections, delta: float,
                 train: TrainConfig) -> ProposedStep:
    """The CPO step of ``data`` (one or m constraints) by ``train.solver`` (fallback and verification as
    configured), accepted while the mean KL is <= delta; shared with MACPO's per-agent steps."""
    return subproblem_proposal(data, lambda d: cpo_problem(d, delta, directions), train,
                               kl_max=lambda solution: delta, recovery_case="infeasible")
