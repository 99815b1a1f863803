"""The backtracking line search (cmdp/algorithms/line_search.py) as a unit, on a hand-made batch of a Gaussian
actor: every measured value is checked against the closed-form Gaussian KL and log-density written out here
(not cmdp's surrogate code), and every accept/reject decision against the first trial those numbers pass."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from _fixed_batches import box_batch

from cmdp.algorithms.line_search import Acceptance, line_search
from cmdp.surrogates import SurrogateValues, get_flat, set_flat, trainable

torch.set_num_threads(1)


def gaussian_parts(params: torch.Tensor, act_dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(mean, std) [N, act_dim] from the actor's stacked (mean, log_std) output."""
    return params[:, :act_dim], params[:, act_dim:].exp()


def closed_form(agent, batch, theta: torch.Tensor, x: np.ndarray, fraction: float,
                adv: torch.Tensor | None = None) -> tuple[float, list[float], float]:
    """(reward surrogate, cost surrogates, mean KL(old || new)) at theta + fraction x, by hand: the diagonal
    Gaussian KL sum_d [log(s'/s) + (s^2 + (m - m')^2) / (2 s'^2) - 1/2] and log-density ratio."""
    params = trainable(agent.actor)
    set_flat(params, theta + fraction * torch.as_tensor(x, dtype=theta.dtype))
    act_dim = batch.act.shape[1]
    with torch.no_grad():
        mean1, std1 = gaussian_parts(agent.actor.dist_params(batch.obs), act_dim)
    set_flat(params, theta)
    mean0, std0 = gaussian_parts(batch.old_params, act_dim)
    kl = (torch.log(std1 / std0) + (std0**2 + (mean0 - mean1) ** 2) / (2 * std1**2) - 0.5).sum(1).mean()

    def logp(mean, std):
        z = (batch.act - mean) / std
        return (-0.5 * z**2 - torch.log(std) - 0.5 * math.log(2 * math.pi)).sum(1)

    ratio = torch.exp(logp(mean1, std1) - logp(mean0, std0))
    adv = batch.adv if adv is None else adv
    costs = batch.adv_c if batch.adv_c.ndim == 2 else batch.adv_c[:, None]
    cost_values = ((ratio[:, None] * costs).mean(0) - costs.mean(0)).tolist()
    return float((ratio * adv).mean() - adv.mean()), cost_values, float(kl)


def step(n: int, size: float, seed: int = 0) -> np.ndarray:
    x = np.random.default_rng(seed).standard_normal(n)
    return size * x / np.linalg.norm(x)


@pytest.fixture
def setup():
    batch, agent = box_batch(n=96, seed=1)
    theta = get_flat(trainable(agent.actor)).clone()
    return batch, agent, theta


def test_accepts_the_first_trial_whose_closed_form_kl_passes(setup):
    """Catches an off-by-one in the backtracking (fraction coef^(j+1), steps counted from 1), a KL measured
    the other way round (KL(new || old)) and parameters left at some other trial than the accepted one."""
    batch, agent, theta = setup
    x, coef = step(theta.numel(), 1.5), 0.8
    kls = [closed_form(agent, batch, theta, x, coef**j)[2] for j in range(30)]
    bound = 0.5 * (kls[6] + kls[7])  # trials 0..6 break it, trial 7 is the first inside
    assert all(k > bound for k in kls[:7]) and kls[7] <= bound
    result = line_search(agent, batch, x, Acceptance(kl_max=bound, reward_gain=False), coef, 30)
    assert result.accepted and result.steps == 7 and result.reject == "kl"
    assert result.fraction == coef**7
    moved = get_flat(trainable(agent.actor))
    torch.testing.assert_close(moved, theta + coef**7 * torch.as_tensor(x, dtype=theta.dtype))
    reward, costs, kl = closed_form(agent, batch, theta, x, coef**7)
    assert result.applied.kl == pytest.approx(kl, rel=1e-5)
    assert result.applied.reward == pytest.approx(reward, rel=1e-4, abs=1e-7)
    assert result.applied.cost == pytest.approx(costs[0], rel=1e-4, abs=1e-7)
    full_reward, _, full_kl = closed_form(agent, batch, theta, x, 1.0)
    assert result.full_step.kl == pytest.approx(full_kl, rel=1e-5)
    assert result.full_step.reward == pytest.approx(full_reward, rel=1e-4, abs=1e-7)


def test_reverts_to_the_old_parameters_bit_for_bit_when_no_trial_passes(setup):
    """Catches a search that leaves the last (rejected) trial applied, or restores theta with rounding
    (theta + f x - f x), and a result that reports a fraction or surrogates of a step it did not keep."""
    batch, agent, theta = setup
    x = step(theta.numel(), 0.5, seed=2)
    result = line_search(agent, batch, x, Acceptance(kl_max=-1.0), 0.8, 7)
    assert not result.accepted and result.steps == 7 and result.fraction == 0.0 and result.reject == "kl"
    assert torch.equal(get_flat(trainable(agent.actor)), theta)
    assert result.applied == SurrogateValues(0.0, 0.0, 0.0, (0.0,))
    assert result.full_step.kl == pytest.approx(closed_form(agent, batch, theta, x, 1.0)[2], rel=1e-5)


