"""FOCOPS: First Order Constrained Optimization in Policy Space (Zhang, Vuong and Ross, NeurIPS 2020).

FOCOPS solves the constrained update in the space of all policies, where it has a closed form for the
Lagrangian advantage A - nu A_c and a temperature lambda:

    pi*(a|s) = pi_k(a|s) exp((A(s,a) - nu A_c(s,a)) / lambda) / Z(s),

then projects pi* back onto the network by minimising KL(pi_theta || pi*)[s] over the visited states. Up to
terms constant in theta, that is the per-sample loss the paper minimises

    l(s, a) = (KL(pi_theta || pi_k)[s] - ratio(s, a) (A(s, a) - nu A_c(s, a)) / lambda) * 1{KL[s] <= eta}

with ratio = pi_theta(a|s) / pi_k(a|s) and the indicator evaluated without gradient: a state whose policy has
already moved more than eta stops pulling (the per-state trust region). Each epoch:

1. nu <- clip(nu + nu_lr (J_c - d), 0, nu_max): a projected gradient step of the dual on the measured episode
   cost J_c against the limit d (the paper's dual update; the authors' code: init 0, lr 0.01, max 2), in the
   units ``nu_units`` picks (:func:`nu_violation`);
2. minibatch Adam passes on mean(l) (:class:`~cmdp.algorithms.first_order.MinibatchOptimizer`), stopping
   early once the batch's mean KL exceeds ``target_kl`` (delta = 0.02, as the authors).

**Several constraints** (``--cost-keys``, m of them). The paper's derivation extends term by term: the
nonparametric problem max_pi E_{pi}[A] s.t. E_{pi}[A_c_i] + (J_c_i - d_i) <= 0 (i = 1..m), KL(pi || pi_k) <= delta
has the Lagrangian E_pi[A - sum_i nu_i A_c_i] - lambda KL(pi || pi_k) + const, whose maximiser is

    pi*(a|s) = pi_k(a|s) exp((A(s,a) - sum_i nu_i A_c_i(s,a)) / lambda) / Z(s),

so the projection loss is l above with the advantage A - sum_i nu_i A_c_i, and the dual has one coordinate
per constraint: nu_i <- clip(nu_i + nu_lr (J_c_i - d_i), 0, nu_max), each from its own cost and limit (with
``standardize_cost_adv`` each A_c_i is divided by its own std). ``multiplier`` logs sum_i nu_i,
``multiplier_<key>`` each nu_i.

Where this follows the paper, where the authors' code, and why: docs/algorithms.md section 5.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import torch
from torch.distributions import Distribution, kl_divergence

from cmdp.algorithms.base import Algorithm, constraint_columns, constraint_values, measured_costs
from cmdp.algorithms.first_order import FirstOrderConfig, MinibatchOptimizer
from cmdp.batch import Batch
from cmdp.config import TrainConfig, check_positive, setting
from cmdp.errors import BadInputError, choice_error
from cmdp.policies import ActorCritic
from cmdp.solvers.multipliers import CappedMultiplier, MultiplierVector
from cmdp.surrogates.objectives import surrogate_values

NU_UNITS = ("episode", "discounted")


def check_nu_units(units: str) -> None:
    if units not in NU_UNITS:
        raise choice_error("nu units", units, NU_UNITS)


def check_nu_settings(config: Any) -> None:
    """The nu settings FOCOPS and CUP share: ``nu_units`` one of NU_UNITS, ``nu_init`` in [0, ``nu_max``]."""
    check_nu_units(config.nu_units)
    if not 0.0 <= config.nu_init <= config.nu_max:
        raise BadInputError(f"bad value for nu_init: {config.nu_init!r}; valid: a number in [0, nu_max = "
                            f"{config.nu_max!r}]")


def nu_multipliers(config: Any, m: int) -> MultiplierVector:
    """One CappedMultiplier per constraint (m of them) from ``nu_init``, ``nu_lr`` and ``nu_max``: the nu_i of
    FOCOPS and CUP."""
    return MultiplierVector(lambda: CappedMultiplier(config.nu_init, config.nu_lr, config.nu_max), m)


def nu_violation(batch: Batch, train: TrainConfig, units: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(measured, limits), one entry per constraint, for the nu step. ``"episode"``: (J_c_i, d_i) in the run's
    cost form. ``"discounted"``: (c_i / (1 - gamma), 0) with c_i = (J_c_i - d_i) / T the per-step violation
    (cmdp.surrogates.units), i.e. the violation of a discounted cost sum at the epoch's cost rate; the same as
    "episode" when the cost form is discounted, and T (1 - gamma) times smaller for undiscounted episodes of T
    steps (1000-step episodes at gamma 0.99: 10x), which is the scale the authors' nu_lr = 0.01 and nu_max = 2
    were chosen for."""
    if units == "episode":
        return tuple(measured_costs(batch, train)), tuple(train.cost_limits())
    if not 0 < train.gamma < 1:
        raise BadInputError(f"bad value for gamma: {train.gamma!r}; valid with nu_units 'discounted': (0, 1)")
    values = constraint_values(batch, train)
    return tuple(v.c / (1.0 - train.gamma) for v in values), (0.0,) * len(values)


