"""The HAPPO/HATRPO/MAPPO-L/MACPO sequence: the factor M, the update order, and the M-weighted surrogates'
gradients."""

from __future__ import annotations

import numpy as np
import torch
from _batches import real_batch

from cmdp.multi_agent.actor_ppo import weighted_clipped_loss
from cmdp.multi_agent.sequential import SequentialWeights, agent_order, agent_ratio
from cmdp.multi_agent.trust_region import weighted_batch
from cmdp.surrogates import build_surrogates, constraint_value, get_flat, set_flat, trainable


def _softmax_probs(actor, obs: torch.Tensor) -> np.ndarray:
    """The categorical actor's probabilities computed by hand (numpy) from its MLP's weights."""
    x = obs.double().numpy()
    layers = [m for m in actor.net if isinstance(m, torch.nn.Linear)]
    for i, layer in enumerate(layers):
        x = x @ layer.weight.detach().double().numpy().T + layer.bias.detach().double().numpy()
        if i < len(layers) - 1:
            x = np.tanh(x)
    e = np.exp(x - x.max(axis=1, keepdims=True))
    return e / e.sum(axis=1, keepdims=True)


def test_sequence_factor_equals_hand_computation():
    """M_k = prod_{j<k} pi_new^j(a^j|o^j) / pi_old^j(a^j|o^j) on a fixed batch, each ratio from softmax
    probabilities computed by hand. Catches M built from the wrong agents (including the current one), per
    action dimension, from new/new or old/old probabilities, or not reset between iterations."""
    policy, batch, _ = real_batch(steps=20, num_envs=2)
    agents = policy.agents
    old = {a: _softmax_probs(policy[a].actor, batch.agents[a].obs) for a in agents}
    torch.manual_seed(3)
    with torch.no_grad():  # move every actor: the "updated" policies
        for a in agents:
            for p in policy[a].actor.parameters():
                p.add_(0.5 * torch.randn_like(p))
    weights = SequentialWeights(len(batch))
    np.testing.assert_array_equal(weights.weight.numpy(), np.ones(len(batch)))
    expected = np.ones(len(batch))
    for a in agents:
        data = batch.agents[a]
        idx = data.act.numpy()
        new = _softmax_probs(policy[a].actor, data.obs)
        rows = np.arange(len(idx))
        # the stored log-probs are those of the collecting policy
        np.testing.assert_allclose(np.exp(data.logp.numpy()), old[a][rows, idx], rtol=1e-5)
        expected = expected * new[rows, idx] / old[a][rows, idx]
        got = weights.advance(policy[a].actor, data)
        np.testing.assert_allclose(got.numpy(), expected, rtol=1e-4)
    assert not np.allclose(expected, 1.0)


def test_agent_order_is_a_fresh_permutation():
    """Every order is a permutation of the agents, orders change across iterations (HAPPO's randperm), and
    shuffle=False keeps the given order. Catches a fixed or a repeating-agent order."""
    agents = [f"agent_{i}" for i in range(5)]
    gen = torch.Generator().manual_seed(0)
    orders = [agent_order(agents, gen) for _ in range(20)]
    assert all(sorted(o) == agents for o in orders)
    assert len({tuple(o) for o in orders}) > 5
    assert agent_order(agents, gen, shuffle=False) == agents


def _double(policy):
    for a in policy.agents:
        policy[a].actor.double()
    return policy


