"""``--critic-l2`` on the first-order path: critic_l2 ||theta||^2 added to each critic's loss (SafePO and
OmniSafe's 1e-3), in both minibatch engines, checked against its hand-derived gradient 2 critic_l2 theta."""

from __future__ import annotations

import pytest
import torch
from _fixed_batches import box_batch

from cmdp.algorithms.base import clipped_surrogate_loss
from cmdp.algorithms.first_order import FirstOrderConfig, MinibatchOptimizer
from cmdp.algorithms.flat_engine import FlatEngine
from cmdp.config import TrainConfig
from cmdp.errors import BadInputError
from cmdp.policies.stacked import StackedMLP

torch.set_num_threads(1)
L2 = 0.37  # large, so the penalty's share of the gradient is far above float32 rounding


def ppo_loss(dist, mb):
    return clipped_surrogate_loss(dist.log_prob(mb.act), mb.logp, mb.adv, 0.2)


def run_cfg() -> TrainConfig:
    return TrainConfig(algo="ppo", task="TinyCMDP-v0", total_steps=960, steps_per_epoch=96)


def flat_gradient(critic_l2: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(gradient, parameters before the step, owner) of one flat-engine step on the whole fixed batch, no
    clipping."""
    batch, agent = box_batch()
    engine = FlatEngine(agent.actor, [agent.reward_critic.net, agent.cost_critic.net],
                        lambda mb: [mb.ret, mb.ret_c], max_grad_norm=1e9, entropy_coef=0.0, critic_l2=critic_l2)
    engine.begin([1e-3, 1e-3, 1e-3])
    before = engine.stack.flat.clone()
    engine.step(batch, ppo_loss, float(len(batch)))
    return engine.stack.grad.clone(), before, engine.stack.owner


def test_flat_engine_adds_two_l2_theta_to_the_critics_gradient_only():
    """grad(loss + l2 ||theta_critics||^2) - grad(loss) = 2 l2 theta on every critic entry and 0 on the actor's
    (its MLP and log-std). Catches the penalty missing (the option ignored), a factor 1 instead of 2, the actor
    penalised too, or the penalty taken on theta after the step instead of before it."""
    plain, theta, owner = flat_gradient(0.0)
    penalised, theta2, _ = flat_gradient(L2)
    torch.testing.assert_close(theta, theta2)
    critic = owner >= 1
    assert critic.any() and (~critic).any()
    torch.testing.assert_close((penalised - plain)[critic], 2 * L2 * theta[critic], rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(penalised[~critic], plain[~critic], rtol=0, atol=0)


def autograd_gradient(critic_l2: float) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """(gradients, stacked parameters before the step) of one autograd-engine step on the whole batch."""
    batch, agent = box_batch()
    before = StackedMLP([agent.actor.net, agent.reward_critic.net, agent.cost_critic.net])
    before.pack()
    cfg = FirstOrderConfig(engine="autograd", update_iters=1, minibatch_size=len(batch), target_kl=1e9,
                           max_grad_norm=1e9, lr_decay=False, critic_l2=critic_l2)
    learner = MinibatchOptimizer(agent, cfg, run_cfg())
    learner.run(batch, ppo_loss)
    return [p.grad.clone() for p in learner.stack.parameters()], [p.detach().clone() for p in before.parameters()]


def test_autograd_engine_adds_two_l2_theta_to_the_critics_gradient_only():
    """The same hand-derived gradient in the autograd engine (rows 1, 2 of each stacked tensor are the
    critics, row 0 the actor). Catches the penalty summed over the actor's row as well, or left out."""
    plain, theta = autograd_gradient(0.0)
    penalised, _ = autograd_gradient(L2)
    for g0, g1, w in zip(plain, penalised, theta, strict=True):
        torch.testing.assert_close((g1 - g0)[1:], 2 * L2 * w[1:], rtol=1e-4, atol=1e-6)
        torch.testing.assert_close(g1[0], g0[0], rtol=0, atol=0)


def test_both_engines_train_the_same_penalised_critics():
    """Three passes of minibatches with the penalty move both engines' critics alike (and differently from
    no penalty). Catches one engine applying the option and the other not."""
    finals = {}
    for engine, l2 in (("flat", L2), ("autograd", L2), ("flat", 0.0)):
        batch, agent = box_batch()
        cfg = FirstOrderConfig(engine=engine, update_iters=3, minibatch_size=32, target_kl=1e9, critic_lr=1e-2,
                               lr_decay=False, critic_l2=l2)
        MinibatchOptimizer(agent, cfg, run_cfg()).run(batch, ppo_loss)
        finals[engine, l2] = torch.cat([p.detach().reshape(-1) for p in agent.reward_critic.parameters()])
    torch.testing.assert_close(finals["flat", L2], finals["autograd", L2], rtol=1e-4, atol=1e-5)
    assert not torch.allclose(finals["flat", L2], finals["flat", 0.0], atol=1e-3)


@pytest.mark.parametrize("bad", [-1e-3, float("nan")])
def test_a_negative_or_nan_critic_l2_is_refused(bad):
    """Bad input names the setting. Catches a NaN passing a `< 0` check."""
    with pytest.raises(BadInputError, match="critic_l2"):
        FirstOrderConfig(critic_l2=bad).validate()
