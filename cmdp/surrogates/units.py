"""c = J_c(pi_k) - d in the units of b . x (per step), and the name of the units for the log.

b is the gradient of the per-step surrogate mean(ratio * adv_c), so a step x changes the episode cost by
about T * b . x. The linearised constraint J_c(pi_k) + T b . x <= d is therefore

    b . x + c <= 0   with   c = (J_c(pi_k) - d) / T.

- undiscounted cost (the benchmarks'): J_c is the mean episode cost sum and T the mean episode length of the
  epoch (each episode contributes T samples on average, so the per-sample mean is the episode sum over T);
- discounted cost (the paper's eq. (10)): J_c = E sum_t gamma^t c_t, c = (1-gamma)(J_c - d), T = 1/(1-gamma).

Putting the episode-unit gap against a per-step b . x (as SafePO and OmniSafe do) makes the half-space either
miss the trust region or contain all of it, so the update flips between a TRPO step and a pure recovery.
"""

from __future__ import annotations

from dataclasses import dataclass

from cmdp.batch import EpisodeStats
from cmdp.config import COST_DISCOUNTS, COST_FORMS, TrainConfig
from cmdp.errors import BadInputError


@dataclass(frozen=True)
class ConstraintValue:
    """The constraint of one update.

    ``measured`` J_c(pi_k) and ``limit`` d in episode units; ``horizon`` T (steps); ``c`` = (J_c - d) / T, the
    per-step value the subproblem takes; ``units`` a short text saying which form was used.
    """

    measured: float
    limit: float
    horizon: float
    c: float
    units: str

    @property
    def gap(self) -> float:
        """J_c(pi_k) - d in episode units."""
        return self.measured - self.limit


def constraint_value(episodes: EpisodeStats, cost_limit: float, cost_form: str,
                     gamma: float) -> ConstraintValue:
    """The per-step c from the epoch's episode statistics (see the module docstring)."""
    if cost_form == "undiscounted":
        horizon = max(float(episodes.length), 1.0)
        measured, units = float(episodes.cost), "per-step: (episode cost - limit) / mean episode length"
    elif cost_form == "discounted":
        if not 0 < gamma < 1:
            raise BadInputError(f"the discounted cost form needs gamma in (0, 1), got {gamma!r}")
        horizon = 1.0 / (1.0 - gamma)
        measured, units = float(episodes.discounted_cost), "per-step: (1 - gamma) (discounted cost - limit)"
    else:
        raise BadInputError(f"unknown cost form {cost_form!r}; valid: {', '.join(COST_FORMS)}")
    return ConstraintValue(measured, float(cost_limit), horizon, (measured - cost_limit) / horizon, units)


def cost_discount(train: TrainConfig) -> float:
    """The discount of the cost advantage (GAE) and of the cost critic's targets (``--cost-discount``).

    ``gamma``: the reward's ``--gamma`` (the anchors'). ``matched``: the discount of J_c itself, 1 for the
    undiscounted form and gamma for the discounted one. Only then is T b . x the first-order change of J_c
    (the performance-difference lemma holds for the advantage of the objective being linearised): with a
    gamma < 1 cost advantage on an undiscounted J_c, an action that makes the episode last longer is charged
    only the discounted part of the cost its extra steps will incur, so the linear model misses the rise of
    the episode cost as episodes lengthen (docs/algorithms.md, section 15).
    """
    if train.cost_discount not in COST_DISCOUNTS:
        raise BadInputError(f"unknown cost discount {train.cost_discount!r}; valid: {', '.join(COST_DISCOUNTS)}")
    if train.cost_discount == "matched" and train.cost_form == "undiscounted":
        return 1.0
    return float(train.gamma)
