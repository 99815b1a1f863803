"""The second-order methods' critic fitting on the flat engine's parts (``--engine flat``, the default).

``FlatCriticFitter`` does what ``second_order.CriticFitter`` does (``critic_iters`` passes of minibatch Adam on
both critics' squared errors, plus ``critic_l2`` ||theta||^2 when set, one gradient all-reduce per minibatch
under ``--dist-update allreduce``), with the two critics in one ``FlatStack`` (hand-derived forward and
backward, cmdp/policies/flatstack.py) and one ``FlatAdam`` step over the flat buffer instead of autograd and
torch.optim.Adam. The same minibatches are drawn (the same generator, ``randperm(n).tensor_split``); the
arithmetic differs by float32 rounding (the test bounds it). ``second_order.make_critic_fitter`` builds it
under ``--engine flat`` where ``FlatCriticFitter.supports(agent)``; checkpoints then hold its flat Adam moments
(marked ``engine: flat``) instead of torch.optim.Adam's, and ``load_state_dict`` reads both.
"""

from __future__ import annotations

from typing import Any

import torch

from cmdp import distributed
from cmdp.algorithms.flat_engine import FlatAdam, load_torch_adam_state, torch_adam_order
from cmdp.batch import Batch
from cmdp.errors import BadInputError
from cmdp.policies import ActorCritic, Critic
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
        self._dy: dict[int, torch.Tensor] = {}

    @staticmethod
    def supports(agent: ActorCritic) -> bool:
        """Whether both critics are plain ``Critic`` modules (their function is their ``.net``, no parameters
        outside it) whose MLPs fit one ``FlatStack`` (Linear layers, one activation, equal hidden sizes)."""
        critics = (agent.reward_critic, agent.cost_critic)
        return all(type(c) is Critic for c in critics) and FlatStack.supports([c.net for c in critics])

    def fit(self, batch: Batch) -> dict[str, float]:
        cfg, stack, n = self.config, self.stack, len(batch)
        stack.pack()
        grad, l2 = stack.grad, float(cfg.critic_l2)
        ret_c = batch.ret_c  # [N] or, m value heads, [N, m]
        width = 1 if ret_c.dim() == 1 else ret_c.shape[1]
        d = batch.obs.shape[1]
        # obs | ret | ret_c side by side [N, d + 1 + width]: a minibatch is one row gather
        rows = torch.cat([batch.obs, batch.ret.view(n, 1), ret_c.reshape(n, width)], dim=1)
        n_minibatches = distributed.minibatch_count(n, cfg.critic_minibatch)
        totals = torch.zeros(2)
        with torch.no_grad():
            for pass_ in range(cfg.critic_iters):
                last = pass_ == cfg.critic_iters - 1  # the reported losses are the last pass's
                for idx in torch.randperm(n, generator=self.generator).tensor_split(n_minibatches):
                    mb = rows[idx]
                    y = stack.forward(mb[:, :d].contiguous(), keep=True)  # [2, B, out]
                    diff_v = y[0, :, 0] - mb[:, d]
                    diff_c = (y[1, :, 0] - mb[:, d + 1]) if ret_c.dim() == 1 else \
                        (y[1, :, :width] - mb[:, d + 1:])
                    dy = self._output_grad(y.shape)
                    dy[0, :, 0] = diff_v * (2.0 / diff_v.numel())
                    dy[1, :, :width] = (diff_c * (2.0 / diff_c.numel())).view(diff_c.shape[0], width)
                    stack.backward(dy)
                    if l2:
                        grad.add_(stack.flat, alpha=2.0 * l2)  # d/dtheta l2 ||theta||^2 (padding stays 0)
                    if distributed.active():
                        grad.copy_(distributed.weighted_mean(grad, float(len(idx))))
                    self.adam.step(grad, self.lr)
                    if last:
                        totals += torch.stack([diff_v.square().mean(), diff_c.square().mean()]) * len(idx)
        stack.unpack()
        loss_v, loss_vc = (totals / n).tolist()
        return {"loss_v": loss_v, "loss_vc": loss_vc}

    def _output_grad(self, shape: torch.Size) -> torch.Tensor:
        """A zero buffer ``[2, B, out]`` per minibatch size B, reused: ``fit`` writes the same entries of it
        (the reward critic's column, the cost critic's ``width``) at every step, so the rest stays zero."""
        buf = self._dy.get(shape[1])
        if buf is None or buf.shape != shape:
            buf = self._dy[shape[1]] = torch.zeros(shape, dtype=self.stack.flat.dtype)
        return buf

    def state_dict(self) -> dict[str, Any]:
        return {"engine": "flat", "adam": self.adam.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Its own state, or torch.optim.Adam's over ``reward_critic.parameters()`` then
        ``cost_critic.parameters()`` (what ``CriticFitter`` saves: every cmdp before this fitter)."""
        if state.get("engine") == "flat":
            self.adam.load_state_dict(state["adam"])
        else:
            self.load_torch_adam(state)

    def load_torch_adam(self, saved: dict[str, Any]) -> None:
        """Convert torch.optim.Adam's per-parameter moments and step count into the flat layout."""
        order = torch_adam_order(saved)
        modules = [self.agent.reward_critic.net, self.agent.cost_critic.net]
        n_params = sum(len(list(m.parameters())) for m in modules)
        if len(order) != n_params:
            raise BadInputError(f"the checkpoint's critic optimiser holds {len(order)} parameters, the critics "
                                f"{n_params}: it was saved for other networks")
        if not load_torch_adam_state(self.adam, saved, self._flat_of):  # saved before its first step: fresh moments
            self.adam.exp_avg.zero_()
            self.adam.exp_avg_sq.zero_()
            self.adam.steps = 0

    def _flat_of(self, tensors: list[torch.Tensor]) -> torch.Tensor:
        """One value per critic parameter (shaped as the parameter: a Linear's weight ``[out, in]``, its bias
        ``[out]``; the reward critic's layers, then the cost critic's) laid out as ``stack.flat`` ``[P]``: the
        StackedMLP layout ``from_stacked`` reads (weights ``[K, in, out]``, biases ``[K, 1, out]``, the last layer
        zero-padded to the widest output)."""
        stack = self.stack
        depth, k_nets, width = len(stack.w), stack.K, stack.sizes
        weights = [torch.zeros(k_nets, width[layer], width[layer + 1]) for layer in range(depth)]
        biases = [torch.zeros(k_nets, 1, width[layer + 1]) for layer in range(depth)]
        it = iter(tensors)
        for k, layers in enumerate(stack.layers):
            for layer, lin in enumerate(layers):
                weights[layer][k, :, : lin.out_features] = next(it).T
                biases[layer][k, 0, : lin.out_features] = next(it)
        return stack.from_stacked(weights, biases, [])
