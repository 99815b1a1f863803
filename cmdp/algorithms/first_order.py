"""The minibatch engine of the first-order methods (PPO, PPO-L, FOCOPS, P3O, CUP, CPPO-PID).

Each pass shuffles the batch, and for every minibatch takes one Adam step on the actor's loss (given by the
algorithm) plus both critics' squared errors. After each pass the exact mean KL to the collecting policy is
measured on the whole batch, and the passes stop early once it exceeds ``target_kl``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from torch.distributions import Distribution

from cmdp import distributed
from cmdp.algorithms.flat_engine import FlatEngine, PackedBatch
from cmdp.batch import Batch
from cmdp.config import TrainConfig, check_positive, setting
from cmdp.errors import BadInputError, choice_error
from cmdp.policies import ActorCritic, mean_kl
from cmdp.policies.stacked import StackedMLP, actor_distribution, critic_values

ActorLoss = Callable[[Distribution, Batch], torch.Tensor]
ENGINES = ("flat", "autograd")


@dataclass
class FirstOrderConfig:
    """The usual first-order settings (SafePO / OmniSafe defaults)."""

    actor_lr: float = setting(3e-4, "Adam learning rate of the actor")
    critic_lr: float = setting(3e-4, "Adam learning rate of both critics")
    lr_decay: bool = setting(True, "decay the actor's learning rate linearly to 0 over the run")
    update_iters: int = setting(40, "most passes over the epoch's batch (fewer when the KL stop fires)")
    minibatch_size: int = setting(64, "samples per minibatch Adam step, per process")
    target_kl: float = setting(0.02, "stop the passes once the batch's mean KL to the collecting policy exceeds this")
    clip: float = setting(0.2, "PPO clip range epsilon of the ratio pi/pi_k")
    max_grad_norm: float = setting(40.0, "gradient-norm clip, per network")
    critic_l2: float = setting(0.0, "L2 penalty coef * ||theta||^2 on each critic's loss (SafePO/OmniSafe: 1e-3), >= 0")
    entropy_coef: float = setting(0.0, "weight of the policy entropy bonus in the actor loss")
    kl_check_every: int = setting(0, "also check the KL every this many minibatches (0: only after each pass)")
    compile: bool = setting(False, "torch.compile the minibatch losses: ~30 s start-up, pays back over long runs "
                            "(uses the autograd engine)")
    engine: str = setting("flat", "minibatch engine: flat (one flat buffer, hand-derived MLP trunk, one Adam "
                          "step; docs/speed.md) or autograd (torch.optim.Adam on a StackedMLP)", choices=ENGINES)

    def validate(self) -> None:
        check_positive(self, "actor_lr", "update_iters", "minibatch_size", "target_kl", "clip", "max_grad_norm")
        if self.engine not in ENGINES:
            raise choice_error("engine", self.engine, ENGINES)
        for name in ("critic_lr", "kl_check_every", "critic_l2"):
            if not getattr(self, name) >= 0:
                raise BadInputError(f"bad value for {name}: {getattr(self, name)!r}; valid: a number >= 0")


class MinibatchOptimizer:
    """Owns the Adam optimiser and the actor's learning-rate schedule.

    The actor's MLP and both critics train as one ``StackedMLP`` (the same functions, a third of the kernel
    launches); the actor's other parameters (a Gaussian's log-std) stay ordinary parameters. Each network
    keeps its own learning rate and its own gradient clipping, exactly as with three optimisers: Adam's step
    is ``lr * u(g)`` with ``u`` independent of lr, so the stack steps with lr 1 and each network's slice is then
    moved by its own lr along that step.
    """

    def __init__(self, agent: ActorCritic, config: FirstOrderConfig, train: TrainConfig) -> None:
        self.agent, self.config = agent, config
        self.stack = StackedMLP([agent.actor.net, agent.reward_critic.net, agent.cost_critic.net])
        self.actor_extra = [p for name, p in agent.actor.named_parameters() if not name.startswith("net.")]
        self.optimizer = torch.optim.Adam(
            [{"params": self.stack.parameters(), "lr": 1.0}, {"params": self.actor_extra, "lr": config.actor_lr}],
            fused=True)
        self.epochs = max(1, -(-train.total_steps // train.steps_per_epoch))
        self.updates_done = 0
        self.generator = torch.Generator().manual_seed(train.seed + 7919 * distributed.rank())
        self._losses = torch.compile(self._minibatch_losses, dynamic=False) if config.compile else \
            self._minibatch_losses
        # The fast engine (cmdp/algorithms/flat_engine.py) where it applies; the autograd path above otherwise.
        critics = [agent.reward_critic.net, agent.cost_critic.net]
        self.fast: FlatEngine | None = None
        if config.engine == "flat" and not config.compile and FlatEngine.supports(agent.actor, critics):
            self.fast = FlatEngine(agent.actor, critics, self._critic_targets, config.max_grad_norm,
                                   config.entropy_coef, critic_l2=config.critic_l2)

    @staticmethod
    def _critic_targets(mb: Batch) -> list[torch.Tensor]:
        """The critics' regression targets: reward returns ``[B]``, cost returns ``[B]`` or ``[B, m]``."""
        return [mb.ret, mb.ret_c]

    def _distribution(self, obs: torch.Tensor) -> tuple[Distribution, torch.Tensor]:
        """The actor's distribution and the stacked output ``[3, B, width]`` (critic values in rows 1, 2)."""
        out = self.stack.forward(obs)
        return actor_distribution(self.agent.actor, out, self.stack.out_dims[0]), out

    def _minibatch_losses(self, mb: Batch, actor_loss: ActorLoss) -> tuple[torch.Tensor, ...]:
        """(actor loss, reward-critic loss, cost-critic loss) of one minibatch."""
        dist, out = self._distribution(mb.obs)
        loss_pi = actor_loss(dist, mb)
        if self.config.entropy_coef:
            loss_pi = loss_pi - self.config.entropy_coef * dist.entropy().mean()
        value, value_c = critic_values(out, mb.n_costs)  # value_c [B] or, m heads, [B, m]
        return loss_pi, (value - mb.ret).pow(2).mean(), (value_c - mb.ret_c).pow(2).mean()

    def actor_lr(self) -> float:
        decay = max(0.0, 1.0 - self.updates_done / self.epochs) if self.config.lr_decay else 1.0
        return self.config.actor_lr * decay

    def _step(self, lr: torch.Tensor) -> None:
        before = [p.detach().clone() for p in self.stack.parameters()]
        self.optimizer.step()
        with torch.no_grad():
            for p, old in zip(self.stack.parameters(), before, strict=True):
                p.copy_(torch.lerp(old, p, lr))

    def _clip(self) -> None:
        sq = self.stack.grad_norms()
        sq[0] = sq[0] + sum(p.grad.pow(2).sum() for p in self.actor_extra if p.grad is not None)
        scale = (self.config.max_grad_norm / (sq.sqrt() + 1e-6)).clamp(max=1.0)
        for p in self.stack.parameters():
            assert p.grad is not None  # every stack parameter is in each loss
            p.grad.mul_(scale.view(-1, 1, 1))
        for p in self.actor_extra:
            if p.grad is not None:
                p.grad.mul_(scale[0])

    def run(self, batch: Batch, actor_loss: ActorLoss) -> dict[str, float]:
        """All passes over ``batch`` with ``actor_loss(new_distribution, minibatch)``; returns metrics."""
        cfg, actor, fast = self.config, self.agent.actor, self.fast
        actor_lr = self.actor_lr()
        if fast is None:
            self.stack.pack()
            self.optimizer.param_groups[1]["lr"] = actor_lr
            lr = torch.tensor([actor_lr, cfg.critic_lr, cfg.critic_lr]).view(-1, 1, 1)
            params = self.stack.parameters() + self.actor_extra
        else:
            fast.begin([actor_lr, cfg.critic_lr, cfg.critic_lr])
            packed = PackedBatch(batch)
        old_dist = actor.distribution_from_params(batch.old_params)
        n = len(batch)
        n_minibatches = distributed.minibatch_count(n, cfg.minibatch_size)
        passes, kl = 0, 0.0
        totals = torch.zeros(3)

        def kl_now() -> float:
            with torch.no_grad():
                new = self._distribution(batch.obs)[0] if fast is None else fast.distribution(batch.obs)
                return float(distributed.weighted_mean(mean_kl(old_dist, new), n))

        stop = False
        for passes in range(1, cfg.update_iters + 1):  # noqa: B007 (passes is reported)
            totals.zero_()
            for step, idx in enumerate(torch.randperm(n, generator=self.generator).tensor_split(n_minibatches)):
                if cfg.kl_check_every and step and step % cfg.kl_check_every == 0 and kl_now() > cfg.target_kl:
                    stop = True
                    break
                if fast is not None:
                    totals += fast.step(packed.minibatch(idx), actor_loss, float(len(idx))) * len(idx)
                    continue
                loss_pi, loss_v, loss_vc = self._losses(batch.minibatch(idx), actor_loss)
                self.optimizer.zero_grad(set_to_none=True)
                penalty = cfg.critic_l2 * sum(p[1:].pow(2).sum() for p in self.stack.parameters()) \
                    if cfg.critic_l2 else 0.0  # rows 1, 2 of the stack: the critics (not in the logged losses)
                (loss_pi + loss_v + loss_vc + penalty).backward()
                distributed.average_gradients(params, float(len(idx)))
                self._clip()
                self._step(lr)
                totals += torch.stack([loss_pi.detach(), loss_v.detach(), loss_vc.detach()]) * len(idx)
            kl = kl_now()
            if stop or kl > cfg.target_kl:
                break
        if fast is None:
            self.stack.unpack()
        else:
            fast.end()
        self.updates_done += 1
        loss_pi, loss_v, loss_vc = (totals / n).tolist()
        return {"kl": kl, "update_passes": float(passes), "loss_pi": loss_pi, "loss_v": loss_v,
                "loss_vc": loss_vc, "actor_lr": actor_lr}

    def state_dict(self) -> dict[str, Any]:
        optimizer = self.optimizer.state_dict() if self.fast is None else self.fast.state_dict()
        return {"optimizer": optimizer, "updates_done": self.updates_done, "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        saved = state["optimizer"]
        flat_saved = saved.get("engine") == "flat"
        if self.fast is not None and flat_saved:
            self.fast.load_state_dict(saved)
        elif self.fast is not None:  # a checkpoint of the autograd engine (or of a cmdp before the flat one)
            self.fast.load_torch_adam(saved, self.stack)
        elif flat_saved:
            raise BadInputError("bad value for engine: 'autograd'; this checkpoint's optimiser state was saved "
                                "by the flat engine: resume with --engine flat")
        else:
            self.optimizer.load_state_dict(saved)
        self.updates_done = state["updates_done"]
        self.generator.set_state(state["generator"])
