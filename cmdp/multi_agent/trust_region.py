"""The second-order multi-agent methods (HATRPO, MACPO): a trust-region step per agent inside HAPPO's sequence.

Each iteration, in a fresh random order i_1 .. i_n, agent i_k's subproblem is built from its M-weighted
surrogates (cmdp/multi_agent/sequential.py) with the single-agent parts, unchanged:

    g_k = grad mean(rho M_k A),   b_k = grad mean(rho M_k A_c),   H_k the damped Fisher of agent i_k's KL

(``build_surrogates`` on the agent's batch with A -> M_k A and A_c -> M_k A_c; A standardised, A_c centred
in raw per-step cost units), H^-1 g and H^-1 b by conjugate gradient, the step from the algorithm's
``propose`` (TRPO's closed form, or a CPO subproblem solved by ``cmdp.solvers``), and the single-agent
backtracking line search on the agent's own M-weighted surrogates and KL.

c is in b's units: c = (J_c - d) / T per step (cmdp/surrogates/units.py). With ``sequential_budget`` agent
i_k's c also counts the cost-surrogate change the agents before it actually made,
c_k = c + sum_{j<k} [mean(M_j rho_j A_c) - mean(M_j A_c)]: by M's telescoping that sum is the importance-
sampled change of the joint policy's cost so far, so the agents' linearised constraints together bound the
team's (MACPO's code gives every agent the same c).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import torch

from cmdp.algorithms.second_order import apply_proposal
from cmdp.algorithms.subproblem import ProposedStep
from cmdp.batch import Batch
from cmdp.config import TrainConfig
from cmdp.errors import BadInputError
from cmdp.multi_agent.algorithm import MultiAgentAlgorithm, per_agent
from cmdp.multi_agent.policy import MultiAgentPolicy
from cmdp.multi_agent.sampler import MultiAgentBatch
from cmdp.multi_agent.sequential import SequentialWeights, agent_order
from cmdp.policies import ActorCritic
from cmdp.surrogates import (
    ConstraintValue,
    NaturalDirections,
    SurrogateData,
    build_surrogates,
    constraint_value,
    fisher_rows,
    natural_directions,
)

NAN = math.nan
AGENT_COLUMNS = ("kl", "case", "multiplier", "solver_disagreement", "ls_accepted", "c", "m_mean")


def weighted_batch(data: Batch, weight: torch.Tensor) -> Batch:
    """``data`` with A -> M A and A_c -> M A_c: the batch whose plain surrogates are the M-weighted ones."""
    return dataclasses.replace(data, adv=weight * data.adv, adv_c=weight * data.adv_c)


def agent_step(member: ActorCritic, data: Batch, constraint: ConstraintValue, config: Any, generator: torch.Generator,
               propose, with_cost: bool) -> dict[str, Any]:
    """One agent's trust-region update on its (M-weighted) batch: surrogates, CG, ``propose(data,
    directions)``, line search. Returns the single-agent bookkeeping columns plus q, r, s."""
    rows = fisher_rows(len(data), config.fisher_fraction, generator)
    sd = build_surrogates(member.actor, data, constraint, config.cg_damping, rows=rows)
    directions = natural_directions(sd, config.cg_iters, with_cost=with_cost)
    proposal: ProposedStep = propose(sd, directions)
    record, _ = apply_proposal(member, data, sd, proposal, config)
    v, w = directions.v, directions.w
    r, s = (float(sd.g @ w), float(sd.b @ w)) if w is not None else (NAN, NAN)
    return {**record.metrics(), "c": sd.c, "q": float(sd.g @ v), "r": r, "s": s, "cg_residual": directions.residual}


class SequentialTrustRegion(MultiAgentAlgorithm):
    """HAPPO's sequence with a trust-region step per agent; subclasses give ``propose`` (and may set
    ``needs_cost_direction`` and ``sequential_budget``)."""

    sequential = True
    needs_cost_direction = True

    def __init__(self, policy: MultiAgentPolicy, config: Any, train: TrainConfig) -> None:
        super().__init__(policy, config, train)

    def propose(self, data: SurrogateData, directions: NaturalDirections) -> ProposedStep:
        raise NotImplementedError

    def sequential_budget(self) -> bool:
        return False

    def update_actors(self, batch: MultiAgentBatch) -> dict[str, Any]:
        train = self.train
        # One team constraint (max_constraints = 1: check_configs refuses several cost keys, so one limit).
        if isinstance(train.cost_limit, tuple):
            raise BadInputError(f"bad value for cost_limit: {train.cost_limit}; valid: one number for a "
                                "multi-agent algorithm")
        team = constraint_value(batch.episodes, train.cost_limit, train.cost_form, train.gamma)
        weights = SequentialWeights(len(batch))
        results, spent = {}, 0.0
        for a in agent_order(self.policy.agents, self.generator):
            data = batch.agents[a]
            constraint = dataclasses.replace(team, c=team.c + spent) if self.sequential_budget() else team
            m_mean = float(weights.weight.mean())
            results[a] = agent_step(self.policy[a], weighted_batch(data, weights.weight), constraint, self.config,
                                    self.generator, self.propose, self.needs_cost_direction)
            results[a]["m_mean"] = m_mean
            actual = results[a]["surr_cost_actual"]
            spent += actual if math.isfinite(actual) else 0.0
            weights.advance(self.policy[a].actor, data)
        disagreements = [r["solver_disagreement"] for r in results.values() if not math.isnan(r["solver_disagreement"])]
        return {"kl": max(r["kl"] for r in results.values()),
                "case": "|".join(str(results[a]["case"]) for a in self.policy.agents),
                "solver_disagreement": max(disagreements) if disagreements else NAN,
                "c": team.c, "cost_gap": team.gap, "c_units": team.units,
                "surr_cost_actual": spent, **per_agent(results, AGENT_COLUMNS)}
