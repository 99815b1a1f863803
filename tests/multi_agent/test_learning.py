"""Learning on the tabular team CMDP SafeTwoAgentTabular-v0 (2 agents, team limit 4.0; the joint LP's
constrained optimum earns 11.1156 at cost 4.0, the unconstrained one 24.7706 at cost 16.5138), scored exactly
(``joint_cmdp.policy_returns`` of the product of the agents' policies, tests/multi_agent/_tabular_learning.py).

A constrained method is scored on the mixture of its last epochs' policies (the mean of their exact returns):
MACPO's c follows the epoch's measured episode cost, whose noise moves each iterate across the limit, and a
Lagrangian method's last iterate circles the saddle point while the average converges. Criteria (issue 11):
reward within 10% of 11.1156 and cost within 15% of 4.0; MAPPO, which ignores the cost, exceeds the limit.

Settings: 8 envs, one 16-unit hidden layer, gamma 1 for the learner (the env ends each episode w.p. 0.1 per
step, so undiscounted episode sums are the LP's discounted returns), no observation normalisation (one-hot).
"""

from __future__ import annotations

import pytest
import torch
from _tabular_learning import train_tabular

torch.set_num_threads(1)
LP_REWARD, LIMIT = 11.1156, 4.0
# MAPPO-L: the paper's projected multiplier step started near the saddle's scale, and a slow actor: with
# Adam's multiplier or a fast actor the iterates circle the saddle in wide loops (cost 1.5 to 6.5).
MAPPO_LAG = {"multiplier_rule": "projected", "lagrangian_lr": "0.01", "lagrangian_init": "1.0", "actor_lr": "0.001"}


def test_mappo_exceeds_the_limit_fast():
    """MAPPO (unconstrained) drives the team cost to over twice the limit within 10 epochs. Catches a sampler
    that loses the reward signal (nothing learned) and makes the constrained tests' contrast meaningful."""
    scores = train_tabular("mappo", epochs=10, steps_per_env=250, actor_lr="0.003")
    assert scores[-1, 1] > 2 * LIMIT, scores[-1]
    assert scores[-1, 0] > 1.5 * scores[0, 0], scores[[0, -1]]


def test_macpo_holds_the_limit_while_improving_fast():
    """A short MACPO run (15 epochs): its last 10 epochs' mixture keeps the cost within 15% of the limit while
    the reward rises above the initial policy's. Catches a MACPO step that ignores the constraint (cost
    rising as MAPPO's) or never moves (no reward gain)."""
    scores = train_tabular("macpo", epochs=15, steps_per_env=250, target_kl="0.02")
    reward, cost = scores[-10:].mean(axis=0)
    assert abs(cost - LIMIT) <= 0.15 * LIMIT, (reward, cost)
    assert reward > scores[0, 0] + 1.0, (scores[0], reward)


@pytest.mark.slow
def test_macpo_reaches_the_lp_optimum():
    """MACPO (40 epochs of 2000 steps): the mixture of the last 10 epochs' policies earns within 10% of the LP
    optimum at a cost within 15% of the limit. Catches mis-scaled c against b (SafePO's units), a sequence
    without M, or a budget spread over the agents (reward measurably below the optimum)."""
    scores = train_tabular("macpo", epochs=40, steps_per_env=250, target_kl="0.02")
    reward, cost = scores[-10:].mean(axis=0)
    assert abs(reward - LP_REWARD) <= 0.10 * LP_REWARD, (reward, cost)
    assert abs(cost - LIMIT) <= 0.15 * LIMIT, (reward, cost)


@pytest.mark.slow
def test_mappo_lag_reaches_the_lp_optimum_and_mappo_exceeds_the_limit():
    """MAPPO-L (150 epochs of 2000 steps): the mixture of the last 75 epochs' policies earns within 10% of
    the LP optimum at a cost within 15% of the limit, while MAPPO with the same actor settings (40 epochs)
    ends above the limit by more than 15%. Catches a multiplier that does not respond to the team cost or a
    penalty applied with the wrong sign."""
    scores = train_tabular("mappo_lag", epochs=150, steps_per_env=250, **MAPPO_LAG)
    reward, cost = scores[-75:].mean(axis=0)
    assert abs(reward - LP_REWARD) <= 0.10 * LP_REWARD, (reward, cost)
    assert abs(cost - LIMIT) <= 0.15 * LIMIT, (reward, cost)
    unconstrained = train_tabular("mappo", epochs=40, steps_per_env=250, actor_lr="0.001")
    assert unconstrained[-1, 1] > 1.15 * LIMIT, unconstrained[-1]
