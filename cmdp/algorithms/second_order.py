"""The update pipeline TRPO, TRPO-Lagrangian, CPO and PCPO share: settings, the pipeline itself and critic
fitting. The line search is :mod:`cmdp.algorithms.line_search`; the proposed step and the solver call with
its fallback and verification are :mod:`cmdp.algorithms.subproblem`.

One update of a second-order method (each algorithm module fills in the middle, ``propose``):

    surrogates (g, b, c, Fisher-vector product)  ->  conjugate gradient (H^-1 g, H^-1 b)
      -> the step x (closed form for TRPO, a CPO/PCPO subproblem for the constrained ones)
      -> backtracking line search on the measured surrogates and KL (revert when no trial passes)
      -> critics fitted by minibatch Adam -> metrics (predicted against actual, timings)

The critics are fitted by ``FlatCriticFitter`` (cmdp/algorithms/flat_critics.py: both critics in one flat
buffer, a hand-derived MLP forward and backward, one Adam step; ``--engine flat``, the default, where the
critics fit a ``FlatStack``) or by ``CriticFitter`` below (autograd and torch.optim.Adam: ``--engine
autograd``, the arithmetic of every cmdp before the flat fitter, and any critic the stack cannot hold).

Metrics of every update (the same keys for all four algorithms and every epoch): the bookkeeping columns of
:class:`cmdp.surrogates.UpdateRecord`, the constraint (``c`` per step, ``cost_gap`` J_c - d, ``cost_horizon``
T, ``c_units``), the span scalars ``q`` = g'H^-1 g, ``r`` = g'H^-1 b, ``s`` = b'H^-1 b (NaN when H^-1 b is not
computed), ``recovery_violation`` (CPO's recovery epochs; NaN otherwise), ``cost_optimism`` (the shift of c by
``--cost-noise split``, per step; NaN otherwise), ``cg_residual``, the critic losses
``loss_v`` / ``loss_vc`` and the seconds spent in each phase
(``time_surrogate``, ``time_cg``, ``solve_time``, ``time_line_search``, ``time_critic``).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch

from cmdp import distributed
from cmdp.algorithms.base import Algorithm, constraint_values
from cmdp.algorithms.first_order import ENGINES
from cmdp.algorithms.flat_critics import FlatCriticFitter
from cmdp.algorithms.line_search import line_search
from cmdp.algorithms.subproblem import ProposedStep, SolveOutcome, check_backends, several_constraint_backends
from cmdp.batch import Batch
from cmdp.config import TrainConfig, check_positive, setting
from cmdp.errors import BadInputError, choice_error
from cmdp.policies import ActorCritic
from cmdp.solvers import conjugate_gradient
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
    natural_directions,
    predict,
    surrogate_gradients,
)
from cmdp.surrogates.units import split_noise, step_optimism

NAN = math.nan
COST_NOISE_RULES = ("none", "split")  # --cost-noise of CPO and PCPO (SubproblemConfig)


@dataclass
class TrustRegionConfig:
    """The usual second-order settings (SafePO / OmniSafe defaults), shared by the single-agent methods and the
    multi-agent trust-region ones (HATRPO, MACPO: their critics are fitted per agent, cmdp/multi_agent)."""

    target_kl: float = setting(0.01, "delta: the trust region 1/2 x'Hx <= delta, and the line search's KL bound")
    cg_iters: int = setting(15, "conjugate-gradient iterations for H^-1 g and H^-1 b")
    cg_damping: float = setting(0.1, "damping of the Fisher matrix: H = F + damping I, >= 0")
    fisher_fraction: float = setting(1.0, "share of the batch the Fisher-vector products are estimated on, in (0, 1]")
    backtrack_coef: float = setting(0.8, "line search: each trial scales the step by this factor, in (0, 1)")
    line_search_steps: int = setting(15, "line search: most trials before the old policy is kept")
    critic_lr: float = setting(1e-3, "Adam learning rate of both critics")
    critic_minibatch: int = setting(128, "samples per critic minibatch, per process")
    critic_iters: int = setting(10, "critic passes over the batch per epoch")
    critic_l2: float = setting(0.0, "L2 penalty coef * ||theta||^2 on each critic's loss (SafePO/OmniSafe: 1e-3), >= 0")

    def validate(self) -> None:
        check_positive(self, "target_kl", "cg_iters", "line_search_steps", "critic_lr", "critic_minibatch",
                       "critic_iters")
        if not self.critic_l2 >= 0:
            raise BadInputError(f"bad value for critic_l2: {self.critic_l2!r}; valid: a number >= 0")
        if not self.cg_damping >= 0:
            raise BadInputError(f"bad value for cg_damping: {self.cg_damping!r}; valid: a number >= 0")
        if not 0 < self.fisher_fraction <= 1:
            raise BadInputError(f"bad value for fisher_fraction: {self.fisher_fraction!r}; "
                                "valid: a number in (0, 1]")
        if not 0 < self.backtrack_coef < 1:
            raise BadInputError(f"bad value for backtrack_coef: {self.backtrack_coef!r}; "
                                "valid: a number in (0, 1)")


@dataclass
class SecondOrderConfig(TrustRegionConfig):
    """The single-agent second-order settings (TRPO, TRPO-L, CPO, PCPO): the shared ones and the critics'
    fitting engine."""

    engine: str = setting("flat", "critic-fitting engine: flat (one flat buffer, hand-derived MLP trunk, one Adam "
                          "step; docs/speed.md) or autograd (torch.optim.Adam through autograd, the arithmetic "
                          "before it)", choices=ENGINES)

    def validate(self) -> None:
        super().validate()
        if self.engine not in ENGINES:
            raise choice_error("engine", self.engine, ENGINES)


@dataclass
class SubproblemConfig(SecondOrderConfig):
    """The settings of the methods whose step solves a constrained subproblem (CPO, PCPO)."""

    cost_noise: str = setting(
        "none", "correction of the constraint for the batch noise the step exploits: none, or split (the "
        "expected excess of the true over the batch's cost change, estimated from two halves of the batch, "
        "added to c; docs/algorithms.md section 15)", choices=COST_NOISE_RULES)

    def validate(self) -> None:
        super().validate()
        if self.cost_noise not in COST_NOISE_RULES:
            raise choice_error("cost noise", self.cost_noise, COST_NOISE_RULES)


def half_gradients(actor: Any, batch: Batch, adv: torch.Tensor) -> tuple[list[np.ndarray], list[np.ndarray],
                                                                        tuple[float, float]]:
    """g and b ``[n]`` float64 of the surrogates on each half of the batch's rows, and the halves' sizes.

    The rows are time-major (step t of env e is row t E + e), so the halves are the first and second half of
    the epoch in every env: independent up to the few episodes that cross the middle. Averaged over ranks
    as :func:`cmdp.surrogates.build_surrogates` averages the full-batch gradients (the same
    :func:`cmdp.surrogates.surrogate_gradients`)."""
    n = len(batch)
    halves = [surrogate_gradients(actor, batch, adv, sample=rows) for rows in (slice(0, n // 2), slice(n // 2, n))]
    return [h[0] for h in halves], [h[1] for h in halves], (halves[0][2], halves[1][2])


class CriticFitter:
    """Minibatch Adam on the squared errors of both critics (one optimiser; Adam is per-parameter), plus
    ``critic_l2`` ||theta||^2 over both critics' parameters when set (the logged losses exclude it): the
    autograd engine (``--engine autograd``)."""

    def __init__(self, agent: ActorCritic, config: TrustRegionConfig, generator: torch.Generator) -> None:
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
                penalty = cfg.critic_l2 * sum(p.pow(2).sum() for p in self.params) if cfg.critic_l2 else 0.0
                (loss_v + loss_vc + penalty).backward()
                distributed.average_gradients(self.params, float(len(idx)))
                self.optimizer.step()
                totals += torch.stack([loss_v.detach(), loss_vc.detach()]) * len(idx)
        loss_v, loss_vc = (totals / n).tolist()
        return {"loss_v": loss_v, "loss_vc": loss_vc}

    def state_dict(self) -> dict[str, Any]:
        return self.optimizer.state_dict()

    def load_state_dict(self, saved: dict[str, Any]) -> None:
        """torch.optim.Adam's state; a flat fitter's checkpoint is refused (its moments are in another layout)."""
        if saved.get("engine") == "flat":
            raise BadInputError("bad value for engine: 'autograd'; this checkpoint's critic optimiser state was "
                                "saved by the flat critic fitter, which this run does not use (--engine autograd, "
                                "or critics the flat stack cannot hold): resume with --engine flat")
        self.optimizer.load_state_dict(saved)


def make_critic_fitter(agent: ActorCritic, config: SecondOrderConfig,
                       generator: torch.Generator) -> CriticFitter | FlatCriticFitter:
    """The flat fitter under ``--engine flat`` where both critics fit a ``FlatStack``; ``CriticFitter``
    otherwise (``--engine autograd``, or critics of other modules)."""
    if config.engine == "flat" and FlatCriticFitter.supports(agent):
        return FlatCriticFitter(agent, config, generator)
    return CriticFitter(agent, config, generator)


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


def apply_proposal(agent: ActorCritic, batch: Batch, data: SurrogateData, proposal: ProposedStep,
                   config: TrustRegionConfig, adv: torch.Tensor | None = None) -> tuple[UpdateRecord, float]:
    """Line-search ``proposal`` on ``batch`` (``config``'s backtracking; the policy stays where it is when there
    is no step) and record what happened: the update's bookkeeping columns and the line search's seconds.
    ``data`` are the surrogates the step was computed from, ``adv`` the reward advantage they used."""
    outcome = proposal.outcome or SolveOutcome(None, "", NAN, "", 0.0)
    if proposal.x is None or proposal.acceptance is None:  # both or neither (ProposedStep checks)
        record = UpdateRecord(prediction=NO_PREDICTION, full_step=NOT_MEASURED,
                              applied=SurrogateValues(0.0, 0.0, 0.0, (0.0,) * data.m), ls_steps=0,
                              ls_accepted=False, ls_fraction=0.0, ls_reject="", case=proposal.case,
                              solve_time=outcome.time, solver_backend=outcome.backend,
                              solver_disagreement=outcome.disagreement,
                              skip_reason=outcome.skip_reason or proposal.case, multiplier=proposal.multiplier)
        return record, 0.0
    ls = line_search(agent, batch, proposal.x, proposal.acceptance, config.backtrack_coef,
                     config.line_search_steps, adv)
    record = UpdateRecord(prediction=predict(data, proposal.x), full_step=ls.full_step, applied=ls.applied,
                          ls_steps=ls.steps, ls_accepted=ls.accepted, ls_fraction=ls.fraction, ls_reject=ls.reject,
                          case=proposal.case, solve_time=outcome.time, solver_backend=outcome.backend,
                          solver_disagreement=outcome.disagreement, skip_reason="", multiplier=proposal.multiplier)
    return record, ls.time


class SecondOrderAlgorithm(Algorithm):
    """Runs the update pipeline; subclasses give ``propose`` (the step) and optionally ``objective_advantage``
    (the reward advantage, e.g. TRPO-L's Lagrangian one) and ``needs_cost_direction`` (whether H^-1 b is
    needed)."""

    needs_cost_direction = True

    def __init__(self, agent: ActorCritic, config: SecondOrderConfig, train: TrainConfig) -> None:
        super().__init__(agent, config, train)
        self.generator = torch.Generator().manual_seed(train.seed + 7919 * distributed.rank())
        self.critics = make_critic_fitter(agent, config, self.generator)
        self._said_units = False

    def objective_advantage(self, batch: Batch) -> torch.Tensor:
        return batch.adv

    def propose(self, data: SurrogateData, directions: NaturalDirections) -> ProposedStep:
        raise NotImplementedError

    def corrected_proposal(self, batch: Batch, adv: torch.Tensor, data: SurrogateData,
                           directions: NaturalDirections) -> tuple[ProposedStep, float]:
        """The step and the shift added to c for it (``cost_optimism``; NaN where none is applied): here
        ``propose`` as it is; the constrained methods may correct c for the batch noise first."""
        return self.propose(data, directions), NAN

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
        proposal, optimism = self.corrected_proposal(batch, adv, data, directions)
        record, ls_time = apply_proposal(self.agent, batch, data, proposal, cfg, adv)
        start = time.perf_counter()
        losses = self.critics.fit(batch)
        v, w = directions.v, directions.w
        q = float(data.g @ v)
        # r and s are scalars for one constraint; with m they are g'H^-1 B' [m] and B H^-1 B' [m, m]: NaN here
        r, s = (float(data.g @ w), float(data.b @ w)) if w is not None and w.ndim == 1 else (NAN, NAN)
        per_key = {} if data.m == 1 else per_constraint_columns(train, record)
        return {**record.metrics(), **constraint_metrics(data, train.cost_key_list()), **per_key,
                "recovery_violation": proposal.recovery_violation, "cost_optimism": optimism,
                "q": q, "r": r, "s": s,
                "cg_residual": directions.residual, **losses, "time_surrogate": data.build_time,
                "time_cg": directions.time, "time_line_search": ls_time,
                "time_critic": time.perf_counter() - start}

    def state_dict(self) -> dict[str, Any]:
        """The critic optimiser's state (torch.optim.Adam's, or the flat fitter's, marked ``engine: flat``)
        and the generator's."""
        return {"critic_optimizer": self.critics.state_dict(), "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Either fitter's state: the flat fitter also reads torch.optim.Adam's (checkpoints of the autograd
        engine and of every cmdp before the flat fitter); the autograd one refuses the flat fitter's."""
        self.critics.load_state_dict(state["critic_optimizer"])
        self.generator.set_state(state["generator"])


