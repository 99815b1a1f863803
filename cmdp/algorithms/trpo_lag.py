"""TRPO-Lagrangian: TRPO on the Lagrangian max_pi min_{lam >= 0} J(pi) - lam (J_c(pi) - d).

Each epoch: (1) update the multiplier from the measured episode cost J_c against the limit d (Adam on
-lam (J_c - d) as SafePO/OmniSafe by default, or the paper's eq. (12) projected step, by ``multiplier_rule``);
(2) a TRPO step (natural gradient, KL and improvement line search) on the advantage (A - lam A_c)/(1 + lam).

Several constraints: one multiplier per constraint, each from its own J_c_i and d_i, and the advantage
(A - sum_i lam_i A_c_i) / (1 + sum_i lam_i); the log's ``multiplier`` is sum_i lam_i, ``multiplier_<key>`` each.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import torch

from cmdp.algorithms.base import constraint_columns, lagrangian_advantage, measured_costs
from cmdp.algorithms.ppo_lag import LagrangeConfig
from cmdp.algorithms.subproblem import ProposedStep
from cmdp.algorithms.trpo import TRPO, TRPOConfig
from cmdp.batch import Batch
from cmdp.config import TrainConfig
from cmdp.policies import ActorCritic
from cmdp.solvers.multipliers import MultiplierVector
from cmdp.surrogates import NaturalDirections, SurrogateData


@dataclass
class TRPOLagConfig(TRPOConfig, LagrangeConfig):
    def validate(self) -> None:
        TRPOConfig.validate(self)
        self.make_multiplier()


class TRPOLag(TRPO):
    Config = TRPOLagConfig
    max_constraints = None

    def __init__(self, agent: ActorCritic, config: TRPOLagConfig, train: TrainConfig) -> None:
        super().__init__(agent, config, train)
        self.multiplier = MultiplierVector(config.make_multiplier, train.n_costs)
        self._lams = [math.nan] * train.n_costs

    def update(self, batch: Batch) -> dict[str, float | str]:
        """(1) the multipliers from this batch's measured J_c against the limits, (2) TRPO's update on the
        Lagrangian advantage they give (``objective_advantage``)."""
        self._lams = self.multiplier.update(measured_costs(batch, self.train), self.train.cost_limits())
        metrics = super().update(batch)
        return {**metrics, **constraint_columns(self.train, "multiplier", self._lams)}

    def objective_advantage(self, batch: Batch) -> torch.Tensor:
        """(A - lam A_c) / (1 + lam) with the multipliers of this epoch (set by ``update``)."""
        return lagrangian_advantage(batch.adv, batch.adv_c, self._lams[0] if len(self._lams) == 1 else self._lams)

    def propose(self, data: SurrogateData, directions: NaturalDirections) -> ProposedStep:
        return dataclasses.replace(super().propose(data, directions), multiplier=sum(self._lams))

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "multiplier": self.multiplier.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.multiplier.load_state_dict(state["multiplier"])
