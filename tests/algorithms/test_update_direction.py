"""One update of every registered algorithm on a fixed batch moves its surrogate the right way: with the
constraint far from binding the reward surrogate mean(r A) - mean(A) rises; with it violated and the cost
term in charge (a large multiplier, or the constraint of CPO / PCPO / P3O) the cost surrogate falls. Both
are measured here from the actor's log-probabilities, not from the algorithm's own metrics. A sign-flipped
loss, advantage or step (which exit-0-and-finite-columns checks would pass) fails one of the two."""

from __future__ import annotations

import copy

import pytest
import torch
from _fixed_batches import box_batch

from cmdp.algorithms import ALGORITHMS, algorithm_class
from cmdp.config import TrainConfig, build

torch.set_num_threads(1)
FAST = {"actor_lr": 3e-3, "update_iters": 3, "cup_update_iters": 3, "critic_iters": 1, "minibatch_size": 32}
# the settings that put the cost term in charge when the constraint is violated
COST_IN_CHARGE = {"ppo_lag": {"lagrangian_init": 50.0}, "trpo_lag": {"lagrangian_init": 50.0},
                  "cppo_pid": {"lagrangian_init": 50.0}, "focops": {"nu_init": 2.0},
                  "cup": {"nu_init": 2.0}, "p3o": {}, "cpo": {}, "pcpo": {}}


def surrogates_after(algo: str, cost_limit: float, settings: dict) -> tuple[float, float]:
    batch, agent = box_batch(n=256, seed=11, ep_cost=7.0)
    agent = copy.deepcopy(agent)
    cls = algorithm_class(algo)
    fields = set(cls.Config.__dataclass_fields__)
    cfg = build(cls.Config, {k: v for k, v in {**FAST, **settings}.items() if k in fields})
    run = TrainConfig(algo=algo, task="TinyCMDP-v0", total_steps=2560, steps_per_epoch=256, cost_limit=cost_limit)
    cls(agent, cfg, run).update(batch)
    with torch.no_grad():
        ratio = torch.exp(agent.actor.distribution(batch.obs).log_prob(batch.act) - batch.logp)
    reward = float((ratio * batch.adv).mean() - batch.adv.mean())
    cost = float((ratio * batch.adv_c).mean() - batch.adv_c.mean())
    return reward, cost


SINGLE_AGENT = [name for name in ALGORITHMS if not algorithm_class(name).multi_agent]  # multi-agent: tests/multi_agent


@pytest.mark.parametrize("algo", SINGLE_AGENT)
def test_update_raises_the_reward_surrogate_when_the_constraint_is_slack(algo):
    reward, _ = surrogates_after(algo, cost_limit=1e6, settings={})
    assert reward > 1e-3, reward


@pytest.mark.parametrize("algo", [name for name in SINGLE_AGENT if name in COST_IN_CHARGE])
def test_update_lowers_the_cost_surrogate_when_the_constraint_is_violated(algo):
    _, cost = surrogates_after(algo, cost_limit=0.0, settings=COST_IN_CHARGE[algo])
    assert cost < -1e-3, cost
