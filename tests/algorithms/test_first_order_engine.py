"""The first-order minibatch engine (cmdp.algorithms.first_order.MinibatchOptimizer) and the switches the
first-order algorithms thread through it, each against an independent computation: three plain
torch.optim.Adam optimisers with per-network clipping, KL measured pass by pass, hand-scaled batches."""

from __future__ import annotations

import copy
import dataclasses
import math

import pytest
import torch
from _fixed_batches import box_batch

from cmdp.algorithms import algorithm_class
from cmdp.algorithms.base import ppo_clip_loss
from cmdp.algorithms.first_order import FirstOrderConfig, MinibatchOptimizer
from cmdp.config import TrainConfig
from cmdp.policies import mean_kl

torch.set_num_threads(1)


def run_cfg(**kw) -> TrainConfig:
    return TrainConfig(algo="ppo", task="TinyCMDP-v0", total_steps=kw.pop("total_steps", 960),
                       steps_per_epoch=96, seed=kw.pop("seed", 0), **kw)


def flat(module: torch.nn.Module) -> torch.Tensor:
    return torch.cat([p.detach().reshape(-1) for p in module.parameters()])


def test_stacked_optimiser_equals_three_adams_with_per_network_clipping():
    """The stacked update is three independent Adam optimisers (actor lr on the actor MLP and log-std, critic
    lr on each critic) with each network's gradient clipped to max_grad_norm on its own. The reference here
    is exactly that, written with torch.optim.Adam and clip_grad_norm_. A clip on the joint norm of the stack,
    the log-std left out of the actor's norm, one lr for all three networks, or the lr applied twice would
    each move some network differently. The tiny max_grad_norm makes clipping fire on every step."""
    batch, agent = box_batch()
    cfg = FirstOrderConfig(actor_lr=3e-3, critic_lr=7e-4, lr_decay=False, update_iters=2, minibatch_size=32,
                           target_kl=1e9, max_grad_norm=0.05)
    reference = copy.deepcopy(agent)
    learner = MinibatchOptimizer(agent, cfg, run_cfg())
    learner.run(batch, ppo_clip_loss(0.2))

    nets = [list(reference.actor.parameters()), list(reference.reward_critic.parameters()),
            list(reference.cost_critic.parameters())]
    opts = [torch.optim.Adam(p, lr=lr) for p, lr in zip(nets, (3e-3, 7e-4, 7e-4), strict=True)]
    gen = torch.Generator().manual_seed(0)  # the engine's minibatch order: seed + 7919 * rank
    clipped = 0
    for _ in range(2):
        for idx in torch.randperm(len(batch), generator=gen).tensor_split(3):
            mb = batch.minibatch(idx)
            loss = (ppo_clip_loss(0.2)(reference.actor.distribution(mb.obs), mb)
                    + (reference.reward_critic(mb.obs) - mb.ret).pow(2).mean()
                    + (reference.cost_critic(mb.obs) - mb.ret_c).pow(2).mean())
            for opt in opts:
                opt.zero_grad()
            loss.backward()
            for params, opt in zip(nets, opts, strict=True):
                clipped += float(torch.nn.utils.clip_grad_norm_(params, 0.05)) > 0.05
                opt.step()
    assert clipped == 18  # every network clipped at every one of the 6 steps
    for mine, theirs in ((agent.actor, reference.actor), (agent.reward_critic, reference.reward_critic),
                         (agent.cost_critic, reference.cost_critic)):
        torch.testing.assert_close(flat(mine), flat(theirs), rtol=1e-5, atol=1e-6)
    assert not torch.equal(agent.actor.log_std, torch.zeros(2))  # the log-std was trained too


def kl_after_passes(agent, batch, passes: int) -> float:
    """The batch's mean KL to pi_k after ``passes`` full passes with the KL stop disabled (on a copy)."""
    twin = copy.deepcopy(agent)
    cfg = FirstOrderConfig(actor_lr=1e-2, lr_decay=False, update_iters=passes, minibatch_size=32, target_kl=1e9)
    MinibatchOptimizer(twin, cfg, run_cfg()).run(batch, ppo_clip_loss(0.2))
    with torch.no_grad():
        return float(mean_kl(twin.actor.distribution_from_params(batch.old_params), twin.actor.distribution(batch.obs)))


