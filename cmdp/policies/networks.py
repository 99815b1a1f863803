"""Actors and critics: small MLPs in torch.

Shapes: observations are ``[N, obs_dim]`` float32 tensors (already normalised), actions ``[N, act_dim]``
(Box) or ``[N]`` int64 (Discrete). Every distribution's ``log_prob`` and KL are per sample ``[N]``, summed
over action dimensions (a diagonal Gaussian's KL is a sum over dims, not a mean: SafePO's defect).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from torch import nn
from torch.distributions import Categorical, Distribution, Independent, Normal

from cmdp.errors import BadInputError
from cmdp.policies.diag_gaussian import DiagGaussian

ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU}


def mlp(sizes: list[int], activation: str = "tanh", output_gain: float = 1.0) -> nn.Sequential:
    """An MLP with orthogonal init (gain sqrt(2) hidden, ``output_gain`` last layer) and zero biases."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        linear = nn.Linear(sizes[i], sizes[i + 1])
        last = i == len(sizes) - 2
        nn.init.orthogonal_(linear.weight, gain=output_gain if last else np.sqrt(2))
        nn.init.zeros_(linear.bias)
        layers.append(linear)
        if not last:
            layers.append(ACTIVATIONS[activation]())
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """A stochastic policy: an MLP ``net`` whose output ``params_from_output`` turns into distribution parameters
    ``[N, k]``, from which ``distribution_from_params`` rebuilds the policy (so old policies can be stored per
    sample and sliced into minibatches)."""

    net: nn.Sequential

    def params_from_output(self, out: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def dist_params(self, obs: torch.Tensor) -> torch.Tensor:
        return self.params_from_output(self.net(obs))

    def distribution_from_params(self, params: torch.Tensor) -> Distribution:
        raise NotImplementedError

    def distribution(self, obs: torch.Tensor) -> Distribution:
        return self.distribution_from_output(self.net(obs))

    def distribution_from_output(self, out: torch.Tensor) -> Distribution:
        """The distribution for the MLP's output ``out [N, out]`` (``distribution_from_params`` of
        ``params_from_output``: the form the stored old policies take)."""
        return self.distribution_from_params(self.params_from_output(out))

    def head_distribution(self, out: torch.Tensor) -> Distribution:
        """The distribution for the MLP's output ``out`` in the fewest operations (the fast update engine's
        loss head); the same distribution as ``distribution_from_output(out)``, not bit for bit."""
        return self.distribution_from_output(out)

    def deterministic_action(self, obs: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError


class GaussianActor(Actor):
    """Diagonal Gaussian with a state-independent log-std (initialised to ``log_std_init``).

    ``dist_params`` is ``[N, 2 act_dim]``: the mean, then the log-std broadcast to every state.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], activation: str,
                 log_std_init: float = 0.0) -> None:
        super().__init__()
        self.act_dim = act_dim
        self.net = mlp([obs_dim, *hidden, act_dim], activation, output_gain=0.01)  # the mean
        self.log_std = nn.Parameter(torch.full((act_dim,), float(log_std_init)))

    def params_from_output(self, out: torch.Tensor) -> torch.Tensor:
        return torch.cat([out, self.log_std.expand_as(out)], dim=-1)

    def distribution_from_params(self, params: torch.Tensor) -> Distribution:
        mean, log_std = params.split(self.act_dim, dim=-1)
        return Independent(Normal(mean, log_std.exp(), validate_args=False), 1, validate_args=False)

    def head_distribution(self, out: torch.Tensor) -> Distribution:
        return DiagGaussian(out, self.log_std)

    def deterministic_action(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)


class CategoricalActor(Actor):
    """Softmax policy over ``n_actions`` discrete actions; ``dist_params`` are the logits ``[N, n_actions]``."""

    def __init__(self, obs_dim: int, n_actions: int, hidden: tuple[int, ...], activation: str) -> None:
        super().__init__()
        self.net = mlp([obs_dim, *hidden, n_actions], activation, output_gain=0.01)  # the logits

    def params_from_output(self, out: torch.Tensor) -> torch.Tensor:
        return out

    def distribution_from_params(self, params: torch.Tensor) -> Distribution:
        return Categorical(logits=params, validate_args=False)

    def deterministic_action(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs).argmax(dim=-1)


class Critic(nn.Module):
    """State-value function ``V(s)``: ``[N, obs_dim] -> [N]``; with ``outputs = m > 1``, m value heads on one
    trunk (the cost critic of m constraints): ``[N, obs_dim] -> [N, m]``."""

    def __init__(self, obs_dim: int, hidden: tuple[int, ...], activation: str, outputs: int = 1) -> None:
        super().__init__()
        self.outputs = outputs
        self.net = mlp([obs_dim, *hidden, outputs], activation, output_gain=1.0)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        out = self.net(obs)
        return out.squeeze(-1) if self.outputs == 1 else out


class ActorCritic(nn.Module):
    """The actor with its reward critic and cost critic."""

    def __init__(self, actor: Actor, reward_critic: Critic, cost_critic: Critic) -> None:
        super().__init__()
        self.actor = actor
        self.reward_critic = reward_critic
        self.cost_critic = cost_critic

    @torch.inference_mode()
    def step(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sample actions for a batch of states: (action, log_prob [N], value [N], cost_value [N])."""
        dist = self.actor.distribution(obs)
        act = dist.sample()
        return act, dist.log_prob(act), self.reward_critic(obs), self.cost_critic(obs)

    @torch.inference_mode()
    def values(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.reward_critic(obs), self.cost_critic(obs)


def mean_kl(old: Distribution, new: Distribution) -> torch.Tensor:
    """KL(old || new), summed over action dimensions, averaged over states (a scalar tensor)."""
    return torch.distributions.kl_divergence(old, new).mean()


def make_actor_critic(obs_space: gym.Space, act_space: gym.Space, hidden: tuple[int, ...] = (64, 64),
                      activation: str = "tanh", log_std_init: float = 0.0, n_costs: int = 1) -> ActorCritic:
    """Build the actor (Gaussian for Box actions, categorical for Discrete) and both critics; the cost critic has
    one value head per constraint (``n_costs``)."""
    if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
        raise BadInputError(f"observation space must be a flat Box, got {obs_space}")
    obs_dim = int(obs_space.shape[0])
    if isinstance(act_space, gym.spaces.Box):
        actor: Actor = GaussianActor(obs_dim, int(np.prod(act_space.shape)), hidden, activation, log_std_init)
    elif isinstance(act_space, gym.spaces.Discrete):
        actor = CategoricalActor(obs_dim, int(act_space.n), hidden, activation)
    else:
        raise BadInputError(f"action space must be Box or Discrete, got {act_space}")
    return ActorCritic(actor, Critic(obs_dim, hidden, activation), Critic(obs_dim, hidden, activation, n_costs))
