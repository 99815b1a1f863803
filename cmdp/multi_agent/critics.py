"""Fitting each agent's reward and cost critics by minibatch Adam on squared errors, on the critic input
(the agent's observation for IPPO, the global state otherwise)."""

from __future__ import annotations

from typing import Any

import torch

from cmdp.multi_agent.policy import MultiAgentPolicy
from cmdp.multi_agent.sampler import MultiAgentBatch


class AgentCritics:
    """One Adam optimiser per agent over its two critics."""

    def __init__(self, policy: MultiAgentPolicy, lr: float, iters: int, minibatch: int,
                 generator: torch.Generator) -> None:
        self.policy, self.iters, self.minibatch, self.generator = policy, iters, minibatch, generator
        self.optimizers = {a: torch.optim.Adam(list(policy[a].reward_critic.parameters())
                                               + list(policy[a].cost_critic.parameters()), lr=lr)
                           for a in policy.agents}

    def fit(self, batch: MultiAgentBatch) -> dict[str, float]:
        """``iters`` passes per agent; returns the mean losses of the last pass, averaged over agents."""
        totals = torch.zeros(2)
        for a in self.policy.agents:
            member, data, x = self.policy[a], batch.agents[a], batch.critic_obs[a]
            n = len(data)
            chunks = max(1, n // self.minibatch)
            for _ in range(self.iters):
                last = torch.zeros(2)
                for idx in torch.randperm(n, generator=self.generator).tensor_split(chunks):
                    loss_v = (member.reward_critic(x[idx]) - data.ret[idx]).pow(2).mean()
                    loss_vc = (member.cost_critic(x[idx]) - data.ret_c[idx]).pow(2).mean()
                    self.optimizers[a].zero_grad(set_to_none=True)
                    (loss_v + loss_vc).backward()
                    self.optimizers[a].step()
                    last += torch.stack([loss_v.detach(), loss_vc.detach()]) * len(idx)
            totals += last / n
        loss_v, loss_vc = (totals / len(self.policy.agents)).tolist()
        return {"loss_v": loss_v, "loss_vc": loss_vc}

    def state_dict(self) -> dict[str, Any]:
        return {a: opt.state_dict() for a, opt in self.optimizers.items()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for a, opt in self.optimizers.items():
            opt.load_state_dict(state[a])
