"""PPO-Lagrangian: PPO on the Lagrangian max_pi min_{lam >= 0} J(pi) - lam (J_c(pi) - d).

Each epoch: (1) update the multiplier from the measured episode cost J_c against the limit d (Adam on
-lam (J_c - d), as SafePO/OmniSafe, or the paper's eq. (12) projected gradient step, by ``multiplier_rule``);
(2) PPO on the advantage (A - lam A_c) / (1 + lam), clipping the combined advantage (``lagrangian_clip =
"combined"``, as SafePO/OmniSafe), or with the clip on the reward term only as Ray et al. (2019):
(L_clip(A) + lam mean(ratio A_c)) / (1 + lam) (``"reward"``). Defaults and why: docs/algorithms.md.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

import torch

from cmdp.algorithms.base import Algorithm, clipped_surrogate_loss, lagrangian_advantage, measured_cost
from cmdp.algorithms.first_order import FirstOrderConfig, MinibatchOptimizer
from cmdp.batch import Batch
from cmdp.config import TrainConfig, setting
from cmdp.errors import BadInputError, choice_error
from cmdp.policies import ActorCritic
from cmdp.solvers.multipliers import make_multiplier
from cmdp.surrogates.objectives import surrogate_values

MULTIPLIER_RULES = ("adam", "projected")
# Each rule's default step per unit of (J_c - d). Adam's step is ~lr whatever the violation's size (SafePO's and
# OmniSafe's 0.035); the projected step is lr * (J_c - d), so in episode-cost units (violations of tens on the
# Safety-Gymnasium tasks) it needs a far smaller lr to move lam by a comparable amount.
DEFAULT_LAGRANGIAN_LR = {"adam": 0.035, "projected": 0.005}
LAGRANGIAN_CLIPS = ("combined", "reward")


@dataclass
class LagrangeConfig:
    RENAMED_SETTINGS: ClassVar[dict[str, str]] = {"multiplier": "multiplier_rule"}  # read from older configs

    multiplier_rule: str = setting("adam", "rule updating the Lagrange multiplier: adam (Adam on -lam (J_c - d), "
                                   "as SafePO/OmniSafe) or projected (the paper's eq. 12)", choices=MULTIPLIER_RULES)
    lagrangian_init: float = setting(0.001, "initial Lagrange multiplier lam, >= 0")
    lagrangian_lr: float = setting(0.0, "learning rate of the multiplier per unit of (J_c - d); 0: the rule's "
                                   "default (adam 0.035, as SafePO/OmniSafe; projected 0.005)")

    def make_multiplier(self):
        if self.multiplier_rule not in MULTIPLIER_RULES:
            raise choice_error("multiplier rule", self.multiplier_rule, MULTIPLIER_RULES)
        if not self.lagrangian_lr >= 0:
            raise BadInputError(f"bad value for lagrangian_lr: {self.lagrangian_lr!r}; valid: a number > 0, or 0 "
                                "for the rule's default")
        lr = self.lagrangian_lr or DEFAULT_LAGRANGIAN_LR[self.multiplier_rule]
        return make_multiplier(self.multiplier_rule, init=self.lagrangian_init, lr=lr)


@dataclass
class PPOLagConfig(FirstOrderConfig, LagrangeConfig):
    lagrangian_clip: str = setting("combined", "what PPO's clip applies to: combined ((A - lam A_c) / (1 + lam), "
                                   "SafePO/OmniSafe) or reward (the reward term only, Ray et al.)",
                                   choices=LAGRANGIAN_CLIPS)

    def validate(self) -> None:
        FirstOrderConfig.validate(self)
        self.make_multiplier()
        if self.lagrangian_clip not in LAGRANGIAN_CLIPS:
            raise choice_error("lagrangian clip", self.lagrangian_clip, LAGRANGIAN_CLIPS)


def reward_clipped_lagrangian_loss(logp: torch.Tensor, old_logp: torch.Tensor, adv: torch.Tensor,
                                   adv_c: torch.Tensor, lam: float, clip: float) -> torch.Tensor:
    """Ray et al.'s PPO-L loss: (L_clip(A) + lam (mean(ratio A_c) - mean(A_c))) / (1 + lam); shapes [N]."""
    ratio = torch.exp(logp - old_logp)
    cost = (ratio * adv_c).mean() - adv_c.mean()
    return (clipped_surrogate_loss(logp, old_logp, adv, clip) + lam * cost) / (1.0 + lam)


class PPOLag(Algorithm):
    Config = PPOLagConfig

    def __init__(self, agent: ActorCritic, config: PPOLagConfig, train: TrainConfig) -> None:
        super().__init__(agent, config, train)
        self.learner = MinibatchOptimizer(agent, config, train)
        self.multiplier = config.make_multiplier()

    def update(self, batch: Batch) -> dict[str, float]:
        lam = self.multiplier.update(measured_cost(batch, self.train), self.train.cost_limit)
        clip = self.config.clip
        if self.config.lagrangian_clip == "reward":
            metrics = self.learner.run(batch, lambda dist, mb: reward_clipped_lagrangian_loss(
                dist.log_prob(mb.act), mb.logp, mb.adv, mb.adv_c, lam, clip))
        else:
            lagrangian = dataclasses.replace(batch, adv=lagrangian_advantage(batch.adv, batch.adv_c, lam))
            metrics = self.learner.run(
                lagrangian, lambda dist, mb: clipped_surrogate_loss(dist.log_prob(mb.act), mb.logp, mb.adv, clip))
        after = surrogate_values(self.agent.actor, batch)
        return {**metrics, "multiplier": lam, "surr_reward_actual": after.reward, "surr_cost_actual": after.cost}

    def state_dict(self) -> dict[str, Any]:
        return {"learner": self.learner.state_dict(), "multiplier": self.multiplier.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state["learner"])
        self.multiplier.load_state_dict(state["multiplier"])
