"""``--cost-noise split`` inside CPO and PCPO: the halves the noise is estimated from, the step solved on the
shifted constraint, and the logged shift (the formulas: tests/surrogates/test_cost_noise.py)."""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest
import torch

from cmdp.algorithms import algorithm_class
from cmdp.algorithms.second_order import half_gradients
from cmdp.config import TrainConfig
from cmdp.envs import make_vector_env
from cmdp.errors import BadInputError
from cmdp.policies import IdentityNormalizer, make_actor_critic
from cmdp.rollout import Collector
from cmdp.solvers import CPOProblem, PCPOProblem, solve
from cmdp.surrogates import build_surrogates, constraint_value, dense_fisher, natural_directions

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def run():
    torch.manual_seed(0)
    envs = make_vector_env("TinyCMDP-v0", 2)
    agent = make_actor_critic(envs.single_observation_space, envs.single_action_space, (8,))
    batch = Collector(envs, agent, IdentityNormalizer(envs.single_observation_space.shape), 0.99, 0.95, 0.95,
                      seed=0).collect(300)
    envs.close()
    return agent, batch


def make(algo: str, agent, **config):
    cls = algorithm_class(algo)
    train = TrainConfig(algo=algo, task="TinyCMDP-v0", seed=0, num_envs=2, cost_limit=1.0)
    return cls(copy.deepcopy(agent), cls.Config(**config), train)


def test_the_halves_make_up_the_full_batch_gradient(run):
    """The size-weighted mean of the halves' g and b is the full batch's (build_surrogates, computed apart).
    Catches overlapping or dropped rows, or halves weighted as equal when they are not (an odd batch)."""
    agent, batch = run
    odd = batch.minibatch(torch.arange(len(batch) - 1))
    constraint = constraint_value(odd.episodes, 1.0, "undiscounted", 0.99)
    full = build_surrogates(agent.actor, odd, constraint, 0.1)
    gs, bs, (n0, n1) = half_gradients(agent.actor, odd, odd.adv)
    assert n0 + n1 == len(odd) and n0 != n1
    np.testing.assert_allclose((n0 * gs[0] + n1 * gs[1]) / (n0 + n1), full.g, rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose((n0 * bs[0] + n1 * bs[1]) / (n0 + n1), full.b, rtol=1e-4, atol=1e-7)
    assert not np.allclose(bs[0], bs[1])


@pytest.mark.parametrize("algo,projection", [("cpo", None), ("pcpo", "kl"), ("pcpo", "l2")])
def test_the_step_solves_the_shifted_subproblem(run, algo, projection):
    """With the constraint on its boundary, the corrected step is the exact solution (dense H, the
    analytic backend) of the subproblem with c + shift, the shift is the logged one, non-zero, and the line
    search bounds the cost rise by max(-(c + shift), 0). Catches the shift computed but not applied, applied
    with the wrong sign, or the acceptance left on the unshifted c."""
    agent, batch = run
    extra = {} if projection is None else {"projection": projection}
    algo_ = make(algo, agent, cost_noise="split", **extra)
    base = constraint_value(batch.episodes, 1.0, "undiscounted", 0.99)
    data = build_surrogates(algo_.agent.actor, batch, base, algo_.config.cg_damping)
    directions = natural_directions(data, iters=10 * data.n)
    # c such that the reward step crosses the constraint: the cost is active
    step_r = math.sqrt(2 * algo_.config.target_kl / float(data.g @ directions.v)) * directions.v
    c = -0.5 * float(data.b @ step_r)
    data = dataclasses.replace(data, constraint=dataclasses.replace(base, c=c), constraints=())
    data.__post_init__()
    proposal, shift = algo_.corrected_proposal(batch, batch.adv, data, directions)
    assert np.isfinite(shift) and shift != 0.0
    H = dense_fisher(algo_.agent.actor, batch, algo_.config.cg_damping)
    if algo == "cpo":
        problem = CPOProblem(g=data.g, b=data.b, c=c + shift, delta=algo_.config.target_kl, H=H)
    else:
        problem = PCPOProblem(g=data.g, b=data.b, c=c + shift, delta=algo_.config.target_kl, H=H, metric=projection)
    expected = solve(problem, backend="analytic").x
    np.testing.assert_allclose(proposal.x, expected, rtol=1e-3, atol=1e-6 * np.abs(expected).max())
    assert proposal.acceptance.cost_rise_max == pytest.approx(max(-(c + shift), 0.0))


def test_off_by_default_and_refused_with_several_constraints(run):
    """The default logs no shift (NaN) and proposes the plain step; split with two cost keys is refused
    (the estimate takes one constraint)."""
    agent, batch = run
    algo_ = make("cpo", agent)
    out = algo_.update(batch)
    assert math.isnan(out["cost_optimism"])
    assert np.isfinite(make("cpo", agent, cost_noise="split").update(batch)["cost_optimism"])
    cls = algorithm_class("cpo")
    train = TrainConfig(algo="cpo", task="TinyCMDP-v0", cost_keys="cost,cost", cost_limit=1.0)
    with pytest.raises(BadInputError, match="cost_noise"):
        cls(copy.deepcopy(agent), cls.Config(cost_noise="split"), train)
