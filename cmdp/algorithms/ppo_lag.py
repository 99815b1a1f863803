"""PPO-Lagrangian: PPO on the Lagrangian max_pi min_{lam >= 0} J(pi) - lam (J_c(pi) - d).

Each epoch: (1) update the multiplier from the measured episode cost J_c against the limit d (Adam on
-lam (J_c - d), as SafePO/OmniSafe, the paper's eq. (12) projected gradient step, or Stooke et al.'s PID
Lagrangian with CPPO-PID's gains, by ``multiplier_rule``); (2) PPO on the advantage (A - lam A_c) / (1 + lam).
With ``multiplier_rule = "pid"`` and the default clip this is CPPO-PID with ``pid_sum_norm``, update for update.

Several constraints (``--cost-keys K1,K2,...``): one multiplier per constraint, each updated from its own J_c_i
against its own d_i, and PPO on (A - sum_i lam_i A_c_i) / (1 + sum_i lam_i). The log's ``multiplier`` is then
sum_i lam_i, with ``multiplier_<key>`` and ``cost_gap_<key>`` (J_c_i - d_i) per key.

The clip: on the combined advantage (``lagrangian_clip = "combined"``, as SafePO/OmniSafe), or on the reward
term only as Ray et al. (2019): (L_clip(A) + lam mean(ratio A_c)) / (1 + lam) (``"reward"``). Defaults and
why: docs/algorithms.md.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import torch

from cmdp.algorithms.base import (
    Algorithm,
    clipped_surrogate_loss,
    constraint_columns,
    lagrangian_advantage,
    measured_costs,
    multiplier_list,
    ppo_clip_loss,
)
from cmdp.algorithms.first_order import FirstOrderConfig, MinibatchOptimizer
from cmdp.batch import Batch
from cmdp.config import TrainConfig, field_default, setting
from cmdp.errors import BadInputError, choice_error
from cmdp.policies import ActorCritic
from cmdp.solvers.multipliers import Multiplier, MultiplierVector, PIDMultiplier, make_multiplier
from cmdp.surrogates.objectives import surrogate_values

MULTIPLIER_RULES = ("adam", "projected", "pid")
# Each rule's default step per unit of (J_c - d). Adam's step is ~lr whatever the violation's size (SafePO's and
# OmniSafe's 0.035); the projected step is lr * (J_c - d), so in episode-cost units (violations of tens on the
# Safety-Gymnasium tasks) it needs a far smaller lr to move lam by a comparable amount. The pid rule has no
# lagrangian_lr: its integral rate is ``pid_ki``.
DEFAULT_LAGRANGIAN_LR = {"adam": 0.035, "projected": 0.005}
LAGRANGIAN_CLIPS = ("combined", "reward")


@dataclass
class PIDGains:
    """The PID Lagrangian's gains (Stooke, Achiam and Abbeel 2020; ``cmdp.solvers.multipliers.PIDMultiplier``):
    lam = max(0, kp P + I + kd D), I <- max(0, I + ki e), P an EMA of e = J_c - d, D the rise of an EMA of J_c
    over ``pid_d_delay`` epochs. CPPO-PID's settings, and those of ``--multiplier-rule pid`` in PPO-L, TRPO-L
    and MAPPO-L (the same fields, so the same flags). Defaults: OmniSafe's CPPO-PID."""

    pid_kp: float = setting(0.1, "proportional gain kp (on an EMA of J_c - d)")
    pid_ki: float = setting(0.01, "integral gain ki (the plain Lagrangian's learning rate)")
    pid_kd: float = setting(0.01, "derivative gain kd (on the rise of an EMA of J_c)")
    pid_d_delay: int = setting(10, "epochs between the two cost EMAs the derivative compares")
    pid_delta_p_ema_alpha: float = setting(0.95, "EMA factor of the proportional term's error, in [0, 1)")
    pid_delta_d_ema_alpha: float = setting(0.95, "EMA factor of the derivative term's cost, in [0, 1)")

    def pid_multiplier(self, init: float, *, what: str, sum_norm: bool = True, diff_norm: bool = False,
                       penalty_max: float = 100.0) -> PIDMultiplier:
        """A PID multiplier with these gains, its integral term starting at ``init``; a bad gain is refused
        as ``bad <what> setting: ...`` naming the value and the valid range."""
        try:
            return PIDMultiplier(
                kp=self.pid_kp, ki=self.pid_ki, kd=self.pid_kd, d_delay=self.pid_d_delay,
                pid_delta_p_ema_alpha=self.pid_delta_p_ema_alpha,
                pid_delta_d_ema_alpha=self.pid_delta_d_ema_alpha, sum_norm=sum_norm,
                diff_norm=diff_norm, penalty_max=penalty_max, init=init)
        except ValueError as err:  # the multiplier names the bad value and the valid range
            raise BadInputError(f"bad {what} setting: {err}") from err


PID_GAIN_SETTINGS = tuple(f.name for f in dataclasses.fields(PIDGains))


