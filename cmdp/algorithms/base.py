"""What every algorithm provides, and the small pieces most of them share."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

import torch

from cmdp.batch import Batch
from cmdp.policies import ActorCritic

if TYPE_CHECKING:  # annotations only: cmdp.config never needs the algorithms, nor they it, to import
    from cmdp.config import TrainConfig


class Algorithm:
    """An update rule. Subclasses set ``Config`` (a dataclass of their hyperparameters) and implement
    ``update``; the trainer owns sampling, logging and checkpoints.

    ``update(batch)`` changes ``self.agent`` in place and returns the epoch's metrics (floats, fixed keys).
    ``state_dict``/``load_state_dict`` cover everything beyond the agent's parameters that a resumed run
    needs (optimisers, multipliers, schedules). They must hold only tensors, plain containers, numbers and
    strings: checkpoints are loaded with ``torch.load(..., weights_only=True)``.

    ``uses_solver`` is True for an algorithm whose update solves a convex subproblem with a pluggable backend
    (``--solver``, ``--verify-solver``, ``--solver-fallback``); the others refuse those settings.
    """

    Config: ClassVar[type]
    uses_solver: ClassVar[bool] = False
    multi_agent: ClassVar[bool] = False  # trains on PettingZoo tasks (cmdp/multi_agent/)

    def __init__(self, agent: ActorCritic, config: Any, train: TrainConfig) -> None:
        self.agent, self.config, self.train = agent, config, train

    def update(self, batch: Batch) -> dict[str, float]:
        raise NotImplementedError

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass


def measured_cost(batch: Batch, train: TrainConfig) -> float:
    """J_c(pi_k) in the run's chosen form: undiscounted episode cost, or sum_t gamma^t c_t."""
    episodes = batch.episodes
    return episodes.cost if train.cost_form == "undiscounted" else episodes.discounted_cost


def lagrangian_advantage(adv: torch.Tensor, adv_c: torch.Tensor, lam: float) -> torch.Tensor:
    """(A - lam A_c) / (1 + lam): the Lagrangian's advantage, rescaled so its size does not grow with lam."""
    return (adv - lam * adv_c) / (1.0 + lam)


def clipped_surrogate_loss(logp: torch.Tensor, old_logp: torch.Tensor, adv: torch.Tensor,
                           clip: float) -> torch.Tensor:
    """PPO's clipped objective, as a loss to minimise: -mean(min(r A, clip(r, 1-e, 1+e) A))."""
    ratio = torch.exp(logp - old_logp)
    return -torch.min(ratio * adv, ratio.clamp(1.0 - clip, 1.0 + clip) * adv).mean()
