"""PPO-Lagrangian with its default multiplier rule (Adam on -lam (J_c - d), init 0.001, lr 0.035) learns the
constrained optimum of Garnet-v0, scored exactly (dense policy evaluation of the actor's action probabilities
in each one-hot state) against the occupancy LP, as tests/algorithms/test_second_order_learning.py scores the
second-order methods.

Garnet-v0 (10 states, 3 actions): LP reward 7.336 at the limit 4.610; the unconstrained optimum pays 7.952
at cost 6.189, the uniform policy 5.459 at 5.146, and the LP's multiplier is 1.19 (in the units of the raw
advantages; PPO-L's lam weighs the centred cost advantage against the standardised reward advantage, so
its lam turns the cost at about 0.4-0.5 here).

Why Garnet and not TinyCMDP: on the fork every binding limit has the same Lagrangian tipping point
(lam* = 0.7), so a lam above it sends the whole policy to the safe lane and saturates the fork's softmax
(docs/algorithms.md section 16). On Garnet the over-safe side is a trap as well, only a shallower one: without
an entropy bonus the measured runs sat at cost 4.0-4.1 (reward 6.6) for 40 epochs after lam had returned to 0.
The small entropy bonus keeps the softmax from saturating, so the policy follows lam back; the slow Adam
multiplier makes one cycle in about 60 epochs, so the score is the mixture of the last ``AVERAGE`` epochs'
policies (a Lagrangian method converges in the average; its last iterate circles the saddle point).

Measured (this configuration; mean of the last 30 epochs' exact scores; reward - LP reward, cost - limit):
seed 0 +0.045 / +0.122, seed 1 -0.097 / -0.014 (lam peaks at 0.49 / 0.55 at epoch 19 / 21, is back at 0 by
epoch 43 / 46, and rises again once the cost is over the limit). Over the last 40 epochs the over-safe half
of the cycle weighs more (-0.097 / -0.253 reward), over the last 10 the over-the-limit end (+0.15 / +0.18 reward,
+0.22 / +0.20 cost). The same run with the multiplier frozen at its init (lagrangian_lr 1e-9, seed 0) is
1.61 over the limit over its last 30 epochs (reward +0.45); the over-safe trap the entropy bonus avoids sits
at reward 6.6 (0.7 under the LP's). The tolerances below (0.3 on the reward, 0.3 on the cost) leave at least
0.18 of margin on both seeds; the frozen multiplier's excess cost is 5x the cost tolerance, the trap's
reward gap 2x the reward tolerance.
"""

from __future__ import annotations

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

TASK = "Garnet-v0"
EPOCHS = 80
STEPS_PER_ENV = 500  # x 8 envs: 4000 steps (about 400 episodes) per epoch
AVERAGE = 30  # epochs whose policies' exact scores are averaged
# the multiplier rule, its init and its lr are left at PPO-L's defaults (adam, 0.001, 0.035); the rest makes
# 80 epochs fit in about a minute: large minibatches, few passes, a faster actor and critics
SETTINGS = {"update_iters": 5, "minibatch_size": 256, "actor_lr": 3e-3, "critic_lr": 3e-3, "entropy_coef": 0.01}


def learn(seed: int = 0) -> tuple[np.ndarray, list[float], object]:
    """Train PPO-L; return the exact (reward, cost) after every epoch [EPOCHS, 2], the multipliers, the CMDP."""
    cmdp = gym.make(TASK).unwrapped.cmdp
    torch.manual_seed(seed)
    envs = make_vector_env(TASK, 8)
    agent = make_actor_critic(envs.single_observation_space, envs.single_action_space, (16,))
    collector = Collector(envs, agent, IdentityNormalizer(envs.single_observation_space.shape), 1.0, 0.95, 0.95,
                          seed=seed)
    cls = algorithm_class("ppo_lag")
    train = TrainConfig(algo="ppo_lag", task=TASK, seed=seed, num_envs=8, gamma=1.0, cost_limit=cmdp.cost_limit,
                        total_steps=EPOCHS * 8 * STEPS_PER_ENV, steps_per_epoch=8 * STEPS_PER_ENV)
    config = build(cls.Config, SETTINGS)
    # the defaults: Adam, init 0.001, lagrangian_lr 0 (= the rule's own, 0.035)
    assert (config.multiplier_rule, config.lagrangian_init, config.lagrangian_lr) == ("adam", 0.001, 0.0)
    algorithm = cls(agent, config, train)
    eye = torch.eye(cmdp.n_states)
    scores, lams = [], []
    for _ in range(EPOCHS):
        lams.append(algorithm.update(collector.collect(STEPS_PER_ENV))["multiplier"])
        with torch.no_grad():
            probs = agent.actor.distribution(eye).probs.double().numpy()
        probs /= probs.sum(axis=1, keepdims=True)
        scores.append(evaluate_policy(cmdp.P, cmdp.R, cmdp.C, cmdp.rho0, cmdp.gamma, probs))
    envs.close()
    return np.array(scores), lams, cmdp


REWARD_TOL = 0.3  # |mean reward - LP reward| (LP 7.336; unconstrained 7.952; the over-safe trap 6.6)
COST_TOL = 0.3  # mean cost - limit (limit 4.610; the frozen multiplier is 1.61 over it)


@pytest.mark.slow
def test_ppo_lag_with_adam_multiplier_reaches_the_lp_optimum():
    """The mixture of the last AVERAGE epochs' policies is within REWARD_TOL of the LP reward and within
    COST_TOL over the limit, and lam rose and came back down.

    Bugs it catches: a multiplier that never moves (its update dropped or its lr lost: cost 1.6 over the
    limit); a sign error in the multiplier's gradient (lam stays at 0: the same); lam that only grows or
    never unwinds (Adam's moments or the clamp mishandled: the policy stays over-safe, reward ~0.7 short);
    a Lagrangian advantage that drops A_c or flips its sign (the cost never turns).
    About a minute on one core."""
    scores, lams, cmdp = learn()
    lp = solve_cmdp_lp(cmdp.P, cmdp.R, cmdp.C, cmdp.rho0, cmdp.gamma, cmdp.cost_limit)
    reward, cost = scores[-AVERAGE:].mean(axis=0)
    assert abs(reward - lp.reward_return) <= REWARD_TOL, (reward, cost, lp.reward_return)
    assert cost <= cmdp.cost_limit + COST_TOL, (reward, cost, cmdp.cost_limit)
    peak = int(np.argmax(lams))
    assert lams[peak] > 0.2, lams  # it moved: 0.49 / 0.55 measured, the init is 0.001
    assert min(lams[peak:]) < 0.5 * lams[peak], lams  # and came back down once the cost was under the limit
