"""Several constraints in one run: on TwoCostFork-v0 (two cost channels, an LP optimum that binds both limits)
the m-constraint algorithms reach the two-constraint optimum, while the same algorithm given one constraint
breaks the other limit. Scored exactly (dense policy evaluation of the actor's action probabilities per
one-hot state) against the occupancy LP with two constraint rows, as tests/algorithms/test_second_order_learning.py
scores one constraint; a Lagrangian method by the mixture of its last epochs' policies (its last iterate circles
the saddle point), CPO by the mixture of its last 5 epochs' policies (its final policy follows the epoch's
sampled costs, whose noise at 4000 steps per epoch is about 0.1 here).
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
from cmdp.solvers import solve_cmdp_lp

torch.set_num_threads(1)
TASK = "TwoCostFork-v0"
KEYS = ("cost_a", "cost_b")


def learn(algo: str, keys: tuple[str, ...], epochs: int, steps_per_env: int, settings: dict,
          seed: int = 0) -> tuple[np.ndarray, object]:
    """Train ``algo`` on ``keys``; return the exact (reward, cost_a, cost_b) after every epoch ``[epochs, 3]``."""
    cmdp = gym.make(TASK).unwrapped.cmdp
    torch.manual_seed(seed)
    envs = make_vector_env(TASK, 8)
    agent = make_actor_critic(envs.single_observation_space, envs.single_action_space, (16,), n_costs=len(keys))
    collector = Collector(envs, agent, IdentityNormalizer(envs.single_observation_space.shape), 1.0, 0.95, 0.95,
                          seed=seed, cost_keys=keys)
    limits = tuple(cmdp.cost_limits[KEYS.index(k)] for k in keys)
    train = TrainConfig(algo=algo, task=TASK, seed=seed, num_envs=8, gamma=1.0, cost_keys=",".join(keys),
                        cost_limit=limits if len(limits) > 1 else limits[0], total_steps=epochs * 8 * steps_per_env,
                        steps_per_epoch=8 * steps_per_env)
    cls = algorithm_class(algo)
    algorithm = cls(agent, build(cls.Config, settings), train)
    eye = torch.eye(cmdp.n_states)
    scores = []
    for _ in range(epochs):
        algorithm.update(collector.collect(steps_per_env))
        with torch.no_grad():
            probs = agent.actor.distribution(eye).probs.double().numpy()
        probs /= probs.sum(axis=1, keepdims=True)
        reward, costs = cmdp.policy_returns(probs)
        scores.append((reward, *costs))
    envs.close()
    return np.array(scores), cmdp


def assert_two_constraint_optimum(reward: float, costs: np.ndarray, cmdp) -> None:
    lp = solve_cmdp_lp(cmdp.P, cmdp.R, cmdp.C, cmdp.rho0, cmdp.gamma, cmdp.cost_limits)
    limits = np.array(cmdp.cost_limits)
    assert abs(reward - lp.reward_return) <= 0.10 * lp.reward_return, (reward, costs, lp.reward_return)
    assert np.all(np.abs(costs - limits) <= 0.15 * limits), (reward, costs, limits)


PPO_LAG = {"update_iters": 5, "minibatch_size": 256, "multiplier_rule": "projected", "lagrangian_init": 0.0,
           "lagrangian_lr": 0.3, "lr_decay": False, "actor_lr": 3e-3, "critic_lr": 3e-3}


def test_ppo_lag_reaches_the_two_constraint_optimum_where_one_constraint_breaks_the_other():
    """Catches m constraints collapsing into one (a single multiplier, a summed cost, the wrong column of
    adv_c): the run must meet BOTH limits at the LP's reward, and the run constraining cost_a alone must
    break cost_b's limit (so the first result is the second constraint's doing)."""
    scores, cmdp = learn("ppo_lag", KEYS, 40, 250, PPO_LAG)
    reward, *costs = scores[-15:].mean(axis=0)
    assert_two_constraint_optimum(reward, np.array(costs), cmdp)
    alone, _ = learn("ppo_lag", ("cost_a",), 25, 250, PPO_LAG)
    reward_a, cost_a, cost_b = alone[-10:].mean(axis=0)
    assert cost_b > 2 * cmdp.cost_limits[1], (reward_a, cost_a, cost_b)


CPO = {"target_kl": 0.02, "critic_minibatch": 512}


@pytest.mark.slow
def test_cpo_with_a_conic_backend_reaches_the_two_constraint_optimum(capsys):
    """Catches CPO's m-constraint path (b [2, n], c [2], Clarabel chosen over the one-constraint analytic dual,
    a line search checking both costs) failing to hold either limit, and the one-constraint run (cost_a only)
    must break cost_b's limit."""
    scores, cmdp = learn("cpo", KEYS, 25, 500, CPO)
    assert "solver clarabel" in capsys.readouterr().out  # the notice: analytic takes one constraint
    reward, *costs = scores[-5:].mean(axis=0)
    assert_two_constraint_optimum(reward, np.array(costs), cmdp)
    alone, _ = learn("cpo", ("cost_a",), 25, 500, CPO)
    assert alone[-1][2] > 2 * cmdp.cost_limits[1], alone[-1]
