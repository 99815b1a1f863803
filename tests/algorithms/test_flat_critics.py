"""FlatCriticFitter (the second-order methods' critic fitting on the flat engine's parts) against
second_order.CriticFitter (autograd and torch.optim.Adam) on the same batch and minibatches."""

from __future__ import annotations

import types

import gymnasium as gym
import numpy as np
import pytest
import torch

from cmdp.algorithms.flat_critics import FlatCriticFitter
from cmdp.algorithms.second_order import CriticFitter
from cmdp.batch import Batch, EpisodeStats
from cmdp.policies import make_actor_critic


def agent_and_batch(n_costs: int, n: int = 500, seed: int = 0):
    torch.manual_seed(seed)
    agent = make_actor_critic(gym.spaces.Box(-1, 1, (6,), np.float32), gym.spaces.Box(-1, 1, (2,), np.float32),
                              (16, 16), n_costs=n_costs)
    obs = torch.randn(n, 6)
    shape = (n,) if n_costs == 1 else (n, n_costs)
    batch = Batch(obs=obs, act=torch.randn(n, 2), logp=torch.zeros(n), old_params=torch.zeros(n, 4),
                  adv=torch.zeros(n), adv_c=torch.zeros(shape), ret=3 * torch.randn(n) + 1,
                  ret_c=2 * torch.randn(shape), episodes=EpisodeStats(0.0, 0.0, 1.0, 0.0, 1))
    return agent, batch


def params(agent) -> torch.Tensor:
    return torch.cat([p.detach().reshape(-1) for m in (agent.reward_critic, agent.cost_critic)
                      for p in m.parameters()])


@pytest.mark.parametrize("n_costs", [1, 2])
@pytest.mark.parametrize("l2", [0.0, 1e-3])
def test_flat_critic_fitter_follows_the_autograd_fitter(n_costs, l2):
    """Catches a wrong critic gradient (a missing 2 / B, the m-head cost critic's columns, the L2 term),
    other minibatches than CriticFitter's, or Adam state that does not carry from one fit to the next."""
    config = types.SimpleNamespace(critic_lr=1e-3, critic_minibatch=128, critic_iters=3, critic_l2=l2)
    agent_a, batch = agent_and_batch(n_costs)
    agent_b, _ = agent_and_batch(n_costs)
    start = params(agent_a)
    plain = CriticFitter(agent_a, config, torch.Generator().manual_seed(1))
    flat = FlatCriticFitter(agent_b, config, torch.Generator().manual_seed(1))
    assert FlatCriticFitter.supports(agent_b)
    for _ in range(2):  # two fits: Adam's moments and step count carry over
        losses_a, losses_b = plain.fit(batch), flat.fit(batch)
        for key in ("loss_v", "loss_vc"):
            assert losses_b[key] == pytest.approx(losses_a[key], rel=1e-5)
    moved = (params(agent_a) - start).abs().max()
    assert moved > 1e-3  # 24 Adam steps of lr 1e-3 moved the weights
    torch.testing.assert_close(params(agent_b), params(agent_a), rtol=0, atol=2e-5 * float(moved))
