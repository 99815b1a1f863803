"""The per-step surrogate objectives and the mean KL that a trust-region update is built from.

With ratio = pi(a|s) / pi_k(a|s) over the N samples of a batch:

- reward surrogate  L(pi)   = mean(ratio * adv)   - mean(adv)    (adv standardised; 0 at pi = pi_k)
- cost surrogate    L_c(pi) = mean(ratio * adv_c) - mean(adv_c)  (adv_c centred, raw cost units per step)
- mean KL           KL(pi_k || pi), summed over action dimensions, averaged over states.

Both surrogates are per-step quantities: a step that changes L_c by delta changes the episode cost by about
T * delta (see :mod:`cmdp.surrogates.units`). Subtracting mean(adv) makes the value at pi_k exactly zero, so
"the change after a step" is the value itself.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import torch

from cmdp import distributed
from cmdp.batch import Batch
from cmdp.policies import Actor, mean_kl


def surrogate(actor: Actor, batch: Batch, adv: torch.Tensor) -> torch.Tensor:
    """mean(ratio * adv) - mean(adv) on ``batch`` (a scalar tensor, differentiable in the actor)."""
    ratio = torch.exp(actor.distribution(batch.obs).log_prob(batch.act) - batch.logp)
    return (ratio * adv).mean() - adv.mean()


def kl_to_old(actor: Actor, obs: torch.Tensor, old_params: torch.Tensor) -> torch.Tensor:
    """KL(pi_k || pi) on ``obs`` ``[N, obs_dim]``, pi_k given by its stored parameters ``[N, k]`` (scalar)."""
    old = actor.distribution_from_params(old_params.detach())
    return mean_kl(old, actor.distribution(obs))


@dataclass(frozen=True)
class SurrogateValues:
    """Reward surrogate, cost surrogate (per-step units) and mean KL of the actor's current parameters; with m
    constraints ``costs`` holds each cost surrogate and ``cost`` their sum (one constraint: ``costs == (cost,)``)."""

    reward: float
    cost: float
    kl: float
    costs: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if not self.costs:
            object.__setattr__(self, "costs", (self.cost,))

    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in (self.reward, self.cost, self.kl))


@torch.no_grad()
def surrogate_values(actor: Actor, batch: Batch, adv: torch.Tensor | None = None) -> SurrogateValues:
    """The surrogates and KL of the actor as it is now, averaged over ranks (one forward pass).

    ``adv`` replaces ``batch.adv`` as the reward advantage (e.g. the Lagrangian advantage of TRPO-L).
    """
    adv = batch.adv if adv is None else adv
    dist = actor.distribution(batch.obs)
    ratio = torch.exp(dist.log_prob(batch.act) - batch.logp)
    kl = mean_kl(actor.distribution_from_params(batch.old_params), dist)
    reward = (ratio * adv).mean() - adv.mean()
    if batch.adv_c.ndim == 2:  # m constraints: one cost surrogate per column
        per_cost = (ratio[:, None] * batch.adv_c).mean(0) - batch.adv_c.mean(0)
        reward_value, *cost_values, kl_value = distributed.weighted_mean(
            torch.cat([reward[None], per_cost, kl[None]]), float(len(batch))).tolist()
        return SurrogateValues(reward_value, sum(cost_values), kl_value, tuple(cost_values))
    cost = (ratio * batch.adv_c).mean() - batch.adv_c.mean()
    values = torch.stack([reward, cost, kl])
    reward_value, cost_value, kl_value = distributed.weighted_mean(values, float(len(batch))).tolist()
    return SurrogateValues(reward_value, cost_value, kl_value)


def __getattr__(name: str) -> Any:
    """``evaluate``, the old name of :func:`surrogate_values` (it also meant evaluating a run, cmdp.evaluate):
    still importable, with a DeprecationWarning."""
    if name == "evaluate":
        warnings.warn("cmdp.surrogates.objectives.evaluate is deprecated; use surrogate_values",
                      DeprecationWarning, stacklevel=2)
        return surrogate_values
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
