"""MACPO's per-agent subproblems, built from real batches of the tabular team task exactly as the update
builds them (the sequence's M-weighted surrogates, c in b's per-step units), are answered by every CPO
backend as cvxpy answers them, in the dense form (explicit Fisher) and in the reduced form the training uses
(Fisher-vector products and conjugate gradient)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from _batches import real_batch

from cmdp.multi_agent.sequential import SequentialWeights, agent_order
from cmdp.multi_agent.trust_region import weighted_batch
from cmdp.solvers import available_backends, solve
from cmdp.surrogates import build_surrogates, constraint_value, cpo_problem, dense_fisher, natural_directions

BACKENDS = [b for b in available_backends("cpo") if b != "cvxpy"]
# the team limits whose c make the constraint cut the trust region differently (feasible, active, infeasible)
LIMITS = (30.0, 3.0, 2.0, 0.5, 0.0)


def compare_agent_subproblems(seed: int, backend: str) -> set[str]:
    """Every agent of one iteration's sequence, in its order: build its M-weighted subproblem data (dense H
    and reduced directions), compare ``backend`` with cvxpy over ``LIMITS``, then move its actor by a random
    step (so M != 1 for the later agents). Returns the cases seen."""
    policy, batch, _ = real_batch(steps=60, num_envs=4, seed=seed)
    gen = torch.Generator().manual_seed(seed)
    weights = SequentialWeights(len(batch))
    cases = set()
    for position, a in enumerate(agent_order(policy.agents, gen)):
        if position:
            assert not torch.allclose(weights.weight, torch.ones(len(batch)))
        data = weighted_batch(batch.agents[a], weights.weight)
        actor = policy[a].actor
        team = constraint_value(batch.episodes, 4.0, "undiscounted", 1.0)
        sd = build_surrogates(actor, data, team, 0.1)
        H, directions = dense_fisher(actor, data, 0.1), natural_directions(sd, 50)
        for limit in LIMITS:
            sd_k = dataclasses.replace(sd, constraint=constraint_value(batch.episodes, limit, "undiscounted", 1.0))
            for problem in (cpo_problem(sd_k, 0.01, H=H), cpo_problem(sd_k, 0.01, directions)):
                ref, got = solve(problem, backend="cvxpy"), solve(problem, backend=backend)
                assert got.case == ref.case, (limit, got.case, ref.case)
                scale = max(np.linalg.norm(ref.x), 1e-12)
                assert np.linalg.norm(got.x - ref.x) / scale < 1e-4, (limit, backend, got.case)
                if ref.case != "infeasible":
                    assert abs(got.nu - ref.nu) <= 1e-4 * max(1.0, abs(ref.nu)), (limit, got.nu, ref.nu)
                cases.add(ref.case)
        with torch.no_grad():
            for p in actor.parameters():
                p.add_(0.2 * torch.randn(p.shape, generator=gen))
        weights.advance(actor, batch.agents[a])
    return cases


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("backend", BACKENDS)
def test_agent_subproblems_agree_with_cvxpy(seed, backend):
    """Each agent's CPO step x and multiplier nu from ``backend`` match cvxpy's to 1e-4 (relative) over team
    limits that put c on both sides of the trust region, in the dense and the reduced form; the cases seen
    include more than one. Catches a subproblem whose g, b or H is not what the solvers expect (shapes,
    dtypes, units) or a backend that disagrees on problems of the multi-agent update's shape."""
    cases = compare_agent_subproblems(seed, backend)
    assert len(cases) >= 2, cases
