"""MAPPO-L as SafePO codes it: HAPPO's sequence (random order, factor M) with a per-agent Lagrangian penalty.

Each epoch agent i's multiplier lam_i is updated from agent i's measured episode cost against the limit by one
of cmdp's multiplier rules (cmdp/solvers/multipliers.py: Adam on -lam (J_c - d) by default, or the paper's
projected step), and agent i maximises the clipped surrogate of (A - lam_i A_c) / (1 + lam_i), weighted by M.

SafePO instead updates lam <- ReLU(lam + 1e-5 mean[(J_c - d)(1 - gamma) + rho A_c]) after every minibatch,
from the previous iteration's cost and starting at 0.78: with (1 - gamma) = 0.01 that moves lam by about 1e-7
(J_c - d) per update, a fixed penalty in practice. We use the single-agent rules, whose rate is per unit of
(J_c - d) in episode units (docs/multi_agent.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch

from cmdp.algorithms.base import lagrangian_advantage
from cmdp.algorithms.ppo_lag import LagrangeConfig
from cmdp.batch import Batch
from cmdp.config import TrainConfig
from cmdp.multi_agent.policy import MultiAgentPolicy
from cmdp.multi_agent.ppo_family import MultiAgentPPO, MultiAgentPPOConfig
from cmdp.multi_agent.sampler import MultiAgentBatch


@dataclass
class MAPPOLagConfig(MultiAgentPPOConfig, LagrangeConfig):
    def validate(self) -> None:
        MultiAgentPPOConfig.validate(self)
        self.make_multiplier()


class MAPPOLag(MultiAgentPPO):
    Config = MAPPOLagConfig
    sequential = True

    def __init__(self, policy: MultiAgentPolicy, config: MAPPOLagConfig, train: TrainConfig) -> None:
        super().__init__(policy, config, train)
        self.multipliers = {a: config.make_multiplier() for a in policy.agents}
        self._lam: dict[str, float] = {}

    def advantage(self, agent: str, data: Batch) -> torch.Tensor:
        return lagrangian_advantage(data.adv, data.adv_c, self._lam[agent])

    def update_actors(self, batch: MultiAgentBatch) -> dict[str, Any]:
        for a, multiplier in self.multipliers.items():
            measured = (batch.agent_costs[a] if self.train.cost_form == "undiscounted"
                        else batch.episodes.discounted_cost)
            self._lam[a] = multiplier.update(measured, self.train.cost_limits()[0])  # one constraint
        metrics = super().update_actors(batch)
        columns = {f"multiplier_{a}": lam for a, lam in self._lam.items()}
        return {**metrics, "multiplier": max(self._lam.values()), **columns}

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "multipliers": {a: m.state_dict() for a, m in self.multipliers.items()}}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        for a, m in self.multipliers.items():
            m.load_state_dict(state["multipliers"][a])
