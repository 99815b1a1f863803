"""IPPO: independent PPO per agent, each agent's critics on its own observation, all agents updating at once.

With Safe MaMuJoCo's default ``obs_mode="global"`` an agent's own observation already holds the state (see
docs/multi_agent_tasks.md), so IPPO and MAPPO differ there only in the critic's input layout.
"""

from __future__ import annotations

from dataclasses import dataclass

from cmdp.multi_agent.ppo_family import MultiAgentPPO, MultiAgentPPOConfig, SharingConfig


@dataclass
class IPPOConfig(MultiAgentPPOConfig, SharingConfig):
    pass


class IPPO(MultiAgentPPO):
    Config = IPPOConfig
    critic_input = "obs"
