"""What every algorithm provides, and the small pieces most of them share."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, ClassVar

import torch
from torch.distributions import Distribution

from cmdp.batch import Batch
from cmdp.policies import ActorCritic
from cmdp.policies.diag_gaussian import clipped_surrogate_head
from cmdp.surrogates.units import ConstraintValue, constraint_value

if TYPE_CHECKING:  # annotations only: cmdp.config never needs the algorithms, nor they it, to import
    from cmdp.config import TrainConfig


class Algorithm:
    """An update rule. Subclasses set ``Config`` (a dataclass of their hyperparameters) and implement
    ``update``; the trainer owns sampling, logging and checkpoints.

    ``update(batch)`` changes ``self.agent`` in place and returns the epoch's metrics (floats, fixed keys).
    ``state_dict``/``load_state_dict`` cover everything beyond the agent's parameters that a resumed run
    needs (optimisers, multipliers, schedules). They must hold only tensors, plain containers, numbers and
    strings: checkpoints are loaded with ``torch.load(..., weights_only=True)``.

    ``max_constraints`` is None for an algorithm whose update takes m constraints (one ``--cost-keys`` key
    each); a run with more keys than it takes is refused before it starts.

    ``uses_solver`` is True for an algorithm whose update solves a convex subproblem with a pluggable backend
    (``--solver``, ``--verify-solver``, ``--solver-fallback``); the others refuse those settings.
    """

    Config: ClassVar[type]
    uses_solver: ClassVar[bool] = False
    # How many constraints (``--cost-keys``) the update handles: 1, or None for any number m.
    max_constraints: ClassVar[int | None] = 1
    multi_agent: ClassVar[bool] = False  # trains on PettingZoo tasks (cmdp/multi_agent/)

    def __init__(self, agent: ActorCritic, config: Any, train: TrainConfig) -> None:
        self.agent, self.config, self.train = agent, config, train

    def update(self, batch: Batch) -> Mapping[str, float | str]:
        """One update on ``batch``; returns its log columns (numbers, and status words such as the
        second-order step's case). A Mapping, so that an override may return the narrower dict[str, float]."""
        raise NotImplementedError

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass


def measured_cost(batch: Batch, train: TrainConfig) -> float:
    """J_c(pi_k) in the run's chosen form: undiscounted episode cost, or sum_t gamma^t c_t."""
    episodes = batch.episodes
    return episodes.cost if train.cost_form == "undiscounted" else episodes.discounted_cost


def constraint_values(batch: Batch, train: TrainConfig) -> list[ConstraintValue]:
    """The per-step c of each of the m constraints (``cmdp.surrogates.constraint_value`` per cost key, each
    against its own limit)."""
    episodes = batch.episodes
    out = []
    for i, limit in enumerate(train.cost_limits()):
        one = dataclasses.replace(episodes, cost=episodes.costs[i], discounted_cost=episodes.discounted_costs[i],
                                  costs=(episodes.costs[i],), discounted_costs=(episodes.discounted_costs[i],))
        out.append(constraint_value(one, limit, train.cost_form, train.gamma))
    return out


def measured_costs(batch: Batch, train: TrainConfig) -> tuple[float, ...]:
    """J_c_i(pi_k) of each of the m constraints, in the run's chosen form (``measured_cost`` per key)."""
    episodes = batch.episodes
    return episodes.costs if train.cost_form == "undiscounted" else episodes.discounted_costs


def multiplier_list(lam: float | Sequence[float]) -> list[float]:
    """The multipliers ``lam`` as a list (one number is one multiplier)."""
    return [float(lam)] if isinstance(lam, float | int) else [float(v) for v in lam]


def lagrangian_advantage(adv: torch.Tensor, adv_c: torch.Tensor, lam: float | Sequence[float]) -> torch.Tensor:
    """(A - lam A_c) / (1 + lam): the Lagrangian's advantage, rescaled so its size does not grow with lam.

    With m constraints (``adv_c [N, m]``, ``lam`` m multipliers): (A - sum_i lam_i A_c_i) / (1 + sum_i lam_i).
    """
    if adv_c.ndim == 1:
        lam = lam if isinstance(lam, float | int) else float(lam[0])
        return (adv - lam * adv_c) / (1.0 + lam)
    lams = torch.as_tensor(multiplier_list(lam), dtype=adv.dtype)
    return (adv - adv_c @ lams) / (1.0 + float(lams.sum()))


def constraint_columns(train: TrainConfig, name: str, values: Sequence[float]) -> dict[str, float]:
    """Per-constraint log columns ``<name>_<key>`` (none for the default single key ``cost``)."""
    keys = train.cost_key_list()
    if keys == ("cost",):
        return {}
    return {f"{name}_{key}": float(v) for key, v in zip(keys, values, strict=True)}


def clipped_surrogate_loss(logp: torch.Tensor, old_logp: torch.Tensor, adv: torch.Tensor,
                           clip: float) -> torch.Tensor:
    """PPO's clipped objective, as a loss to minimise: -mean(min(r A, clip(r, 1-e, 1+e) A))."""
    ratio = torch.exp(logp - old_logp)
    return -torch.min(ratio * adv, ratio.clamp(1.0 - clip, 1.0 + clip) * adv).mean()


class PPOClipLoss:
    """The actor loss ``loss(dist, mb)`` of PPO's clipped objective with clip range ``clip``, for
    ``MinibatchOptimizer.run``: :func:`clipped_surrogate_loss` of the minibatch's actions ``mb.act``, collecting
    log-probabilities ``mb.logp`` [B] and advantages ``mb.adv`` [B] under the new distribution ``dist``.

    It also declares the flat engine's fast path (``cmdp/algorithms/flat_engine.py``):
    ``gaussian_head_gradient`` is the same loss of a diagonal Gaussian head with its gradient derived by hand.
    An actor loss without that method (FOCOPS, CUP's projection, P3O, a plain function) goes through autograd.
    """

    def __init__(self, clip: float) -> None:
        self.clip = float(clip)

    def __call__(self, dist: Distribution, mb: Batch) -> torch.Tensor:
        return clipped_surrogate_loss(dist.log_prob(mb.act), mb.logp, mb.adv, self.clip)

    def gaussian_head_gradient(self, mean: torch.Tensor, log_std: torch.Tensor, mb: Batch, entropy_coef: float = 0.0,
                               out_mean: torch.Tensor | None = None, out_log_std: torch.Tensor | None = None
                               ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(loss ``[]``, d loss / d mean ``[B, k]``, d loss / d log_std ``[k]``) of this loss, minus
        ``entropy_coef`` times the mean entropy, for ``DiagGaussian(mean, log_std)`` (no autograd; the gradients
        written into ``out_mean`` / ``out_log_std`` where given):
        :func:`cmdp.policies.diag_gaussian.clipped_surrogate_head`."""
        return clipped_surrogate_head(mean, log_std, mb.act, mb.logp, mb.adv, self.clip, entropy_coef,
                                      out_mean, out_log_std)


def ppo_clip_loss(clip: float) -> PPOClipLoss:
    """PPO's clipped actor loss with clip range ``clip`` (a :class:`PPOClipLoss`: callable as ``loss(dist, mb)``,
    with the flat engine's hand-derived Gaussian head)."""
    return PPOClipLoss(clip)