def test_the_reward_rule_uses_the_advantage_it_is_given(setup):
    """Catches a line search that measures the reward surrogate on ``batch.adv`` although the update's
    objective is another advantage (TRPO-L's Lagrangian one): with -A a step that helps A must be refused."""
    batch, agent, theta = setup
    x = step(theta.numel(), 0.05, seed=3)
    reward, _, _ = closed_form(agent, batch, theta, x, 1.0)
    x = x if reward > 0 else -x  # a step that improves the surrogate on batch.adv
    rule = Acceptance(kl_max=1.0, reward_gain=True)
    assert line_search(agent, batch, x, rule, 0.8, 1).accepted
    set_flat(trainable(agent.actor), theta)
    result = line_search(agent, batch, x, rule, 0.8, 1, adv=-batch.adv)
    assert not result.accepted and result.reject == "reward"
    assert result.full_step.reward == pytest.approx(closed_form(agent, batch, theta, x, 1.0, adv=-batch.adv)[0],
                                                    rel=1e-4, abs=1e-7)


def test_each_cost_surrogate_is_held_to_its_own_bound(setup):
    """Catches m cost bounds checked against the sum of the cost surrogates (or only the first): the search
    must backtrack until the second constraint's closed-form surrogate is within its own bound."""
    batch, agent, theta = setup
    gen = torch.Generator().manual_seed(5)
    batch = dataclasses.replace(batch, adv_c=torch.randn(len(batch), 2, generator=gen))
    x, coef = step(theta.numel(), 0.3, seed=4), 0.8
    costs = [closed_form(agent, batch, theta, x, coef**j)[1] for j in range(20)]
    x = x if costs[0][1] > 0 else -x  # the full step raises cost surrogate 1
    costs = [closed_form(agent, batch, theta, x, coef**j)[1] for j in range(20)]
    top = 0.5 * (costs[2][1] + costs[3][1])  # trials 0..2 raise it above the bound, trial 3 does not
    assert all(c[1] > top for c in costs[:3]) and costs[3][1] <= top
    rule = Acceptance(kl_max=1.0, cost_rise_max=(math.inf, top), reward_gain=False)
    result = line_search(agent, batch, x, rule, coef, 20)
    assert result.accepted and result.steps == 3 and result.reject == "cost 1"
    assert result.applied.costs == pytest.approx(costs[3], rel=1e-4, abs=1e-7)
    assert result.applied.cost == pytest.approx(sum(costs[3]), rel=1e-4, abs=1e-7)


def test_acceptance_rules():
    """Catches a reordered or inverted check in Acceptance.rejects (KL first, then cost, then reward)."""
    rule = Acceptance(kl_max=0.01, cost_rise_max=0.002, reward_gain=True)
    assert rule.rejects(SurrogateValues(0.1, 0.001, 0.005)) == ""
    assert rule.rejects(SurrogateValues(0.1, 0.001, 0.02)) == "kl"
    assert rule.rejects(SurrogateValues(0.1, 0.003, 0.005)) == "cost"
    assert rule.rejects(SurrogateValues(-0.1, 0.001, 0.005)) == "reward"
    assert rule.rejects(SurrogateValues(math.nan, 0.0, 0.0)) == "non-finite surrogate"
    relaxed = Acceptance(kl_max=0.01, cost_rise_max=None, reward_gain=False)
    assert relaxed.rejects(SurrogateValues(-0.1, 10.0, 0.005)) == ""


@pytest.mark.parametrize(("c", "rise", "gain"), [
    (0.3, 0.0, False),               # infeasible: the cost may not rise, the reward may fall
    (-0.2, 0.2, True),               # feasible: a rise up to the slack, no loss of reward
    (0.0, 0.0, True),                # on the boundary counts as feasible
    (np.array([-0.1, 0.2]), (0.1, 0.0), False),
    (np.array([-0.1, -0.2]), (0.1, 0.2), True),
])
def test_the_constrained_rule_from_the_constraint_values(c, rise, gain):
    """Catches a sign slip in CPO's/PCPO's rule (a bound of max(c, 0) instead of max(-c, 0)) or a reward
    check that is on when any (not every) constraint is satisfied; hand-worked numbers."""
    rule = Acceptance.for_constraints(c, kl_max=0.02)
    assert rule.kl_max == 0.02 and rule.reward_gain is gain
    assert isinstance(rule.cost_rise_max, type(rise)) and rule.cost_rise_max == pytest.approx(rise)