@dataclass
class LagrangeConfig(PIDGains):
    RENAMED_SETTINGS: ClassVar[dict[str, str]] = {"multiplier": "multiplier_rule"}  # read from older configs

    multiplier_rule: str = setting("adam", "rule updating the Lagrange multiplier: adam (Adam on -lam (J_c - d), "
                                   "as SafePO/OmniSafe), projected (the paper's eq. 12) or pid (Stooke et al.'s "
                                   "PID Lagrangian, CPPO-PID's multiplier: gains --pid-kp, --pid-ki, ...)",
                                   choices=MULTIPLIER_RULES)
    lagrangian_init: float = setting(0.001, "initial Lagrange multiplier lam, >= 0 (pid: of its integral term)")
    lagrangian_lr: float = setting(0.0, "learning rate of the multiplier per unit of (J_c - d); 0: the rule's "
                                   "default (adam 0.035, as SafePO/OmniSafe; projected 0.005; pid takes "
                                   "--pid-ki instead)")

    def make_multiplier(self) -> Multiplier:
        """One multiplier of the chosen rule (the pid rule with the advantage's sum norm, (A - lam A_c) /
        (1 + lam), which is what PPO-L, TRPO-L and MAPPO-L use: lam unbounded above)."""
        if self.multiplier_rule not in MULTIPLIER_RULES:
            raise choice_error("multiplier rule", self.multiplier_rule, MULTIPLIER_RULES)
        if not self.lagrangian_lr >= 0:
            raise BadInputError(f"bad value for lagrangian_lr: {self.lagrangian_lr!r}; valid: a number > 0, or 0 "
                                "for the rule's default")
        if self.multiplier_rule == "pid":
            if self.lagrangian_lr != 0:  # it would be silently ignored
                raise BadInputError(f"bad value for lagrangian_lr: {self.lagrangian_lr!r} with --multiplier-rule "
                                    "pid; valid: 0 (the pid rule's integral rate is --pid-ki)")
            return self.pid_multiplier(self.lagrangian_init, what="PID multiplier")
        changed = [name for name in PID_GAIN_SETTINGS
                   if getattr(self, name) != field_default(PIDGains.__dataclass_fields__[name])]
        if changed:  # gains of a rule that is off would be silently ignored
            flags = ", ".join("--" + name.replace("_", "-") for name in changed)
            raise BadInputError(f"bad settings {flags}: they configure --multiplier-rule pid, and the rule is "
                                f"{self.multiplier_rule}; valid: add --multiplier-rule pid, or leave them out")
        lr = self.lagrangian_lr or DEFAULT_LAGRANGIAN_LR[self.multiplier_rule]
        return make_multiplier(self.multiplier_rule, init=self.lagrangian_init, lr=lr)


@dataclass
class PPOLagConfig(FirstOrderConfig, LagrangeConfig):
    lagrangian_clip: str = setting("combined", "what PPO's clip applies to: combined ((A - lam A_c) / (1 + lam), "
                                   "SafePO/OmniSafe) or reward (the reward term only, Ray et al.)",
                                   choices=LAGRANGIAN_CLIPS)

    def validate(self) -> None:
        FirstOrderConfig.validate(self)
        self.make_multiplier()
        if self.lagrangian_clip not in LAGRANGIAN_CLIPS:
            raise choice_error("lagrangian clip", self.lagrangian_clip, LAGRANGIAN_CLIPS)


def reward_clipped_lagrangian_loss(logp: torch.Tensor, old_logp: torch.Tensor, adv: torch.Tensor,
                                   adv_c: torch.Tensor, lam: float | Sequence[float], clip: float) -> torch.Tensor:
    """Ray et al.'s PPO-L loss: (L_clip(A) + lam (mean(ratio A_c) - mean(A_c))) / (1 + lam); shapes [N].

    With m constraints (``adv_c [N, m]``, ``lam`` m multipliers): (L_clip(A) + sum_i lam_i (mean(ratio A_c_i) -
    mean(A_c_i))) / (1 + sum_i lam_i)."""
    ratio = torch.exp(logp - old_logp)
    if adv_c.ndim == 1:
        total = float(lam) if isinstance(lam, float | int) else float(lam[0])
        cost = total * ((ratio * adv_c).mean() - adv_c.mean())
    else:
        lams = torch.as_tensor(multiplier_list(lam), dtype=adv_c.dtype)
        cost = ((ratio[:, None] * adv_c).mean(0) - adv_c.mean(0)) @ lams
        total = float(lams.sum())
    return (clipped_surrogate_loss(logp, old_logp, adv, clip) + cost) / (1.0 + total)


class PPOLag(Algorithm):
    Config = PPOLagConfig
    max_constraints = None

    def __init__(self, agent: ActorCritic, config: PPOLagConfig, train: TrainConfig) -> None:
        super().__init__(agent, config, train)
        self.learner = MinibatchOptimizer(agent, config, train)
        self.multiplier = MultiplierVector(config.make_multiplier, train.n_costs)

    def update(self, batch: Batch) -> dict[str, float]:
        costs, limits = measured_costs(batch, self.train), self.train.cost_limits()
        lams = self.multiplier.update(costs, limits)
        lam = lams[0] if len(lams) == 1 else lams
        clip = self.config.clip
        if self.config.lagrangian_clip == "reward":
            metrics = self.learner.run(batch, lambda dist, mb: reward_clipped_lagrangian_loss(
                dist.log_prob(mb.act), mb.logp, mb.adv, mb.adv_c, lam, clip))
        else:
            lagrangian = dataclasses.replace(batch, adv=lagrangian_advantage(batch.adv, batch.adv_c, lam))
            metrics = self.learner.run(lagrangian, ppo_clip_loss(clip))
        after = surrogate_values(self.agent.actor, batch)
        return {**metrics, "multiplier": sum(lams), "surr_reward_actual": after.reward,
                "surr_cost_actual": after.cost, **constraint_columns(self.train, "multiplier", lams),
                **constraint_columns(self.train, "cost_gap", [j - d for j, d in zip(costs, limits, strict=True)])}

    def state_dict(self) -> dict[str, Any]:
        return {"learner": self.learner.state_dict(), "multiplier": self.multiplier.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state["learner"])
        self.multiplier.load_state_dict(state["multiplier"])
