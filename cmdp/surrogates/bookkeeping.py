"""Predicted against actual: what the linear and quadratic models said a step would do, and what it did.

For a step x: the reward surrogate should change by g.x, the cost surrogate by b.x, and the mean KL should be
1/2 x'Hx. These go to progress.csv beside the measured values, at the full step and after the line search,
so the analysis tools can study how good the approximations are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cmdp.surrogates.builder import SurrogateData
from cmdp.surrogates.objectives import SurrogateValues

NAN = math.nan


@dataclass(frozen=True)
class StepPrediction:
    """The models' predictions for a step: ``reward`` g.x, ``cost`` b.x (per step), ``kl`` 1/2 x'Hx with the
    damped H the solver used, ``kl_fisher`` 1/2 x'Fx with the undamped Fisher (the Taylor prediction). With m
    constraints ``costs`` holds b_i.x per constraint and ``cost`` their sum."""

    reward: float
    cost: float
    kl: float
    kl_fisher: float
    costs: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if not self.costs:
            object.__setattr__(self, "costs", (self.cost,))


def predict(data: SurrogateData, x: np.ndarray) -> StepPrediction:
    """The predictions for step ``x`` ``[n]`` (one Fisher-vector product)."""
    Hx = data.fvp.numpy(x)
    kl = 0.5 * float(x @ Hx)
    kl_fisher = kl - 0.5 * data.fvp.damping * float(x @ x)
    if data.b.ndim == 2:
        costs = tuple(float(v) for v in data.b @ x)
        return StepPrediction(float(data.g @ x), sum(costs), kl, kl_fisher, costs)
    return StepPrediction(float(data.g @ x), float(data.b @ x), kl, kl_fisher)


NO_PREDICTION = StepPrediction(NAN, NAN, NAN, NAN)
NOT_MEASURED = SurrogateValues(NAN, NAN, NAN)


@dataclass(frozen=True)
class UpdateRecord:
    """Everything one update logs about its step (the fixed bookkeeping columns of progress.csv).

    ``full_step`` are the surrogates measured at the full step, ``applied`` at the parameters the update
    left (zeros when the line search reverted). ``case`` is the solver's case name; ``skip_reason`` is
    empty unless no step was applied because the solver failed.
    """

    prediction: StepPrediction
    full_step: SurrogateValues
    applied: SurrogateValues
    ls_steps: int
    ls_accepted: bool
    ls_fraction: float
    ls_reject: str
    case: str
    solve_time: float
    solver_backend: str
    solver_disagreement: float
    skip_reason: str
    multiplier: float

    def metrics(self) -> dict[str, float | str]:
        """The columns: ``surr_reward_pred`` g.x, ``surr_reward_full`` / ``surr_reward_actual`` the measured
        reward-surrogate change at the full step / after the line search (likewise ``surr_cost_*`` with b.x),
        ``kl_pred`` 1/2 x'Hx (damped H), ``kl_pred_fisher`` 1/2 x'Fx, ``kl_full`` / ``kl`` the measured mean
        KL, ``ls_steps`` backtracking steps, ``ls_accepted`` 1/0, ``ls_fraction`` of the step applied,
        ``ls_reject`` why the last rejected trial failed, ``case`` (the solver's), ``solve_time`` (s),
        ``solver_backend``, ``solver_disagreement`` (NaN without verification), ``skip_reason``,
        ``multiplier``. NaN where a value does not exist (no step was proposed)."""
        p = self.prediction
        return {
            "surr_reward_pred": p.reward, "surr_reward_actual": self.applied.reward,
            "surr_reward_full": self.full_step.reward,
            "surr_cost_pred": p.cost, "surr_cost_actual": self.applied.cost,
            "surr_cost_full": self.full_step.cost,
            "kl_pred": p.kl, "kl_pred_fisher": p.kl_fisher, "kl": self.applied.kl,
            "kl_full": self.full_step.kl,
            "ls_steps": float(self.ls_steps), "ls_accepted": float(self.ls_accepted),
            "ls_fraction": self.ls_fraction, "ls_reject": self.ls_reject,
            "case": self.case, "solve_time": self.solve_time, "solver_backend": self.solver_backend,
            "solver_disagreement": self.solver_disagreement, "skip_reason": self.skip_reason,
            "multiplier": self.multiplier,
        }


def constraint_metrics(data: SurrogateData, keys: tuple[str, ...] = ()) -> dict[str, float | str]:
    """c and its units: ``c`` (per step, as the solver saw it), ``cost_gap`` J_c - d (episode units),
    ``cost_horizon`` T, ``c_units`` the text naming the form.

    With m constraints (named ``keys``): ``c`` is the largest c_i (the most violated), ``cost_gap`` the sum of
    the gaps (as ``ep_cost`` is the sum of the costs), and ``c_<key>`` / ``cost_gap_<key>`` each one."""
    k = data.constraint
    if data.m == 1:
        return {"c": k.c, "cost_gap": k.gap, "cost_horizon": k.horizon, "c_units": k.units}
    keys = keys or tuple(str(i) for i in range(data.m))
    out: dict[str, float | str] = {"c": max(v.c for v in data.constraints),
                                   "cost_gap": sum(v.gap for v in data.constraints), "cost_horizon": k.horizon,
                                   "c_units": k.units}
    for key, v in zip(keys, data.constraints, strict=True):
        out[f"c_{key}"], out[f"cost_gap_{key}"] = v.c, v.gap
    return out
