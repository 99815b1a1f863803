"""The two-cost tabular task and the occupancy LP with m constraint rows, each checked against an independent
computation: a brute-force search over the fork's action distribution (exact policy evaluation), scipy's
linprog on a dense formulation, and Monte Carlo episode sums of the env."""

import gymnasium as gym
import numpy as np
import pytest
from scipy.optimize import linprog

import tasks  # noqa: F401
from cmdp.errors import CMDPInfeasibleError
from cmdp.solvers import evaluate_policy, solve_cmdp_lp
from tasks.tabular import garnet


@pytest.fixture(scope="module")
def fork():
    return gym.make("TwoCostFork-v0").unwrapped.cmdp


def test_lp_optimum_binds_both_limits_and_matches_brute_force(fork):
    """Catches an LP that drops or mixes up a constraint row (the optimum would break a limit or fall short of
    the best policy a brute-force search finds); both multipliers positive means both limits bind."""
    sol = solve_cmdp_lp(fork.P, fork.R, fork.C, fork.rho0, fork.gamma, fork.cost_limits)
    assert sol.cost_return.shape == (2,) and sol.cost_multiplier.shape == (2,)
    assert np.all(sol.cost_multiplier > 1e-3)
    np.testing.assert_allclose(sol.cost_return, fork.cost_limits, atol=1e-6)
    reward, costs = fork.policy_returns(sol.policy)
    assert reward == pytest.approx(sol.reward_return, abs=1e-6)
    np.testing.assert_allclose(costs, sol.cost_return, atol=1e-6)
    # brute force: working every lane, randomising at the fork over a simplex grid
    best = -np.inf
    grid = np.linspace(0, 1, 201)
    for pa in grid:
        for pb in grid[grid <= 1 - pa + 1e-12]:
            pi = np.array([[pa, pb, max(0.0, 1 - pa - pb)], [1, 0, 0], [1, 0, 0], [1, 0, 0]])
            r, c = fork.policy_returns(pi)
            if np.all(c <= np.array(fork.cost_limits) + 1e-12):
                best = max(best, r)
    assert best <= sol.reward_return + 1e-9
    assert best == pytest.approx(sol.reward_return, abs=0.02)


def test_one_constraint_breaks_the_other_limit(fork):
    """The task's point: constraining cost_a alone sends the optimum far over the cost_b limit."""
    alone = solve_cmdp_lp(fork.P, fork.R, fork.C[0], fork.rho0, fork.gamma, fork.cost_limits[0])
    reward, costs = fork.policy_returns(alone.policy)
    assert costs[0] == pytest.approx(1.5, abs=1e-6) and costs[1] > 3 * fork.cost_limits[1]
    assert reward > 1.4 * solve_cmdp_lp(fork.P, fork.R, fork.C, fork.rho0, fork.gamma, fork.cost_limits).reward_return


def test_m_constraint_lp_equals_dense_linprog():
    """Catches a wrong m-row LP on a random CMDP: the same optimum from scipy's linprog on a dense matrix
    formulation written here, and one row of shape (1, S, A) equal to the plain (S, A) call."""
    base = garnet(n_states=6, n_actions=3, seed=3)
    rng = np.random.default_rng(0)
    C = np.stack([base.C, rng.random(base.C.shape)])
    S, A = base.R.shape
    limits = np.array([base.cost_limit, 0.6 * evaluate_policy(base.P, base.R, C, base.rho0, base.gamma,
                                                              np.full((S, A), 1 / A))[1][1]])
    sol = solve_cmdp_lp(base.P, base.R, C, base.rho0, base.gamma, limits)
    flow = np.zeros((S, S * A))
    for s in range(S):
        for a in range(A):
            flow[s, s * A + a] += 1.0
            flow[:, s * A + a] -= base.gamma * base.P[s, a]
    ref = linprog(-base.R.reshape(-1), A_ub=C.reshape(2, -1), b_ub=limits, A_eq=flow, b_eq=base.rho0,
                  bounds=(0, None), method="highs")
    assert ref.status == 0
    assert sol.reward_return == pytest.approx(-ref.fun, rel=1e-7)
    np.testing.assert_allclose(sol.cost_return, C.reshape(2, -1) @ ref.x, atol=1e-6)
    one = solve_cmdp_lp(base.P, base.R, base.C[None], base.rho0, base.gamma, [base.cost_limit])
    plain = solve_cmdp_lp(base.P, base.R, base.C, base.rho0, base.gamma, base.cost_limit)
    assert one.reward_return == pytest.approx(plain.reward_return, rel=1e-9)


def test_infeasible_and_mismatched_limits_are_refused(fork):
    """Catches m limits silently broadcast or an infeasible pair reported without the least costs."""
    with pytest.raises(ValueError, match="one number or 2"):
        solve_cmdp_lp(fork.P, fork.R, fork.C, fork.rho0, fork.gamma, [1.0, 1.0, 1.0])
    with pytest.raises(CMDPInfeasibleError, match="least achievable"):
        solve_cmdp_lp(fork.P, fork.R, fork.C, fork.rho0, fork.gamma, [-1.0, 1.0])


def test_env_episode_sums_are_the_discounted_returns(fork):
    """Catches an env whose info keys or per-channel costs disagree with C: Monte Carlo episode sums of the
    uniform policy equal its exact discounted returns, and info["cost"] is the sum of the channels."""
    env = gym.make("TwoCostFork-v0")
    rng = np.random.default_rng(0)
    totals = []
    for k in range(4000):
        env.reset(seed=k)
        ret, costs, done = 0.0, np.zeros(2), False
        while not done:
            _, r, term, trunc, info = env.step(int(rng.integers(3)))
            assert info["cost"] == pytest.approx(info["cost_a"] + info["cost_b"])
            ret, costs, done = ret + r, costs + [info["cost_a"], info["cost_b"]], term or trunc
        totals.append((ret, *costs))
    mean, sem = np.mean(totals, axis=0), np.std(totals, axis=0) / np.sqrt(len(totals))
    reward, costs = fork.policy_returns(np.full((4, 3), 1 / 3))
    assert np.all(np.abs(mean - [reward, *costs]) < 4 * sem + 1e-9)
