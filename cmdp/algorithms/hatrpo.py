"""HATRPO (Kuba et al. 2022, HARL's form): HAPPO's sequence with a TRPO step per agent on its M-weighted
surrogate, x = sqrt(2 delta / g'H^-1 g) H^-1 g, then the single-agent backtracking line search (KL <= delta
and no loss of the agent's surrogate). Unconstrained: the cost is only logged.

HARL backtracks with coefficient 0.8 over 10 steps and an accept ratio of 0.5 on the predicted improvement;
we use cmdp's line search (every trust-region method shares it: docs/multi_agent.md)."""

from __future__ import annotations

from dataclasses import dataclass

from cmdp.algorithms.second_order import TrustRegionConfig
from cmdp.algorithms.subproblem import ProposedStep
from cmdp.algorithms.trpo import trpo_proposal
from cmdp.multi_agent.trust_region import SequentialTrustRegion
from cmdp.surrogates import NaturalDirections, SurrogateData


@dataclass
class HATRPOConfig(TrustRegionConfig):
    pass


class HATRPO(SequentialTrustRegion):
    Config = HATRPOConfig
    needs_cost_direction = False

    def propose(self, data: SurrogateData, directions: NaturalDirections) -> ProposedStep:
        return trpo_proposal(data, directions, self.config.target_kl)