def test_kl_early_stop_ends_after_the_first_pass_whose_kl_exceeds_the_target():
    """The passes stop after the first pass at whose end the batch KL exceeds target_kl, and update_passes
    reports how many ran. The reference KL after p passes is measured with the stop disabled. A stop checked
    before the pass (one pass too few), a KL measured against the wrong policy, or update_passes off by one
    would fail."""
    batch, agent = box_batch(seed=1)
    kls = [kl_after_passes(agent, batch, p) for p in range(1, 6)]
    assert all(a < b for a, b in zip(kls, kls[1:], strict=False))  # the KL grows pass by pass here
    for p in (1, 3, 5):
        target = (kls[p - 2] + kls[p - 1]) / 2 if p > 1 else kls[0] / 2
        twin = copy.deepcopy(agent)
        cfg = FirstOrderConfig(actor_lr=1e-2, lr_decay=False, update_iters=10, minibatch_size=32,
                               target_kl=target)
        metrics = MinibatchOptimizer(twin, cfg, run_cfg()).run(batch, ppo_clip_loss(0.2))
        assert metrics["update_passes"] == p, (p, metrics)
        assert metrics["kl"] == pytest.approx(kls[p - 1], rel=1e-4)
    cfg = FirstOrderConfig(actor_lr=1e-2, lr_decay=False, update_iters=4, minibatch_size=32, target_kl=1e9)
    assert MinibatchOptimizer(copy.deepcopy(agent), cfg, run_cfg()).run(batch, ppo_clip_loss(0.2))["update_passes"] == 4


def adam_steps(learner: MinibatchOptimizer) -> int:
    """Adam's step count, from either engine's optimiser state (the flat engine keeps one counter)."""
    saved = learner.state_dict()["optimizer"]
    if saved.get("engine") == "flat":
        return int(saved["adam"]["steps"])
    steps = {int(s["step"]) for s in saved["state"].values()}
    assert len(steps) == 1
    return steps.pop()


@pytest.mark.parametrize("every, expected", [(0, 6), (1, 1), (2, 2), (4, 4)])
def test_kl_check_every_stops_inside_a_pass(every, expected):
    """With a target KL every step exceeds, kl_check_every = k stops the first pass after k minibatch steps
    (the check runs before minibatches k, 2k, ...; none before the first); 0 checks only at the end of each
    pass, so the whole first pass (6 minibatches) runs. Counted as Adam's step count. A check that never
    fires, fires before the first step (no step at all), or is off by one would fail."""
    batch, agent = box_batch(seed=2)
    cfg = FirstOrderConfig(actor_lr=1e-2, update_iters=5, minibatch_size=16, target_kl=1e-12, kl_check_every=every)
    learner = MinibatchOptimizer(agent, cfg, run_cfg())
    metrics = learner.run(batch, ppo_clip_loss(0.2))
    assert adam_steps(learner) == expected
    assert metrics["update_passes"] == 1


def test_actor_lr_decays_linearly_and_is_the_lr_applied():
    """With lr_decay the actor's lr after u updates of an E-epoch run is actor_lr (1 - u / E) (hand-worked:
    E = 10 epochs, u = 3 gives 0.7 actor_lr), it is the lr the step uses (the same update as a run with
    that constant lr), and the critics' lr does not decay. A decay counted in passes, a schedule reported
    but not applied, or one applied to the critics too would fail."""
    batch, agent = box_batch(seed=3)
    cfg = FirstOrderConfig(actor_lr=1e-2, critic_lr=1e-3, update_iters=1, minibatch_size=32, target_kl=1e9)
    learner = MinibatchOptimizer(agent, cfg, run_cfg(total_steps=960))  # 10 epochs of 96 steps
    for u in range(3):
        assert learner.run(batch, ppo_clip_loss(0.2))["actor_lr"] == pytest.approx(1e-2 * (1 - u / 10))
    state, before = copy.deepcopy(learner.state_dict()), copy.deepcopy(agent)
    metrics = learner.run(batch, ppo_clip_loss(0.2))
    assert metrics["actor_lr"] == pytest.approx(7e-3)
    constant = dataclasses.replace(cfg, actor_lr=7e-3, lr_decay=False)
    twin_learner = MinibatchOptimizer(before, constant, run_cfg(total_steps=960))
    twin_learner.load_state_dict(state)
    twin_learner.run(batch, ppo_clip_loss(0.2))
    for mine, theirs in ((agent.actor, before.actor), (agent.cost_critic, before.cost_critic)):
        torch.testing.assert_close(flat(mine), flat(theirs), rtol=1e-6, atol=1e-7)


