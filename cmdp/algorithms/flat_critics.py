"""The second-order methods' critic fitting on the flat engine's parts (not yet wired in: see below).

``FlatCriticFitter`` does what ``second_order.CriticFitter`` does (``critic_iters`` passes of minibatch Adam on
both critics' squared errors, plus ``critic_l2`` ||theta||^2 when set, one gradient all-reduce per minibatch
under ``--dist-update allreduce``), with the two critics in one ``FlatStack`` (hand-derived forward and
backward, cmdp/policies/flatstack.py) and one ``FlatAdam`` step over the flat buffer instead of autograd and
torch.optim.Adam. The same minibatches are drawn (the same generator, ``randperm(n).tensor_split``); the
arithmetic differs by float32 rounding (the test bounds it). CriticFitter is 2.3-2.5 s of CPO's ~3.1-3.6 s
update per 20000-step Hopper epoch (docs/speed.md). To use it, ``second_order.py`` builds
``FlatCriticFitter(agent, config, generator)`` where ``FlatCriticFitter.supports(agent)`` (checkpoints then
hold ``state_dict()``'s flat Adam moments instead of torch.optim.Adam's).
"""

from __future__ import annotations

from typing import Any

import torch

from cmdp import distributed
from cmdp.algorithms.flat_engine import FlatAdam
from cmdp.batch import Batch
from cmdp.policies import ActorCritic
from cmdp.policies.flatstack import FlatStack


class FlatCriticFitter:
    """Minibatch Adam on both critics' squared errors (``config``: ``critic_lr``, ``critic_minibatch``,
    ``critic_iters``, ``critic_l2``) through one flat buffer; ``fit(batch)`` returns the last pass's mean losses
    ``{"loss_v", "loss_vc"}`` as ``CriticFitter.fit`` does."""

    def __init__(self, agent: ActorCritic, config: Any, generator: torch.Generator) -> None:
        self.agent, self.config, self.generator = agent, config, generator
        self.stack = FlatStack([agent.reward_critic.net, agent.cost_critic.net])
        self.adam = FlatAdam(self.stack.flat)
        self.lr = torch.full_like(self.stack.flat, float(config.critic_lr))

    @staticmethod
    def supports(agent: ActorCritic) -> bool:
        """Whether both critics fit one ``FlatStack`` (Linear layers, one activation, equal hidden sizes)."""
        return FlatStack.supports([agent.reward_critic.net, agent.cost_critic.net])

    def fit(self, batch: Batch) -> dict[str, float]:
        cfg, stack, n = self.config, self.stack, len(batch)
        stack.pack()
        grad, l2 = stack.grad, float(cfg.critic_l2)
        ret_c = batch.ret_c  # [N] or, m value heads, [N, m]
        width = 1 if ret_c.dim() == 1 else ret_c.shape[1]
        n_minibatches = distributed.minibatch_count(n, cfg.critic_minibatch)
        totals = torch.zeros(2)
        with torch.no_grad():
            for _ in range(cfg.critic_iters):
                totals.zero_()
                for idx in torch.randperm(n, generator=self.generator).tensor_split(n_minibatches):
                    y = stack.forward(batch.obs[idx], keep=True)  # [2, B, out]
                    diff_v = y[0, :, 0] - batch.ret[idx]
                    target_c = ret_c[idx]
                    diff_c = (y[1, :, 0] if target_c.dim() == 1 else y[1, :, :width]) - target_c
                    dy = torch.zeros_like(y)
                    dy[0, :, 0] = diff_v * (2.0 / diff_v.numel())
                    dy[1, :, :width] = (diff_c * (2.0 / diff_c.numel())).view(diff_c.shape[0], width)
                    stack.backward(dy)
                    if l2:
                        grad.add_(stack.flat, alpha=2.0 * l2)  # d/dtheta l2 ||theta||^2 (padding stays 0)
                    if distributed.active():
                        grad.copy_(distributed.weighted_mean(grad, float(len(idx))))
                    self.adam.step(grad, self.lr)
                    totals += torch.stack([diff_v.square().mean(), diff_c.square().mean()]) * len(idx)
        stack.unpack()
        loss_v, loss_vc = (totals / n).tolist()
        return {"loss_v": loss_v, "loss_vc": loss_vc}

    def state_dict(self) -> dict[str, Any]:
        return {"engine": "flat", "adam": self.adam.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.adam.load_state_dict(state["adam"])
