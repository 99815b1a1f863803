"""MACPO (Gu et al. 2023): a CPO step per agent inside HAPPO's sequence. Agent i_k's subproblem

    maximise g_k.x   subject to   b_k.x + c_k <= 0,   1/2 x'H_k x <= delta

has g_k, b_k the gradients of its M-weighted reward and cost surrogates (b also weighted by M) and c_k in
b's per-step units (cmdp/multi_agent/trust_region.py); it is a ``cmdp.solvers.CPOProblem`` solved by
``--solver`` with ``--verify-solver`` and ``--solver-fallback`` exactly as single-agent CPO
(cmdp.algorithms.cpo.cpo_proposal). SafePO's MACPO puts a standardised cost advantage against c in
(1 - gamma)-scaled episode units, which mis-scales the half-space; we keep both in one unit.
"""

from __future__ import annotations

from dataclasses import dataclass

from cmdp.algorithms.cpo import cpo_proposal
from cmdp.algorithms.second_order import TrustRegionConfig
from cmdp.algorithms.subproblem import ProposedStep, check_backends
from cmdp.config import TrainConfig, setting
from cmdp.multi_agent.policy import MultiAgentPolicy
from cmdp.multi_agent.trust_region import SequentialTrustRegion
from cmdp.surrogates import NaturalDirections, SurrogateData


@dataclass
class MACPOConfig(TrustRegionConfig):
    sequential_budget: bool = setting(True, "agent k's c counts the cost-surrogate change the agents before it "
                                      "made (False: every agent gets the team's c, as SafePO)")


class MACPO(SequentialTrustRegion):
    Config = MACPOConfig
    uses_solver = True

    def __init__(self, policy: MultiAgentPolicy, config: MACPOConfig, train: TrainConfig) -> None:
        check_backends(train, "cpo")
        super().__init__(policy, config, train)

    def sequential_budget(self) -> bool:
        return self.config.sequential_budget

    def propose(self, data: SurrogateData, directions: NaturalDirections) -> ProposedStep:
        return cpo_proposal(data, directions, self.config.target_kl, self.train)
