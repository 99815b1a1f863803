"""Minibatch Adam on one actor's clipped surrogate, each sample weighted by the sequence factor M (1 for the
simultaneous methods IPPO and MAPPO):

    L(theta) = -mean( M * min(rho A, clip(rho, 1 - eps, 1 + eps) A) ) - entropy_coef * mean(entropy)

rho = pi_theta(a|o) / pi_old(a|o) is the agent's joint ratio (log-probabilities summed over its action
dimensions; SafePO's MAPPO keeps per-dimension ratios, not copied). After each pass the exact mean KL to the
collecting policy is measured on the whole batch and the passes stop once it exceeds ``target_kl`` (0: never).
"""

from __future__ import annotations

from typing import Any

import torch

from cmdp.batch import Batch
from cmdp.policies import Actor, mean_kl


def weighted_clipped_loss(logp: torch.Tensor, old_logp: torch.Tensor, adv: torch.Tensor, weight: torch.Tensor,
                          clip: float) -> torch.Tensor:
    """-mean(M min(rho A, clip(rho) A)) over ``[N]`` tensors: HAPPO's per-agent loss (M = 1: PPO's)."""
    ratio = torch.exp(logp - old_logp)
    return -(weight * torch.min(ratio * adv, ratio.clamp(1.0 - clip, 1.0 + clip) * adv)).mean()


class ActorPPO:
    """Adam over one actor's parameters; ``run`` makes the passes of one update."""

    def __init__(self, actor: Actor, lr: float, generator: torch.Generator) -> None:
        self.actor, self.generator = actor, generator
        self.optimizer = torch.optim.Adam(actor.parameters(), lr=lr, eps=1e-5)

    def run(self, batch: Batch, adv: torch.Tensor, weight: torch.Tensor, cfg: Any) -> dict[str, float]:
        """``cfg.update_iters`` passes of ``cfg.num_minibatches`` minibatches (``clip``, ``target_kl``,
        ``max_grad_norm``, ``entropy_coef`` from ``cfg``); returns kl, passes and the mean loss."""
        actor, n = self.actor, len(batch)
        old = actor.distribution_from_params(batch.old_params)
        kl, passes, total = 0.0, 0, 0.0
        for passes in range(1, cfg.update_iters + 1):  # noqa: B007 (reported)
            total = 0.0
            for idx in torch.randperm(n, generator=self.generator).tensor_split(min(cfg.num_minibatches, n)):
                dist = actor.distribution(batch.obs[idx])
                loss = weighted_clipped_loss(dist.log_prob(batch.act[idx]), batch.logp[idx], adv[idx], weight[idx],
                                             cfg.clip)
                if cfg.entropy_coef:
                    loss = loss - cfg.entropy_coef * dist.entropy().mean()
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(actor.parameters(), cfg.max_grad_norm)
                self.optimizer.step()
                total += float(loss.detach()) * len(idx)
            with torch.no_grad():
                kl = float(mean_kl(old, actor.distribution(batch.obs)))
            if cfg.target_kl and kl > cfg.target_kl:
                break
        return {"kl": kl, "update_passes": float(passes), "loss_pi": total / n}
