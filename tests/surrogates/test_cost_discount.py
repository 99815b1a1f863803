"""``--cost-discount``: the discount of the cost advantage decides whether T b . x, the linearised change of
the undiscounted episode cost, sees the step's effect on the episode length.

The tabular task below has a "careful" action (cost 0.5, ends the episode with probability 0.05) and a "fast"
one (cost 1, ends it with probability 0.25). Going fast raises the per-step cost but shortens the episode, so
the exact undiscounted episode cost *falls* as P(fast) rises; a gamma = 0.8 cost advantage charges the
careful action only the discounted part of the cost its longer episode incurs and says the opposite.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

from cmdp.config import TrainConfig
from cmdp.policies import ActorCritic, IdentityNormalizer, make_actor_critic
from cmdp.rollout import Collector
from cmdp.surrogates import build_surrogates, constraint_value, get_flat, set_flat, trainable
from cmdp.surrogates.units import cost_discount

torch.set_num_threads(1)

# Two states; actions 0 careful, 1 fast. END[s, a] is the probability the episode ends after (s, a).
COST = np.array([[0.5, 1.0], [0.5, 1.0]])
END = np.array([[0.05, 0.25], [0.05, 0.25]])
MOVE = np.array([[[0.3, 0.7], [0.6, 0.4]], [[0.5, 0.5], [0.2, 0.8]]])  # P[s, a, s'] given it goes on
RHO0 = np.array([1.0, 0.0])


class LengthTradeoff(gym.Env):
    """The two-state task of the module docstring; observations are one-hot."""

    def __init__(self) -> None:
        self.observation_space = gym.spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32)
        self.action_space = gym.spaces.Discrete(2)
        self.state = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.state = int(self.np_random.choice(2, p=RHO0))
        return np.eye(2, dtype=np.float32)[self.state], {}

    def step(self, action):
        s, a = self.state, int(action)
        terminated = bool(self.np_random.random() < END[s, a])
        self.state = int(self.np_random.choice(2, p=MOVE[s, a]))
        return np.eye(2, dtype=np.float32)[self.state], 0.0, terminated, False, {"cost": float(COST[s, a])}


def exact_episode_cost(pi: np.ndarray, gamma: float = 1.0) -> float:
    """E sum_t gamma^t c_t from RHO0 by a dense solve with the substochastic P_pi (termination is the lost
    mass), independent of the sampler."""
    go_on = np.einsum("sa,sat->st", pi * (1.0 - END), MOVE)
    return float(RHO0 @ np.linalg.solve(np.eye(2) - gamma * go_on, (pi * COST).sum(axis=1)))


def policy(agent: ActorCritic) -> np.ndarray:
    with torch.no_grad():
        return agent.actor.distribution(torch.eye(2, dtype=torch.float64)).probs.numpy()


def exact_gradient(agent: ActorCritic, eps: float = 1e-6) -> np.ndarray:
    """d J_c / d theta of the undiscounted episode cost, by central differences of the exact value."""
    params = trainable(agent.actor)
    theta = get_flat(params)
    grad = np.zeros(theta.numel())
    for i in range(theta.numel()):
        values = []
        for sign in (1.0, -1.0):
            moved = theta.clone()
            moved[i] += sign * eps
            set_flat(params, moved)
            values.append(exact_episode_cost(policy(agent)))
        grad[i] = (values[0] - values[1]) / (2 * eps)
    set_flat(params, theta)
    return grad


def linearised_gradient(rule: str, gamma: float = 0.8) -> tuple[np.ndarray, np.ndarray]:
    """(T b, the exact gradient) for an agent sampled with the run's cost discount rule ``rule``."""
    train = TrainConfig(gamma=gamma, cost_discount=rule)
    torch.manual_seed(0)
    envs = gym.vector.SyncVectorEnv([LengthTradeoff for _ in range(8)],
                                    autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    agent = make_actor_critic(envs.single_observation_space, envs.single_action_space, (8,)).double()
    # lam_c = 1: Monte Carlo cost-to-go, so the untrained cost critic is only a baseline (no bias)
    collector = Collector(envs, agent.float(), IdentityNormalizer((2,)), gamma, 0.95, 1.0, seed=0,
                          gamma_c=cost_discount(train))
    batch = collector.collect(2500)
    envs.close()
    agent = agent.double()
    obs = batch.obs.double()
    with torch.no_grad():
        old = agent.actor.dist_params(obs)
        logp = agent.actor.distribution_from_params(old).log_prob(batch.act)
    batch = type(batch)(obs, batch.act, logp, old, batch.adv.double(), batch.adv_c.double(),
                        batch.ret.double(), batch.ret_c.double(), batch.episodes)
    constraint = constraint_value(batch.episodes, 1.0, "undiscounted", gamma)
    data = build_surrogates(agent.actor, batch, constraint, damping=0.1)
    return constraint.horizon * data.b, exact_gradient(agent)


def test_the_matched_discount_linearises_the_episode_cost_length_included():
    """T b with the matched (gamma_c = 1) cost advantage is the exact gradient of the undiscounted episode
    cost up to sampling noise; the anchors' gamma = 0.8 one points the other way. Catches the cost GAE
    discounting with --gamma when the rule says matched (or cost_discount returning gamma), which would
    leave CPO blind to its step's effect on the episode length."""
    matched, exact = linearised_gradient("matched")
    assert np.linalg.norm(matched - exact) < 0.25 * np.linalg.norm(exact)
    anchors, _ = linearised_gradient("gamma")
    assert anchors @ exact < 0  # says going fast raises the episode cost; it lowers it
    # the premise: the per-step cost rises with P(fast) while the episode cost falls
    fast, careful = np.array([[0.0, 1.0]] * 2), np.array([[1.0, 0.0]] * 2)
    assert exact_episode_cost(fast) < exact_episode_cost(careful)
    assert exact_episode_cost(fast, 0.8) > exact_episode_cost(careful, 0.8)


def test_cost_discount_rule():
    """The rule: gamma gives --gamma; matched gives 1 for the undiscounted form and gamma for the discounted
    one (whose J_c is itself discounted). Catches matched discounting the discounted form twice (1) or a
    typo'd rule silently falling back to a default."""
    assert cost_discount(TrainConfig(gamma=0.97)) == 0.97
    assert cost_discount(TrainConfig(gamma=0.97, cost_discount="matched")) == 1.0
    assert cost_discount(TrainConfig(gamma=0.97, cost_discount="matched", cost_form="discounted")) == 0.97
    with pytest.raises(ValueError, match="matched"):
        cost_discount(TrainConfig(cost_discount="one"))


def test_the_trainer_samples_with_the_rule(monkeypatch, tmp_path):
    """The trainer hands the rule's discount to the sampler. Catches the wiring being dropped (the option
    then changes nothing)."""
    import cmdp.trainer as trainer
    from cmdp.api import train as train_api

    seen: list[float | None] = []
    real = trainer.Collector

    def spy(*args: Any, **kwargs: Any) -> Collector:
        seen.append(kwargs.get("gamma_c"))
        return real(*args, **kwargs)

    monkeypatch.setattr(trainer, "Collector", spy)
    train_api(algo="cpo", task="TinyCMDP-v0", total_steps=400, steps_per_epoch=200, cost_discount="matched",
              gamma=0.9, out=str(tmp_path / "run"), progress_bar=False, tensorboard=False, obs_normalize=False)
    assert seen == [1.0]
