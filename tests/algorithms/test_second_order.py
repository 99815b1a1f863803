"""The shared second-order machinery: solver fallback and verification, the step each algorithm proposes,
bookkeeping columns, configuration errors and state round trips (the line search:
test_second_order_line_search.py)."""

from __future__ import annotations

import copy
import dataclasses
import functools
import math

import numpy as np
import pytest
import torch

from cmdp.algorithms import algorithm_class
from cmdp.algorithms import subproblem as so
from cmdp.config import TrainConfig
from cmdp.envs import make_vector_env
from cmdp.errors import BadInputError
from cmdp.policies import IdentityNormalizer, make_actor_critic
from cmdp.rollout import Collector
from cmdp.solvers import solve
from cmdp.surrogates import (
    build_surrogates,
    constraint_value,
    dense_fisher,
    get_flat,
    natural_directions,
    trainable,
)

torch.set_num_threads(1)  # as the trainer does; tiny ops are far slower with a thread pool on 2 cores
SECOND_ORDER = ("trpo", "trpo_lag", "cpo", "pcpo")


@functools.cache
def experience(task: str, steps_per_env: int, seed: int):
    """A fresh agent and one epoch of its experience (cached: tests copy the agent)."""
    torch.manual_seed(seed)
    envs = make_vector_env(task, 2)
    agent = make_actor_critic(envs.single_observation_space, envs.single_action_space, (8,))
    batch = Collector(envs, agent, IdentityNormalizer(envs.single_observation_space.shape), 0.99, 0.95, 0.95,
                      seed=seed).collect(steps_per_env)
    envs.close()
    return agent, batch


def make_run(algo: str, task: str = "TinyCMDP-v0", steps_per_env: int = 200, seed: int = 0, config=None,
             **train):
    """(algorithm, batch): the algorithm on a copy of the batch's agent (cost limit 1 unless given)."""
    agent, batch = experience(task, steps_per_env, seed)
    train = {"cost_limit": 1.0, **train}
    train_cfg = TrainConfig(algo=algo, task=task, seed=seed, num_envs=2, gamma=0.99, **train)
    cls = algorithm_class(algo)
    return cls(copy.deepcopy(agent), config or cls.Config(), train_cfg), batch


@pytest.fixture(scope="module")
def tiny():
    return make_run("cpo")


# ---------------------------------------------------------------------------- the steps the algorithms take


def surrogate_parts(algo, batch, c: float):
    cfg = algo.config
    constraint = constraint_value(batch.episodes, 0.0, "undiscounted", 0.99)
    constraint = dataclasses.replace(constraint, c=c)
    data = build_surrogates(algo.agent.actor, batch, constraint, cfg.cg_damping)
    return data, natural_directions(data, iters=10 * data.n)


def test_pcpo_and_trpo_reward_steps_are_h_inverse_g_scaled(tiny):
    _, batch = tiny
    pcpo, _ = make_run("pcpo")
    trpo, _ = make_run("trpo")
    data, directions = surrogate_parts(pcpo, batch, c=-1e3)  # constraint far away: no projection
    H = dense_fisher(pcpo.agent.actor, batch, pcpo.config.cg_damping)
    Hinv_g = np.linalg.solve(H, data.g)
    expected = math.sqrt(2 * pcpo.config.target_kl / (data.g @ Hinv_g)) * Hinv_g
    for algo in (pcpo, trpo):
        step = algo.propose(data, directions)
        np.testing.assert_allclose(step.x, expected, rtol=0, atol=1e-5 * np.linalg.norm(expected))
    Hg = H @ data.g
    assert np.linalg.norm(Hg / np.linalg.norm(Hg) - expected / np.linalg.norm(expected)) > 0.1


@pytest.mark.parametrize("c_scale", [-0.5, 0.5, 10.0])
def test_cpo_step_is_the_solution_of_its_subproblem(tiny, c_scale):
    algo, batch = tiny
    delta = algo.config.target_kl
    data0, directions = surrogate_parts(algo, batch, 0.0)
    reach = math.sqrt(2 * delta * (data0.b @ directions.w))
    data, directions = surrogate_parts(algo, batch, c_scale * reach)
    step = algo.propose(data, directions)
    H = dense_fisher(algo.agent.actor, batch, algo.config.cg_damping)
    assert 0.5 * step.x @ H @ step.x <= delta * (1 + 1e-4)
    if step.case != "infeasible":
        assert data.b @ step.x + data.c <= 1e-6 * reach
    else:
        assert c_scale == 10.0
        assert step.acceptance.cost_rise_max == 0.0 and not step.acceptance.reward_gain
    cvx = solve(so.CPOProblem(g=data.g, b=data.b, c=data.c, delta=delta, H=H), backend="cvxpy")
    np.testing.assert_allclose(step.x, cvx.x, atol=1e-3 * np.linalg.norm(cvx.x))
    assert step.acceptance.kl_max == delta
    if step.case == "infeasible":  # nu is the violation left by the recovery step, logged under its own name
        assert math.isnan(step.multiplier)
        assert step.recovery_violation == pytest.approx(float(step.outcome.solution.nu))
    else:
        assert step.multiplier == pytest.approx(float(step.outcome.solution.nu))


# ------------------------------------------------------------------------------- failures, fallback, verify


def failing_solve(mode: str, failing_backend: str):
    real = so.solve

    def fake(problem, backend="analytic", **kw):
        sol = real(problem, backend=backend, **kw)
        if backend != failing_backend:
            return sol
        if mode == "raise":
            raise RuntimeError("forced failure")
        if mode == "status":
            return dataclasses.replace(sol, ok=False, status="forced failure", x=np.full_like(sol.x, np.nan))
        return dataclasses.replace(sol, x=np.full_like(sol.x, np.inf))  # ok but garbage

    return fake


