"""CUP: Constrained Update Projection (Yang et al., NeurIPS 2022).

Two stages per epoch, both minibatch Adam passes of :class:`~cmdp.algorithms.first_order.MinibatchOptimizer`:

1. **Policy improvement.** PPO's clipped surrogate on the reward advantage, early-stopped once the batch KL
   from pi_k exceeds ``target_kl``; its result is pi_{k+1/2}.
2. **Projection.** Pull pi_{k+1/2} back toward the cost constraint by minimising (the paper's practical loss)

       mean(nu * coef * ratio(s, a) A_c(s, a) + KL(pi_theta || pi_{k+1/2})[s]),
       coef = (1 - gamma lam_c) / (1 - gamma)

   with ratio = pi_theta / pi_k (the collecting policy: the samples are pi_k's) and nu >= 0 the cost
   multiplier, updated before the stages by a projected gradient step on the measured J_c - d, kept in
   [0, nu_max] (the authors' code: init 0, lr 0.01, max 2). When nu = 0 the loss is KL alone, minimal at
   pi_{k+1/2}: stage 2 then leaves the policy where stage 1 put it.

Stage 2 has its own KL budget (``cup_target_kl``, measured from pi_{k+1/2}) and pass count
(``cup_update_iters``), logged as ``cup_stage2_iters``, and trains the actor only. The anchors' defect this
fixes (stage 2 getting one pass) and every other departure: docs/algorithms.md section 6.

**Several constraints** (``--cost-keys``, m of them). The projection step's derivation (a first-order
expansion of each cost constraint J_c_i(pi) <= d_i around pi_k, dualised with nu_i >= 0, plus the KL proximity
to pi_{k+1/2}) gives one penalty term per constraint:

    mean(coef * ratio(s, a) sum_i nu_i A_c_i(s, a) + KL(pi_theta || pi_{k+1/2})[s]),

with each nu_i <- clip(nu_i + nu_lr (J_c_i - d_i), 0, nu_max) from its own cost and limit (a constraint whose
nu_i is 0 does not pull). ``multiplier`` logs sum_i nu_i, ``multiplier_<key>`` each nu_i.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import torch
from torch.distributions import Distribution, kl_divergence

from cmdp.algorithms.base import Algorithm, constraint_columns, ppo_clip_loss
from cmdp.algorithms.first_order import FirstOrderConfig, MinibatchOptimizer
from cmdp.algorithms.focops import NU_UNITS, check_nu_settings, nu_multipliers, nu_violation, standardized
from cmdp.batch import Batch
from cmdp.config import TrainConfig, check_positive, setting
from cmdp.errors import BadInputError
from cmdp.policies import ActorCritic
from cmdp.surrogates.objectives import surrogate_values


@dataclass
class CUPConfig(FirstOrderConfig):
    nu_init: float = setting(0.0, "initial cost multiplier nu, in [0, nu_max]")
    nu_lr: float = setting(0.01, "step of nu per unit of (J_c - d), in the units of the run's cost form")
    nu_max: float = setting(2.0, "upper bound of nu: it is kept in [0, nu_max]")
    cup_update_iters: int = setting(40, "most passes of the projection stage (stage 2)")
    cup_target_kl: float = setting(0.02, "stage 2 stops once KL(pi_{k+1/2} || pi) on the batch exceeds this")
    standardize_cost_adv: bool = setting(False, "divide A_c by its std for stage 2, as the authors' code")
    nu_units: str = setting("episode", "units of the violation nu steps on: episode (J_c - d in the run's cost form) "
                            "or discounted ((J_c - d) / T / (1 - gamma), the scale nu_lr 0.01 was tuned on)",
                            choices=NU_UNITS)

    def validate(self) -> None:
        FirstOrderConfig.validate(self)
        check_positive(self, "nu_lr", "nu_max", "cup_update_iters", "cup_target_kl")
        check_nu_settings(self)


def projection_coef(gamma: float, lam_c: float) -> float:
    """CUP's (1 - gamma lam_c) / (1 - gamma); needs gamma < 1."""
    if not 0.0 < gamma < 1.0:
        raise BadInputError(f"bad value for gamma: {gamma!r}; valid: a number in (0, 1) for CUP, whose "
                            "projection weight is (1 - gamma lam_c) / (1 - gamma)")
    return (1.0 - gamma * lam_c) / (1.0 - gamma)


