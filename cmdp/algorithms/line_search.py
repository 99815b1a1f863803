"""The backtracking line search every trust-region method ends its update with (TRPO, TRPO-L, CPO, PCPO and
the multi-agent HATRPO and MACPO), and the rule that decides when a trial passes.

    theta_j = theta_k + coef^j x,   j = 0 .. max_steps - 1

Each trial is measured on the batch (the reward and cost surrogates and the mean KL from the batch's old
policy, :func:`cmdp.surrogates.surrogate_values`); the first that :class:`Acceptance` passes is kept, and
when none does the parameters are restored to theta_k exactly.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from cmdp.batch import Batch
from cmdp.policies import ActorCritic
from cmdp.surrogates import NOT_MEASURED, SurrogateValues, get_flat, set_flat, surrogate_values, trainable


@dataclass(frozen=True)
class Acceptance:
    """When a line-search trial passes: mean KL <= ``kl_max``; the cost surrogate rose by at most
    ``cost_rise_max`` (None: not checked; with m constraints a tuple, one bound per cost surrogate, every one
    checked); the reward surrogate did not get worse (if ``reward_gain``)."""

    kl_max: float
    cost_rise_max: float | tuple[float, ...] | None = None
    reward_gain: bool = True

    @classmethod
    def for_constraints(cls, c: float | Sequence[float] | np.ndarray, kl_max: float) -> Acceptance:
        """The constrained methods' rule (CPO, PCPO, MACPO) for the per-step constraint values ``c`` (a float,
        or one per constraint): each cost surrogate may rise by at most max(-c_i, 0), the reward must not get
        worse when the current policy is feasible (every c_i <= 0), and the mean KL stays <= ``kl_max``."""
        if np.ndim(c) == 0:
            gap = float(c)  # type: ignore[arg-type]
            return cls(kl_max=kl_max, cost_rise_max=max(-gap, 0.0), reward_gain=gap <= 0)
        gaps = np.asarray(c, dtype=float)
        return cls(kl_max=kl_max, cost_rise_max=tuple(max(-ci, 0.0) for ci in gaps),
                   reward_gain=bool(np.all(gaps <= 0)))

    def rejects(self, values: SurrogateValues) -> str:
        """Why ``values`` fail (empty when they pass)."""
        if not values.is_finite():
            return "non-finite surrogate"
        if values.kl > self.kl_max:
            return "kl"
        if isinstance(self.cost_rise_max, tuple):
            over = [i for i, (v, top) in enumerate(zip(values.costs, self.cost_rise_max, strict=True)) if v > top]
            if over:
                return f"cost {over[0]}"
        elif self.cost_rise_max is not None and values.cost > self.cost_rise_max:
            return "cost"
        if self.reward_gain and values.reward < 0:
            return "reward"
        return ""


@dataclass(frozen=True)
class LineSearchResult:
    """``steps`` backtracking steps were taken (``max_steps`` when every trial failed); ``fraction`` of the
    full step is applied (0 when reverted); ``full_step`` / ``applied`` are the surrogates measured at the
    full step and at the parameters left; ``reject`` why the last rejected trial failed; ``time`` seconds."""

    accepted: bool
    steps: int
    fraction: float
    full_step: SurrogateValues
    applied: SurrogateValues
    reject: str
    time: float


def line_search(agent: ActorCritic, batch: Batch, x: np.ndarray, acceptance: Acceptance, coef: float,
                max_steps: int, adv: torch.Tensor | None = None) -> LineSearchResult:
    """Try theta_k + coef^j x for j = 0 .. max_steps - 1 (``x`` [n_actor_params], the flat step); keep the
    first that ``acceptance`` passes, else restore theta_k. ``adv`` [N] is the reward advantage the surrogate
    uses (default ``batch.adv``)."""
    start = time.perf_counter()
    params = trainable(agent.actor)
    theta = get_flat(params)
    step = torch.as_tensor(x, dtype=theta.dtype)
    full, reject = NOT_MEASURED, ""
    for j in range(max_steps):
        fraction = coef ** j
        set_flat(params, theta + fraction * step)
        values = surrogate_values(agent.actor, batch, adv)
        if j == 0:
            full = values
        why = acceptance.rejects(values)
        if not why:
            return LineSearchResult(accepted=True, steps=j, fraction=fraction, full_step=full, applied=values,
                                    reject=reject, time=time.perf_counter() - start)
        reject = why
    set_flat(params, theta)
    unmoved = SurrogateValues(0.0, 0.0, 0.0, (0.0,) * batch.n_costs)
    return LineSearchResult(accepted=False, steps=max_steps, fraction=0.0, full_step=full, applied=unmoved,
                            reject=reject, time=time.perf_counter() - start)