@pytest.mark.parametrize("mode", ["raise", "status", "nonfinite"])
@pytest.mark.parametrize("algo_name", ["cpo", "pcpo"])
def test_failed_solver_falls_back(monkeypatch, mode, algo_name):
    algo, batch = make_run(algo_name, solver="clarabel", solver_fallback="analytic")
    monkeypatch.setattr(so, "solve", failing_solve(mode, "clarabel"))
    with pytest.warns(UserWarning, match="failed"):
        metrics = algo.update(batch)
    assert metrics["solver_backend"] == "analytic" and metrics["skip_reason"] == ""
    assert np.isfinite(metrics["surr_reward_pred"])


@pytest.mark.parametrize("mode", ["raise", "status", "nonfinite"])
def test_failed_solver_without_fallback_skips_the_update(monkeypatch, mode):
    algo, batch = make_run("cpo", solver="analytic", solver_fallback="")
    monkeypatch.setattr(so, "solve", failing_solve(mode, "analytic"))
    theta = get_flat(trainable(algo.agent.actor))
    with pytest.warns(UserWarning, match="update skipped"):
        metrics = algo.update(batch)
    assert torch.equal(get_flat(trainable(algo.agent.actor)), theta)  # never applies garbage
    assert metrics["ls_accepted"] == 0.0 and metrics["case"] == "failed" and metrics["kl"] == 0.0
    assert "analytic" in metrics["skip_reason"] and metrics["solver_backend"] == ""


def test_verify_logs_the_disagreement_and_warns_above_tolerance(monkeypatch):
    algo, batch = make_run("cpo", verify_solver="cvxpy")
    metrics = algo.update(batch)
    assert 0.0 <= metrics["solver_disagreement"] < 1e-6
    real = so.verify

    def shifted(problem, backends=None, reference="cvxpy", **kw):
        report = real(problem, backends=backends, reference=reference, **kw)
        name = backends[0]
        bad = dataclasses.replace(report.per_backend[name], x=0.5)
        return dataclasses.replace(report, per_backend={name: bad})

    monkeypatch.setattr(so, "verify", shifted)
    algo, batch = make_run("cpo", verify_solver="cvxpy", seed=1)
    with pytest.warns(UserWarning, match="SOLVER DISAGREEMENT"):
        metrics = algo.update(batch)
    assert metrics["solver_disagreement"] == 0.5


def test_without_verification_the_disagreement_is_nan(tiny):
    algo, batch = make_run("pcpo")
    assert math.isnan(algo.update(batch)["solver_disagreement"])


# ------------------------------------------------------------------------------------ metrics, config, state


def test_every_algorithm_logs_the_same_bookkeeping_keys_each_epoch():
    required = {"surr_reward_pred", "surr_reward_actual", "surr_cost_pred", "surr_cost_actual", "kl_pred",
                "kl", "ls_steps", "ls_accepted", "case", "solve_time", "solver_disagreement", "multiplier",
                "c", "c_units", "time_surrogate", "time_cg", "time_line_search"}
    keys = None
    for name in SECOND_ORDER:
        algo, batch = make_run(name, steps_per_env=100)
        first, second = algo.update(batch), algo.update(batch)
        assert set(first) == set(second) and required <= set(first), name
        keys = keys or set(first)
        assert set(first) == keys, name  # one schema for all four: the analysis tools read the same columns
        assert all(isinstance(v, (float, str)) for v in first.values()), name
        if name == "trpo_lag":
            assert first["multiplier"] > 0
        if name == "cpo":  # the step fills the trust region in these cases (PCPO's kl_pred: its own test)
            assert first["case"] in ("cost-inactive", "both-active", "infeasible"), first["case"]
            assert first["kl_pred"] == pytest.approx(algo.config.target_kl, rel=1e-3)


def test_bad_settings_are_refused_with_the_valid_values():
    with pytest.raises(BadInputError, match="osqp.*valid for CPO: analytic"):
        make_run("cpo", solver="osqp")
    with pytest.raises(BadInputError, match="verify_solver"):
        make_run("pcpo", verify_solver="nosuch")
    with pytest.raises(BadInputError, match="l1"):
        algorithm_class("pcpo").Config(projection="l1").validate()
    with pytest.raises(BadInputError, match="backtrack_coef"):
        algorithm_class("cpo").Config(backtrack_coef=1.5).validate()
    with pytest.raises(BadInputError, match="target_kl"):
        algorithm_class("trpo").Config(target_kl=0.0).validate()
    with pytest.raises(BadInputError, match="multiplier"):
        algorithm_class("trpo_lag").Config(multiplier_rule="nosuch").validate()
    names = set(TrainConfig.__dataclass_fields__)
    for algo in SECOND_ORDER:
        clash = names & set(algorithm_class(algo).Config.__dataclass_fields__)
        assert not clash, (algo, clash)  # every field becomes a CLI flag


@pytest.mark.parametrize("name", ["trpo_lag", "cpo"])
def test_state_round_trip_continues_identically(name):
    algo, batch = make_run(name, steps_per_env=100)
    algo.update(batch)
    saved = copy.deepcopy(algo.state_dict())
    agent_state = copy.deepcopy(algo.agent.state_dict())
    after_a = algo.update(batch)
    twin, _ = make_run(name, steps_per_env=100)
    twin.agent.load_state_dict(agent_state)
    twin.load_state_dict(saved)
    after_b = twin.update(batch)
    for key in ("surr_reward_pred", "kl", "multiplier", "loss_v"):
        a, b = after_a[key], after_b[key]
        assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-6), key