@dataclass
class FOCOPSConfig(FirstOrderConfig):
    focops_lambda: float = setting(1.5, "temperature lambda of the nonparametric optimum (the paper's lambda)")
    focops_eta: float = setting(0.02, "per-state KL bound eta of the indicator 1{KL(pi || pi_k)[s] <= eta}")
    nu_init: float = setting(0.0, "initial cost multiplier nu, in [0, nu_max]")
    nu_lr: float = setting(0.01, "step of nu per unit of (J_c - d), in the units of the run's cost form")
    nu_max: float = setting(2.0, "upper bound of nu: it is kept in [0, nu_max]")
    standardize_cost_adv: bool = setting(False, "divide A_c by its std, as the authors' code (docs/algorithms.md 5)")
    nu_units: str = setting("episode", "units of the violation nu steps on: episode (J_c - d in the run's cost form) "
                            "or discounted ((J_c - d) / T / (1 - gamma), the scale nu_lr 0.01 was tuned on)",
                            choices=NU_UNITS)

    def validate(self) -> None:
        FirstOrderConfig.validate(self)
        check_positive(self, "focops_lambda", "focops_eta", "nu_lr", "nu_max")
        check_nu_settings(self)


def focops_loss(dist: Distribution, old_dist: Distribution, act: torch.Tensor, old_logp: torch.Tensor,
                adv: torch.Tensor, lam: float, eta: float) -> torch.Tensor:
    """mean over samples of (KL(pi || pi_k)[s] - ratio adv / lam) * 1{KL(pi || pi_k)[s] <= eta}.

    ``dist`` is pi_theta on the samples' states (differentiable), ``old_dist`` pi_k on the same states,
    ``act`` the actions, ``old_logp`` [N] log pi_k(a|s), ``adv`` [N] the Lagrangian advantage A - nu A_c.
    """
    kl = kl_divergence(dist, old_dist)  # [N] KL(pi_theta || pi_k) per state, summed over action dims
    ratio = torch.exp(dist.log_prob(act) - old_logp)
    inside = (kl.detach() <= eta).to(kl.dtype)
    return ((kl - ratio * adv / lam) * inside).mean()


def standardized(x: torch.Tensor) -> torch.Tensor:
    """x / std(x) (``[N, m]``: each column by its own std); a batch whose x is constant (e.g. no cost at all)
    stays all zeros, never NaN."""
    if x.ndim == 2:
        return x / x.std(dim=0).clamp_min(1e-8) if x.shape[0] > 1 else torch.zeros_like(x)
    return x / x.std().clamp_min(1e-8) if x.numel() > 1 else torch.zeros_like(x)


class FOCOPS(Algorithm):
    Config = FOCOPSConfig
    max_constraints = None

    def __init__(self, agent: ActorCritic, config: FOCOPSConfig, train: TrainConfig) -> None:
        super().__init__(agent, config, train)
        self.learner = MinibatchOptimizer(agent, config, train)
        self.nu = nu_multipliers(config, train.n_costs)

    def update(self, batch: Batch) -> dict[str, float]:
        cfg, actor = self.config, self.agent.actor
        nus = self.nu.update(*nu_violation(batch, self.train, cfg.nu_units))
        adv_c = standardized(batch.adv_c) if cfg.standardize_cost_adv else batch.adv_c
        if adv_c.ndim == 1:
            lagrangian = dataclasses.replace(batch, adv=batch.adv - nus[0] * adv_c)
        else:
            lagrangian = dataclasses.replace(batch, adv=batch.adv - adv_c @ torch.as_tensor(nus, dtype=adv_c.dtype))

        def loss(dist: Distribution, mb: Batch) -> torch.Tensor:
            old = actor.distribution_from_params(mb.old_params)
            return focops_loss(dist, old, mb.act, mb.logp, mb.adv, cfg.focops_lambda, cfg.focops_eta)

        metrics = self.learner.run(lagrangian, loss)
        after = surrogate_values(actor, batch)
        with torch.no_grad():  # share of states still inside the indicator's trust region after the update
            old = actor.distribution_from_params(batch.old_params)
            per_state = kl_divergence(actor.distribution(batch.obs), old)
            inside = float((per_state <= cfg.focops_eta).float().mean())
        return {**metrics, "kl": after.kl, "surr_reward_actual": after.reward, "surr_cost_actual": after.cost,
                "multiplier": sum(nus), "focops_inside": inside, **constraint_columns(self.train, "multiplier", nus)}

    def state_dict(self) -> dict[str, Any]:
        return {"learner": self.learner.state_dict(), "multiplier": self.nu.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state["learner"])
        self.nu.load_state_dict(state["multiplier"])
