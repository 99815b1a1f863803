"""HAPPO (Kuba et al. 2022): agents update one after another in a fresh random order each iteration; agent
i_k's clipped surrogate is weighted by M_k, the product of the already-updated agents' new/old ratios
(cmdp/multi_agent/sequential.py). Critics on the global state. Unconstrained."""

from __future__ import annotations

from dataclasses import dataclass

from cmdp.multi_agent.ppo_family import MultiAgentPPO, MultiAgentPPOConfig


@dataclass
class HAPPOConfig(MultiAgentPPOConfig):
    pass


class HAPPO(MultiAgentPPO):
    Config = HAPPOConfig
    sequential = True
