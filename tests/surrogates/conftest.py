"""Real batches for the surrogate tests: short rollouts on the tabular CMDPs (cheap) and a MuJoCo task."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from cmdp.batch import Batch
from cmdp.envs import make_vector_env
from cmdp.policies import ActorCritic, IdentityNormalizer, make_actor_critic
from cmdp.rollout import Collector

# One intra-op thread, as the trainer uses: on a shared 2-core machine torch's thread pool makes tiny
# tensor operations (one softmax per environment step) orders of magnitude slower.
torch.set_num_threads(1)


def collect(task: str, steps_per_env: int, num_envs: int = 2, hidden: tuple[int, ...] = (8,), seed: int = 0,
            gamma: float = 0.99, lam: float = 0.95, lam_c: float = 0.95,
            agent: ActorCritic | None = None) -> tuple[ActorCritic, Batch]:
    """An agent and one epoch of its experience on ``task``."""
    torch.manual_seed(seed)
    envs = make_vector_env(task, num_envs)
    if agent is None:
        agent = make_actor_critic(envs.single_observation_space, envs.single_action_space, hidden)
    collector = Collector(envs, agent, IdentityNormalizer(envs.single_observation_space.shape), gamma, lam,
                          lam_c, seed=seed)
    batch = collector.collect(steps_per_env)
    envs.close()
    return agent, batch


def as_float64(agent: ActorCritic, batch: Batch) -> tuple[ActorCritic, Batch]:
    """The agent and batch in float64, with logp and old_params recomputed so pi_k is the agent exactly."""
    agent = agent.double()
    obs = batch.obs.double()
    with torch.no_grad():
        old_params = agent.actor.dist_params(obs)
        act = batch.act.double() if batch.act.is_floating_point() else batch.act
        logp = agent.actor.distribution_from_params(old_params).log_prob(act)
    return agent, dataclasses.replace(batch, obs=obs, act=act, logp=logp, old_params=old_params,
                                      adv=batch.adv.double(), adv_c=batch.adv_c.double(),
                                      ret=batch.ret.double(), ret_c=batch.ret_c.double())


def surrogate_at(agent: ActorCritic, batch: Batch, adv: torch.Tensor, theta: torch.Tensor) -> float:
    """The surrogate mean(ratio adv) - mean(adv) with the actor's flat parameters set to ``theta`` (restored
    after): the function the finite-difference checks differentiate."""
    from cmdp.surrogates import get_flat, set_flat, surrogate, trainable

    params = trainable(agent.actor)
    saved = get_flat(params)
    set_flat(params, theta)
    with torch.no_grad():
        value = float(surrogate(agent.actor, batch, adv))
    set_flat(params, saved)
    return value


def perturb(agent: ActorCritic, scale: float, seed: int) -> None:
    """Move the actor's parameters randomly so the policy is not the near-uniform initial one."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in agent.actor.parameters():
            p.add_(scale * torch.randn(p.shape, generator=gen, dtype=p.dtype))


@pytest.fixture(scope="session")
def tiny_batch64() -> tuple[ActorCritic, Batch]:
    """TinyCMDP-v0, 2 x 300 steps, a one-hidden-layer actor moved off its initial point, in float64."""
    agent, _ = collect("TinyCMDP-v0", 1)
    perturb(agent, 0.5, seed=1)
    agent, batch = collect("TinyCMDP-v0", 300, agent=agent)
    return as_float64(agent, batch)


@pytest.fixture(scope="session")
def hopper_batch64() -> tuple[ActorCritic, Batch]:
    """SafetyHopperVelocity-v1, 2 x 200 steps, a Gaussian actor with hidden (8,), in float64."""
    agent, batch = collect("SafetyHopperVelocity-v1", 200)
    return as_float64(agent, batch)


@pytest.fixture(scope="session")
def big_tiny_batch64() -> tuple[ActorCritic, Batch]:
    """TinyCMDP-v0, 8 x 2500 steps (about 2000 episodes) of the initial actor, in float64. lam_c = 1 (Monte
    Carlo cost advantages), so b is unbiased whatever the untrained critic says; gamma = 1 because the tabular
    env already discounts by ending episodes with probability 1 - gamma."""
    agent, batch = collect("TinyCMDP-v0", 2500, num_envs=8, gamma=1.0, lam_c=1.0)
    return as_float64(agent, batch)


def exact_policy(actor, n_states: int) -> np.ndarray:
    """The actor's action probabilities [S, A] (float64) in each one-hot state."""
    with torch.no_grad():
        p = actor.distribution(torch.eye(n_states, dtype=torch.float64)).probs.numpy()
    return p / p.sum(axis=1, keepdims=True)


@pytest.fixture
def policy_of():
    return exact_policy
