"""Hand-made batches shared by the algorithm tests."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

from cmdp.batch import Batch, EpisodeStats
from cmdp.policies import make_actor_critic


def box_batch(n: int = 96, seed: int = 0, ep_cost: float = 7.0) -> tuple:
    """(batch, agent): a Gaussian actor (obs 5, act 2, hidden (8,)) on random states, actions it sampled,
    random standardised advantages and critic targets."""
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    obs_space = gym.spaces.Box(-1, 1, (5,), np.float32)
    act_space = gym.spaces.Box(-1, 1, (2,), np.float32)
    agent = make_actor_critic(obs_space, act_space, (8,))
    obs = torch.randn(n, 5, generator=gen)
    adv, adv_c, ret, ret_c = torch.randn(4, n, generator=gen)
    episodes = EpisodeStats(ret=1.0, cost=ep_cost, length=10.0, discounted_cost=ep_cost / 2, count=5)
    with torch.no_grad():
        params = agent.actor.dist_params(obs)
        dist = agent.actor.distribution_from_params(params)
        act = dist.sample()
    return Batch(obs, act, dist.log_prob(act), params, adv, adv_c, 3 * ret, 2 * ret_c, episodes), agent


def agent_batch(agent, n: int = 600, seed: int = 1, m: int = 1, adv_scale: float = 1.0) -> Batch:
    """A batch for ``agent`` (11-dim observations): random states, actions its actor sampled, random
    advantages times ``adv_scale`` and critic targets; ``m`` cost columns (``[n]`` for one, ``[n, m]`` else)."""
    gen = torch.Generator().manual_seed(seed)
    obs = torch.randn(n, 11, generator=gen)
    with torch.no_grad():
        params = agent.actor.dist_params(obs)
        dist = agent.actor.distribution_from_params(params)
        act = dist.sample()
    cost_shape = (n,) if m == 1 else (n, m)
    return Batch(obs, act, dist.log_prob(act), params, adv_scale * torch.randn(n, generator=gen),
                 torch.randn(*cost_shape, generator=gen), torch.randn(n, generator=gen),
                 torch.randn(*cost_shape, generator=gen), EpisodeStats(0, 0, 0, 0, 0))
