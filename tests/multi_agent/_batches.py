"""Shared by the multi-agent tests: a real batch collected on the tabular team task by a fresh policy."""

from __future__ import annotations

import torch

from cmdp.multi_agent.envs import make_parallel_envs
from cmdp.multi_agent.policy import make_multi_agent_policy
from cmdp.multi_agent.sampler import MultiAgentCollector
from cmdp.multi_agent.trainer import make_normalizers


def real_batch(task: str = "SafeTwoAgentTabular-v0", steps: int = 100, num_envs: int = 4, seed: int = 0,
               hidden: tuple[int, ...] = (8,), **env_kwargs):
    """(policy, batch, env) after one collection of ``steps`` x ``num_envs`` samples per agent."""
    torch.manual_seed(seed)
    envs = make_parallel_envs(task, num_envs, **env_kwargs)
    policy = make_multi_agent_policy(envs[0], hidden, "tanh", 0.0, "state")
    collector = MultiAgentCollector(envs, policy, make_normalizers(envs[0], policy.agents, False), 1.0, 0.95, 0.95,
                                    seed=seed)
    return policy, collector.collect(steps), envs[0]
