"""The parts TRPO, TRPO-Lagrangian, CPO and PCPO share: settings, critic fitting, the solver call with its
fallback and verification, and the backtracking line search.

One update of a second-order method (each algorithm module fills in the middle):

    surrogates (g, b, c, Fisher-vector product)  ->  conjugate gradient (H^-1 g, H^-1 b)
      -> the step x (closed form for TRPO, a CPO/PCPO subproblem for the constrained ones)
      -> backtracking line search on the measured surrogates and KL (revert when no trial passes)
      -> critics fitted by minibatch Adam -> metrics (predicted against actual, timings)

Metrics of every update (the same keys for all four algorithms and every epoch): the bookkeeping columns of
:class:`cmdp.surrogates.UpdateRecord`, the constraint (``c`` per step, ``cost_gap`` J_c - d, ``cost_horizon``
T, ``c_units``), the span scalars ``q`` = g'H^-1 g, ``r`` = g'H^-1 b, ``s`` = b'H^-1 b (NaN when H^-1 b is not
computed), ``cg_residual``, the critic losses ``loss_v`` / ``loss_vc`` and the seconds spent in each phase
(``time_surrogate``, ``time_cg``, ``solve_time``, ``time_line_search``, ``time_critic``).
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from cmdp import distributed
from cmdp.algorithms.base import Algorithm, constraint_values
from cmdp.batch import Batch
from cmdp.config import TrainConfig, check_positive, setting
from cmdp.errors import BadInputError
from cmdp.policies import ActorCritic
from cmdp.solvers import CPOProblem, PCPOProblem, Solution, available_backends, solve, verify
from cmdp.surrogates import (
    NO_PREDICTION,
    NOT_MEASURED,
    NaturalDirections,
    SurrogateData,
    SurrogateValues,
    UpdateRecord,
    build_surrogates,
    constraint_metrics,
    fisher_rows,
    get_flat,
    natural_directions,
    predict,
    set_flat,
    surrogate_values,
    trainable,
)

NAN = math.nan


@dataclass
class SecondOrderConfig:
    """The usual second-order settings (SafePO / OmniSafe defaults)."""

    target_kl: float = setting(0.01, "delta: the trust region 1/2 x'Hx <= delta, and the line search's KL bound")
    cg_iters: int = setting(15, "conjugate-gradient iterations for H^-1 g and H^-1 b")
    cg_damping: float = setting(0.1, "damping of the Fisher matrix: H = F + damping I, >= 0")
    fisher_fraction: float = setting(1.0, "share of the batch the Fisher-vector products are estimated on, in (0, 1]")
    backtrack_coef: float = setting(0.8, "line search: each trial scales the step by this factor, in (0, 1)")
    line_search_steps: int = setting(15, "line search: most trials before the old policy is kept")
    critic_lr: float = setting(1e-3, "Adam learning rate of both critics")
    critic_minibatch: int = setting(128, "samples per critic minibatch, per process")
    critic_iters: int = setting(10, "critic passes over the batch per epoch")

    def validate(self) -> None:
        check_positive(self, "target_kl", "cg_iters", "line_search_steps", "critic_lr", "critic_minibatch",
                       "critic_iters")
        if not self.cg_damping >= 0:
            raise BadInputError(f"bad value for cg_damping: {self.cg_damping!r}; valid: a number >= 0")
        if not 0 < self.fisher_fraction <= 1:
            raise BadInputError(f"bad value for fisher_fraction: {self.fisher_fraction!r}; "
                                "valid: a number in (0, 1]")
        if not 0 < self.backtrack_coef < 1:
            raise BadInputError(f"bad value for backtrack_coef: {self.backtrack_coef!r}; "
                                "valid: a number in (0, 1)")


class CriticFitter:
    """Minibatch Adam on the squared errors of both critics (one optimiser; Adam is per-parameter)."""

    def __init__(self, agent: ActorCritic, config: SecondOrderConfig, generator: torch.Generator) -> None:
        self.agent, self.config, self.generator = agent, config, generator
        self.params = list(agent.reward_critic.parameters()) + list(agent.cost_critic.parameters())
        self.optimizer = torch.optim.Adam(self.params, lr=config.critic_lr, foreach=True)

    def fit(self, batch: Batch) -> dict[str, float]:
        """``critic_iters`` passes of minibatches; returns the mean losses of the last pass."""
        cfg, agent, n = self.config, self.agent, len(batch)
        n_minibatches = distributed.minibatch_count(n, cfg.critic_minibatch)
        totals = torch.zeros(2)
        for _ in range(cfg.critic_iters):
            totals.zero_()
            for idx in torch.randperm(n, generator=self.generator).tensor_split(n_minibatches):
                loss_v = (agent.reward_critic(batch.obs[idx]) - batch.ret[idx]).pow(2).mean()
                loss_vc = (agent.cost_critic(batch.obs[idx]) - batch.ret_c[idx]).pow(2).mean()
                self.optimizer.zero_grad(set_to_none=True)
                (loss_v + loss_vc).backward()
                distributed.average_gradients(self.params, float(len(idx)))
                self.optimizer.step()
                totals += torch.stack([loss_v.detach(), loss_vc.detach()]) * len(idx)
        loss_v, loss_vc = (totals / n).tolist()
        return {"loss_v": loss_v, "loss_vc": loss_vc}


@dataclass(frozen=True)
class Acceptance:
    """When a line-search trial passes: mean KL <= ``kl_max``; the cost surrogate rose by at most
    ``cost_rise_max`` (None: not checked; with m constraints a tuple, one bound per cost surrogate, every one
    checked); the reward surrogate did not get worse (if ``reward_gain``)."""

    kl_max: float
    cost_rise_max: float | tuple[float, ...] | None = None
    reward_gain: bool = True

    def rejects(self, values: SurrogateValues) -> str:
        """Why ``values`` fail (empty when they pass)."""
        if not values.is_finite():
            return "non-finite surrogate"
        if values.kl > self.kl_max:
            return "kl"
        if isinstance(self.cost_rise_max, tuple):
            over = [i for i, (v, top) in enumerate(zip(values.costs, self.cost_rise_max, strict=True)) if v > top]
            if over:
                return f"cost {over[0]}"
        elif self.cost_rise_max is not None and values.cost > self.cost_rise_max:
            return "cost"
        if self.reward_gain and values.reward < 0:
            return "reward"
        return ""


@dataclass(frozen=True)
class LineSearchResult:
    """``steps`` backtracking steps were taken (``max_steps`` when every trial failed); ``fraction`` of the
    full step is applied (0 when reverted); ``full_step`` / ``applied`` are the surrogates measured at the
    full step and at the parameters left; ``reject`` why the last rejected trial failed."""

    accepted: bool
    steps: int
    fraction: float
    full_step: SurrogateValues
    applied: SurrogateValues
    reject: str
    time: float


def line_search(agent: ActorCritic, batch: Batch, x: np.ndarray, acceptance: Acceptance, coef: float,
                max_steps: int, adv: torch.Tensor | None = None) -> LineSearchResult:
    """Try theta_k + coef^j x for j = 0 .. max_steps - 1; keep the first that ``acceptance`` passes, else
    restore theta_k. ``adv`` is the reward advantage the surrogate uses (default ``batch.adv``)."""
    start = time.perf_counter()
    params = trainable(agent.actor)
    theta = get_flat(params)
    step = torch.as_tensor(x, dtype=theta.dtype)
    full, reject = NOT_MEASURED, ""
    for j in range(max_steps):
        fraction = coef ** j
        set_flat(params, theta + fraction * step)
        values = surrogate_values(agent.actor, batch, adv)
        if j == 0:
            full = values
        why = acceptance.rejects(values)
        if not why:
            return LineSearchResult(True, j, fraction, full, values, reject, time.perf_counter() - start)
        reject = why
    set_flat(params, theta)
    unmoved = SurrogateValues(0.0, 0.0, 0.0, (0.0,) * batch.n_costs)
    return LineSearchResult(False, max_steps, 0.0, full, unmoved, reject,
                            time.perf_counter() - start)


@dataclass(frozen=True)
class SolveOutcome:
    """The solver's answer (None when the update is skipped, with ``skip_reason``), the backend that gave
    it, and with ``verify_solver`` the relative difference of its step from the reference's."""

    solution: Solution | None
    backend: str
    disagreement: float
    skip_reason: str
    time: float


