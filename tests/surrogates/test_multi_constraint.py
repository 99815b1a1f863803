"""m constraints through the surrogates: each row b_i of b [m, n] is the gradient of constraint i's surrogate
(central finite differences), the cost surrogates are measured per column, and the CPO step with two
constraints built from real batches agrees with cvxpy (dense H) and between the reduced and dense forms."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from cmdp.envs import make_vector_env
from cmdp.policies import IdentityNormalizer, make_actor_critic
from cmdp.rollout import Collector
from cmdp.solvers import solve
from cmdp.surrogates import (
    ConstraintValue,
    build_surrogates,
    cpo_problem,
    dense_fisher,
    get_flat,
    natural_directions,
    predict,
    set_flat,
    surrogate_values,
    trainable,
)
from tests.surrogates.conftest import as_float64, perturb, surrogate_at

KEYS = ("cost_a", "cost_b")
DELTA, DAMPING = 0.01, 0.1


def two_cost_batch(task: str, keys: tuple[str, ...], steps: int, hidden=(8,)):
    torch.manual_seed(0)
    envs = make_vector_env(task, 2)
    agent = make_actor_critic(envs.single_observation_space, envs.single_action_space, hidden, n_costs=len(keys))
    perturb(agent, 0.5, seed=1)
    collector = Collector(envs, agent, IdentityNormalizer(envs.single_observation_space.shape), 0.99, 0.95, 0.95,
                          seed=0, cost_keys=keys)
    batch = collector.collect(steps)
    envs.close()
    return as_float64(agent, batch)


@pytest.fixture(scope="module")
def fork_batch():
    return two_cost_batch("TwoCostFork-v0", KEYS, 300)


@pytest.fixture(scope="module")
def hopper_like_batch():
    """A Gaussian policy on a MuJoCo navigation task, with two of its cost terms as the two constraints."""
    return two_cost_batch("SafetyPointGoal1-v0", ("cost_hazards", "cost"), 150)


def constraints(cs):
    return [ConstraintValue(c, 0.0, 1.0, c, "test") for c in cs]




@pytest.mark.parametrize("name", ["fork_batch", "hopper_like_batch"])
def test_each_b_row_matches_central_differences(name, request):
    """Catches b rows built from the wrong cost column (or from their sum): each b_i against finite differences
    of mean(ratio * adv_c[:, i]), and the rows differ from each other."""
    agent, batch = request.getfixturevalue(name)
    assert batch.adv_c.shape == (len(batch), 2) and batch.ret_c.shape == (len(batch), 2)
    data = build_surrogates(agent.actor, batch, constraints([0.1, -0.2]), DAMPING)
    assert data.b.shape == (2, data.n) and data.m == 2
    np.testing.assert_allclose(data.c, [0.1, -0.2])
    theta = get_flat(trainable(agent.actor))
    gen = np.random.default_rng(3)
    eps = 1e-5
    for i in range(2):
        assert np.linalg.norm(data.b[i]) > 1e-5  # not vacuous
        for _ in range(4):
            u = gen.standard_normal(theta.numel())
            step = torch.as_tensor(eps * u)
            fd = (surrogate_at(agent, batch, batch.adv_c[:, i], theta + step)
                  - surrogate_at(agent, batch, batch.adv_c[:, i], theta - step)) / (2 * eps)
            assert data.b[i] @ u == pytest.approx(fd, rel=1e-6, abs=1e-9 * np.linalg.norm(data.b[i]))
    assert np.linalg.norm(data.b[0] - data.b[1]) > 1e-3 * np.linalg.norm(data.b[0])


def test_cost_surrogates_are_measured_per_column(fork_batch):
    """Catches a line search that sees only the summed cost: after a step each measured cost surrogate equals
    mean(ratio * adv_c_i) - mean(adv_c_i) computed here, and their prediction b_i.x is first-order right."""
    agent, batch = fork_batch
    data = build_surrogates(agent.actor, batch, constraints([0.0, 0.0]), DAMPING)
    params = trainable(agent.actor)
    theta = get_flat(params)
    x = 1e-3 * data.b[1] / np.linalg.norm(data.b[1])
    set_flat(params, theta + torch.as_tensor(x))
    values = surrogate_values(agent.actor, batch)
    with torch.no_grad():
        ratio = torch.exp(agent.actor.distribution(batch.obs).log_prob(batch.act) - batch.logp)
    set_flat(params, theta)
    for i in range(2):
        direct = float((ratio * batch.adv_c[:, i]).mean() - batch.adv_c[:, i].mean())
        assert values.costs[i] == pytest.approx(direct, rel=1e-9)
    assert values.cost == pytest.approx(sum(values.costs))
    pred = predict(data, x)
    np.testing.assert_allclose(pred.costs, data.b @ x)
    assert values.costs[1] == pytest.approx(pred.costs[1], rel=1e-2)


@pytest.mark.parametrize("name", ["fork_batch", "hopper_like_batch"])
@pytest.mark.parametrize("cs", [(-1e-3, -1e-3), (0.02, -1e-3), (0.02, 0.02), (1e3, 1e3)],
                         ids=["both-slack", "one-violated", "both-violated", "infeasible"])
def test_two_constraint_cpo_agrees_with_cvxpy(name, cs, request):
    """Catches an m-constraint subproblem built or solved wrongly: Clarabel on the reduced problem (CG
    directions) against cvxpy on the dense one (explicit Fisher), from real batches."""
    agent, batch = request.getfixturevalue(name)
    data = build_surrogates(agent.actor, batch, constraints(cs), DAMPING)
    directions = natural_directions(data, iters=10 * data.n)
    assert directions.w.shape == (2, data.n)
    H = dense_fisher(agent.actor, batch, DAMPING)
    reduced, dense = cpo_problem(data, DELTA, directions), cpo_problem(data, DELTA, H=H)
    ours, ref = solve(reduced, backend="clarabel"), solve(dense, backend="cvxpy")
    assert ours.ok and ref.ok, (ours.status, ref.status)
    assert ours.case == ref.case, (ours.case, ref.case)
    assert np.linalg.norm(ours.x - ref.x) <= 1e-3 * max(np.linalg.norm(ref.x), 1e-12)
    if ours.case != "infeasible":
        assert np.all(data.b @ ours.x + data.c <= 1e-6 * np.abs(data.c).max() + 1e-9)
        assert 0.5 * ours.x @ H @ ours.x <= DELTA * (1 + 1e-5)
    with pytest.raises(Exception, match="clarabel|cvxpy"):
        solve(dataclasses.replace(reduced), backend="analytic")