class SubproblemAlgorithm(SecondOrderAlgorithm):
    """A second-order method whose step solves a convex subproblem of kind ``problem_kind`` ("cpo" or
    "pcpo") with the ``--solver`` backend (CPO, PCPO): the solver settings are checked against the backends
    that solve that kind before the run starts, and with m > 1 constraints the one-constraint analytic
    backend is replaced (:func:`cmdp.algorithms.subproblem.several_constraint_backends`)."""

    uses_solver = True
    max_constraints = None
    problem_kind: ClassVar[str]
    config: SubproblemConfig

    def __init__(self, agent: ActorCritic, config: SubproblemConfig, train: TrainConfig) -> None:
        train = several_constraint_backends(train, self.problem_kind)
        check_backends(train, self.problem_kind)
        if config.cost_noise != "none" and len(train.cost_key_list()) > 1:
            raise BadInputError(f"bad value for cost_noise: {config.cost_noise!r} with "
                                f"{len(train.cost_key_list())} constraints; valid: none (the split correction "
                                "takes one constraint)")
        super().__init__(agent, config, train)

    def cost_metric_is_fisher(self) -> bool:
        """Whether the step's cost direction is H^-1 b (CPO, PCPO-kl) rather than b itself (PCPO-l2)."""
        return True

    def corrected_proposal(self, batch: Batch, adv: torch.Tensor, data: SurrogateData,
                           directions: NaturalDirections) -> tuple[ProposedStep, float]:
        """``--cost-noise split``: the step solved with c + u, u = E[b.x - b_hat.x] the excess of the true
        over the batch's cost change of the step (:func:`cmdp.surrogates.units.step_optimism`, the noise
        traces from the batch's two halves, :func:`half_gradients`). u depends on the step, so two
        fixed-point rounds: x_0 on c, x_1 on c + u(x_0), x_2 on c + u(x_1). A round with no step keeps the
        one before. The line search then bounds the cost rise by max(-(c + u), 0) as well."""
        proposal = self.propose(data, directions)
        if self.config.cost_noise == "none" or proposal.x is None or directions.w is None:
            return proposal, NAN
        gs, bs, sizes = half_gradients(self.agent.actor, batch, adv)
        d_b = bs[0] - bs[1]
        hinv_db = conjugate_gradient(data.fvp.numpy, d_b, iters=self.config.cg_iters).x
        fisher = self.cost_metric_is_fisher()
        noise = split_noise((bs[0], bs[1]), (gs[0], gs[1]), sizes, hinv_db, hinv_db if fisher else d_b)
        minv_b = directions.w if fisher else data.b
        used = 0.0  # the shift the current proposal was solved with
        for _ in range(2):
            assert proposal.x is not None
            shift = step_optimism(proposal.x, directions.v, minv_b, noise)
            constraint = dataclasses.replace(data.constraint, c=data.constraint.c + shift)
            shifted = self.propose(dataclasses.replace(data, constraint=constraint, constraints=(constraint,)),
                                   directions)
            if shifted.x is None:
                break
            proposal, used = shifted, shift
        return proposal, used
