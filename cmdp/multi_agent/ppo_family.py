"""The first-order multi-agent methods: IPPO, MAPPO, HAPPO and MAPPO-L differ only in the critic input, the
update order and the advantage each agent maximises.

- IPPO: critics on each agent's own observation; agents update simultaneously (M = 1).
- MAPPO: critics on the global state; simultaneous (SafePO builds HAPPO's factor and then discards it).
- HAPPO: critics on the state; a fresh random order every iteration, agent i_k's surrogate weighted by M_k
  (:mod:`cmdp.multi_agent.sequential`).
- MAPPO-L: HAPPO's sequence with agent i's Lagrangian advantage (A - lam_i A_c) / (1 + lam_i) (SafePO's
  MAPPO-L is this HAPPO-L; see docs/multi_agent.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import torch

from cmdp.batch import Batch
from cmdp.config import TrainConfig, check_positive, setting
from cmdp.errors import BadInputError
from cmdp.multi_agent.actor_ppo import ActorPPO
from cmdp.multi_agent.algorithm import MultiAgentAlgorithm, per_agent
from cmdp.multi_agent.policy import MultiAgentPolicy
from cmdp.multi_agent.sampler import MultiAgentBatch
from cmdp.multi_agent.sequential import SequentialWeights, agent_order


@dataclass
class MultiAgentPPOConfig:
    """Settings of the multi-agent PPO family (SafePO's Safe MaMuJoCo values where it has them)."""

    actor_lr: float = setting(5e-4, "Adam learning rate of each agent's actor")
    critic_lr: float = setting(5e-4, "Adam learning rate of each agent's critics")
    update_iters: int = setting(5, "passes over the batch per agent and update (fewer when the KL stop fires)")
    num_minibatches: int = setting(1, "minibatches per pass (1: the whole batch, as SafePO)")
    clip: float = setting(0.2, "PPO clip range epsilon of each agent's ratio")
    target_kl: float = setting(0.0, "stop an agent's passes once its mean KL exceeds this (0: never, as SafePO)")
    max_grad_norm: float = setting(10.0, "gradient-norm clip of each actor")
    entropy_coef: float = setting(0.01, "weight of the entropy bonus in each actor's loss")
    critic_iters: int = setting(5, "critic passes over the batch per epoch")
    critic_minibatch: int = setting(1000, "samples per critic minibatch")

    def validate(self) -> None:
        check_positive(self, "actor_lr", "critic_lr", "update_iters", "num_minibatches", "clip", "max_grad_norm",
                       "critic_iters", "critic_minibatch")
        for name in ("target_kl", "entropy_coef"):
            if not getattr(self, name) >= 0:
                raise BadInputError(f"bad value for {name}: {getattr(self, name)!r}; valid: a number >= 0")


@dataclass
class SharingConfig:
    share_actors: bool = setting(False, "one actor for every agent (parameter sharing; needs equal spaces)")


def concat_batches(batches: list[Batch]) -> Batch:
    """The agents' batches stacked into one (for a shared actor)."""
    first = batches[0]
    fields = ("obs", "act", "logp", "old_params", "adv", "adv_c", "ret", "ret_c")
    return Batch(**{f: torch.cat([getattr(b, f) for b in batches]) for f in fields}, episodes=first.episodes)


class MultiAgentPPO(MultiAgentAlgorithm):
    """Per-agent clipped-surrogate updates, simultaneous or sequential (see the module docstring)."""

    # ClassVar[type], as on Algorithm: a subclass's config mixes in more settings dataclasses, whose fields come
    # first in its constructor, so it is no type[MultiAgentPPOConfig] as a callable
    Config: ClassVar[type] = MultiAgentPPOConfig

    def __init__(self, policy: MultiAgentPolicy, config: Any, train: TrainConfig) -> None:
        super().__init__(policy, config, train)
        self.learners = {agents[0]: ActorPPO(actor, config.actor_lr, self.generator)
                         for agents, actor in policy.distinct_actors()}

    def advantage(self, agent: str, data: Batch) -> torch.Tensor:
        """The advantage agent ``agent`` maximises (the reward advantage; MAPPO-L's Lagrangian one)."""
        return data.adv

    def update_actors(self, batch: MultiAgentBatch) -> dict[str, Any]:
        cfg, policy = self.config, self.policy
        if policy.shared_actor:  # one actor, trained on every agent's samples at once
            data = concat_batches([batch.agents[a] for a in policy.agents])
            adv = torch.cat([self.advantage(a, batch.agents[a]) for a in policy.agents])
            m = self.learners[policy.agents[0]].run(data, adv, torch.ones(len(data)), cfg)
            return {**m, **per_agent(dict.fromkeys(policy.agents, m), ("kl",))}
        weights = SequentialWeights(len(batch))
        results = {}
        for a in agent_order(policy.agents, self.generator, shuffle=self.sequential):
            data = batch.agents[a]
            results[a] = self.learners[a].run(data, self.advantage(a, data), weights.weight, cfg)
            if self.sequential:
                results[a]["m_mean"] = float(weights.weight.mean())
                weights.advance(policy[a].actor, data)
        return {"kl": max(r["kl"] for r in results.values()),
                "update_passes": sum(r["update_passes"] for r in results.values()) / len(results),
                "loss_pi": sum(r["loss_pi"] for r in results.values()) / len(results),
                **per_agent(results, ("kl", "m_mean"))}

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "actors": {a: lr.optimizer.state_dict() for a, lr in self.learners.items()}}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        for a, learner in self.learners.items():
            learner.optimizer.load_state_dict(state["actors"][a])
