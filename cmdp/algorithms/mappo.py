"""MAPPO (Yu et al. 2022): per-agent PPO with centralised critics on the global state, agents updating at
once (M = 1). Unconstrained: the cost is only logged."""

from __future__ import annotations

from dataclasses import dataclass

from cmdp.multi_agent.ppo_family import MultiAgentPPO, MultiAgentPPOConfig, SharingConfig


@dataclass
class MAPPOConfig(MultiAgentPPOConfig, SharingConfig):
    pass


class MAPPO(MultiAgentPPO):
    Config = MAPPOConfig
