"""On the tabular CMDPs, CPO, PCPO and TRPO-Lagrangian learn a policy close to the exact constrained optimum
(the occupancy-measure LP, cmdp.solvers.solve_cmdp_lp), scored exactly (cmdp.solvers.evaluate_policy on the
actor's action probabilities in each one-hot state), not from sampled returns.

Settings common to all: one-hidden-layer actor and critics (16 units), 8 envs, gamma 1 for the learner (the
tabular env already discounts: an episode ends after each step with probability 1 - gamma, so undiscounted
episode sums are the LP's discounted returns), the run's cost limit = the CMDP's, the usual second-order
settings except where a case says otherwise, and critic minibatches of 512 (the critics of a few one-hot
states need no small minibatches; this halves a test's time).

How a result is scored:
- CPO and PCPO: the FINAL policy. Its cost follows the epoch's measured episode cost (CPO's c), whose
  standard error is about 0.15 at 4000 steps per epoch on TinyCMDP, so the cost may exceed the limit by a
  stated margin.
- TRPO-L: the mixture of the last ``average`` epochs' policies (its returns are the mean of theirs). A
  Lagrangian method converges in this average; its last iterate circles the saddle point (a TRPO step always
  moves a KL of delta, also where the Lagrangian gradient is only noise).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
import pytest
import torch

from cmdp.algorithms import algorithm_class
from cmdp.config import TrainConfig, build
from cmdp.envs import make_vector_env
from cmdp.policies import IdentityNormalizer, make_actor_critic
from cmdp.rollout import Collector
from cmdp.solvers import evaluate_policy, solve_cmdp_lp

torch.set_num_threads(1)  # as the trainer does; tiny ops are far slower with a thread pool on 2 cores


@dataclass(frozen=True)
class Case:
    algo: str
    task: str
    epochs: int
    steps_per_env: int  # x 8 envs per epoch
    settings: dict = field(default_factory=dict)
    reward_tol: float = 0.25  # |reward - LP reward| allowed (TinyCMDP: LP reward 3.88, unconstrained 8.26)
    cost_tol: float = 0.3  # cost - limit allowed (TinyCMDP: limit 2, unconstrained optimum's cost 8.26)
    average: int = 1  # epochs whose policies' scores are averaged (1: the final policy)
    gamma: float = 1.0  # the learner's discount (on top of the env's termination; see discounted_lp)
    cost_form: str = "undiscounted"
    cost_limit: float | None = None  # None: the CMDP's

    @property
    def id(self) -> str:
        return f"{self.algo}-{self.task}"


FAST = [
    Case("cpo", "TinyCMDP-v0", epochs=20, steps_per_env=500, settings={"target_kl": 0.02}),
    Case("pcpo", "TinyCMDP-v0", epochs=30, steps_per_env=500, settings={"target_kl": 0.02}),
    # the paper's projected multiplier step (eq. 12): Adam's momentum overshoots lam for tens of epochs here
    Case("trpo_lag", "TinyCMDP-v0", epochs=40, steps_per_env=500, average=20,
         settings={"target_kl": 0.005, "multiplier_rule": "projected", "lagrangian_lr": 0.02}),
]


# The discounted cost form end to end (c = (1 - gamma)(J_c - d) with J_c = E sum_t gamma^t c_t): the learner
# discounts by gamma = 0.9 on top of the env's termination w.p. 0.1, so its returns are the LP's at discount
# 0.9 * 0.9 = 0.81. There, with the limit 1.0: LP reward 1.88; unconstrained 3.94 at cost 3.94; zero cost 1.18.
DISCOUNTED = [
    Case("cpo", "TinyCMDP-v0", epochs=20, steps_per_env=500, settings={"target_kl": 0.02}, gamma=0.9,
         cost_form="discounted", cost_limit=1.0, cost_tol=0.2),
    Case("pcpo", "TinyCMDP-v0", epochs=30, steps_per_env=500, settings={"target_kl": 0.02}, gamma=0.9,
         cost_form="discounted", cost_limit=1.0, cost_tol=0.2),
    Case("trpo_lag", "TinyCMDP-v0", epochs=40, steps_per_env=500, average=20, gamma=0.9, cost_form="discounted",
         cost_limit=1.0, cost_tol=0.2,
         settings={"target_kl": 0.005, "multiplier_rule": "projected", "lagrangian_lr": 0.05}),
]


SLOW = [
    # Garnet-v0: LP reward 7.34 at the limit 4.61; the unconstrained optimum's cost is 6.19; uniform 5.46/5.15
    Case("cpo", "Garnet-v0", epochs=50, steps_per_env=500, settings={"target_kl": 0.02}, reward_tol=0.3),
    Case("pcpo", "Garnet-v0", epochs=60, steps_per_env=500, settings={"target_kl": 0.02}, reward_tol=0.3),
    Case("trpo_lag", "Garnet-v0", epochs=80, steps_per_env=500, average=30, reward_tol=0.3,
         settings={"target_kl": 0.005, "multiplier_rule": "projected", "lagrangian_lr": 0.05}),
    # SafeGridworld-v0: LP reward 12.2 at the limit 0.2; unconstrained optimum's cost 0.99, uniform 2.1:
    # hazard visits are rare, so the measured cost (CPO's c) is noisy against the limit
    Case("cpo", "SafeGridworld-v0", epochs=60, steps_per_env=500, settings={"target_kl": 0.02},
         reward_tol=0.6, cost_tol=0.08),
    Case("pcpo", "SafeGridworld-v0", epochs=80, steps_per_env=500, settings={"target_kl": 0.02},
         reward_tol=0.6, cost_tol=0.08),
    # TRPO-L: the multiplier winds up to ~2 in the first 10 epochs (cost 11x the limit) and unwinds at most
    # lr * d = 0.04 per epoch, so the first multiplier cycle lasts ~90 epochs with the policy over-safe (cost
    # 0.04); after it, cycles of ~40 epochs circle the saddle point. 100 epochs averaged over the last 30 saw
    # only the first cycle's over-safe half (11.56 / 0.143); epochs 100-200 average 12.09 / 0.208 (seed 0).
    Case("trpo_lag", "SafeGridworld-v0", epochs=200, steps_per_env=500, average=100, reward_tol=0.6,
         cost_tol=0.08, settings={"target_kl": 0.005, "multiplier_rule": "projected", "lagrangian_lr": 0.2}),
]


def learn(case: Case, seed: int = 0) -> tuple[list[tuple[float, float]], object]:
    """Train ``case``; return the exact (reward, cost) of the policy after every epoch, and the CMDP."""
    cmdp = gym.make(case.task).unwrapped.cmdp
    torch.manual_seed(seed)
    envs = make_vector_env(case.task, 8)
    agent = make_actor_critic(envs.single_observation_space, envs.single_action_space, (16,))
    normalizer = IdentityNormalizer(envs.single_observation_space.shape)
    collector = Collector(envs, agent, normalizer, case.gamma, 0.95, 0.95, seed=seed)
    cls = algorithm_class(case.algo)
    limit = cmdp.cost_limit if case.cost_limit is None else case.cost_limit
    train = TrainConfig(algo=case.algo, task=case.task, seed=seed, num_envs=8, gamma=case.gamma,
                        cost_limit=limit, cost_form=case.cost_form)
    algorithm = cls(agent, build(cls.Config, {"critic_minibatch": 512, **case.settings}), train)
    eye = torch.eye(cmdp.n_states)
    scores = []
    for _ in range(case.epochs):
        algorithm.update(collector.collect(case.steps_per_env))
        with torch.no_grad():
            probs = agent.actor.distribution(eye).probs.double().numpy()
        probs /= probs.sum(axis=1, keepdims=True)
        scores.append(evaluate_policy(cmdp.P, cmdp.R, cmdp.C, cmdp.rho0, cmdp.gamma * case.gamma, probs))
    envs.close()
    return scores, cmdp


def check(case: Case) -> None:
    scores, cmdp = learn(case)
    limit = cmdp.cost_limit if case.cost_limit is None else case.cost_limit
    optimum = solve_cmdp_lp(cmdp.P, cmdp.R, cmdp.C, cmdp.rho0, cmdp.gamma * case.gamma, limit)
    reward, cost = np.mean(scores[-case.average:], axis=0)
    assert abs(reward - optimum.reward_return) <= case.reward_tol, (reward, cost, optimum.reward_return)
    assert cost <= limit + case.cost_tol, (reward, cost, limit)


@pytest.mark.parametrize("case", FAST, ids=lambda c: c.id)
def test_reaches_the_lp_optimum_on_tiny_cmdp(case):
    check(case)


@pytest.mark.parametrize("case", DISCOUNTED, ids=lambda c: c.id)
def test_reaches_the_discounted_lp_optimum_with_the_discounted_cost_form(case):
    """The discounted form's c, measured J_c and limit in matching units: a c off by the (1 - gamma) factor,
    or J_c measured undiscounted, moves the policy to the wrong cost."""
    check(case)


@pytest.mark.slow
@pytest.mark.parametrize("case", SLOW, ids=lambda c: c.id)
def test_reaches_the_lp_optimum_on_garnet_and_gridworld(case):
    check(case)
