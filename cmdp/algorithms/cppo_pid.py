"""CPPO-PID: PPO-Lagrangian whose multiplier is a PID controller on the cost (Stooke, Achiam and Abbeel 2020).

The plain Lagrangian multiplier is an integral controller of the constraint error e = J_c - d, which makes
it lag and overshoot (cost oscillations). The PID Lagrangian adds a proportional term (an EMA of e) and a
derivative term (the rise of an EMA of J_c over ``pid_d_delay`` epochs), damping the oscillation:

    lam = max(0, kp P + I + kd D)           (cmdp.solvers.multipliers.PIDMultiplier)

Each epoch: (1) lam from the measured episode cost (the run's cost form); (2) PPO on the mixed advantage:
with ``pid_sum_norm`` (default) (A - lam A_c) / (1 + lam), as OmniSafe's CPPO-PID; with ``pid_diff_norm``
(1 - lam) A - lam A_c with lam kept in [0, 1], as the paper's code; with neither A - lam A_c.
Several constraints: one PID multiplier per constraint (each on its own J_c_i - d_i) and the advantage
(A - sum_i lam_i A_c_i) / (1 + sum_i lam_i) (``pid_sum_norm``) or A - sum_i lam_i A_c_i (neither norm);
``pid_diff_norm`` keeps one lam in [0, 1] and is refused with more than one constraint. The log's ``multiplier``
is sum_i lam_i, ``multiplier_<key>`` each.

Defaults: kp 0.1, ki 0.01, kd 0.01, delay 10, EMA 0.95 for both, penalty_max 100, init 0.001 (OmniSafe).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch

from cmdp.algorithms.base import (
    Algorithm,
    constraint_columns,
    lagrangian_advantage,
    measured_costs,
    multiplier_list,
    ppo_clip_loss,
)
from cmdp.algorithms.first_order import FirstOrderConfig, MinibatchOptimizer
from cmdp.algorithms.ppo_lag import PIDGains
from cmdp.batch import Batch
from cmdp.config import TrainConfig, setting
from cmdp.errors import BadInputError
from cmdp.policies import ActorCritic
from cmdp.solvers.multipliers import MultiplierVector, PIDMultiplier
from cmdp.surrogates.objectives import surrogate_values


@dataclass
class CPPOPIDConfig(PIDGains, FirstOrderConfig):
    # The gains (pid_kp ... pid_delta_d_ema_alpha) are PIDGains', shared with --multiplier-rule pid of PPO-L and
    # TRPO-L; PIDGains comes first among the bases so that the fields keep their order (FirstOrderConfig's,
    # then the gains, then these).
    pid_sum_norm: bool = setting(True, "advantage (A - lam A_c) / (1 + lam); lam unbounded above")
    pid_diff_norm: bool = setting(False, "advantage (1 - lam) A - lam A_c with lam in [0, 1] (the paper's code)")
    penalty_max: float = setting(100.0, "cap on lam when neither norm is used")
    lagrangian_init: float = setting(0.001, "initial value of the integral term (so of lam)")

    def validate(self) -> None:
        FirstOrderConfig.validate(self)
        self.make_multiplier()

    def make_multiplier(self) -> PIDMultiplier:
        return self.pid_multiplier(self.lagrangian_init, what="CPPO-PID", sum_norm=self.pid_sum_norm,
                                   diff_norm=self.pid_diff_norm, penalty_max=self.penalty_max)


def pid_advantage(adv: torch.Tensor, adv_c: torch.Tensor, lam: float | Sequence[float], sum_norm: bool,
                  diff_norm: bool) -> torch.Tensor:
    """The advantage PPO maximises for multiplier ``lam`` (m multipliers when ``adv_c`` is [N, m]; see the
    module docstring)."""
    if adv_c.ndim == 2:
        if sum_norm:
            return lagrangian_advantage(adv, adv_c, lam)
        return adv - adv_c @ torch.as_tensor(multiplier_list(lam), dtype=adv.dtype)
    one = lam if isinstance(lam, float | int) else float(lam[0])
    if diff_norm:
        return (1.0 - one) * adv - one * adv_c
    if sum_norm:
        return lagrangian_advantage(adv, adv_c, one)
    return adv - one * adv_c


class CPPOPID(Algorithm):
    Config = CPPOPIDConfig
    max_constraints = None

    def __init__(self, agent: ActorCritic, config: CPPOPIDConfig, train: TrainConfig) -> None:
        super().__init__(agent, config, train)
        if config.pid_diff_norm and train.n_costs > 1:
            raise BadInputError(f"bad value for pid_diff_norm: True with {train.n_costs} constraints; valid: "
                                "--no-pid-diff-norm (it keeps one multiplier in [0, 1])")
        self.learner = MinibatchOptimizer(agent, config, train)
        self.multiplier = MultiplierVector(config.make_multiplier, train.n_costs)

    def update(self, batch: Batch) -> dict[str, float]:
        cfg = self.config
        lams = self.multiplier.update(measured_costs(batch, self.train), self.train.cost_limits())
        lam = lams[0] if len(lams) == 1 else lams
        mixed = dataclasses.replace(
            batch, adv=pid_advantage(batch.adv, batch.adv_c, lam, cfg.pid_sum_norm, cfg.pid_diff_norm))
        metrics = self.learner.run(mixed, ppo_clip_loss(cfg.clip))
        after = surrogate_values(self.agent.actor, batch)
        return {**metrics, "kl": after.kl, "surr_reward_actual": after.reward, "surr_cost_actual": after.cost,
                "multiplier": sum(lams), **constraint_columns(self.train, "multiplier", lams)}

    def state_dict(self) -> dict[str, Any]:
        return {"learner": self.learner.state_dict(), "multiplier": self.multiplier.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state["learner"])
        self.multiplier.load_state_dict(state["multiplier"])