def test_two_agent_surrogate_gradient_equals_finite_differences():
    """Agent 2's HAPPO loss -mean(M min(rho A, clip(rho) A)) with M from agent 1's moved policy: its autograd
    gradient equals central finite differences in float64, and so does MACPO's g and b (build_surrogates on
    the M-weighted batch) against mean(M rho A) and mean(M rho A_c). Catches M detached wrongly (a gradient
    through agent 1), M left out of g or b, or a sign error."""
    policy, batch, _ = real_batch(steps=25, num_envs=2)
    policy = _double(policy)
    first, second = policy.agents
    for a in policy.agents:
        d = batch.agents[a]
        d.obs, d.old_params = d.obs.double(), d.old_params.double()
        d.logp, d.adv, d.adv_c = d.logp.double(), d.adv.double(), d.adv_c.double()
    with torch.no_grad():
        for p in policy[first].actor.parameters():
            p.add_(0.3 * torch.randn_like(p, generator=torch.Generator().manual_seed(1)))
    M = agent_ratio(policy[first].actor, batch.agents[first])
    assert not torch.allclose(M, torch.ones_like(M))
    actor, data = policy[second].actor, batch.agents[second]
    with torch.no_grad():  # inside the clip range's interior and outside it
        for p in actor.parameters():
            p.add_(0.05 * torch.randn_like(p, generator=torch.Generator().manual_seed(2)))
    params = trainable(actor)
    theta = get_flat(params).clone()

    def happo_loss() -> torch.Tensor:
        return weighted_clipped_loss(actor.distribution(data.obs).log_prob(data.act), data.logp, data.adv, M, 0.2)

    def surr(adv: torch.Tensor) -> torch.Tensor:
        return (torch.exp(actor.distribution(data.obs).log_prob(data.act) - data.logp) * M * adv).mean()

    def fd(fn) -> np.ndarray:
        out, h = np.zeros(theta.numel()), 1e-6
        with torch.no_grad():
            for i in range(theta.numel()):
                e = torch.zeros_like(theta)
                e[i] = h
                set_flat(params, theta + e)
                up = float(fn())
                set_flat(params, theta - e)
                out[i] = (up - float(fn())) / (2 * h)
            set_flat(params, theta)
        return out

    loss = happo_loss()
    grad = torch.autograd.grad(loss, params)
    np.testing.assert_allclose(torch.cat([g.reshape(-1) for g in grad]).numpy(), fd(happo_loss), atol=1e-7,
                               rtol=1e-5)
    constraint = constraint_value(batch.episodes, 4.0, "undiscounted", 1.0)
    sd = build_surrogates(actor, weighted_batch(data, M), constraint, 0.1)
    np.testing.assert_allclose(sd.g, fd(lambda: surr(data.adv)), atol=1e-7, rtol=1e-5)
    np.testing.assert_allclose(sd.b, fd(lambda: surr(data.adv_c)), atol=1e-7, rtol=1e-5)


def test_stacked_critic_values_equal_the_critics():
    """The sampler's one batched forward of every agent's centralised critics gives each agent's reward and
    cost values as its own critic modules do. Catches a stacking order mix-up (agent or reward/cost swapped)."""
    policy, batch, _ = real_batch(steps=10, num_envs=2)
    from cmdp.multi_agent.envs import make_parallel_envs
    from cmdp.multi_agent.sampler import MultiAgentCollector
    from cmdp.multi_agent.trainer import make_normalizers

    with torch.no_grad():  # distinct critics, so a swap shows
        for p in policy.parameters():
            p.add_(0.3 * torch.randn_like(p))
    envs = make_parallel_envs("SafeTwoAgentTabular-v0", 1)
    collector = MultiAgentCollector(envs, policy, make_normalizers(envs[0], policy.agents, False), 1.0, 0.9, 0.9, 0)
    collector.critic_stack.pack()
    state = batch.critic_obs[policy.agents[0]][:7].numpy()
    got = collector._values({}, state)
    for i, a in enumerate(policy.agents):
        with torch.no_grad():
            np.testing.assert_allclose(got[0, i], policy[a].reward_critic(torch.from_numpy(state)).numpy(), rtol=1e-5,
                                       atol=1e-6)
            np.testing.assert_allclose(got[1, i], policy[a].cost_critic(torch.from_numpy(state)).numpy(), rtol=1e-5,
                                       atol=1e-6)
