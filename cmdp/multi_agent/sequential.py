"""The heterogeneous-agent sequence of HAPPO / HATRPO / MAPPO-L / MACPO (Kuba et al. 2022).

Each iteration the agents update one after another in a random order i_1, ..., i_n. Agent i_k's surrogate is
weighted per sample by

    M_k = prod_{j < k} pi_new^{i_j}(a^{i_j} | o^{i_j}) / pi_old^{i_j}(a^{i_j} | o^{i_j})

(M_1 = 1), the ratio of the agents already updated, evaluated on the stored actions; each ratio is a joint
ratio over the agent's action dimensions (its log-probabilities summed over dimensions). Because M telescopes,
sum_k [mean(M_k rho_k A) - mean(M_k A)] = mean(prod_k rho_k A) - mean(A): the agents' surrogate changes add
up to the importance-sampled change of the joint policy (what MACPO's sequential budget uses).
"""

from __future__ import annotations

import torch

from cmdp.batch import Batch
from cmdp.policies import Actor


def agent_order(agents: list[str], generator: torch.Generator, shuffle: bool = True) -> list[str]:
    """The update order: a fresh random permutation of ``agents`` (``shuffle``) or their fixed order."""
    if not shuffle:
        return list(agents)
    return [agents[i] for i in torch.randperm(len(agents), generator=generator).tolist()]


@torch.no_grad()
def agent_ratio(actor: Actor, batch: Batch) -> torch.Tensor:
    """pi_new(a|o) / pi_old(a|o) ``[N]`` of one agent on its stored actions (joint over action dims)."""
    return torch.exp(actor.distribution(batch.obs).log_prob(batch.act) - batch.logp)


class SequentialWeights:
    """M over the batch ``[N]``: ``weight`` is the current M (1 at the start of an iteration), ``advance``
    multiplies in the ratio of the agent just updated."""

    def __init__(self, n: int) -> None:
        self.weight = torch.ones(n)

    def advance(self, actor: Actor, batch: Batch) -> torch.Tensor:
        self.weight = self.weight * agent_ratio(actor, batch)
        return self.weight
