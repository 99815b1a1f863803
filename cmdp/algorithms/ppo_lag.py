"""PPO-Lagrangian: PPO on the Lagrangian max_pi min_{lam >= 0} J(pi) - lam (J_c(pi) - d).

Each epoch: (1) update the multiplier from the measured episode cost J_c against the limit d (Adam on
-lam (J_c - d), as SafePO/OmniSafe, or the paper's eq. (12) projected gradient step, by ``multiplier_rule``);
(2) PPO on the advantage (A - lam A_c) / (1 + lam).

Several constraints (``--cost-keys K1,K2,...``): one multiplier per constraint, each updated from its own J_c_i
against its own d_i, and PPO on (A - sum_i lam_i A_c_i) / (1 + sum_i lam_i). The log's ``multiplier`` is then
sum_i lam_i, with ``multiplier_<key>`` and ``cost_gap_<key>`` (J_c_i - d_i) per key.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

from cmdp.algorithms.base import (
    Algorithm,
    clipped_surrogate_loss,
    constraint_columns,
    lagrangian_advantage,
    measured_costs,
)
from cmdp.algorithms.first_order import FirstOrderConfig, MinibatchOptimizer
from cmdp.batch import Batch
from cmdp.config import TrainConfig, setting
from cmdp.errors import choice_error
from cmdp.policies import ActorCritic
from cmdp.solvers.multipliers import MultiplierVector, make_multiplier
from cmdp.surrogates.objectives import surrogate_values

MULTIPLIER_RULES = ("adam", "projected")


@dataclass
class LagrangeConfig:
    RENAMED_SETTINGS: ClassVar[dict[str, str]] = {"multiplier": "multiplier_rule"}  # read from older configs

    multiplier_rule: str = setting("adam", "rule updating the Lagrange multiplier: adam (Adam on -lam (J_c - d), "
                                   "as SafePO/OmniSafe) or projected (the paper's eq. 12)", choices=MULTIPLIER_RULES)
    lagrangian_init: float = setting(0.001, "initial Lagrange multiplier lam, >= 0")
    lagrangian_lr: float = setting(0.035, "learning rate of the multiplier per unit of (J_c - d)")

    def make_multiplier(self):
        if self.multiplier_rule not in MULTIPLIER_RULES:
            raise choice_error("multiplier rule", self.multiplier_rule, MULTIPLIER_RULES)
        return make_multiplier(self.multiplier_rule, init=self.lagrangian_init, lr=self.lagrangian_lr)


@dataclass
class PPOLagConfig(FirstOrderConfig, LagrangeConfig):
    def validate(self) -> None:
        FirstOrderConfig.validate(self)
        self.make_multiplier()


class PPOLag(Algorithm):
    Config = PPOLagConfig
    max_constraints = None

    def __init__(self, agent: ActorCritic, config: PPOLagConfig, train: TrainConfig) -> None:
        super().__init__(agent, config, train)
        self.learner = MinibatchOptimizer(agent, config, train)
        self.multiplier = MultiplierVector(config.make_multiplier, train.n_costs)

    def update(self, batch: Batch) -> dict[str, float]:
        costs, limits = measured_costs(batch, self.train), self.train.cost_limits()
        lams = self.multiplier.update(costs, limits)
        lam = lams[0] if len(lams) == 1 else lams
        lagrangian = dataclasses.replace(batch, adv=lagrangian_advantage(batch.adv, batch.adv_c, lam))
        clip = self.config.clip
        metrics = self.learner.run(
            lagrangian, lambda dist, mb: clipped_surrogate_loss(dist.log_prob(mb.act), mb.logp, mb.adv, clip))
        after = surrogate_values(self.agent.actor, batch)
        return {**metrics, "multiplier": sum(lams), "surr_reward_actual": after.reward,
                "surr_cost_actual": after.cost, **constraint_columns(self.train, "multiplier", lams),
                **constraint_columns(self.train, "cost_gap", [j - d for j, d in zip(costs, limits, strict=True)])}

    def state_dict(self) -> dict[str, Any]:
        return {"learner": self.learner.state_dict(), "multiplier": self.multiplier.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state["learner"])
        self.multiplier.load_state_dict(state["multiplier"])