def cup_projection_loss(dist: Distribution, mid_dist: Distribution, act: torch.Tensor, old_logp: torch.Tensor,
                        adv_c: torch.Tensor, weight: float) -> torch.Tensor:
    """mean(weight * ratio A_c + KL(pi_theta || pi_{k+1/2})[s]).

    ``dist`` pi_theta (differentiable) and ``mid_dist`` pi_{k+1/2} on the samples' states; ``old_logp`` [N]
    log pi_k(a|s) of the collecting policy; ``adv_c`` [N]; ``weight`` = nu * coef.
    """
    ratio = torch.exp(dist.log_prob(act) - old_logp)
    return (weight * ratio * adv_c + kl_divergence(dist, mid_dist)).mean()


class CUP(Algorithm):
    Config = CUPConfig
    max_constraints = None

    def __init__(self, agent: ActorCritic, config: CUPConfig, train: TrainConfig) -> None:
        super().__init__(agent, config, train)
        self.coef = projection_coef(train.gamma, train.lam_c)
        self.improve = MinibatchOptimizer(agent, config, train)
        # The projection's own engine: its pass count and KL budget, the actor only (critic lr 0: the critics
        # were fitted in stage 1), no entropy bonus (not part of the projection).
        # KL is also checked every 10 minibatches: on large batches one pass can overshoot the budget.
        stage2 = dataclasses.replace(config, update_iters=config.cup_update_iters,
                                     target_kl=config.cup_target_kl, critic_lr=0.0, entropy_coef=0.0,
                                     kl_check_every=10)
        self.project = MinibatchOptimizer(agent, stage2, train)
        self.nu = nu_multipliers(config, train.n_costs)

    def update(self, batch: Batch) -> dict[str, float]:
        cfg, actor = self.config, self.agent.actor
        nus = self.nu.update(*nu_violation(batch, self.train, cfg.nu_units))
        stage1 = self.improve.run(batch, ppo_clip_loss(cfg.clip))
        mid = surrogate_values(actor, batch)

        with torch.no_grad():
            mid_params = actor.dist_params(batch.obs)
        adv_c = standardized(batch.adv_c) if cfg.standardize_cost_adv else batch.adv_c
        # old_params -> pi_{k+1/2}: the KL term and the stage's early stop measure from it; logp stays pi_k's.
        if adv_c.ndim == 1:
            weight = nus[0] * self.coef
        else:  # m constraints: one combined cost advantage sum_i nu_i A_c_i, weighted by coef
            adv_c, weight = adv_c @ torch.as_tensor(nus, dtype=adv_c.dtype), self.coef
        projection = dataclasses.replace(batch, old_params=mid_params, adv_c=adv_c)

        def loss(dist: Distribution, mb: Batch) -> torch.Tensor:
            mid_dist = actor.distribution_from_params(mb.old_params)
            return cup_projection_loss(dist, mid_dist, mb.act, mb.logp, mb.adv_c, weight)

        stage2 = self.project.run(projection, loss)
        after = surrogate_values(actor, batch)
        return {**stage1, "kl": after.kl, "surr_reward_actual": after.reward, "surr_cost_actual": after.cost,
                "multiplier": sum(nus), **constraint_columns(self.train, "multiplier", nus),
                "cup_stage1_iters": stage1["update_passes"],
                "cup_stage2_iters": stage2["update_passes"], "cup_stage2_kl": stage2["kl"],
                "cup_stage2_cost_change": after.cost - mid.cost}

    def state_dict(self) -> dict[str, Any]:
        return {"improve": self.improve.state_dict(), "project": self.project.state_dict(),
                "multiplier": self.nu.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.improve.load_state_dict(state["improve"])
        self.project.load_state_dict(state["project"])
        self.nu.load_state_dict(state["multiplier"])
