"""The batch one epoch of rollouts hands to an algorithm's update."""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class EpisodeStats:
    """Means over the episodes that finished in the epoch (see ``Collector`` for the fallback when none did).

    ``cost`` is the undiscounted episode cost (the benchmarks' J_c); ``discounted_cost`` is sum_t gamma^t c_t.
    """

    ret: float
    cost: float
    length: float
    discounted_cost: float
    count: int
    costs: tuple[float, ...] = ()  # per cost key (m entries; ``cost`` is their sum)
    discounted_costs: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if not self.costs:
            self.costs = (self.cost,)
        if not self.discounted_costs:
            self.discounted_costs = (self.discounted_cost,)


@dataclass
class Batch:
    """One epoch of experience, flattened over time and environments (N samples).

    obs [N, obs_dim] normalised float32; act [N, act_dim] float32 or [N] int64; logp [N] log pi_k(a|s);
    old_params [N, k] the collecting policy's distribution parameters (``Actor.distribution_from_params``);
    adv [N] reward advantages, standardised; adv_c [N] cost advantages, centred (not scaled, so b keeps its
    units); ret / ret_c [N] critic targets; episodes: statistics of finished episodes. With m > 1 cost keys
    (constraints) adv_c and ret_c are [N, m], one column per key (``cost_columns``).
    """

    obs: torch.Tensor
    act: torch.Tensor
    logp: torch.Tensor
    old_params: torch.Tensor
    adv: torch.Tensor
    adv_c: torch.Tensor
    ret: torch.Tensor
    ret_c: torch.Tensor
    episodes: EpisodeStats

    @property
    def n_costs(self) -> int:
        """m, the number of cost streams (constraints)."""
        return 1 if self.adv_c.ndim == 1 else int(self.adv_c.shape[1])

    def cost_columns(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(adv_c, ret_c) as ``[N, m]`` whatever m is."""
        return self.adv_c.reshape(len(self), -1), self.ret_c.reshape(len(self), -1)

    def __len__(self) -> int:
        return int(self.obs.shape[0])

    def minibatch(self, idx: torch.Tensor) -> Batch:
        """The rows ``idx`` of every per-sample field (episode statistics are shared)."""
        return Batch(self.obs[idx], self.act[idx], self.logp[idx], self.old_params[idx], self.adv[idx],
                     self.adv_c[idx], self.ret[idx], self.ret_c[idx], self.episodes)
