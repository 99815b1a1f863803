"""PPO (Schulman et al. 2017) with the clipped surrogate: the unconstrained baseline. It ignores the cost."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from cmdp.algorithms.base import Algorithm, ppo_clip_loss
from cmdp.algorithms.first_order import FirstOrderConfig, MinibatchOptimizer
from cmdp.batch import Batch
from cmdp.config import TrainConfig
from cmdp.policies import ActorCritic
from cmdp.surrogates.objectives import surrogate_values


@dataclass
class PPOConfig(FirstOrderConfig):
    pass


class PPO(Algorithm):
    max_constraints = None  # it ignores the costs: any number are logged
    Config = PPOConfig

    def __init__(self, agent: ActorCritic, config: PPOConfig, train: TrainConfig) -> None:
        super().__init__(agent, config, train)
        self.learner = MinibatchOptimizer(agent, config, train)

    def update(self, batch: Batch) -> dict[str, float]:
        metrics = self.learner.run(batch, ppo_clip_loss(self.config.clip))
        after = surrogate_values(self.agent.actor, batch)
        return {**metrics, "surr_reward_actual": after.reward, "surr_cost_actual": after.cost}

    def state_dict(self) -> dict[str, Any]:
        return {"learner": self.learner.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state["learner"])