def _failure(sol: Solution) -> str:
    if not sol.ok:
        return f"status {sol.status!r}"
    if not np.all(np.isfinite(sol.x)):
        return "non-finite step"
    return ""


def solve_subproblem(problem: CPOProblem | PCPOProblem, train: TrainConfig) -> SolveOutcome:
    """Solve with ``train.solver``; on a failure (an exception, a failed status or a non-finite step) try
    ``train.solver_fallback`` (when set and different), else skip. Never returns a garbage step."""
    start = time.perf_counter()
    reasons = []
    backends = [train.solver]
    if train.solver_fallback not in ("", train.solver):
        backends.append(train.solver_fallback)
    for backend in backends:
        try:
            sol = solve(problem, backend=backend)
        except Exception as err:  # noqa: BLE001 (any solver failure is reported and survived)
            reasons.append(f"{backend}: {type(err).__name__}: {err}")
            continue
        why = _failure(sol)
        if why:
            reasons.append(f"{backend}: {why}")
            continue
        if reasons:
            warnings.warn(f"solver {train.solver!r} failed ({'; '.join(reasons)}); used {backend!r}",
                          stacklevel=2)
        disagreement = _verify(problem, backend, train) if train.verify_solver else NAN
        return SolveOutcome(sol, backend, disagreement, "", time.perf_counter() - start)
    reason = "; ".join(reasons)
    warnings.warn(f"update skipped: every solver failed ({reason})", stacklevel=2)
    return SolveOutcome(None, "", NAN, reason, time.perf_counter() - start)