def test_entropy_bonus_raises_the_entropy_and_enters_the_loss_with_a_minus_sign():
    """With an actor loss that is zero, entropy_coef = 0.1 makes loss_pi = -0.1 * mean entropy (one
    minibatch, one pass: the logged loss is the loss before the step) and the step raises the policy's
    entropy (a Gaussian's: sum of log-stds + const). A bonus added with the wrong sign lowers it."""
    batch, agent = box_batch(seed=4)
    cfg = FirstOrderConfig(actor_lr=1e-2, lr_decay=False, update_iters=1, minibatch_size=len(batch),
                           target_kl=1e9, entropy_coef=0.1)
    with torch.no_grad():
        entropy0 = float(agent.actor.distribution(batch.obs).entropy().mean())
    assert entropy0 == pytest.approx(2 * 0.5 * math.log(2 * math.pi * math.e))  # log-std 0: N(0, 1) per dim
    metrics = MinibatchOptimizer(agent, cfg, run_cfg()).run(batch, lambda dist, mb: 0.0 * dist.log_prob(mb.act).sum())
    assert metrics["loss_pi"] == pytest.approx(-0.1 * entropy0, rel=1e-6)
    assert torch.all(agent.actor.log_std > 0)  # Adam's first step: +lr on each log-std


def unit_std(x: torch.Tensor) -> torch.Tensor:
    return (x - x.mean()) / x.std()


@pytest.mark.parametrize("algo", ["focops", "cup"])
def test_standardize_cost_adv_divides_the_cost_advantage_by_its_std(algo):
    """standardize_cost_adv on a batch whose A_c is 5 z (z of std exactly 1) updates the policy exactly as
    the setting off on the batch with A_c = z. A switch that is ignored, divides by the variance, or (CUP)
    standardises only stage 1's copy would fail; the last assert shows the switch matters here."""
    batch, agent = box_batch(seed=5)
    z = unit_std(batch.adv_c)
    cls = algorithm_class(algo)
    # CUP: enough stage-2 passes that the KL term balances the cost term (Adam's step ignores a loss's scale)
    extra = {"cup_update_iters": 20, "cup_target_kl": 10.0} if algo == "cup" else {}
    cfg = cls.Config(update_iters=2, minibatch_size=32, nu_init=1.5, lr_decay=False, **extra)
    run = TrainConfig(algo=algo, task="TinyCMDP-v0", total_steps=960, steps_per_epoch=96, cost_limit=7.0)
    outcomes = {}
    for name, scaled, on in (("on", 5 * z, True), ("off", z, False), ("raw", 5 * z, False)):
        twin = copy.deepcopy(agent)
        cls(twin, dataclasses.replace(cfg, standardize_cost_adv=on), run).update(
            dataclasses.replace(batch, adv_c=scaled))
        outcomes[name] = flat(twin.actor)
    torch.testing.assert_close(outcomes["on"], outcomes["off"], rtol=1e-5, atol=1e-6)
    assert (outcomes["raw"] - outcomes["off"]).abs().max() > 1e-4


def test_p3o_clip_cost_false_is_the_unclipped_cost_surrogate():
    """P3O with clip_cost = False takes the same steps as the engine on the hand-written unclipped loss
    -mean(min(r A, clip(r) A)) + kappa relu(mean(r A_c) - mean(A_c) + c) (c = (7 - 2) / 10 per step here),
    and differs from the clipped one once ratios leave the clip range. A flag not threaded through to the
    loss would make the two P3O runs equal."""
    batch, agent = box_batch(seed=6)
    cls = algorithm_class("p3o")
    cfg = cls.Config(update_iters=4, minibatch_size=32, actor_lr=3e-2, lr_decay=False, target_kl=1e9,
                     clip=0.05, kappa=5.0)
    run = TrainConfig(algo="p3o", task="TinyCMDP-v0", total_steps=960, steps_per_epoch=96, cost_limit=2.0)
    params = {}
    for clip_cost in (True, False):
        twin = copy.deepcopy(agent)
        cls(twin, dataclasses.replace(cfg, clip_cost=clip_cost), run).update(batch)
        params[clip_cost] = flat(twin.actor)

    def unclipped(dist, mb):
        ratio = torch.exp(dist.log_prob(mb.act) - mb.logp)
        reward = -torch.min(ratio * mb.adv, ratio.clamp(0.95, 1.05) * mb.adv).mean()
        return reward + 5.0 * torch.relu((ratio * mb.adv_c).mean() - mb.adv_c.mean() + 0.5)

    reference = copy.deepcopy(agent)
    MinibatchOptimizer(reference, cfg, run).run(batch, unclipped)
    torch.testing.assert_close(params[False], flat(reference.actor), rtol=1e-5, atol=1e-6)
    assert (params[True] - params[False]).abs().max() > 1e-4
