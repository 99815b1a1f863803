"""P3O: Penalized Proximal Policy Optimization (Zhang et al., IJCAI 2022; SafePO paper eq. (9)-(10)).

P3O replaces the constrained update by one unconstrained minimisation with an exact (ReLU) penalty:

    L(theta) = L_clip^R(theta) + kappa * max(0, L_clip^C(theta) + (1 - gamma)(J_c(pi_k) - d)),
    L_clip^R = -mean(min(ratio A, clip(ratio, 1-e, 1+e) A))           (PPO's pessimistic reward surrogate)
    L_clip^C =  mean(max(ratio A_c, clip(ratio, 1-e, 1+e) A_c))       (the pessimistic, i.e. larger, cost)

For kappa above the optimal Lagrange multiplier the penalised problem has the constrained optimum (the
paper's exact-penalty result), so there is no multiplier to learn. Minibatch Adam passes with the batch-KL
early stop (:class:`~cmdp.algorithms.first_order.MinibatchOptimizer`); kappa 20 and clip 0.2 as usual.

**Units.** ``(1 - gamma)(J_c - d)`` turns the episode-unit constraint gap into the per-step units of
mean(ratio A_c): a step changing the per-step surrogate by x changes the discounted cost by x / (1 - gamma).
We use :func:`cmdp.surrogates.units.constraint_value`: with ``cost_form = "discounted"`` it is exactly the
paper's (1 - gamma)(J_c - d); with the benchmarks' undiscounted episode cost it is (J_c - d) / T with T the
mean episode length, the same conversion for that form. A_c is the batch's centred, *unstandardised* cost
advantage: standardising it would break the units the gap term is added in.

**Several constraints** (``--cost-keys``): one exact penalty per constraint, each with its own gap c_i,

    L(theta) = L_clip^R(theta) + kappa * sum_i max(0, L_clip^C_i(theta) + c_i),

so the penalised problem has the constrained optimum once kappa exceeds every optimal multiplier (the exact
penalty result holds for each ReLU term). ``multiplier`` logs kappa times the summed shares of
minibatch steps whose ReLU was active, ``multiplier_<key>`` per constraint, and ``constraint_c_<key>`` each c_i.

Where SafePO's and OmniSafe's P3O differ from the paper (we follow the paper): docs/algorithms.md section 8.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch.distributions import Distribution

from cmdp.algorithms.base import Algorithm, clipped_surrogate_loss, constraint_columns, constraint_values
from cmdp.algorithms.first_order import FirstOrderConfig, MinibatchOptimizer
from cmdp.batch import Batch
from cmdp.config import TrainConfig, check_positive, setting
from cmdp.policies import ActorCritic
from cmdp.surrogates.objectives import surrogate_values


@dataclass
class P3OConfig(FirstOrderConfig):
    kappa: float = setting(20.0, "penalty factor kappa; the penalty is exact once kappa exceeds the optimal multiplier")
    clip_cost: bool = setting(True, "the paper's clipped cost surrogate; off: OmniSafe's unclipped mean(ratio A_c)")

    def validate(self) -> None:
        FirstOrderConfig.validate(self)
        check_positive(self, "kappa")


def clipped_cost_surrogate(logp: torch.Tensor, old_logp: torch.Tensor, adv_c: torch.Tensor,
                           clip: float | None) -> torch.Tensor:
    """mean(max(ratio A_c, clip(ratio, 1-e, 1+e) A_c)) - mean(A_c): the pessimistic (upper) estimate of the
    per-step cost change; ``clip=None`` gives the plain mean(ratio A_c) - mean(A_c). Shapes [N] -> scalar.

    Subtracting mean(A_c) changes nothing in expectation (E[A_c] = 0 under pi_k, and the batch's A_c is
    centred) but makes the term exactly 0 at pi = pi_k on every minibatch, so whether the ReLU is active
    depends on the gap and the policy's change, not on the noise of a minibatch's mean advantage (that noise
    would switch the penalty on at random and, through the ReLU, bias the update toward lower cost).
    """
    ratio = torch.exp(logp - old_logp)
    if clip is None:
        return (ratio * adv_c).mean() - adv_c.mean()
    return torch.max(ratio * adv_c, ratio.clamp(1.0 - clip, 1.0 + clip) * adv_c).mean() - adv_c.mean()


def p3o_loss(logp: torch.Tensor, old_logp: torch.Tensor, adv: torch.Tensor, adv_c: torch.Tensor, c: float,
             kappa: float, clip: float, clip_cost: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
    """(loss, penalty active) with loss = L_clip^R + kappa relu(L_clip^C + c); ``c`` the per-step gap."""
    cost = clipped_cost_surrogate(logp, old_logp, adv_c, clip if clip_cost else None) + c
    return clipped_surrogate_loss(logp, old_logp, adv, clip) + kappa * torch.relu(cost), (cost > 0).detach()


class P3O(Algorithm):
    Config = P3OConfig
    max_constraints = None

    def __init__(self, agent: ActorCritic, config: P3OConfig, train: TrainConfig) -> None:
        super().__init__(agent, config, train)
        self.learner = MinibatchOptimizer(agent, config, train)

    def update(self, batch: Batch) -> dict[str, float]:
        cfg, train = self.config, self.train
        gaps = constraint_values(batch, train)
        gap = gaps[0]
        active = []

        def loss(dist: Distribution, mb: Batch) -> torch.Tensor:
            logp = dist.log_prob(mb.act)
            if mb.adv_c.ndim == 1:
                value, on = p3o_loss(logp, mb.logp, mb.adv, mb.adv_c, gap.c, cfg.kappa, cfg.clip, cfg.clip_cost)
                active.append(on.reshape(1))
                return value
            value, ons = clipped_surrogate_loss(logp, mb.logp, mb.adv, cfg.clip), []
            for i, g in enumerate(gaps):  # one exact penalty per constraint
                cost = clipped_cost_surrogate(logp, mb.logp, mb.adv_c[:, i], cfg.clip if cfg.clip_cost else None)
                value = value + cfg.kappa * torch.relu(cost + g.c)
                ons.append((cost + g.c > 0).detach())
            active.append(torch.stack(ons))
            return value

        metrics = self.learner.run(batch, loss)
        after = surrogate_values(self.agent.actor, batch)
        shares = torch.stack(active).float().mean(0).tolist() if active else [0.0] * len(gaps)
        # The penalty's effective multiplier: kappa on the minibatch steps where the ReLU was active.
        return {**metrics, "kl": after.kl, "surr_reward_actual": after.reward, "surr_cost_actual": after.cost,
                "multiplier": cfg.kappa * sum(shares),
                "constraint_c": max(g.c for g in gaps),
                **constraint_columns(train, "multiplier", [cfg.kappa * s for s in shares]),
                **constraint_columns(train, "constraint_c", [g.c for g in gaps])}

    def state_dict(self) -> dict[str, Any]:
        return {"learner": self.learner.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state["learner"])
