"""The fast minibatch engine of the first-order methods: one flat buffer, a hand-derived trunk, one Adam.

Per minibatch step (the same mathematics as the autograd engine in ``first_order.py``):

1. the trunk of the actor and the ``K - 1`` critics (reward critic, then ``m >= 1`` cost critics) runs
   forward without autograd (:class:`~cmdp.policies.flatstack.FlatStack`);
2. the actor's loss head: a loss that declares ``gaussian_head_gradient`` (``ppo_clip_loss``) on a Gaussian
   actor by hand (``clipped_surrogate_head``, no graph); any other loss under autograd from a leaf on the
   actor's output rows (so every algorithm's ``actor_loss(dist, mb)`` works unchanged: FOCOPS, CUP, P3O ...);
   the critics' squared errors are differentiated by hand: d/dv mean((v - t)^2) = 2 (v - t) / B;
3. ``FlatStack.backward`` writes the trunk's gradient into the flat gradient buffer;
4. under torch.distributed, one all-reduce of that buffer;
5. per-network clipping to ``max_grad_norm`` (one ``index_add`` of squared entries by network, one gather);
6. one Adam step over the whole buffer with a per-entry learning rate (each network's own rate; the actor's
   decays), torch.optim.Adam's arithmetic (``FlatAdam``).

Minibatches are drawn as in the autograd engine (the same generator, ``randperm(n).tensor_split``), and the
batch's float32 per-sample fields are packed into one matrix so that a minibatch is one row gather.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import torch
from torch.distributions import Distribution

from cmdp import distributed
from cmdp.batch import Batch
from cmdp.policies import Actor
from cmdp.policies.flatstack import FlatStack
from cmdp.policies.networks import GaussianActor
from cmdp.policies.stacked import actor_distribution

ActorLoss = Callable[[Distribution, Batch], torch.Tensor]
# torch's fused Adam kernel (what torch.optim.Adam(fused=True) calls); the plain formula where it is missing
_FUSED = getattr(torch, "_fused_adam_", None)


class FlatAdam:
    """Adam (Kingma & Ba; torch.optim.Adam's update, no weight decay, no amsgrad) over a flat buffer, with a
    per-entry learning rate ``lr [P]`` (so several networks keep their own rates in one step)."""

    def __init__(self, params: torch.Tensor, betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8) -> None:
        self.params, self.betas, self.eps = params, betas, eps
        self.exp_avg = torch.zeros_like(params)
        self.exp_avg_sq = torch.zeros_like(params)
        self.steps = 0
        self._scratch = torch.zeros_like(params)
        self._step_t = torch.zeros(())

    @torch.no_grad()
    def step(self, grad: torch.Tensor, lr: torch.Tensor) -> None:
        beta1, beta2 = self.betas
        self.steps += 1
        if _FUSED is not None:  # torch's fused kernel at lr 1 on a zeroed scratch gives -u; then p += lr * -u
            self._step_t.fill_(float(self.steps))
            self._scratch.zero_()
            _FUSED([self._scratch], [grad], [self.exp_avg], [self.exp_avg_sq], [], [self._step_t], lr=1.0,
                   beta1=beta1, beta2=beta2, weight_decay=0.0, eps=self.eps, amsgrad=False, maximize=False)
            self.params.addcmul_(self._scratch, lr)
            return
        self.exp_avg.lerp_(grad, 1.0 - beta1)
        self.exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1.0 - beta2)
        bias1 = 1.0 - beta1 ** self.steps
        bias2_sqrt = math.sqrt(1.0 - beta2 ** self.steps)
        denom = (self.exp_avg_sq.sqrt() / bias2_sqrt).add_(self.eps)
        self.params.addcdiv_(self.exp_avg * lr, denom, value=-1.0 / bias1)

    def state_dict(self) -> dict[str, Any]:
        return {"exp_avg": self.exp_avg.clone(), "exp_avg_sq": self.exp_avg_sq.clone(), "steps": self.steps}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.exp_avg.copy_(state["exp_avg"])
        self.exp_avg_sq.copy_(state["exp_avg_sq"])
        self.steps = int(state["steps"])


def torch_adam_order(saved: dict[str, Any]) -> list[int]:
    """The parameter ids of torch.optim.Adam's state dict ``saved`` in the optimiser's parameter order (its
    param groups', in turn): the order of the tensors ``load_torch_adam_state`` hands to ``flat_of``."""
    return [i for group in saved["param_groups"] for i in group["params"]]


def load_torch_adam_state(adam: FlatAdam, saved: dict[str, Any],
                          flat_of: Callable[[list[torch.Tensor]], torch.Tensor]) -> bool:
    """Copy torch.optim.Adam's state dict ``saved`` into ``adam``: both moments (``exp_avg``, ``exp_avg_sq``)
    and the step count (Adam's bias correction). ``flat_of`` lays out one tensor per parameter (each shaped as
    its parameter, in ``torch_adam_order``) as ``adam``'s flat buffer ``[P]``. Returns False and leaves ``adam``
    as it is when ``saved`` holds no state (an Adam saved before its first step), True otherwise."""
    states = saved["state"]
    if not states:
        return False
    per_param = [states[i] for i in torch_adam_order(saved)]
    adam.exp_avg.copy_(flat_of([s["exp_avg"] for s in per_param]))
    adam.exp_avg_sq.copy_(flat_of([s["exp_avg_sq"] for s in per_param]))
    adam.steps = int(float(per_param[0]["step"]))
    return True


class PackedBatch:
    """A batch whose float32 per-sample fields (1-D ``[N]`` or 2-D ``[N, k]``) sit side by side in one matrix
    ``[N, F]``: ``minibatch(idx)`` gathers the rows once and hands out column views. Other per-sample
    fields (an int64 discrete action) are indexed on their own; non-tensor fields are shared."""

    def __init__(self, batch: Batch) -> None:
        self.batch, n = batch, len(batch)
        self.columns: dict[str, tuple[int, int, bool]] = {}  # name -> (start, stop, squeeze)
        self.other: list[str] = []
        parts, offset = [], 0
        for f in dataclasses.fields(batch):
            value = getattr(batch, f.name)
            if not isinstance(value, torch.Tensor) or value.dim() == 0 or value.shape[0] != n:
                continue
            if value.dtype == torch.float32 and value.dim() <= 2:
                col = value.reshape(n, -1)
                self.columns[f.name] = (offset, offset + col.shape[1], value.dim() == 1)
                parts.append(col)
                offset += col.shape[1]
            else:
                self.other.append(f.name)
        self.matrix = torch.cat(parts, dim=1) if parts else torch.zeros(n, 0)

    def minibatch(self, idx: torch.Tensor) -> Batch:
        rows = self.matrix[idx]
        fields: dict[str, torch.Tensor] = {}
        for name, (start, stop, squeeze) in self.columns.items():
            fields[name] = rows[:, start] if squeeze else rows[:, start:stop]
        for name in self.other:
            fields[name] = getattr(self.batch, name)[idx]
        return dataclasses.replace(self.batch, **fields)  # type: ignore[arg-type]  # fields are the tensor ones


def _plain_gaussian(actor: Actor) -> bool:
    """Whether ``actor``'s loss head is ``DiagGaussian(out, actor.log_std)``: a GaussianActor whose head
    distribution is not overridden."""
    return isinstance(actor, GaussianActor) and type(actor).head_distribution is GaussianActor.head_distribution


class FlatEngine:
    """The state and the minibatch step of the fast engine for ``actor`` and ``critics`` (their ``.net``
    MLPs; the reward critic first, then each cost critic), with per-network learning rates and clipping.

    ``targets(mb)`` gives the critics' regression targets in the critics' order, each ``[B]`` or (a critic with
    m value heads) ``[B, m]``.
    """

    def __init__(self, actor: Actor, critic_nets: list[torch.nn.Sequential],
                 targets: Callable[[Batch], list[torch.Tensor]], max_grad_norm: float, entropy_coef: float,
                 critic_l2: float = 0.0, hand_head: bool = True) -> None:
        self.actor = actor
        self.extras = [p for name, p in actor.named_parameters() if not name.startswith("net.")]
        self.stack = FlatStack([actor.net, *critic_nets], self.extras)
        self.targets, self.max_grad_norm, self.entropy_coef = targets, max_grad_norm, entropy_coef
        self.adam = FlatAdam(self.stack.flat)
        self.lr = torch.zeros_like(self.stack.flat)
        self.actor_width = self.stack.out_dims[0]
        # d/dtheta of critic_l2 ||theta||^2 over the critics' entries (owner >= 1): 2 critic_l2 theta
        self.l2 = (2.0 * critic_l2) * (self.stack.owner >= 1).to(self.stack.flat.dtype) if critic_l2 else None
        # The hand-derived loss head (``step``) applies to a GaussianActor whose only extra is its log-std, with a
        # loss that declares ``gaussian_head_gradient`` (ppo_clip_loss); it reads the log-std's view in the flat
        # buffer (what Adam moves). ``hand_head = False`` sends every loss through autograd.
        self.hand_head = hand_head
        gaussian = _plain_gaussian(actor) and len(self.extras) == 1
        self.log_std: torch.Tensor | None = self.stack.extra_views[0] if gaussian else None

    @staticmethod
    def supports(actor: Actor, critic_nets: list[torch.nn.Sequential]) -> bool:
        return FlatStack.supports([actor.net, *critic_nets])

    def begin(self, lrs: list[float]) -> None:
        """Load the modules' values and set each network's learning rate (``lrs [K]``) for this update."""
        self.stack.pack()
        self.lr.copy_(torch.tensor(lrs, dtype=torch.float32)[self.stack.owner])

    def end(self) -> None:
        self.stack.unpack()

    def distribution(self, obs: torch.Tensor) -> Distribution:
        """The actor's current distribution on ``obs`` (no graph: for KL checks)."""
        out = self.stack.forward(obs)
        with torch.no_grad():
            return actor_distribution(self.actor, out, self.actor_width)

    def step(self, mb: Batch, actor_loss: ActorLoss, weight: float) -> torch.Tensor:
        """One Adam step on ``mb``; returns the (actor, critic...) losses ``[K]`` (detached)."""
        stack, grad = self.stack, self.stack.grad
        y = stack.forward(mb.obs, keep=True)  # [K, B, out]
        dy = torch.zeros_like(y)
        hand = getattr(actor_loss, "gaussian_head_gradient", None) \
            if self.hand_head and self.log_std is not None else None
        if hand is not None:  # the hand-derived head (PPO's clip): no graph, no Distribution
            with torch.no_grad():
                loss_pi = hand(y[0, :, : self.actor_width], self.log_std, mb, self.entropy_coef,
                               dy[0, :, : self.actor_width], stack.extra_grads[0])[0]
        else:
            loss_pi = self._autograd_head(y, dy, mb, actor_loss)
        with torch.no_grad():
            targets = self.targets(mb)  # [B] or, m value heads, [B, m]
            if all(t.dim() == 1 for t in targets):  # one value head each: every critic in one op per stage
                diff = y[1:, :, 0] - torch.stack(targets)  # [K - 1, B]
                torch.mul(diff, 2.0 / diff.shape[1], out=dy[1:, :, 0])
                losses = torch.cat([loss_pi.detach().view(1), diff.square().mean(1)])
            else:
                parts = [loss_pi.detach().view(1)]
                for k, target in enumerate(targets, start=1):
                    value = y[k, :, 0] if target.dim() == 1 else y[k, :, : target.shape[1]]
                    diff = value - target
                    parts.append(diff.square().mean().view(1))
                    dy[k, :, : (1 if target.dim() == 1 else target.shape[1])] = \
                        (diff * (2.0 / diff.numel())).view(diff.shape[0], -1)
                losses = torch.cat(parts)
            stack.backward(dy)
            if self.l2 is not None:
                grad.addcmul_(self.l2, stack.flat)
            if distributed.active():
                grad.copy_(distributed.weighted_mean(grad, weight))
            norms = stack.network_sq_norms().sqrt_()
            scale = (self.max_grad_norm / (norms + 1e-6)).clamp_(max=1.0)
            if not bool((scale == 1.0).all()):  # a factor of exactly 1 changes nothing: only a clipped step pays
                grad.mul_(stack.per_entry(scale))
            self.adam.step(grad, self.lr)
            stack.sync_extras()
        return losses

    def _autograd_head(self, y: torch.Tensor, dy: torch.Tensor, mb: Batch, actor_loss: ActorLoss) -> torch.Tensor:
        """Any actor loss, under autograd from a leaf on the actor's rows of ``y [K, B, out]``: writes
        d loss / d rows into ``dy`` and the extras' gradients into the flat gradient buffer; returns the loss
        (with the entropy bonus)."""
        head = y[0, :, : self.actor_width].detach().requires_grad_()
        dist = self.actor.head_distribution(head)
        loss_pi = actor_loss(dist, mb)
        if self.entropy_coef:
            loss_pi = loss_pi - self.entropy_coef * dist.entropy().mean()
        grads = torch.autograd.grad(loss_pi, [head, *self.extras], allow_unused=True)
        with torch.no_grad():
            dy[0, :, : self.actor_width] = grads[0]
            for g, out in zip(grads[1:], self.stack.extra_grads, strict=True):
                if g is None:
                    out.zero_()
                else:
                    out.copy_(g)
        return loss_pi

    def state_dict(self) -> dict[str, Any]:
        return {"engine": "flat", "adam": self.adam.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.adam.load_state_dict(state["adam"])

    def load_torch_adam(self, saved: dict[str, Any], stacked: Any) -> None:
        """Read the state of the autograd engine's torch.optim.Adam (params: ``stacked``'s weights, biases,
        then the actor's extras), so a checkpoint of either engine resumes with this one."""
        depth = len(stacked.weights)

        def flat_of(ts: list[torch.Tensor]) -> torch.Tensor:
            return self.stack.from_stacked(ts[:depth], ts[depth:2 * depth], ts[2 * depth:])

        load_torch_adam_state(self.adam, saved, flat_of)  # saved before its first step: left as it is
