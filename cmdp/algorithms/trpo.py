"""TRPO (Schulman et al. 2015): the natural-gradient step that fills the trust region, then a line search.

    maximise g.x  s.t.  1/2 x'Hx <= delta    =>    x = sqrt(2 delta / q) v,  v = H^-1 g (CG),  q = g'v

The line search backtracks (coef 0.8) until the measured mean KL is <= delta and the reward surrogate has
not got worse; when no trial passes, the old policy is kept. The cost is ignored (it is only logged).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from cmdp.algorithms.line_search import Acceptance
from cmdp.algorithms.second_order import SecondOrderAlgorithm, SecondOrderConfig
from cmdp.algorithms.subproblem import ProposedStep
from cmdp.surrogates import NaturalDirections, SurrogateData


@dataclass
class TRPOConfig(SecondOrderConfig):
    pass


def natural_gradient_step(data: SurrogateData, directions: NaturalDirections,
                          delta: float) -> np.ndarray | None:
    """sqrt(2 delta / q) H^-1 g, or None when q = g'H^-1 g is not positive and finite (no ascent)."""
    q = float(data.g @ directions.v)
    if not (math.isfinite(q) and q > 0):
        return None
    return math.sqrt(2.0 * delta / q) * directions.v


class TRPO(SecondOrderAlgorithm):
    # ClassVar[type], as on Algorithm: a subclass's config mixes in more settings dataclasses, whose fields come
    # first in its constructor, so it is no type[TRPOConfig] as a callable
    Config: ClassVar[type] = TRPOConfig
    needs_cost_direction = False
    max_constraints = None  # it ignores the costs: any number are logged

    def propose(self, data: SurrogateData, directions: NaturalDirections) -> ProposedStep:
        return trpo_proposal(data, directions, self.config.target_kl)


def trpo_proposal(data: SurrogateData, directions: NaturalDirections, delta: float) -> ProposedStep:
    """TRPO's step: the natural gradient scaled to the trust region, accepted when the KL stays within
    ``delta`` and the reward surrogate improves; shared with HATRPO's per-agent steps."""
    x = natural_gradient_step(data, directions, delta)
    if x is None:
        return ProposedStep(None, None, "zero-gradient")
    return ProposedStep(x, Acceptance(kl_max=delta, reward_gain=True), "unconstrained")
