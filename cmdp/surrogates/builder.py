"""Batch + actor -> the data of one trust-region subproblem (g, b, c, H) and the CPO / PCPO problem itself.

Two forms of the problem:
- reduced (any network): H is the matrix-free Fisher-vector product, and H^-1 g, H^-1 b come from conjugate
  gradient; the solvers then work exactly in span{H^-1 g, H^-1 b};
- dense (small networks): H is the explicit damped Fisher from torch.func, so a solver can work in R^n and
  the reduced answer can be checked against it.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch

from cmdp import distributed
from cmdp.batch import Batch
from cmdp.errors import BadInputError
from cmdp.policies import Actor
from cmdp.solvers import CPOProblem, PCPOProblem, conjugate_gradient
from cmdp.surrogates.fisher import FisherVectorProduct, explicit_fisher
from cmdp.surrogates.flat import flat_grad, trainable
from cmdp.surrogates.units import ConstraintValue


@dataclass
class SurrogateData:
    """What one update's subproblems are made of.

    g, b ``[n]`` float64: gradients of the reward and cost surrogates (per step) at the current policy;
    ``constraint`` holds c = (J_c - d) / T in the units of b . x; ``fvp`` is v -> (F + damping I) v;
    ``build_time`` the seconds spent here (forward, two gradients, the KL graph).

    With m constraints b is ``[m, n]`` (row i the gradient of constraint i's surrogate), ``constraints`` holds
    the m ConstraintValues and ``c`` is ``[m]``; ``constraint`` is then the first one.
    """

    g: np.ndarray
    b: np.ndarray
    constraint: ConstraintValue
    fvp: FisherVectorProduct
    build_time: float
    constraints: tuple[ConstraintValue, ...] = ()

    def __post_init__(self) -> None:
        if not self.constraints:
            self.constraints = (self.constraint,)

    @property
    def m(self) -> int:
        """The number of constraints."""
        return len(self.constraints)

    @property
    def c(self) -> float | np.ndarray:
        """c = (J_c - d) / T: a float for one constraint, ``[m]`` for several."""
        return self.constraint.c if self.m == 1 else np.array([k.c for k in self.constraints])

    @property
    def n(self) -> int:
        return self.g.size


def fisher_rows(n: int, fraction: float, generator: torch.Generator) -> torch.Tensor | None:
    """Indices of the batch rows the Fisher is estimated on: a random ``fraction`` of n, or None for all."""
    if not 0 < fraction <= 1:
        raise BadInputError(f"the Fisher subsample fraction must lie in (0, 1], got {fraction!r}")
    if fraction == 1:
        return None
    return torch.randperm(n, generator=generator)[: max(1, int(round(fraction * n)))]


def surrogate_gradients(actor: Actor, batch: Batch, adv: torch.Tensor,
                        sample: slice | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """g = grad mean(ratio * adv) ``[n]`` and b = grad mean(ratio * adv_c) ``[n]`` (``[m, n]``, one row per cost
    column, when ``batch.adv_c`` is ``[N, m]``), float64, averaged over ranks weighted by the rows used, and
    that weight: over the ``sample`` rows of the batch (all when None), at the current parameters."""
    params = trainable(actor)
    obs, act, logp = (batch.obs, batch.act, batch.logp) if sample is None else (
        batch.obs[sample], batch.act[sample], batch.logp[sample])
    adv_c = batch.adv_c if sample is None else batch.adv_c[sample]
    adv = adv if sample is None else adv[sample]
    ratio = torch.exp(actor.distribution(obs).log_prob(act) - logp)
    g = flat_grad((ratio * adv).mean(), params, retain_graph=True)
    weight = float(ratio.shape[0])
    if adv_c.ndim == 2:
        m = adv_c.shape[1]
        b = torch.stack([flat_grad((ratio * adv_c[:, i]).mean(), params, retain_graph=i < m - 1)
                         for i in range(m)])
    else:
        b = flat_grad((ratio * adv_c).mean(), params)
    g_avg, b_avg = (distributed.weighted_mean(t, weight).detach().to(torch.float64).numpy() for t in (g, b))
    return g_avg, b_avg, weight


def build_surrogates(actor: Actor, batch: Batch, constraint: ConstraintValue | Sequence[ConstraintValue],
                     damping: float, adv: torch.Tensor | None = None,
                     rows: torch.Tensor | None = None) -> SurrogateData:
    """g (of mean(ratio * adv), ``adv`` defaulting to ``batch.adv``), b (of mean(ratio * adv_c)) and the
    Fisher-vector product on ``rows`` of the batch (all rows when None), averaged over ranks
    (:func:`surrogate_gradients`).

    With m constraints (``batch.adv_c [N, m]`` and m ConstraintValues) b is ``[m, n]``, one gradient per column."""
    start = time.perf_counter()
    constraints = (constraint,) if isinstance(constraint, ConstraintValue) else tuple(constraint)
    if batch.adv_c.ndim == 2 and batch.adv_c.shape[1] != len(constraints):
        raise BadInputError(f"{batch.adv_c.shape[1]} cost columns but {len(constraints)} constraint values")
    g_avg, b_avg, _ = surrogate_gradients(actor, batch, batch.adv if adv is None else adv)
    obs, old = (batch.obs, batch.old_params) if rows is None else (batch.obs[rows], batch.old_params[rows])
    fvp = FisherVectorProduct(actor, obs, old, damping)
    return SurrogateData(g_avg, b_avg, constraints[0], fvp, time.perf_counter() - start, constraints)


@dataclass(frozen=True)
class NaturalDirections:
    """v = H^-1 g and w = H^-1 b ``[n]`` (``[m, n]`` for m constraints; w None when not asked for) by conjugate
    gradient.

    ``residual`` is the largest relative residual |H u - rhs| / |rhs| of the solves (CG's recursive one);
    ``time`` in seconds.
    """

    v: np.ndarray
    w: np.ndarray | None
    residual: float
    time: float


def natural_directions(data: SurrogateData, iters: int, with_cost: bool = True) -> NaturalDirections:
    """H^-1 g (and H^-1 b) by ``iters`` steps of conjugate gradient on the Fisher-vector product."""
    start = time.perf_counter()
    solves, residual = [], 0.0
    cost_rows = list(np.atleast_2d(data.b)) if with_cost else []
    for rhs in (data.g, *cost_rows):
        result = conjugate_gradient(data.fvp.numpy, rhs, iters=iters)
        if result.residual_norms[0] > 0:  # the recursive residual: no extra product needed
            residual = max(residual, float(result.residual_norms[-1] / result.residual_norms[0]))
        solves.append(result.x)
    w = (solves[1] if data.b.ndim == 1 else np.stack(solves[1:])) if with_cost else None
    return NaturalDirections(solves[0], w, residual, time.perf_counter() - start)


def dense_fisher(actor: Actor, batch: Batch, damping: float, rows: torch.Tensor | None = None) -> np.ndarray:
    """The explicit damped Fisher ``[n, n]`` float64 on ``rows`` of the batch (small networks only)."""
    obs, old = (batch.obs, batch.old_params) if rows is None else (batch.obs[rows], batch.old_params[rows])
    return explicit_fisher(actor, obs, old, damping).detach().to(torch.float64).numpy()


def cpo_problem(data: SurrogateData, delta: float, directions: NaturalDirections | None = None,
                H: np.ndarray | None = None) -> CPOProblem:
    """The CPO subproblem max g.x s.t. b.x + c <= 0, 1/2 x'Hx <= delta.

    Reduced form with ``directions`` (H the Fisher-vector product), dense form with ``H`` ``[n, n]``.
    """
    if H is not None and directions is None:
        return CPOProblem(g=data.g, b=data.b, c=data.c, delta=delta, H=H)
    if directions is None or H is not None:  # neither, or both
        raise BadInputError("give either directions (reduced form) or a dense H, not both or neither")
    if directions.w is None:
        raise BadInputError("the reduced CPO problem needs H^-1 b: call natural_directions(with_cost=True)")
    return CPOProblem(g=data.g, b=data.b, c=data.c, delta=delta, H=data.fvp.numpy, Hinv_g=directions.v,
                      Hinv_b=directions.w)


def pcpo_problem(data: SurrogateData, delta: float, metric: Literal["kl", "l2"],
                 directions: NaturalDirections | None = None, H: np.ndarray | None = None) -> PCPOProblem:
    """The PCPO step: x_r = sqrt(2 delta / g'H^-1 g) H^-1 g projected onto b.x + c <= 0 in metric "kl" (L = H)
    or "l2" (L = I). Reduced form with ``directions``, dense form with ``H`` ``[n, n]``."""
    if H is not None and directions is None:
        return PCPOProblem(g=data.g, b=data.b, c=data.c, delta=delta, H=H, metric=metric)
    if directions is None or H is not None:  # neither, or both
        raise BadInputError("give either directions (reduced form) or a dense H, not both or neither")
    return PCPOProblem(g=data.g, b=data.b, c=data.c, delta=delta, H=data.fvp.numpy, metric=metric,
                       Hinv_g=directions.v, Hinv_b=directions.w)