def _verify(problem: CPOProblem | PCPOProblem, backend: str, train: TrainConfig) -> float:
    """Relative difference |x - x_ref| / max(|x|, |x_ref|) of ``backend``'s step from the reference's."""
    if backend == train.verify_solver:
        return 0.0
    try:
        report = verify(problem, backends=[backend], reference=train.verify_solver)
        disagreement = report.per_backend[backend].x
    except Exception as err:  # noqa: BLE001 (a failing reference is reported, not fatal)
        warnings.warn(f"verification with {train.verify_solver!r} failed: {type(err).__name__}: {err}",
                      stacklevel=3)
        return math.inf
    if not disagreement <= train.verify_tolerance:
        warnings.warn(f"SOLVER DISAGREEMENT: {backend!r} and reference {train.verify_solver!r} steps differ "
                      f"by {disagreement:.3g} (relative), above the tolerance {train.verify_tolerance:g}",
                      stacklevel=3)
    return disagreement


def several_constraint_backends(train: TrainConfig, problem_kind: str) -> TrainConfig:
    """With m > 1 constraints the analytic dual does not apply (it takes one): a run on the default
    ``--solver analytic`` moves to ``clarabel`` with a printed notice, an ``analytic`` fallback to ``cvxpy``;
    ``--verify-solver analytic`` (asked for explicitly) is refused. One constraint: ``train`` unchanged."""
    if train.n_costs == 1:
        return train
    if train.verify_solver == "analytic":
        able = [b for b in available_backends(problem_kind) if b != "analytic"]
        raise BadInputError(f"bad value for verify_solver: 'analytic' with {train.n_costs} constraints; the "
                            f"analytic dual takes one; valid: {', '.join(able)}")
    changes = {}
    if train.solver == "analytic":
        changes["solver"] = "clarabel"
    if train.solver_fallback == "analytic":
        changes["solver_fallback"] = "cvxpy" if changes.get("solver", train.solver) != "cvxpy" else "clarabel"
    if changes and distributed.is_main():
        print(f"{train.algo}: {train.n_costs} constraints: the analytic dual takes one, so "
              + ", ".join(f"{k.replace('_', '-')} {v}" for k, v in changes.items()) + " (docs/algorithms.md)")
    return dataclasses.replace(train, **changes)


def check_backends(train: TrainConfig, problem_kind: str) -> None:
    """Refuse unknown or unsuitable solver names before the run starts (bad input)."""
    able = available_backends(problem_kind)
    for flag, name in (("solver", train.solver), ("solver_fallback", train.solver_fallback),
                       ("verify_solver", train.verify_solver)):
        if name and name not in able:
            raise BadInputError(f"bad value for {flag}: {name!r}; valid for {problem_kind.upper()}: "
                                f"{', '.join(able)}")


@dataclass(frozen=True)
class ProposedStep:
    """What an algorithm's middle part hands back: the step (None to skip), the line search's rule, the
    solver bookkeeping, and the algorithm's multiplier for the log."""

    x: np.ndarray | None
    acceptance: Acceptance | None
    case: str
    multiplier: float = NAN
    outcome: SolveOutcome | None = None


def per_constraint_columns(train: TrainConfig, record: UpdateRecord) -> dict[str, float]:
    """Predicted and measured cost-surrogate changes per constraint: ``surr_cost_pred_<key>`` b_i.x,
    ``surr_cost_full_<key>`` at the full step, ``surr_cost_actual_<key>`` after the line search (NaN where
    nothing was measured)."""
    out: dict[str, float] = {}
    keys = train.cost_key_list()
    for name, values in (("pred", record.prediction.costs), ("full", record.full_step.costs),
                         ("actual", record.applied.costs)):
        values = values if len(values) == len(keys) else (NAN,) * len(keys)
        out.update({f"surr_cost_{name}_{k}": float(v) for k, v in zip(keys, values, strict=True)})
    return out


class SecondOrderAlgorithm(Algorithm):
    """Runs the update pipeline; subclasses give ``propose`` (the step) and optionally ``objective_advantage``
    (the reward advantage, e.g. TRPO-L's Lagrangian one) and ``needs_cost_direction`` (whether H^-1 b is
    needed)."""

    needs_cost_direction = True

    def __init__(self, agent: ActorCritic, config: SecondOrderConfig, train: TrainConfig) -> None:
        super().__init__(agent, config, train)
        self.generator = torch.Generator().manual_seed(train.seed + 7919 * distributed.rank())
        self.critics = CriticFitter(agent, config, self.generator)
        self._said_units = False

    def objective_advantage(self, batch: Batch) -> torch.Tensor:
        return batch.adv

    def propose(self, data: SurrogateData, directions: NaturalDirections) -> ProposedStep:
        raise NotImplementedError

    def update(self, batch: Batch) -> dict[str, float | str]:
        cfg, train = self.config, self.train
        adv = self.objective_advantage(batch)
        constraint = constraint_values(batch, train)
        if not self._said_units and distributed.is_main():
            print(f"{train.algo}: c = {constraint[0].units} (cost form: {train.cost_form})")
            self._said_units = True
        rows = fisher_rows(len(batch), cfg.fisher_fraction, self.generator)
        data = build_surrogates(self.agent.actor, batch, constraint, cfg.cg_damping, adv=adv, rows=rows)
        directions = natural_directions(data, cfg.cg_iters, with_cost=self.needs_cost_direction)
        proposal = self.propose(data, directions)
        outcome = proposal.outcome or SolveOutcome(None, "", NAN, "", 0.0)
        solver = (proposal.case, outcome.time, outcome.backend, outcome.disagreement)
        if proposal.x is None:
            unmoved = SurrogateValues(0.0, 0.0, 0.0, (0.0,) * data.m)
            record = UpdateRecord(NO_PREDICTION, NOT_MEASURED, unmoved, 0, False, 0.0, "", *solver,
                                  outcome.skip_reason or proposal.case, proposal.multiplier)
            ls_time = 0.0
        else:
            prediction = predict(data, proposal.x)
            ls = line_search(self.agent, batch, proposal.x, proposal.acceptance, cfg.backtrack_coef,
                             cfg.line_search_steps, adv)
            ls_time = ls.time
            record = UpdateRecord(prediction, ls.full_step, ls.applied, ls.steps, ls.accepted, ls.fraction,
                                  ls.reject, *solver, "", proposal.multiplier)
        start = time.perf_counter()
        losses = self.critics.fit(batch)
        v, w = directions.v, directions.w
        q = float(data.g @ v)
        # r and s are scalars for one constraint; with m they are g'H^-1 B' [m] and B H^-1 B' [m, m]: NaN here
        r, s = (float(data.g @ w), float(data.b @ w)) if w is not None and w.ndim == 1 else (NAN, NAN)
        per_key = {} if data.m == 1 else per_constraint_columns(train, record)
        return {**record.metrics(), **constraint_metrics(data, train.cost_key_list()), **per_key,
                "q": q, "r": r, "s": s,
                "cg_residual": directions.residual, **losses, "time_surrogate": data.build_time,
                "time_cg": directions.time, "time_line_search": ls_time,
                "time_critic": time.perf_counter() - start}

    def state_dict(self) -> dict[str, Any]:
        return {"critic_optimizer": self.critics.optimizer.state_dict(),
                "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.critics.optimizer.load_state_dict(state["critic_optimizer"])
        self.generator.set_state(state["generator"])
